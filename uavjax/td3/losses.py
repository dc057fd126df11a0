"""TD3 targets and losses as pure functions of parameters, a batch and explicit apply functions.

`actor_fn(params, obs) -> action`, `critic_fn(params, obs, action) -> (2, B)` and
`q1_fn(params, obs, action) -> (B,)` are the network apply functions with sizes bound.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp

from uavjax.td3.types import Transition


def smoothed_target_action(
    actor_fn: Callable, target_actor_params: Any, next_obs: jax.Array, key: jax.Array,
    policy_noise: float, noise_clip: float,
) -> jax.Array:
    """Target policy smoothing: clip(pi'(s') + clip(N(0, policy_noise), +-noise_clip), -1, 1)."""
    action = actor_fn(target_actor_params, next_obs)  # (B, act_dim)
    noise = policy_noise * jax.random.normal(key, action.shape, action.dtype)
    noise = jnp.clip(noise, -noise_clip, noise_clip)
    return jnp.clip(action + noise, -1.0, 1.0)


def critic_target(
    actor_fn: Callable, critic_fn: Callable, target_actor_params: Any, target_critic_params: Any,
    batch: Transition, key: jax.Array, gamma: float, policy_noise: float, noise_clip: float,
) -> jax.Array:
    """Clipped double-Q target y = r + gamma * (1 - terminated) * min(Q1', Q2') (B,), no gradient."""
    next_action = smoothed_target_action(
        actor_fn, target_actor_params, batch.next_obs, key, policy_noise, noise_clip
    )  # (B, act_dim)
    next_q = critic_fn(target_critic_params, batch.next_obs, next_action)  # (2, B)
    y = batch.reward + gamma * (1.0 - batch.terminated) * jnp.min(next_q, axis=0)  # (B,)
    return jax.lax.stop_gradient(y)


def mean_squared_distance(a: jax.Array, b: jax.Array) -> jax.Array:
    """Batch mean of the squared Euclidean distance |a - b|^2 between actions (B, act_dim); a scalar."""
    return jnp.mean(jnp.sum(jnp.square(a - b), axis=-1))


def critic_loss(
    critic_fn: Callable, critic_params: Any, batch: Transition, target: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Sum over the twin critics of the batch-mean squared TD error, and the online Q (2, B)."""
    q = critic_fn(critic_params, batch.obs, batch.action)  # (2, B)
    loss = jnp.sum(jnp.mean(jnp.square(q - target[None, :]), axis=1))
    return loss, q


def actor_loss(
    actor_fn: Callable, q1_fn: Callable, actor_params: Any, critic_params: Any, obs: jax.Array
) -> jax.Array:
    """Deterministic policy-gradient loss -mean(Q1(s, pi(s))) over obs (B, obs_dim)."""
    return -jnp.mean(q1_fn(critic_params, obs, actor_fn(actor_params, obs)))


def prior_regularized_actor_loss(
    actor_fn: Callable, prior_fn: Callable, q1_fn: Callable, actor_params: Any, critic_params: Any, obs: jax.Array,
    prior_weight: float,
) -> jax.Array:
    """TD3+BC-style loss: -mean Q1 / mean|Q1| (scale-free) + prior_weight * mean |pi(s) - prior(s)|^2."""
    action = actor_fn(actor_params, obs)
    q = q1_fn(critic_params, obs, action)
    scale = jax.lax.stop_gradient(jnp.mean(jnp.abs(q))) + 1e-6
    distance = mean_squared_distance(action, prior_fn(actor_params, obs))
    return -jnp.mean(q) / scale + prior_weight * distance


def temporal_smoothness(actor_fn: Callable, actor_params: Any, obs: jax.Array, next_obs: jax.Array) -> jax.Array:
    """CAPS temporal term (Mysore et al. 2021) of the noise-free actor: mean |pi(s) - pi(s')|^2 over the batch."""
    return mean_squared_distance(actor_fn(actor_params, obs), actor_fn(actor_params, next_obs))


def spatial_smoothness(actor_fn: Callable, actor_params: Any, obs: jax.Array, key: jax.Array,
                       spatial_std: float) -> jax.Array:
    """CAPS spatial term of the noise-free actor: mean |pi(s) - pi(s + N(0, spatial_std^2))|^2 over the batch."""
    nearby_obs = obs + spatial_std * jax.random.normal(key, obs.shape, obs.dtype)
    return mean_squared_distance(actor_fn(actor_params, obs), actor_fn(actor_params, nearby_obs))
