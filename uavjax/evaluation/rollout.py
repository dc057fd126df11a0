"""Fixed-length evaluation episodes for any policy, and their tracking metrics.

A policy is `policy(policy_params, obs) -> action` for one env; `run_episodes` vmaps it over
episode keys and scans over time. Because policy_params is an argument, the same function is
vmapped over PD gains (tuning) or over a stacked pool of actors (agent selection).
"""

from __future__ import annotations

from typing import Callable

import flax.struct
import jax
import jax.numpy as jnp

from uavjax.evaluation.tracking_metrics import episode_metrics


@flax.struct.dataclass
class Trace:
    """Per-step record of a batch of episodes; arrays are (T, N, ...)."""

    image_offset: jnp.ndarray  # (T, N, 2) true normalized offset
    uav_yz_m: jnp.ndarray  # (T, N, 2)
    target_yz_m: jnp.ndarray  # (T, N, 2)
    action: jnp.ndarray  # (T, N, 2)
    alive: jnp.ndarray  # (T, N) 1 until the step that terminated, 0 after
    failed: jnp.ndarray  # (N,) 1 if the episode ended in failure (lost, out of bounds, flipped, diverged)
    scenario_id: jnp.ndarray  # (N,)
    crashed: jnp.ndarray | None = None  # (N,) 1 if it left the volume, flipped or diverged (run_episodes' detail)
    obs: jnp.ndarray | None = None  # (T, N, OBS_SIZE) the observation each action was taken on (detail)


def run_episodes(env, policy: Callable | None, policy_params, keys: jax.Array, env_params=None,
                 num_steps: int | None = None, actions: jax.Array | None = None, remat: bool = False,
                 starts=None, cut_at_jump_m: float = 0.0, detail: bool = False) -> Trace:
    """Runs len(keys) episodes of num_steps (default: the env's episode length) without reset.

    With `actions` (N, T, 2) the episodes replay those actions open loop (policy is ignored);
    remat=True rematerialises each env step in the backward pass (for gradients through the episode);
    `starts` are the episodes' reset states if already made (start_states). cut_at_jump_m > 0 stops the
    gradient through the state at every step where the target moves by more than that (a blinking jump):
    the values are unchanged, but no error after a jump is differentiated into an action before it. It may
    be traced (one program for any threshold, 0 = no cut); a Python 0 adds nothing to the program.
    detail=True also records each episode's crash flag and every observation (Trace.crashed, Trace.obs).
    """
    num_steps = env.episode_steps if num_steps is None else num_steps
    params = env.params if env_params is None else env_params
    if actions is None:
        actions = jnp.zeros((keys.shape[0], num_steps, 0), jnp.float32)  # no open-loop actions: the policy acts

    starts = start_states(env, keys, params) if starts is None else starts

    def one_episode(state, planned):
        def body(carry, planned_action):
            state, alive = carry
            action = planned_action if planned_action.shape[-1] else policy(policy_params, state.obs)
            target_before, obs = state.info["target_position_m"], state.obs
            state = env.step(state, action, params)
            if not (isinstance(cut_at_jump_m, (int, float)) and cut_at_jump_m <= 0):  # a plain 0: no cut traced
                jumped = ((jnp.linalg.norm(state.info["target_position_m"] - target_before) > cut_at_jump_m)
                          & (cut_at_jump_m > 0))  # a traced 0 cuts nowhere either
                state = jax.tree.map(lambda x: jnp.where(jumped, jax.lax.stop_gradient(x), x), state)
            record, alive = step_record(state, action, alive, obs if detail else None)
            return (state, alive), record

        step = jax.checkpoint(body, prevent_cse=False) if remat else body
        alive = 1.0 - state.done  # 1 (a fresh episode), batched like the state
        (_, _), records = jax.lax.scan(step, (state, alive), planned, length=num_steps)
        return episode_record(records, state)

    return trace_of(jax.vmap(one_episode)(starts, actions))


def step_record(state, action, alive, obs=None):
    """(what a Trace keeps of one step into `state` after `action`, alive after it): the one recording rule. With
    obs (the observation the action was taken on) the step's crash flag and obs are kept too (run_episodes' detail)."""
    failed = state.info["failed"] > 0
    record = (state.info["image_offset"], state.pipeline_state.qpos[1:3], state.info["target_position_m"][1:],
              action, alive, failed & (alive > 0))
    if obs is not None:
        crash = sum(state.metrics[name] for name in ("out_of_bounds", "flipped", "diverged")) > 0
        record += (crash & (alive > 0), obs)
    return record, alive * (1.0 - state.info["terminated"])


def episode_record(records, start):
    """One episode's scanned step_records (T, ...) and its start state -> the fields of a Trace of that episode."""
    offset, uav, target, action, alive, failed, *details = records
    details = (jnp.any(details[0]).astype(jnp.float32), details[1]) if details else ()
    return offset, uav, target, action, alive, jnp.any(failed), start.info["target"].scenario_id, *details


def trace_of(episodes) -> Trace:
    """The Trace (T, N, ...) of vmapped episode_records (N, T, ...), with crash flags and observations if recorded."""
    offset, uav, target, action, alive, failed, scenario, *details = episodes
    swap = lambda x: jnp.swapaxes(x, 0, 1)  # noqa: E731
    crashed, obs = (details[0], swap(details[1])) if details else (None, None)
    return Trace(swap(offset), swap(uav), swap(target), swap(action), swap(alive), failed.astype(jnp.float32),
                 scenario, crashed, obs)


def start_states(env, keys: jax.Array, env_params):
    """The episodes' reset states, every leaf with the episode axis (N, ...).

    run_episodes scans from them: a scan under vmap batches its body once more for every carry leaf that
    the first pass finds unbatched, and here the body is the whole env step, so the tracing time halves.
    """
    return jax.vmap(env.reset, in_axes=(0, None))(keys, env_params)


def per_policy_episodes(env, policy: Callable, params_batch, keys: jax.Array, env_params=None,
                        detail: bool = False) -> Trace:
    """run_episodes of each of a stack of policy params (P, ...) on the same keys: a Trace of (P, T, N, ...)."""
    params = env.params if env_params is None else env_params
    count = jax.tree.leaves(params_batch)[0].shape[0]
    starts = jax.tree.map(lambda x: jnp.broadcast_to(x, (count,) + x.shape), start_states(env, keys, params))
    one = lambda p, s: run_episodes(env, policy, p, keys, params, starts=s, detail=detail)  # noqa: E731
    return jax.vmap(one)(params_batch, starts)


def make_evaluator(env, policy: Callable):
    """jit(fn(policy_params_batch (P, ...), keys (N,), env_params) -> metrics (P, N)); compiles once per shape."""

    def evaluate(policy_params_batch, keys, env_params):
        traces = per_policy_episodes(env, policy, policy_params_batch, keys, env_params)
        return jax.vmap(lambda trace: episode_metrics(trace, env.config.env.tolerance, env.dt))(traces)

    return jax.jit(evaluate)
