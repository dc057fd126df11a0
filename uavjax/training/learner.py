"""The compiled collect -> store -> learn loop: make_train(config, env) -> pure init / epoch.

    state = init(key)                               # TrainState: TD3, replay, envs, key, counters
    state, metrics = epoch(state, stage)            # vector_steps_per_epoch vector env steps + updates

`stage` (StageParams) holds the env params of the curriculum stage and the PD-mix schedule as
leaves, so switching stage, reward staging or mix schedule never recompiles. Both functions are
pure in (config, key): vmap them over keys to train several seeds in one process.

Behaviour action, per env and step: with probability pd_mix(t) the PD tracker's action (plus
the same Gaussian exploration noise), otherwise the actor's exploration action, or a uniform
random action during warm-up. Updates: `updates_per_epoch` gradient steps after each epoch's
collection, skipped (lax.cond) until warm-up is over.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import optax

from uavjax.config import PD_MIX_SCHEDULES, Config
from uavjax.env.tracking import EnvParams, TrackingEnv
from uavjax.leaves import f32
from uavjax.evaluation.pd_tuning import pd_policy
from uavjax.training.replay import ReplayBuffer, replay_init, replay_insert, replay_sample
from uavjax.training.sharding import constrain_batch
from uavjax.training.window import WINDOW_METRICS, make_window
from uavjax.td3 import TD3, TD3State, Transition, example_transition, make_td3

WINDOW_STREAM = 0x3D0  # folded into the run's key: the window learner's episodes are their own stream
LOGGED_ENV_METRICS = ("image_error", "position_error_m", "in_view", "held", "lost", "out_of_bounds", "flipped",
                      "diverged")


@flax.struct.dataclass
class StageParams:
    """A curriculum stage: env params and PD-mix schedule (all leaves)."""

    env: EnvParams
    window_env: EnvParams  # the window learner's episodes (learner.scenario_weights), same reward
    pd_gains: jnp.ndarray  # (2,) kp, kd of the guiding PD
    pd_mix_schedule: jnp.ndarray  # int32 index into PD_MIX_SCHEDULES
    pd_mix_start: jnp.ndarray
    pd_mix_end: jnp.ndarray
    pd_mix_steps: jnp.ndarray  # env steps (transitions) over which the mix decays


@flax.struct.dataclass
class TrainState:
    """Everything the loop carries; a checkpoint saves exactly this."""

    td3: TD3State
    buffer: ReplayBuffer
    env_state: Any  # brax State, batched (num_envs,)
    key: jax.Array  # raw key data (uint32), so checkpoints stay plain arrays
    env_steps: jnp.ndarray  # int32 total transitions collected (all envs)
    updates: jnp.ndarray  # int32 gradient updates done
    window: Any = None  # WindowState where the actor learns from simulator windows (learner.actor_gradient)


class Trainer(NamedTuple):
    """The compiled pieces of one training configuration."""

    td3: TD3
    init: Any  # (key) -> TrainState
    epoch: Any  # (TrainState, StageParams) -> (TrainState, metrics)
    restart: Any  # (TrainState, StageParams, clear_buffer: static bool) -> TrainState
    updates_per_epoch: int


def make_stage(config: Config, env: TrackingEnv, scenario_weights: dict, pd_gains, dynamic_terms: bool = True,
               reward_kind: str | None = None) -> StageParams:
    """StageParams for given scenario weights and PD gains, the mix schedule taken from config.train."""
    train = config.train
    return StageParams(
        env=env.make_params(scenario_weights=scenario_weights, reward_kind=reward_kind, dynamic_terms=dynamic_terms),
        window_env=env.make_params(scenario_weights=dict(config.learner.scenario_weights), reward_kind=reward_kind,
                                   dynamic_terms=dynamic_terms),
        pd_gains=f32(pd_gains),
        pd_mix_schedule=jnp.asarray(PD_MIX_SCHEDULES.index(train.pd_mix_schedule), jnp.int32),
        pd_mix_start=f32(train.pd_mix_start),
        pd_mix_end=f32(train.pd_mix_end),
        pd_mix_steps=f32(max(train.pd_mix_steps, 1)),
    )


def pd_mix_probability(stage: StageParams, env_steps) -> jnp.ndarray:
    """Probability that an env step takes the PD action, by schedule (off/constant/linear/exponential)."""
    progress = env_steps.astype(jnp.float32) / stage.pd_mix_steps
    start, end = stage.pd_mix_start, stage.pd_mix_end
    options = jnp.stack([
        jnp.zeros(()),
        start,
        start + (end - start) * jnp.clip(progress, 0.0, 1.0),
        end + (start - end) * jnp.exp(-progress),
    ])
    return options[stage.pd_mix_schedule]


def make_train(config: Config, env: TrackingEnv, mesh=None, actor_prior=None) -> Trainer:
    """Builds pure init/epoch functions for a config (jit them, or vmap over keys first).

    actor_prior: the (obs_dim, act_dim) linear policy a residual actor starts from (training/prior.py),
    required when config.train.actor_prior is not "none".

    With a device mesh (uavjax.training.sharding) the env batch, the replay slots and each minibatch are
    constrained to be split over it; jit them with sharding.jit_trainer.
    """
    td3_config, train = config.td3, config.train
    if (train.actor_prior != "none") != (actor_prior is not None):
        raise ValueError(f"train.actor_prior={train.actor_prior!r} and the actor_prior matrix given do not agree")
    window_learning = config.learner.actor_gradient != "critic"
    td3 = make_td3(td3_config, env.observation_size, env.action_size, actor_prior, learn_actor=not window_learning)
    window = make_window(config, env, td3, mesh) if window_learning else None
    num_envs = train.num_envs
    updates_per_epoch = max(int(round(train.vector_steps_per_epoch * train.updates_per_step)), 1)
    learn = train.updates_per_step > 0
    reset_batch = jax.vmap(env.reset, in_axes=(0, None))
    step_batch = jax.vmap(env.step_autoreset, in_axes=(0, 0, None))
    split = lambda tree: constrain_batch(tree, mesh)  # noqa: E731  (leading axis over the mesh)

    def fresh_episodes(key, env_params):
        return split(reset_batch(jax.random.split(key, num_envs), env_params))

    def init(key: jax.Array, stage: StageParams) -> TrainState:
        """Fresh networks, empty buffer and num_envs fresh episodes of the given stage."""
        key_td3, key_env, key_loop = jax.random.split(key, 3)
        td3_state = td3.init(key_td3)
        return TrainState(
            td3=td3_state,
            buffer=_split_slots(replay_init(example_transition(env.observation_size, env.action_size),
                                            td3_config.buffer_size), mesh),
            env_state=fresh_episodes(key_env, stage.env),
            key=jax.random.key_data(key_loop),
            env_steps=jnp.zeros((), jnp.int32),
            updates=jnp.zeros((), jnp.int32),
            window=(window.init(jax.random.fold_in(key, WINDOW_STREAM), stage.window_env, td3_state.actor_params)
                    if window_learning else None),
        )

    def behaviour_action(state: TrainState, stage: StageParams, key) -> tuple[jnp.ndarray, jnp.ndarray]:
        """(num_envs, 2) actions and the (num_envs,) mask of those the PD took."""
        obs = state.env_state.obs
        key_explore, key_random, key_mix, key_pd = jax.random.split(key, 4)
        actor = td3.explore(state.td3.actor_params, obs, key_explore)
        random = jax.random.uniform(key_random, actor.shape, minval=-1.0, maxval=1.0)
        base = jnp.where(state.env_steps < train.warmup_env_steps, random, actor)
        pd = jax.vmap(pd_policy, in_axes=(None, 0))(stage.pd_gains, obs)
        pd = jnp.clip(pd + td3_config.exploration_noise * jax.random.normal(key_pd, pd.shape), -1.0, 1.0)
        use_pd = jax.random.uniform(key_mix, (num_envs,)) < pd_mix_probability(stage, state.env_steps)
        return jnp.where(use_pd[:, None], pd, base), use_pd

    def collect_step(state: TrainState, stage: StageParams):
        key, key_action = jax.random.split(jax.random.wrap_key_data(state.key))
        action, use_pd = behaviour_action(state, stage, key_action)
        final, restarted = step_batch(state.env_state, action, stage.env)
        transition = split(Transition(obs=state.env_state.obs, action=action, reward=final.reward,
                                      next_obs=final.obs, terminated=final.info["terminated"]))
        state = state.replace(
            buffer=_split_slots(replay_insert(state.buffer, transition), mesh),
            env_state=split(restarted),
            key=jax.random.key_data(key),
            env_steps=state.env_steps + num_envs,
        )
        log = {name: final.metrics[name].mean() for name in LOGGED_ENV_METRICS}
        log.update({name: value.mean() for name, value in final.metrics.items() if name.startswith("reward/")})
        log["reward"] = final.reward.mean()
        log["episodes_done"] = final.done.sum()
        log["episodes_terminated"] = final.info["terminated"].sum()
        log["episodes_diverged"] = final.metrics["diverged"].sum()
        log["explore/pd_fraction"] = use_pd.mean()
        return state, log

    def learn_phase(state: TrainState) -> tuple[TrainState, dict]:
        key, key_update = jax.random.split(jax.random.wrap_key_data(state.key))
        sample = lambda buffer, k: split(replay_sample(buffer, k, td3_config.batch_size))  # noqa: E731

        def run(td3_state):
            return td3.update_many(td3_state, sample, state.buffer, key_update, updates_per_epoch)

        def skip(td3_state):
            zeros = {name: jnp.zeros(()) for name in ("critic_loss", "actor_loss", "q_mean", "target_q_mean")}
            return td3_state, zeros

        ready = learning_started(state)
        td3_state, metrics = jax.lax.cond(ready, run, skip, state.td3)
        updates = state.updates + jnp.where(ready, updates_per_epoch, 0)
        # non-finite if any parameter is: the host's once-per-epoch check stops training on it
        metrics["actor_param_norm"] = optax.global_norm(td3_state.actor_params)
        metrics["critic_param_norm"] = optax.global_norm(td3_state.critic_params)
        return state.replace(td3=td3_state, key=jax.random.key_data(key), updates=updates), metrics

    def learning_started(state: TrainState) -> jnp.ndarray:
        """Whether the warm-up is over and the buffer holds a batch: gradient steps run from then on."""
        return (state.env_steps >= train.warmup_env_steps) & (state.buffer.size >= td3_config.batch_size) & learn

    def window_phase(state: TrainState, stage: StageParams) -> tuple[TrainState, dict]:
        """learner.window_updates actor steps on simulator windows (after the warm-up)."""
        key, key_window = jax.random.split(jax.random.wrap_key_data(state.key))

        def run(operand):
            actor_params, window_state = operand

            def one(carry, step_key):
                actor_params, window_state = carry
                actor_params, window_state, metrics = window.update(
                    actor_params, state.td3.target_critic_params, window_state, step_key, stage.window_env)
                return (actor_params, window_state), metrics

            carry, metrics = jax.lax.scan(one, operand, jax.random.split(key_window, config.learner.window_updates))
            return carry, jax.tree.map(jnp.mean, metrics)

        def skip(operand):
            return operand, {name: jnp.zeros(()) for name in WINDOW_METRICS}

        (actor_params, window_state), metrics = jax.lax.cond(learning_started(state), run, skip,
                                                             (state.td3.actor_params, state.window))
        state = state.replace(td3=state.td3.replace(actor_params=actor_params), window=window_state,
                              key=jax.random.key_data(key))
        return state, metrics

    def epoch(state: TrainState, stage: StageParams) -> tuple[TrainState, dict]:
        """vector_steps_per_epoch vector env steps, then the epoch's gradient updates; metrics reduced on device."""
        state, logs = jax.lax.scan(lambda s, _: collect_step(s, stage), state, None, length=train.vector_steps_per_epoch)
        metrics = {name: value.mean() for name, value in logs.items()}
        metrics["episodes_done"] = logs["episodes_done"].sum()
        metrics["episodes_terminated"] = logs["episodes_terminated"].sum()
        metrics["episodes_diverged"] = logs["episodes_diverged"].sum()
        state, learn_metrics = learn_phase(state)
        metrics.update({f"td3/{name}": value for name, value in learn_metrics.items()})
        if window_learning:  # static choice from config
            state, window_metrics = window_phase(state, stage)
            metrics.update({f"learner/{name}": value for name, value in window_metrics.items()})
        # what Q would be if the epoch's mean reward went on forever: a reference for td3/q_mean (the
        # critic has converged when q_mean tracks it, up to terminations and the approach phase)
        metrics["q_reference"] = metrics["reward"] / (1.0 - td3_config.gamma)
        metrics["explore/pd_mix"] = pd_mix_probability(stage, state.env_steps)
        metrics["env_steps"] = state.env_steps
        metrics["updates"] = state.updates
        return state, metrics

    def restart(state: TrainState, stage: StageParams, clear_buffer: bool) -> TrainState:
        """Fresh episodes of a new stage (networks kept); optionally an emptied replay buffer."""
        key, key_env = jax.random.split(jax.random.wrap_key_data(state.key))
        buffer = state.buffer
        if clear_buffer:  # static choice from config
            buffer = buffer.replace(insert_index=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))
        state = state.replace(env_state=fresh_episodes(key_env, stage.env), buffer=buffer, key=jax.random.key_data(key))
        if window_learning:  # the window's episodes move to the new stage too, its optimiser state kept
            fresh = window.init(jax.random.fold_in(key_env, WINDOW_STREAM), stage.window_env, state.td3.actor_params)
            state = state.replace(window=state.window.replace(env_state=fresh.env_state))
        return state

    return Trainer(td3=td3, init=init, epoch=epoch, restart=restart, updates_per_epoch=updates_per_epoch)


def _split_slots(buffer: ReplayBuffer, mesh) -> ReplayBuffer:
    """The buffer with its slot axis constrained over the mesh (counters stay replicated)."""
    return buffer.replace(data=constrain_batch(buffer.data, mesh))
