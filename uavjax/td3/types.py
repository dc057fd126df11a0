"""Pytrees of the TD3 agent: a batch of transitions and the full learner state."""

from __future__ import annotations

from typing import Any

import flax
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class Transition:
    """One transition per row; `terminated` is 1 only for a true termination (not a time limit)."""

    obs: jax.Array  # (B, obs_dim)
    action: jax.Array  # (B, act_dim), in [-1, 1]
    reward: jax.Array  # (B,)
    next_obs: jax.Array  # (B, obs_dim)
    terminated: jax.Array  # (B,) float in {0, 1}; truncation keeps 0 so the critic bootstraps


@flax.struct.dataclass
class TD3State:
    """Online and target parameters, both optimiser states and the number of critic updates."""

    actor_params: Any
    critic_params: Any  # every leaf has a leading axis 2 (the twin critics)
    target_actor_params: Any
    target_critic_params: Any
    actor_opt_state: Any
    critic_opt_state: Any
    averaged_actor_params: Any  # Polyak average of actor_params (td3.actor_ema_rate; equal to it at rate 0): the pool's actor
    update_count: jax.Array  # int32 (), critic updates done so far


def example_transition(obs_dim: int, act_dim: int) -> Transition:
    """One unbatched zero transition, the `example_item` for replay_init."""
    return Transition(
        obs=jnp.zeros((obs_dim,), jnp.float32),
        action=jnp.zeros((act_dim,), jnp.float32),
        reward=jnp.zeros((), jnp.float32),
        next_obs=jnp.zeros((obs_dim,), jnp.float32),
        terminated=jnp.zeros((), jnp.float32),
    )
