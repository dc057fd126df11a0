"""Refinement: the trained actor's parameters improved by gradients of the tracking error through the simulator.

    refined = refine(env, config, actor_params, key, on_chunk=...)   # a list of (actor_params, info)

After TD3, the actor is flown closed loop on fresh training episodes (a new batch every step, from
the run's training seed, apart from every evaluation stream) and its parameters take Adam steps
on the gradient of the episodes' mean image error, back-propagated through the MJX env: physics,
flight stack, motor lag and camera (an analytic policy gradient, as in short-horizon actor-critic
methods, here over the whole episode with each env step rematerialised). TD3's critic only
estimates dQ/da from the spread of its data, which is too coarse to improve a tracker that is
already within a few per cent of the best classical one (benchmarks/RESULTS.md, issue 15); the
simulator's own gradient is exact for the metric.

Start (refine.start): TD3's final actor ('trained'), or ('better') the bare prior of a residual actor
(its output layer zeroed) unless TD3's actor beats that prior on every trained scenario of the reference
episodes. On the 2-core CPU TD3 left its prior worse on fixed targets at every seed measured, and
refinement from there needed all 100 steps to win on fixed at seed 2, against 40 from the prior
(benchmarks/RESULTS.md, "refinement start").

Loss per episode: mean over steps of tracking_metrics.smooth_step_errors (the image error with
its norm smoothed at 0, a failed step counting FAILED_ERROR as in evaluation), divided by the starting actor's mean error on that episode's
scenario (measured once on reference episodes), so every scenario weighs by its relative error,
as the selection judges agents. With refine.episode_seconds each training (and reference) episode is
flown and scored over its first seconds only: the policy sees no clock, so what it learns on the
approach, the first jumps and corners and the first seconds of steady tracking holds later too, at a
fraction of the cost of a step (the test metric stays the whole episode; benchmarks/RESULTS.md
measures it). `snapshot_every` steps run as one compiled lax.scan (one host
sync per chunk); each chunk's actor joins the run's pool as stage "refine", so the selection
chooses among TD3's snapshots and the refined ones on the validation episodes, and a refinement
that does not help is never chosen.
"""

from __future__ import annotations

import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from uavjax.config import SCENARIOS, Config
from uavjax.env.tracking import TrackingEnv
from uavjax.evaluation.rollout import run_episodes
from uavjax.evaluation.tracking_metrics import smooth_step_errors
from uavjax.leaves import zeros_of
from uavjax.td3 import make_td3
from uavjax.td3.networks import bare_prior
from uavjax.training import sharding

REFINE_STREAM = 0x5EF1  # folded into the training seed: the refinement's episodes are their own stream


def episode_errors(env: TrackingEnv, policy: Callable, actor_params, keys, env_params, num_steps: int | None = None):
    """(smoothed mean image error (N,), scenario id (N,)) of closed-loop episodes (their first num_steps steps,
    default all), differentiable in actor_params."""
    trace = run_episodes(env, policy, actor_params, keys, env_params, num_steps=num_steps, remat=True)
    return smooth_step_errors(trace).mean(axis=0), trace.scenario_id


def flown_steps(config: Config, env: TrackingEnv) -> int:
    """Env steps of each refinement episode: refine.episode_seconds of it (0 = the whole episode), at most all."""
    seconds = config.refine.episode_seconds
    return env.episode_steps if not seconds else max(1, min(env.episode_steps, int(round(seconds / env.dt))))


def make_refine_chunk(env: TrackingEnv, policy: Callable, optimizer, episodes: int, steps: int,
                      num_steps: int | None, mesh):
    """jit(chunk(actor_params, opt_state, key, scale (S,), env_params) -> (actor_params, opt_state, losses (steps,))).

    scale[s] is 1 / the reference error of scenario id s (0 for scenarios not trained on); each episode is
    flown for num_steps env steps (None: the whole episode). The episodes are split over the mesh's devices (XLA
    all-reduces the gradient) and everything else is replicated."""

    def loss(actor_params, keys, scale, env_params):
        keys = sharding.constrain_batch(keys, mesh)
        error, scenario = episode_errors(env, policy, actor_params, keys, env_params, num_steps)
        return jnp.mean(error * scale[scenario])

    def chunk(actor_params, opt_state, key, scale, env_params):
        def one_step(carry, step_key):
            actor_params, opt_state = carry
            value, grad = jax.value_and_grad(loss)(actor_params, jax.random.split(step_key, episodes), scale,
                                                   env_params)
            updates, opt_state = optimizer.update(grad, opt_state, actor_params)
            return (optax.apply_updates(actor_params, updates), opt_state), value

        (actor_params, opt_state), losses = jax.lax.scan(one_step, (actor_params, opt_state),
                                                         jax.random.split(key, steps))
        return actor_params, opt_state, losses

    return _jit_replicated(chunk, mesh)


def _jit_replicated(function: Callable, mesh):
    """jit(function), its inputs and outputs whole on every device of the mesh."""
    whole = sharding.replicated(mesh)
    return jax.jit(function, in_shardings=whole, out_shardings=whole)


def learning_rate_schedule(settings):
    """refine.learning_rate, ramped up linearly over the first refine.warmup_steps (Adam's first steps are its
    largest), from learning_rate / (warmup_steps + 1) at step 0, then cosine-decayed to learning_rate *
    refine.final_rate_fraction at refine.iterations (1 = constant)."""
    rate, warmup, final = settings.learning_rate, settings.warmup_steps, settings.final_rate_fraction
    if final == 1.0:
        return optax.linear_schedule(rate / (warmup + 1), rate, warmup) if warmup else rate
    return optax.warmup_cosine_decay_schedule(rate / (warmup + 1), rate, warmup, max(settings.iterations, warmup + 1),
                                              rate * final)


def refined_env_steps(config: Config, env: TrackingEnv, refine_steps: int) -> int:
    """Transitions simulated by refine_steps steps (each flies refine.episodes episodes of flown_steps)."""
    return refine_steps * config.refine.episodes * flown_steps(config, env)


def make_reference(env: TrackingEnv, policy: Callable, env_params, num_steps: int | None, mesh):
    """jit(reference(actor_params, keys (N, 2)) -> (error (N,), scenario id (N,))): the reference pass's episodes
    (num_steps each, None: whole), split over the mesh's devices."""
    return _jit_replicated(lambda params, keys: episode_errors(env, policy, params, sharding.constrain_batch(keys, mesh),
                                                               env_params, num_steps), mesh)


def reference_errors(reference: Callable, actor_params, key, episodes: int) -> np.ndarray:
    """(len(SCENARIOS),) the actor's mean smoothed error per scenario on `episodes` reference episodes
    (make_reference's program; NaN where none)."""
    error, scenario = reference(actor_params, jax.random.split(key, episodes))
    error, scenario = np.asarray(error), np.asarray(scenario)
    return np.array([float(error[scenario == index].mean()) if (scenario == index).any() else np.nan
                     for index in range(len(SCENARIOS))], np.float32)


def reference_scale(reference: Callable, actor_params, key, episodes: int) -> np.ndarray:
    """(len(SCENARIOS),) 1 / the actor's mean error per scenario on `episodes` reference episodes (make_reference's
    program; 0 where none)."""
    return scale_of(reference_errors(reference, actor_params, key, episodes))


def scale_of(errors: np.ndarray) -> np.ndarray:
    """1 / each scenario's reference error (0 where it has none): the loss's per-scenario weights."""
    return np.where(np.isnan(errors), 0.0, 1.0 / np.maximum(np.nan_to_num(errors, nan=1.0), 1e-6)).astype(np.float32)


def choose_start(reference: Callable, actor_params, key, episodes: int, start: str):
    """(actor, its reference errors (S,), 'trained' or 'prior', the trained actor's worst ratio to its prior or None):
    where the refinement starts. start 'trained': the given actor; 'better': its bare prior instead where the actor
    has one and does not beat it on every scenario trained on (worst ratio of reference errors >= 1)."""
    errors = reference_errors(reference, actor_params, key, episodes)
    if start == "trained" or "prior" not in actor_params["params"]:
        return actor_params, errors, "trained", None
    prior = bare_prior(actor_params)
    prior_errors = reference_errors(reference, prior, key, episodes)
    worst = float(np.nanmax(errors / prior_errors))
    return (actor_params, errors, "trained", worst) if worst < 1.0 else (prior, prior_errors, "prior", worst)


class RefinePrograms(NamedTuple):
    """The refinement's compiled programs and what they were built for (compile_refinement)."""

    optimizer: optax.GradientTransformation
    env_params: object
    reference: Callable  # make_reference's program
    chunk: Callable  # make_refine_chunk's program
    mesh: object  # the devices its episodes are split over (refine.devices)


def _optimizer(settings) -> optax.GradientTransformation:
    """Adam on the clipped gradient (NaN steps zeroed), refine.learning_rate with its warm-up."""
    return optax.chain(optax.zero_nans(), optax.clip_by_global_norm(settings.max_grad_norm),
                       optax.adam(learning_rate_schedule(settings)))


def compile_refinement(env: TrackingEnv, config: Config, actor_shape) -> RefinePrograms:
    """The reference pass and the chunk AOT-compiled for actor parameters of actor_shape (a pytree of arrays or
    jax.ShapeDtypeStruct): train builds them in a background thread while TD3 trains, on the core it leaves idle.
    The episodes are split over refine.devices (on a CPU split into train.host_devices devices: one core each;
    benchmarks/RESULTS.md "host devices")."""
    settings = config.refine
    mesh = sharding.refine_mesh(config)
    policy = make_td3(config.td3, env.observation_size, env.action_size).act
    env_params = env.make_params(scenario_weights=dict(settings.scenario_weights))
    optimizer = _optimizer(settings)
    num_steps = flown_steps(config, env)
    actor = zeros_of(actor_shape)  # numpy, as refine passes them
    key = jax.random.PRNGKey(0)
    reference = make_reference(env, policy, env_params, num_steps, mesh).lower(
        actor, jax.random.split(key, settings.reference_episodes)).compile()
    chunk = make_refine_chunk(env, policy, optimizer, settings.episodes, settings.snapshot_every, num_steps,
                              mesh).lower(
        actor, optimizer.init(actor), key, jnp.zeros(len(SCENARIOS), jnp.float32), env_params).compile()
    return RefinePrograms(optimizer, env_params, _on_mesh(reference, mesh), _on_mesh(chunk, mesh), mesh)


def _on_mesh(compiled: Callable, mesh) -> Callable:
    """The compiled program, its arguments first put whole on every device of the mesh (it was compiled so)."""
    whole = sharding.replicated(mesh)
    return lambda *args: compiled(*jax.device_put(args, whole))


def refine(env: TrackingEnv, config: Config, actor_params, key, on_chunk: Callable | None = None,
           programs: RefinePrograms | Callable[[], RefinePrograms] | None = None,
           log: Callable[[str], None] | None = None) -> list:
    """config.refine.iterations Adam steps on the actor; returns [(actor_params, info)] after every chunk.

    on_chunk(done_steps, losses (chunk,), seconds, actor_params) is called after each chunk (progress, logging,
    scoring); a truthy return stops the refinement there. programs: compile_refinement's for this config and
    actor (or a function returning them, e.g. a background compile's result), else compiled here. The start is
    refine.start's choice (choose_start), said to log; each snapshot's info names it."""
    settings = config.refine
    actor_params = jax.tree.map(np.asarray, actor_params)
    programs = programs() if callable(programs) else programs
    programs = programs or compile_refinement(env, config, actor_params)
    optimizer, env_params, chunk = programs.optimizer, programs.env_params, programs.chunk
    key = jax.random.fold_in(key, REFINE_STREAM)
    reference_key, key = jax.random.split(key)
    actor_params, errors, origin, worst = choose_start(programs.reference, actor_params, reference_key,
                                                       settings.reference_episodes, settings.start)
    if log is not None and worst is not None:
        log(f"refinement starts from {'the bare prior' if origin == 'prior' else 'the trained actor'}: the trained "
            f"actor's worst ratio of reference error to its prior's is {worst:.3f}")
    scale = jnp.asarray(scale_of(errors))
    chunk_steps = settings.snapshot_every  # config.validate: iterations is a whole number of chunks
    opt_state = optimizer.init(actor_params)
    snapshots, done = [], 0
    while done < settings.iterations:
        start = time.perf_counter()
        actor_params, opt_state, losses = chunk(actor_params, opt_state, jax.random.fold_in(key, done), scale,
                                                env_params)
        losses = np.asarray(jax.device_get(losses))  # the chunk's one host sync
        done += chunk_steps
        snapshots.append((jax.device_get(actor_params), {"refine_steps": done, "loss": float(losses.mean()),
                                                         "start": origin}))
        if on_chunk is not None and on_chunk(done, losses, time.perf_counter() - start, actor_params):
            break
    return snapshots
