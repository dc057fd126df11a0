"""Run brax's own trainers (brax.training.agents.sac / ppo) on a TrackingEnv.

    from uavjax.interop.brax_training import ensure_brax_compat, StageEnv
    ensure_brax_compat()                       # before brax's trainers run
    from brax.training.agents.sac import train as sac
    make_policy, params, _ = sac.train(StageEnv(env, env.make_params(...)), num_timesteps=..., ...)

brax 0.14.2's trainers call `jax.device_put_replicated`, which jax >= 0.10 no longer provides
(accessing it raises AttributeError). `ensure_brax_compat` defines it again, only when it is
missing, as the documented replacement: stack one copy per device along a new leading axis and
place the stack with one shard per device (for one device: a plain device_put of the stack), the
replacement that jax's pmap migration guide gives for the jit/shard_map-based pmap (the default
since jax 0.8). Nothing else of jax is touched; brax's jax.pmap calls run as they are.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State, Wrapper


def _device_put_replicated(x, devices):
    """Stand-in for the removed jax.device_put_replicated: leaves (len(devices), ...) sharded over devices."""
    devices = list(devices)
    stacked = jax.tree.map(lambda a: np.stack([np.asarray(a)] * len(devices)), x)
    if len(devices) == 1:
        return jax.device_put(stacked, devices[0])
    mesh = jax.sharding.Mesh(np.asarray(devices), ("replica",))
    sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("replica"))
    return jax.device_put(stacked, sharding)


def has_device_put_replicated() -> bool:
    """Whether this jax still provides a working jax.device_put_replicated."""
    try:
        return callable(getattr(jax, "device_put_replicated"))
    except AttributeError:
        return False


def ensure_brax_compat() -> bool:
    """Defines jax.device_put_replicated if this jax lacks it; returns True if it patched."""
    if has_device_put_replicated():
        return False
    jax.device_put_replicated = _device_put_replicated
    return True


class StageEnv(Wrapper):
    """A TrackingEnv with fixed EnvParams (scenario mix, reward kind) behind the plain brax Env API."""

    def __init__(self, env: Env, params):
        super().__init__(env)
        self.params = params

    def reset(self, rng: jax.Array) -> State:
        """A new episode drawn with this wrapper's params."""
        return self.env.reset(rng, self.params)

    def step(self, state: State, action: jax.Array) -> State:
        """One policy step with this wrapper's params.

        Metrics that wrappers above added to the state (brax's EvalWrapper adds 'reward' on reset)
        are carried over, so the state's pytree structure stays the same inside their scans.
        """
        new = self.env.step(state, action, self.params)
        return new.replace(metrics={**state.metrics, **new.metrics})


def brax_policy(make_policy: Callable) -> Callable:
    """policy(params, obs) -> action for uavjax.evaluation.rollout, from a brax make_policy (deterministic)."""

    def policy(params, obs):
        action, _ = make_policy(params, deterministic=True)(obs[None], jax.random.PRNGKey(0))
        return jnp.clip(action[0], -1.0, 1.0)

    return policy
