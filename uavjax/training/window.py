"""The actor's gradient from H-step windows flown through the simulator (short-horizon actor-critic).

    window = make_window(config, env, td3, mesh)
    carry = window.init(key, env_params)                       # WindowState: episodes in flight, Adam state
    actor_params, carry, metrics = window.update(actor_params, target_critic_params, carry, key, env_params)

An update flies learner.window_envs episodes for learner.window_steps (H) steps with the deterministic actor through
the MJX env (physics, flight stack, motor lag, camera; each step rematerialised) and takes one Adam step on minus the
windows' discounted return (each over its scenario's mean in the batch), plus, with actor_gradient 'both', gamma^H min(Q1', Q2')(s_H, pi(s_H)) of TD3's target
critics (SHAC, Xu et al. ICLR 2022; MAAC, Clavera et al. ICLR 2020); 'window' is truncated back-propagation.
An episode that ends inside a window adds the critics' value where it was truncated (none where it terminated),
restarts and begins a new return. With window_start 'continue' each window starts where the last one ended and the
first episodes end at random steps, so the windows cover whole episodes at desynchronised clocks; with 'fresh' every
window starts new episodes.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import optax

from uavjax.config import SCENARIOS, Config
from uavjax.env.tracking import TrackingEnv
from uavjax.td3 import TD3
from uavjax.training.sharding import constrain_batch


WINDOW_METRICS = ("window_return", "window_reward", "window_grad_norm")  # what update reports, per step


@flax.struct.dataclass
class WindowState:
    """What the window learner carries between epochs: the episodes in flight and its optimiser state."""

    env_state: Any  # brax State, batched (window_envs,)
    opt_state: Any


class Window(NamedTuple):
    """The window learner's pure functions (make_window)."""

    init: Callable  # (key, env_params, actor_params) -> WindowState
    begin: Callable  # (WindowState, key, env_params) -> the batched env states the next window starts from
    returns: Callable  # (actor_params, critic_params, start, env_params) -> (objective, (end, return, reward))
    update: Callable  # (actor_params, target_critic_params, WindowState, key, env_params) -> (params, state, metrics)


def window_envs(config: Config) -> int:
    """Episodes flown per window: learner.window_envs, 0 meaning train.num_envs."""
    return config.learner.window_envs or config.train.num_envs


def make_window(config: Config, env: TrackingEnv, td3: TD3, mesh=None) -> Window:
    """The window learner for a config whose learner.actor_gradient is 'window' or 'both'."""
    learner, gamma = config.learner, config.td3.gamma
    steps, count = learner.window_steps, window_envs(config)
    with_value = learner.actor_gradient == "both"
    optimizer = optax.chain(optax.zero_nans(), optax.clip_by_global_norm(learner.window_max_grad_norm),
                            optax.adam(learner.window_lr))
    reset_batch = jax.vmap(env.reset, in_axes=(0, None))
    step_batch = jax.vmap(env.step_autoreset, in_axes=(0, 0, None))
    split = lambda tree: constrain_batch(tree, mesh)  # noqa: E731

    def value(actor_params, critic_params, obs):
        """min(Q1', Q2')(s, pi(s)) (count,): the critics' estimate of the return from obs on."""
        return jnp.min(td3.critic_values(critic_params, obs, td3.act(actor_params, obs)), axis=0)

    def fresh_episodes(key, env_params, desynchronise: bool):
        states = reset_batch(jax.random.split(key, count), env_params)
        if desynchronise:  # the first episodes end after a random number of steps, later ones run whole
            first = jax.random.randint(jax.random.fold_in(key, 1), (count,), 0, env.episode_steps)
            states = states.replace(info={**states.info, "episode_step": first.astype(states.info["episode_step"].dtype)})
        return split(states)

    def init(key, env_params, actor_params) -> WindowState:
        """Episodes in flight (desynchronised for 'continue') and a fresh Adam state."""
        return WindowState(env_state=fresh_episodes(key, env_params, learner.window_start == "continue"),
                           opt_state=optimizer.init(actor_params))

    def window_return(actor_params, critic_params, start, env_params):
        """(the objective: each episode's window return over its scenario's mean |return| in the batch, averaged;
        (end states, mean return per env and step, mean reward))."""
        def body(carry, _):
            state, discount, total = carry
            final, restarted = step_batch(state, td3.act(actor_params, state.obs), env_params)
            gain = final.reward
            if with_value:  # static: where an episode was truncated, the critics value what it would have earned
                truncated = final.done * (1.0 - final.info["terminated"])
                gain = gain + truncated * gamma * value(actor_params, critic_params, final.obs)
            total = total + discount * gain
            discount = jnp.where(final.done > 0, 1.0, discount * gamma)
            return (split(restarted), discount, total), final.reward

        ones = jnp.ones((count,))
        (end, discount, total), rewards = jax.lax.scan(jax.checkpoint(body, prevent_cse=False),
                                                       (start, ones, jnp.zeros((count,))), None, length=steps)
        if with_value:
            total = total + discount * value(actor_params, critic_params, end.obs)
        return jnp.mean(total / scenario_scale(total, start.info["target"].scenario_id)), (
            end, jnp.mean(total) / steps, jnp.mean(rewards))

    def begin(state: WindowState, key, env_params):
        """Where the next window starts: the episodes in flight ('continue') or new ones ('fresh')."""
        if learner.window_start == "fresh":  # static choice from config
            return fresh_episodes(key, env_params, False)
        return state.env_state

    def scenario_scale(total, scenario):
        """(count,) the batch's mean |return| of each episode's scenario, no gradient: every scenario weighs alike."""
        one_hot = jax.nn.one_hot(scenario, len(SCENARIOS))  # (count, S)
        mean = (one_hot.T @ jnp.abs(total)) / jnp.maximum(one_hot.sum(axis=0), 1.0)
        return jax.lax.stop_gradient(one_hot @ mean + 1e-6)

    def update(actor_params, target_critic_params, state: WindowState, key, env_params):
        """One Adam step of the actor on a window; the episodes then continue from its end (or start afresh)."""
        start = begin(state, key, env_params)
        critic_params = jax.lax.stop_gradient(target_critic_params)
        (_, (end, mean_return, reward)), grads = jax.value_and_grad(window_return, has_aux=True)(
            actor_params, critic_params, start, env_params)
        grads = jax.tree.map(jnp.negative, grads)  # ascend the return
        updates, opt_state = optimizer.update(grads, state.opt_state, actor_params)
        metrics = {"window_return": mean_return, "window_reward": reward, "window_grad_norm": optax.global_norm(grads)}
        end = jax.lax.stop_gradient(end)
        return optax.apply_updates(actor_params, updates), WindowState(env_state=end, opt_state=opt_state), metrics

    return Window(init=init, begin=begin, returns=window_return, update=update)
