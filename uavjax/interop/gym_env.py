"""Gymnasium interfaces to the tracking env (optional extra `gym`): vector env, single env, SB3 VecEnv.

    from uavjax.interop.gym_env import TrackingVectorEnv
    envs = TrackingVectorEnv(num_envs=64)                 # gymnasium.vector.VectorEnv, numpy in / out
    obs, infos = envs.reset(seed=0)                       # obs (64, 13) float32
    obs, rewards, terminations, truncations, infos = envs.step(actions)   # actions (64, 2) in [-1, 1]

TrackingVectorEnv runs the jitted, vmapped TrackingEnv.step_autoreset on the device and moves one
tuple of numpy arrays to the host per step (obs, reward, terminated, truncated, final obs, image
error). Autoreset is **same-step** (metadata["autoreset_mode"] = AutoresetMode.SAME_STEP): where an
episode ends, `step` already returns the first observation of the next episode, and the true last
observation is in infos["final_obs"][i] (a dense (N, 13) array, valid where infos["_final_obs"][i]).
This is the mode off-policy learners need (the replay buffer stores final_obs as next_obs, and
bootstraps through truncations), and it is what SB3's VecEnv does ("terminal_observation").

TrackingGymEnv is one episode at a time as a gymnasium.Env (jitted reset / step, no vmap): for
gymnasium's env checker, wrappers and tools that want a single env. SB3 users should take
`sb3_vec_env(TrackingVectorEnv(n))` instead of DummyVecEnv([TrackingGymEnv] * n): the adapter keeps
all n episodes in one device call per step, where DummyVecEnv makes n calls of one env each.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from uavjax.config import Config
from uavjax.env.tracking import EnvParams, TrackingEnv

SEED_RANGE = 2 ** 31 - 1


def observation_space(env: TrackingEnv) -> spaces.Box:
    """The observation Box of one env (float32; unbounded, fields and scales in uavjax/env/observation.py)."""
    return spaces.Box(-np.inf, np.inf, (env.observation_size,), np.float32)


def action_space(env: TrackingEnv) -> spaces.Box:
    """The action Box of one env: velocity commands in y, z as fractions of max_speed_m_s, in [-1, 1]."""
    return spaces.Box(-1.0, 1.0, (env.action_size,), np.float32)


def _host(state) -> tuple:
    return state.obs, state.reward, state.info["terminated"] > 0, state.info["truncation"] > 0


class TrackingVectorEnv(gymnasium.vector.VectorEnv):
    """num_envs tracking episodes in one jitted, vmapped call per step; same-step autoreset.

    config (or a built env) fixes the plant and episode rules; params (EnvParams, default the env's
    own) the scenarios, reward and disturbances, e.g. env.make_params(scenario_weights={"square": 1}).
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int, config: Config | None = None, env: TrackingEnv | None = None,
                 params: EnvParams | None = None):
        self.env = env if env is not None else TrackingEnv(config if config is not None else Config())
        self.params = self.env.params if params is None else params
        self.num_envs = int(num_envs)
        self.single_observation_space = observation_space(self.env)
        self.single_action_space = action_space(self.env)
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._state = None
        self._reset = jax.jit(jax.vmap(self.env.reset, in_axes=(0, None)))
        self._merge = jax.jit(lambda mask, fresh, state: jax.tree.map(
            lambda a, b: jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - 1)), a, b), fresh, state))

        def step_fn(state, actions, params):
            final, restarted = jax.vmap(self.env.step_autoreset, in_axes=(0, 0, None))(state, actions, params)
            return restarted, (restarted.obs,) + _host(final)[1:] + (final.obs, final.metrics["image_error"])

        self._step = jax.jit(step_fn, donate_argnums=0)

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        """Resets every env (or those in options["reset_mask"]); seed: one int for all, or one per env."""
        if isinstance(seed, (list, tuple, np.ndarray)):
            if len(seed) != self.num_envs:
                raise ValueError(f"expected {self.num_envs} seeds, got {len(seed)}")
            keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(np.asarray(seed, np.int64) % SEED_RANGE, jnp.uint32))
        else:
            super().reset(seed=seed)  # seeds self.np_random when seed is an int
            keys = jax.random.split(jax.random.PRNGKey(int(self.np_random.integers(SEED_RANGE))), self.num_envs)
        fresh = self._reset(keys, self.params)
        if options and "reset_mask" in options:
            if self._state is None:
                raise ValueError("reset_mask needs a full reset first")
            fresh = self._merge(jnp.asarray(np.asarray(options["reset_mask"], bool)), fresh, self._state)
        self._state = fresh
        return np.asarray(jax.device_get(fresh.obs)), {}

    def step(self, actions):
        """One policy step of every env; where an episode ends, obs is already the next episode's first."""
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        actions = jnp.asarray(np.asarray(actions, np.float32).reshape(self.num_envs, -1))
        self._state, host = self._step(self._state, actions, self.params)
        obs, reward, terminated, truncated, final_obs, image_error = jax.device_get(host)  # the step's one transfer
        done = terminated | truncated
        infos = {"image_error": image_error, "_image_error": np.ones(self.num_envs, bool)}
        if done.any():
            infos.update(final_obs=final_obs, _final_obs=done)
        return obs, reward, terminated, truncated, infos

    def close_extras(self, **kwargs):
        """Drops the device state."""
        self._state = None


@functools.partial(jax.jit, static_argnums=0)
def _reset_one(env: TrackingEnv, key, params):
    return env.reset(key, params)


@functools.partial(jax.jit, static_argnums=0)
def _step_one(env: TrackingEnv, state, action, params):
    state = env.step(state, action, params)
    return state, _host(state)


class TrackingGymEnv(gymnasium.Env):
    """One tracking episode at a time as a gymnasium.Env; envs on one TrackingEnv share the compiled step."""

    metadata = {"render_modes": []}

    def __init__(self, config: Config | None = None, env: TrackingEnv | None = None, params: EnvParams | None = None):
        self.env = env if env is not None else TrackingEnv(config if config is not None else Config())
        self.params = self.env.params if params is None else params
        self.observation_space = observation_space(self.env)
        self.action_space = action_space(self.env)
        self._state = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """A new episode, drawn from self.np_random (seeded when seed is given)."""
        super().reset(seed=seed)
        key = jax.random.PRNGKey(int(self.np_random.integers(SEED_RANGE)))
        self._state = _reset_one(self.env, key, self.params)
        return np.asarray(jax.device_get(self._state.obs)), {}

    def step(self, action):
        """One policy step; call reset() after terminated or truncated."""
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        self._state, host = _step_one(self.env, self._state, jnp.asarray(np.asarray(action, np.float32)), self.params)
        obs, reward, terminated, truncated = jax.device_get(host)
        return obs, float(reward), bool(terminated), bool(truncated), {}


def sb3_vec_env(vector_env: TrackingVectorEnv):
    """A stable_baselines3 VecEnv over a TrackingVectorEnv (needs stable-baselines3)."""
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    class TrackingSB3VecEnv(VecEnv):
        """SB3's VecEnv API (terminal_observation, TimeLimit.truncated) on the jitted vector env."""

        def __init__(self, venv: TrackingVectorEnv):
            self.venv = venv
            self._actions = None
            super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

        def reset(self):
            seeds = None if self._seeds[0] is None else [int(s) for s in self._seeds]
            obs, _ = self.venv.reset(seed=seeds)
            self._reset_seeds()
            self._reset_options()
            return obs

        def step_async(self, actions):
            self._actions = actions

        def step_wait(self):
            obs, reward, terminated, truncated, infos = self.venv.step(self._actions)
            done = terminated | truncated
            out = [{"TimeLimit.truncated": bool(truncated[i] and not terminated[i])} for i in range(self.num_envs)]
            for i in np.flatnonzero(done):
                out[i]["terminal_observation"] = infos["final_obs"][i]
            return obs, reward, done, out

        def close(self):
            self.venv.close()

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.venv, attr_name)] * len(list(self._get_indices(indices)))

        def set_attr(self, attr_name, value, indices=None):
            setattr(self.venv, attr_name, value)

        def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
            result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
            return [result] * len(list(self._get_indices(indices)))

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(list(self._get_indices(indices)))

    return TrackingSB3VecEnv(vector_env)
