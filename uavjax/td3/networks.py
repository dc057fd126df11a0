"""Actor and twin-critic MLPs (flax.linen) with pure init/apply functions.

The twin critics are one Q network: two independent inits stacked on a leading ensemble axis
(every critic parameter leaf has shape (2, ...)) and an apply vmapped over that axis.
"""

from __future__ import annotations

from typing import Any, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

NUM_CRITICS = 2


class MLP(nn.Module):
    """Dense layers with relu between them and a linear output layer."""

    hidden_sizes: Sequence[int]
    out_dim: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """(..., in_dim) -> (..., out_dim)."""
        for width in self.hidden_sizes:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.out_dim)(x)


class Actor(nn.Module):
    """Deterministic policy obs -> action in [-1, 1]^act_dim."""

    hidden_sizes: Sequence[int]
    act_dim: int

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        """(..., obs_dim) -> (..., act_dim)."""
        return jnp.tanh(MLP(self.hidden_sizes, self.act_dim)(obs))


class QNetwork(nn.Module):
    """One state-action value function."""

    hidden_sizes: Sequence[int]

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        """(..., obs_dim), (..., act_dim) -> (...)."""
        return MLP(self.hidden_sizes, 1)(jnp.concatenate([obs, action], axis=-1))[..., 0]


def actor_init(hidden_sizes: Sequence[int], obs_dim: int, act_dim: int, key: jax.Array) -> Any:
    """Fresh actor parameters."""
    return Actor(tuple(hidden_sizes), act_dim).init(key, jnp.zeros((1, obs_dim)))


def actor_apply(hidden_sizes: Sequence[int], act_dim: int, params: Any, obs: jax.Array) -> jax.Array:
    """Deterministic actions (..., act_dim) for obs (..., obs_dim)."""
    return Actor(tuple(hidden_sizes), act_dim).apply(params, obs)


def critic_init(hidden_sizes: Sequence[int], obs_dim: int, act_dim: int, key: jax.Array) -> Any:
    """Twin critic parameters, each leaf stacked on a leading axis of NUM_CRITICS."""
    # Independent inits stacked (not vmapped): same result, but XLA on CPU compiles vmapped
    # threefry much more slowly.
    net = QNetwork(tuple(hidden_sizes))
    dummy_obs, dummy_action = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
    members = [net.init(k, dummy_obs, dummy_action) for k in jax.random.split(key, NUM_CRITICS)]
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *members)


def critic_apply(hidden_sizes: Sequence[int], params: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
    """Both critics' values (NUM_CRITICS, ...) for obs (..., obs_dim) and action (..., act_dim)."""
    net = QNetwork(tuple(hidden_sizes))
    return jax.vmap(net.apply, in_axes=(0, None, None))(params, obs, action)


def first_critic_apply(hidden_sizes: Sequence[int], params: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
    """The first critic's values (...) only; the actor loss uses Q1 as in TD3."""
    q1_params = jax.tree.map(lambda leaf: leaf[0], params)
    return QNetwork(tuple(hidden_sizes)).apply(q1_params, obs, action)
