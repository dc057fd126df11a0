"""TD3 learner: `make_td3` binds a TD3Config and sizes into a bundle of pure, jit-able functions.

Update schedule: every call of `update` is one critic step. After the n-th critic step
(n = update_count after increment) the actor step and the Polyak target update run only when
n % policy_delay == 0, selected with lax.cond; on skipped steps the actor parameters, the actor
optimiser state and both target networks are returned unchanged.

The `actor_loss` metric is reported on every step: it is -mean Q1(s, pi(s)) of the actor before
this step's (possible) actor update, evaluated against the critic just updated in this step.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax

from uavjax.config import TD3Config
from uavjax.td3 import losses, networks
from uavjax.td3.types import TD3State, Transition

METRIC_NAMES = ("critic_loss", "actor_loss", "q_mean", "target_q_mean")


class TD3(NamedTuple):
    """Pure functions of one TD3 learner (see make_td3 for signatures)."""

    init: Callable  # (key) -> TD3State
    act: Callable  # (actor_params, obs (..., obs_dim)) -> action (..., act_dim)
    explore: Callable  # (actor_params, obs (..., obs_dim), key) -> action (..., act_dim)
    update: Callable  # (state, batch: Transition, key) -> (state, metrics)
    update_many: Callable  # (state, sample_fn, data, key, num_updates) -> (state, mean metrics)
    critic_target: Callable  # (target_actor_params, target_critic_params, batch, key) -> y (B,)
    target_action: Callable  # (target_actor_params, next_obs (B, obs_dim), key) -> (B, act_dim)
    critic_values: Callable  # (critic_params, obs (..., obs_dim), action) -> (2, ...)


def make_optimizer(learning_rate: float, max_grad_norm: float) -> optax.GradientTransformation:
    """Adam, preceded by global-norm gradient clipping when max_grad_norm > 0."""
    if max_grad_norm > 0:
        return optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.adam(learning_rate))
    return optax.adam(learning_rate)


def make_td3(config: TD3Config, obs_dim: int, act_dim: int, actor_prior=None, learn_actor: bool = True) -> TD3:
    """Builds the TD3 functions for observation size obs_dim and action size act_dim.

    actor_prior: an optional (obs_dim, act_dim) linear policy the actor starts as and learns a
    residual on (networks.Actor); None for a plain actor. learn_actor=False: the delayed step moves only the
    targets and the average (the actor learns elsewhere, e.g. from simulator windows).
    """
    hidden = tuple(config.hidden_sizes)
    actor_fn = functools.partial(networks.actor_apply, hidden, act_dim, squash_kind=config.actor_squash)
    prior_fn = functools.partial(networks.prior_apply, squash_kind=config.actor_squash)
    critic_shape = {"layer_norm": config.critic_layer_norm, "split": config.critic_split}
    critic_fn = functools.partial(networks.critic_apply, hidden, **critic_shape)
    q1_fn = functools.partial(networks.first_critic_apply, hidden, **critic_shape)
    actor_opt = make_optimizer(config.actor_lr, config.max_grad_norm)
    critic_opt = make_optimizer(config.critic_lr, config.max_grad_norm)

    def init(key: jax.Array) -> TD3State:
        """Fresh online networks, identical targets and zeroed optimiser states."""
        actor_key, critic_key = jax.random.split(key)
        actor_params = networks.actor_init(hidden, obs_dim, act_dim, actor_key, actor_prior)
        critic_params = networks.critic_init(hidden, obs_dim, act_dim, critic_key, **critic_shape)
        return TD3State(
            actor_params=actor_params,
            critic_params=critic_params,
            target_actor_params=actor_params,
            target_critic_params=critic_params,
            actor_opt_state=actor_opt.init(actor_params),
            critic_opt_state=critic_opt.init(critic_params),
            averaged_actor_params=actor_params,
            update_count=jnp.int32(0),
        )

    def act(actor_params: Any, obs: jax.Array) -> jax.Array:
        """Deterministic action in [-1, 1] (..., act_dim) for obs (..., obs_dim)."""
        return actor_fn(actor_params, obs)

    def explore(actor_params: Any, obs: jax.Array, key: jax.Array) -> jax.Array:
        """Actor action plus N(0, exploration_noise) noise, clipped to [-1, 1] (..., act_dim)."""
        action = actor_fn(actor_params, obs)
        noise = config.exploration_noise * jax.random.normal(key, action.shape, action.dtype)
        return jnp.clip(action + noise, -1.0, 1.0)

    def target_action(target_actor_params: Any, next_obs: jax.Array, key: jax.Array) -> jax.Array:
        """Smoothed target-policy action (B, act_dim) used in the critic target."""
        return losses.smoothed_target_action(
            actor_fn, target_actor_params, next_obs, key, config.policy_noise, config.noise_clip
        )

    def critic_target(target_actor_params: Any, target_critic_params: Any, batch: Transition,
                      key: jax.Array) -> jax.Array:
        """TD target y (B,) = r + gamma * (1 - terminated) * min of the target critics."""
        return losses.critic_target(
            actor_fn, critic_fn, target_actor_params, target_critic_params, batch, key,
            config.gamma, config.policy_noise, config.noise_clip,
        )

    smoothing = config.temporal_smoothness_weight > 0 or config.spatial_smoothness_weight > 0

    def actor_objective(actor_params: Any, critic_params: Any, batch: Transition, key: jax.Array) -> jax.Array:
        """The actor's loss: plain TD3, or regularised towards the prior (config.prior_weight > 0), plus the
        CAPS smoothness terms when their weights are > 0 (key: the spatial term's observation noise)."""
        if config.prior_weight > 0 and actor_prior is not None:  # static choice from config
            loss = losses.prior_regularized_actor_loss(actor_fn, prior_fn, q1_fn, actor_params,
                                                       critic_params, batch.obs, config.prior_weight)
        else:
            loss = losses.actor_loss(actor_fn, q1_fn, actor_params, critic_params, batch.obs)
        if config.temporal_smoothness_weight > 0:  # static choices from config: a term at weight 0 is not computed
            loss = loss + config.temporal_smoothness_weight * losses.temporal_smoothness(
                actor_fn, actor_params, batch.obs, batch.next_obs)
        if config.spatial_smoothness_weight > 0:
            loss = loss + config.spatial_smoothness_weight * losses.spatial_smoothness(
                actor_fn, actor_params, batch.obs, key, config.spatial_smoothness_std)
        return loss

    def actor_step(critic_params: Any, batch: Transition, key: jax.Array, count: jax.Array, operand: tuple) -> tuple:
        """Actor gradient step (once count > actor_start_updates), Polyak update of both targets and the average."""
        actor_params, actor_opt_state, target_actor, target_critic, averaged = operand
        if learn_actor:  # static choice
            loss, grads = jax.value_and_grad(actor_objective)(actor_params, critic_params, batch, key)
            updates, new_opt_state = actor_opt.update(grads, actor_opt_state, actor_params)
            started = count > config.actor_start_updates
            keep = lambda new, old: jax.tree.map(lambda a, b: jnp.where(started, a, b), new, old)  # noqa: E731
            actor_params = keep(optax.apply_updates(actor_params, updates), actor_params)
            actor_opt_state = keep(new_opt_state, actor_opt_state)
        else:
            loss = actor_objective(actor_params, critic_params, batch, key)
        target_actor = optax.incremental_update(actor_params, target_actor, config.tau)
        target_critic = optax.incremental_update(critic_params, target_critic, config.tau)
        averaged = (optax.incremental_update(actor_params, averaged, config.actor_ema_rate)
                    if config.actor_ema_rate > 0 else actor_params)  # static choice from config
        return (actor_params, actor_opt_state, target_actor, target_critic, averaged), loss

    def skip_step(critic_params: Any, batch: Transition, key: jax.Array, operand: tuple) -> tuple:
        """No actor or target change; only the current actor loss is evaluated."""
        return operand, actor_objective(operand[0], critic_params, batch, key)

    def update(state: TD3State, batch: Transition, key: jax.Array) -> tuple[TD3State, dict]:
        """One critic step, plus the delayed actor and target step every policy_delay calls."""
        smooth_key = key  # unused unless smoothing; then the target noise gets its own key
        if smoothing:  # static choice from config: runs without it keep their random streams
            key, smooth_key = jax.random.split(key)
        target = critic_target(state.target_actor_params, state.target_critic_params, batch, key)
        (c_loss, q), grads = jax.value_and_grad(losses.critic_loss, argnums=1, has_aux=True)(
            critic_fn, state.critic_params, batch, target
        )
        updates, critic_opt_state = critic_opt.update(grads, state.critic_opt_state, state.critic_params)
        critic_params = optax.apply_updates(state.critic_params, updates)
        count = state.update_count + 1
        operand = (state.actor_params, state.actor_opt_state,
                   state.target_actor_params, state.target_critic_params, state.averaged_actor_params)
        (actor_params, actor_opt_state, target_actor, target_critic, averaged), a_loss = jax.lax.cond(
            count % config.policy_delay == 0,
            functools.partial(actor_step, critic_params, batch, smooth_key, count),
            functools.partial(skip_step, critic_params, batch, smooth_key),
            operand,
        )
        new_state = TD3State(
            actor_params=actor_params,
            critic_params=critic_params,
            target_actor_params=target_actor,
            target_critic_params=target_critic,
            actor_opt_state=actor_opt_state,
            critic_opt_state=critic_opt_state,
            averaged_actor_params=averaged,
            update_count=count.astype(jnp.int32),
        )
        metrics = {
            "critic_loss": c_loss,
            "actor_loss": a_loss,
            "q_mean": jnp.mean(q),
            "target_q_mean": jnp.mean(target),
        }
        return new_state, metrics

    def update_many(state: TD3State, sample_fn: Callable, data: Any, key: jax.Array,
                    num_updates: int) -> tuple[TD3State, dict]:
        """lax.scan of num_updates (static) updates on batches sample_fn(data, key); mean metrics."""
        if num_updates < 1:
            raise ValueError(f"update_many needs num_updates >= 1, got {num_updates}")

        def step(carry: TD3State, step_key: jax.Array) -> tuple[TD3State, dict]:
            sample_key, update_key = jax.random.split(step_key)
            return update(carry, sample_fn(data, sample_key), update_key)

        state, metrics = jax.lax.scan(step, state, jax.random.split(key, num_updates))
        return state, jax.tree.map(jnp.mean, metrics)  # scalars

    return TD3(
        init=init,
        act=act,
        explore=explore,
        update=update,
        update_many=update_many,
        critic_target=critic_target,
        target_action=target_action,
        critic_values=critic_fn,
    )
