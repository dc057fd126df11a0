"""Actor and twin-critic MLPs (flax.linen) with pure init/apply functions.

An actor may carry a fixed linear prior policy: action = squash(obs @ prior + MLP(obs)), with the
prior an (obs_dim, act_dim) matrix held in its parameters (params["params"]["prior"]) but never
trained (its gradient is stopped) and the MLP's output layer initialised to zero, so that a fresh
actor *is* the prior and learning adds a residual to it (residual policy learning). The squash is
tanh, or soft_clip (td3.actor_squash; uavjax/deploy/numpy_policy.squash, the one definition the
export shares), under which a linear prior is exactly the clipped classical tracker below |0.9|.

The twin critics are one Q network: two independent inits stacked on a leading ensemble axis
(every critic parameter leaf has shape (2, ...)) and an apply vmapped over that axis.
"""

from __future__ import annotations

from typing import Any, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from uavjax.deploy.numpy_policy import squash

NUM_CRITICS = 2


class MLP(nn.Module):
    """Dense layers with relu between them (LayerNorm before each relu if layer_norm) and a linear
    output layer (zero-initialised if zero_output)."""

    hidden_sizes: Sequence[int]
    out_dim: int
    zero_output: bool = False
    layer_norm: bool = False

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """(..., in_dim) -> (..., out_dim)."""
        for width in self.hidden_sizes:
            x = nn.Dense(width)(x)
            x = nn.relu(nn.LayerNorm()(x) if self.layer_norm else x)
        if self.zero_output:
            return nn.Dense(self.out_dim, kernel_init=nn.initializers.zeros)(x)
        return nn.Dense(self.out_dim)(x)


class Actor(nn.Module):
    """Deterministic policy obs -> action in [-1, 1]^act_dim, optionally a residual on a linear prior."""

    hidden_sizes: Sequence[int]
    act_dim: int
    linear_prior: bool = False
    squash: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        """(..., obs_dim) -> (..., act_dim)."""
        pre_squash = MLP(self.hidden_sizes, self.act_dim, zero_output=self.linear_prior)(obs)
        if self.linear_prior:  # static network shape, not a traced value
            prior = self.param("prior", nn.initializers.zeros, (obs.shape[-1], self.act_dim))
            pre_squash = pre_squash + obs @ jax.lax.stop_gradient(prior)
        return squash(pre_squash, self.squash, jnp)


class QNetwork(nn.Module):
    """One state-action value function."""

    hidden_sizes: Sequence[int]
    layer_norm: bool = False
    split: bool = False  # Q = V(obs) + A(obs, action), two MLPs

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        """(..., obs_dim), (..., act_dim) -> (...)."""
        q = MLP(self.hidden_sizes, 1, layer_norm=self.layer_norm)(jnp.concatenate([obs, action], axis=-1))[..., 0]
        if self.split:  # static network shape
            q = q + MLP(self.hidden_sizes, 1, layer_norm=self.layer_norm)(obs)[..., 0]
        return q


def actor_init(hidden_sizes: Sequence[int], obs_dim: int, act_dim: int, key: jax.Array, prior=None) -> Any:
    """Fresh actor parameters; prior (obs_dim, act_dim) makes it a residual actor on that linear policy."""
    params = Actor(tuple(hidden_sizes), act_dim, prior is not None).init(key, jnp.zeros((1, obs_dim)))
    if prior is None:
        return params
    prior = jnp.asarray(prior, jnp.float32)
    if prior.shape != (obs_dim, act_dim):
        raise ValueError(f"actor prior must have shape {(obs_dim, act_dim)}, got {prior.shape}")
    return {"params": {**params["params"], "prior": prior}}


def actor_apply(hidden_sizes: Sequence[int], act_dim: int, params: Any, obs: jax.Array,
                squash_kind: str = "tanh") -> jax.Array:
    """Deterministic actions (..., act_dim) for obs (..., obs_dim) (a residual actor if params hold a prior)."""
    return Actor(tuple(hidden_sizes), act_dim, "prior" in params["params"], squash_kind).apply(params, obs)


def critic_init(hidden_sizes: Sequence[int], obs_dim: int, act_dim: int, key: jax.Array,
                layer_norm: bool = False, split: bool = False) -> Any:
    """Twin critic parameters, each leaf stacked on a leading axis of NUM_CRITICS."""
    # Independent inits stacked (not vmapped): same result, but XLA on CPU compiles vmapped
    # threefry much more slowly.
    net = QNetwork(tuple(hidden_sizes), layer_norm, split)
    dummy_obs, dummy_action = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
    members = [net.init(k, dummy_obs, dummy_action) for k in jax.random.split(key, NUM_CRITICS)]
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *members)


def critic_apply(hidden_sizes: Sequence[int], params: Any, obs: jax.Array, action: jax.Array,
                 layer_norm: bool = False, split: bool = False) -> jax.Array:
    """Both critics' values (NUM_CRITICS, ...) for obs (..., obs_dim) and action (..., act_dim)."""
    net = QNetwork(tuple(hidden_sizes), layer_norm, split)
    return jax.vmap(net.apply, in_axes=(0, None, None))(params, obs, action)


def first_critic_apply(hidden_sizes: Sequence[int], params: Any, obs: jax.Array, action: jax.Array,
                       layer_norm: bool = False, split: bool = False) -> jax.Array:
    """The first critic's values (...) only; the actor loss uses Q1 as in TD3."""
    q1_params = jax.tree.map(lambda leaf: leaf[0], params)
    return QNetwork(tuple(hidden_sizes), layer_norm, split).apply(q1_params, obs, action)


def prior_apply(params: Any, obs: jax.Array, squash_kind: str = "tanh") -> jax.Array:
    """The residual actor's prior alone: squash(obs @ prior) (..., act_dim)."""
    return squash(obs @ jax.lax.stop_gradient(params["params"]["prior"]), squash_kind, jnp)


def layer_names(mlp: Any) -> list[str]:
    """The Dense layers' names of an actor's or critic's MLP parameters (Dense_0, Dense_1, ...), input layer first."""
    return sorted(mlp, key=lambda name: int(name.split("_")[1]))


def bare_prior(params: Any) -> Any:
    """A residual actor's parameters with its MLP's output layer zeroed: the actor then flies its prior alone
    (what a fresh residual actor is). Numpy leaves; a batched actor keeps its leading axis."""
    mlp = dict(params["params"]["MLP_0"])
    last = layer_names(mlp)[-1]
    mlp[last] = jax.tree.map(np.zeros_like, mlp[last])
    return {"params": {**params["params"], "MLP_0": mlp}}
