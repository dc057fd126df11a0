"""Time-to-solve: wall-clock from launch until the selected agent beats the strongest classical baseline on
fixed, square AND blinking.

    python benchmarks/time_to_solve.py --size gpu --set train.seed=0   # one H100: the gpu preset (1024 envs, 3M env steps)
    python benchmarks/time_to_solve.py --size cpu --time-cap 300    # this CPU: the cpu preset, capped
    python benchmarks/time_to_solve.py --smoke                      # tiny, for the test suite

The config is a preset's learning setup (--size gpu: preset gpu, --size cpu: preset cpu, the residual
actor on a tuned PD+FF prior; --smoke: preset cpu at toy sizes), then --set overrides. The training loop
is uavjax's (uavjax.training.loop.run_loop over learner.make_train's compiled epoch of collect + TD3
updates, one host sync per epoch). Every --eval-every epochs of a stage, and at each stage's end (the
loop's snapshot rule), the actor is snapshotted and scored in ONE compiled call on the validation
episodes (fixed, square, blinking; uavjax.select's keys) and on the test episodes (fixed, square,
blinking; the keys of uavjax.evaluation.compare), on a thread of its own while training goes on (the
evaluator fills the core an epoch or a refinement step leaves idle, each episode set split over every device,
as a CPU split into train.host_devices flew a one-device judgement at half speed; --judge-inline judges in the
training thread, training waiting); the run stops at the first snapshot after a judgement found it solved, and the
time to solve is the moment that judgement ended. The selected agent over all snapshots so far follows
uavjax.evaluation.selection.selection_rule: residual runs (train.actor_prior != none) the relative rule
(least worst-scenario ratio of validation mean error to the run's prior scaled to the strongest classical
tracker, on eval.selection_episodes paired episodes: select_relative's criterion without its halving), plain runs the Pareto front of
arrival time and hold % (choose).

"Solved" = the selected agent's mean test image error is below the strongest classical baseline's on
each of fixed, square and blinking: per scenario the least test error among every classical row of
uavjax.evaluation.baselines.baseline_rows (PD default, the run's PD, PD and PD+FF tuned on the average
and per scenario on the widening grid), flown by uavjax.evaluation.compare on the same test keys as the
agent. The baselines are tuned once at start-up (load_or_tune_baselines, cached in pd.baseline_store;
the default plant's ship with the package, uavjax/stores).

Every jitted function is compiled ahead of time (AOT lower + compile) right after start-up, in
--compile-threads threads (XLA compiles with the GIL released): TD3's init and epoch, the refinement's
reference pass and chunk, the evaluator, the restart (multistage runs), and the baselines' test episodes. TD3 starts as soon
as its init and epoch are compiled; the rest compile and fly while it trains, each awaited at its first use
(the refinement when TD3 ends, the evaluator at the first judgement). compile_s is the time either thread waited on compiles, so the report
splits the wall-clock into start-up, PD tuning (only with --pd-gains tune), prior tuning (residual runs), baseline
tuning, compile (+ the baselines' test episodes), training epochs, refinement, the final wait for the judgements
still running (judge_wait_s) and host; eval_s and host_s are the judging thread's time, beside the training (in the
split only with --judge-inline). Learning-curve records (env steps, wall-clock, training-only wall-clock,
test errors of the latest and of the selected snapshot) go to --json; the markdown tables print at the end.
"""

from __future__ import annotations

import time

LAUNCH = time.perf_counter()  # before the heavy imports: "from launch" includes them

import concurrent.futures  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import pathlib  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from uavjax import cli  # noqa: E402
from uavjax.config import Config, ConfigError  # noqa: E402
from uavjax.training.curriculum import run_label, stages  # noqa: E402
from uavjax.env.tracking import TrackingEnv  # noqa: E402
from uavjax.evaluation.rollout import run_episodes  # noqa: E402
from uavjax.evaluation.tracking_metrics import episode_metrics  # noqa: E402
from uavjax.training.learner import make_stage, make_train  # noqa: E402
from uavjax.training.prior import prior_matrix  # noqa: E402
from uavjax.evaluation.baselines import PD_TUNED, baseline_rows, classical_factors, load_or_tune_baselines, pd_gains3  # noqa: E402
from uavjax.evaluation.compare import compare, summarise  # noqa: E402
from uavjax.evaluation.episode_keys import episode_keys  # noqa: E402
from uavjax.evaluation.pd_tuning import tune_pd  # noqa: E402
from uavjax.evaluation.relative_choice import worst_ratio  # noqa: E402
from uavjax.presets import SIZES, learner_config, sized  # noqa: E402, F401  (SIZES: the --size choices, also of the scripts built on this)
from uavjax.evaluation.selection import (actor_policy_for, choose, combine_scenarios, prior_actor,  # noqa: E402
                                         selection_rule, validation_keys, validation_scenarios, validation_seed)
from uavjax.train import tuned_prior_gains  # noqa: E402
from uavjax.training.loop import EpochRecord, LoopFns, Snapshot, epochs_per_stage, run_loop  # noqa: E402
from uavjax.training.refine import compile_refinement, refine, refined_env_steps  # noqa: E402
from uavjax.training import sharding  # noqa: E402
from uavjax.training.xla_flags import apply_xla_flags  # noqa: E402
from jax.sharding import NamedSharding, PartitionSpec  # noqa: E402

TEST_SCENARIOS = ("fixed", "square", "blinking")  # "solved" = beats the strongest classical baseline on each
TUNED_PD_GAINS = (12.0, 1.2)  # tune_pd's result here, fixed grid (RESULTS.md); --pd-gains tune re-tunes

EVAL_EVERY = {"gpu": 5, "cpu": 20, "smoke": 1}  # epochs between snapshots (gpu: 51k env steps)

# the method's agent type (plain TD3, FM-multistage, achievement reward) on the experiment sizes of
# uavjax.presets.SIZES: what brax_head_to_head and profile_stages measure (method_config), also run-able here
AGENT_TYPE = {"curriculum": {"training_type": "FM", "schedule": "multistage"}, "reward": {"kind": "achievement"}}
BUDGETS = {"gpu": {"train": {"total_env_steps": 2_000_000}}, "cpu": {"eval": {"episodes": 16}},
           "smoke": {"train": {"total_env_steps": 240}}}


def build_config(size: str, sets: list[str]) -> Config:
    """The project's learner at the size (presets.learner_config: gpu / cpu; smoke: cpu at toy sizes), then --set
    overrides."""
    return learner_config(size, list(sets))


def method_config(size: str, sets: list[str]) -> Config:
    """The method's agent type at an experiment size (no prior), then --set overrides."""
    return sized(size, AGENT_TYPE, BUDGETS[size], sets)


def make_set_evaluator(env: TrackingEnv, policy):
    """jit(fn(policy_params (P, ...), keys (K, N), env_params stacked (K,)) -> metrics (K, P, N)).

    One call scores every policy on K episode sets (scenario x seed), so a periodic evaluation is
    one dispatch instead of one per scenario.
    """

    def evaluate(params_batch, key_sets, param_sets):
        def one_set(keys, env_params):
            def one(params):
                return episode_metrics(run_episodes(env, policy, params, keys, env_params), env.config.env.tolerance,
                                       env.dt)
            return jax.vmap(one)(params_batch)
        return jax.vmap(one_set)(key_sets, param_sets)

    return evaluate


def make_group_evaluator(env: TrackingEnv, policy, mesh=None):
    """fn(policy_params (P, ...), (keys (K_g, N_g), ...), (env_params (K_g,), ...)) -> (metrics (K_g, P, N_g), ...):
    several groups of episode sets (each its own episode count) in one compiled call.

    Every set is cut into sets of n = gcd(N_g) episodes (each with its set's env params), so the program holds
    ONE trace of the episode rollout whatever the groups (one per group compiled twice as long on CPU: 45.6 s
    for the cpu preset's 128 validation + 64 test episodes; the episodes and their metrics are the same). With a
    mesh, each set's n episodes are split over its devices (where they divide)."""
    evaluate = make_set_evaluator(env, policy)

    def evaluate_groups(params, key_groups, param_groups):
        n = math.gcd(*(keys.shape[1] for keys in key_groups))
        cuts = [keys.shape[1] // n for keys in key_groups]  # r_g: sets of n episodes per set of group g
        keys = jnp.concatenate([k.reshape(k.shape[0] * r, n, *k.shape[2:]) for k, r in zip(key_groups, cuts)])
        if mesh is not None and n % mesh.size == 0:
            keys = jax.lax.with_sharding_constraint(keys, NamedSharding(mesh, PartitionSpec(None, sharding.AXIS)))
        env_params = jax.tree.map(lambda *leaves: jnp.concatenate(leaves), *(
            jax.tree.map(lambda x, r=r: jnp.repeat(x, r, axis=0), p) for p, r in zip(param_groups, cuts)))
        metrics = evaluate(params, keys, env_params)  # (sum K_g r_g, P, n)
        out, start = [], 0
        for k, r in zip(key_groups, cuts):
            sets = k.shape[0]
            out.append(jax.tree.map(lambda m, sets=sets, r=r, start=start: jnp.swapaxes(
                m[start:start + sets * r].reshape(sets, r, *m.shape[1:]), 1, 2).reshape(sets, m.shape[1], r * n),
                metrics))
            start += sets * r
        return tuple(out)

    return evaluate_groups


def _stacked(params: list):
    """Env params stacked along a new leading axis."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *params)


def validation_sets(env: TrackingEnv, config: Config, episodes: int, rule: str = "pareto") -> tuple[jax.Array, object]:
    """Keys (S, episodes) and stacked env params of the selection rule's validation scenarios (uavjax.select's keys)."""
    scenarios = validation_scenarios(config, rule)
    keys = [validation_keys(validation_seed(config), index, episodes) for index in range(len(scenarios))]
    return jnp.stack(keys), _stacked([env.make_params(scenario_weights={s: 1.0}) for s in scenarios])


def heldout_sets(env: TrackingEnv, config: Config) -> tuple[jax.Array, object]:
    """Keys (len(TEST_SCENARIOS), eval.episodes) and stacked env params of the test sets (compare's keys)."""
    keys = [episode_keys(config, "test", s) for s in TEST_SCENARIOS]
    return jnp.stack(keys), _stacked([env.make_params(scenario_weights={s: 1.0}) for s in TEST_SCENARIOS])


def episode_sets(env: TrackingEnv, config: Config) -> tuple[list[str], jax.Array, object]:
    """Names, keys (K, eval.episodes) and stacked env params of the validation sets, then the test sets."""
    val_keys, val_params = validation_sets(env, config, config.eval.episodes)
    keys, params = heldout_sets(env, config)
    names = [f"val/{s}" for s in validation_scenarios(config)] + [f"test/{s}" for s in TEST_SCENARIOS]
    return (names, jnp.concatenate([val_keys, keys]),
            jax.tree.map(lambda a, b: jnp.concatenate([a, b]), val_params, params))


def baseline_test_errors(env: TrackingEnv, config: Config, rows: dict) -> dict[str, dict[str, float]]:
    """{scenario: {baseline: mean test image error}} of classical rows {scenario: {name: gains (3,)}}, flown by
    uavjax.evaluation.compare on the test keys."""
    comparison = compare(env, config, list(rows), {}, lambda scenario: rows[scenario])
    return {s: {name: value["mean_error"] for name, value in entry["controllers"].items()}
            for s, entry in summarise(comparison, config, env.dt).items()}


def strongest_baselines(errors: dict[str, dict[str, float]]) -> dict[str, dict]:
    """{scenario: {"name", "mean_error"}}: the classical baseline of least test error on each scenario."""
    best = {}
    for scenario, table in errors.items():
        name = min(table, key=table.get)
        best[scenario] = {"name": name, "mean_error": float(table[name])}
    return best


def verdict(agent_errors: dict[str, float], best: dict[str, dict]) -> tuple[bool, dict[str, bool]]:
    """(solved, {scenario: beats}): the agent beats the strongest baseline on a scenario when its mean test error is
    lower; solved = it does on every one of TEST_SCENARIOS."""
    beats = {s: bool(agent_errors[s] < best[s]["mean_error"]) for s in TEST_SCENARIOS}
    return all(beats.values()), beats


def pd_test_errors(env: TrackingEnv, config: Config, gains: np.ndarray) -> dict:
    """Mean test image error of PD gains on each test scenario (uavjax.evaluation.compare on the test keys)."""
    errors = baseline_test_errors(env, config, {s: {PD_TUNED: pd_gains3(gains)} for s in TEST_SCENARIOS})
    return {s: table[PD_TUNED] for s, table in errors.items()}


def pd_gains_from(env: TrackingEnv, config: Config, gains_arg: str) -> np.ndarray:
    """The PD gains 'kp,kd', or tune_pd's choice for 'tune'."""
    if gains_arg == "tune":
        return np.asarray(tune_pd(env, config)[0], np.float32)
    return np.array([float(g) for g in gains_arg.split(",")], np.float32)


def pd_baseline(env: TrackingEnv, config: Config, gains_arg: str) -> tuple[np.ndarray, dict]:
    """Tuned PD gains (given or re-tuned) and its mean test error per test scenario."""
    gains = pd_gains_from(env, config, gains_arg)
    return gains, pd_test_errors(env, config, gains)


class Clock:
    """Named wall-clock accumulators (seconds), added to from the training thread and the judging thread."""

    def __init__(self):
        self.totals: dict[str, float] = {}
        self._lock = threading.Lock()

    def add(self, name: str, seconds: float) -> None:
        """Adds seconds to a named total."""
        with self._lock:
            self.totals[name] = self.totals.get(name, 0.0) + seconds


def run(config: Config, pd_gains_arg: str = ",".join(map(str, TUNED_PD_GAINS)), eval_every: int = 10,
        stop_when_solved: bool = True, time_cap_s: float | None = None, compile_threads: int = 4,
        judge_inline: bool = False, log=print) -> dict:
    """Trains until solved (or budget / time cap); returns the timing split, curve and outcome.

    Each snapshot is judged on a thread of its own while training goes on (judge_inline: in the training
    thread, training waiting for it); the run stops at the first snapshot after a judgement said solved."""
    clock = Clock()
    clock.add("startup_s", time.perf_counter() - LAUNCH)
    tick = time.perf_counter()
    env = TrackingEnv(config)
    plan = stages(config)
    epochs = epochs_per_stage(config, plan)
    clock.add("startup_s", time.perf_counter() - tick)

    tick = time.perf_counter()
    # the yardstick first (pd.baseline_store caches it): the PD and prior searches then reuse its flown points
    tuned = load_or_tune_baselines(env, config, None, TEST_SCENARIOS, log)
    clock.add("baseline_tuning_s", time.perf_counter() - tick)
    tick = time.perf_counter()
    pd_gains = pd_gains_from(env, config, pd_gains_arg)  # given gains: instant; 'tune': the grid search
    clock.add("pd_tuning_s", time.perf_counter() - tick)
    tick = time.perf_counter()
    prior_gains = tuned_prior_gains(env, config, None)  # residual runs: the PD+FF prior's grid search; else None
    clock.add("prior_tuning_s", time.perf_counter() - tick)
    rows = {s: baseline_rows(tuned, s, (config.pd.kp, config.pd.kd), pd_gains) for s in TEST_SCENARIOS}

    tick = time.perf_counter()
    trainer = make_train(config, env, None, None if prior_gains is None else prior_matrix(prior_gains))
    stage_params = [make_stage(config, env, s.scenario_weights, pd_gains, s.dynamic_terms) for s in plan]
    key0 = jax.random.PRNGKey(config.train.seed)
    state_shape = jax.eval_shape(trainer.init, key0, stage_params[0])
    rule = selection_rule(config, state_shape.td3.actor_params)
    validation_episodes = config.eval.selection_episodes if rule == "relative" else config.eval.episodes
    groups = (validation_sets(env, config, validation_episodes, rule), heldout_sets(env, config))
    judge_mesh = sharding.make_mesh(len(jax.devices()))  # the judgements' episodes are split over every device
    on_all = sharding.replicated(judge_mesh)
    key_groups, param_groups = jax.device_put((tuple(g[0] for g in groups), tuple(g[1] for g in groups)), on_all)
    policy = actor_policy_for(config, env)
    clock.add("startup_s", time.perf_counter() - tick)

    # ---- AOT compile of everything the loop calls, in threads (XLA compiles with the GIL released): the loop's own
    # programs first; TD3 starts once they are ready while the evaluator compiles and the classical baselines fly,
    # and the first judgement waits for those. compile_s is the time the run waited on them.
    actor_shape = jax.eval_shape(lambda p: jax.tree.map(lambda x: x[None], p), state_shape.td3.actor_params)
    jobs = {
        "init": lambda: jax.jit(trainer.init).lower(key0, stage_params[0]).compile(),
        "epoch": lambda: jax.jit(trainer.epoch, donate_argnums=0).lower(state_shape, stage_params[0]).compile(),
        # the refinement's reference pass and chunk (the longest compile), needed when TD3 ends
        "refine": lambda: compile_refinement(env, config, state_shape.td3.averaged_actor_params),
        # on every device: on a CPU split in two (train.host_devices) a one-device judgement flew at half speed
        "evaluate": lambda: jax.jit(make_group_evaluator(env, policy, judge_mesh), in_shardings=on_all,
                                    out_shardings=on_all).lower(actor_shape, key_groups, param_groups).compile(),
        "restart": lambda: jax.jit(functools.partial(trainer.restart, clear_buffer=not config.curriculum.keep_buffer)
                                   ).lower(state_shape, stage_params[0]).compile(),
        "baselines": lambda: baseline_test_errors(env, config, rows),  # every classical row's test errors
    }
    if not config.refine.iterations:
        del jobs["refine"]
    if len(plan) == 1:  # no stage to restart into
        del jobs["restart"]
    threads = concurrent.futures.ThreadPoolExecutor(max(1, compile_threads), thread_name_prefix="uavjax-aot")
    futures = {name: threads.submit(job) for name, job in jobs.items()}  # in this order on one thread
    threads.shutdown(wait=False)
    compiled: dict = {}
    compiled_lock = threading.Lock()  # the training and the judging thread both ask

    def ready(name: str):
        """The job's result, waited for (and the wait counted as compile) the first time."""
        with compiled_lock:
            if name not in compiled:
                tick = time.perf_counter()
                compiled[name] = futures[name].result()
                clock.add("compile_s", time.perf_counter() - tick)
            return compiled[name]

    for name in ("init", "epoch"):
        ready(name)
    state = ready("init")(key0, stage_params[0])
    initial_actor = jax.tree.map(lambda x: np.asarray(x)[None], state.td3.actor_params)  # before the epoch donates it
    log(f"compiled init and epoch in {clock.totals['compile_s']:.1f} s ({compile_threads} threads); the refinement "
        "and the evaluator compile and the classical baselines fly while TD3 trains")
    scenarios = validation_scenarios(config, rule)
    yardstick: dict = {}  # best (strongest classical per scenario), pd_errors, prior: at the first judgement

    def score(actor) -> tuple[dict, dict]:
        """(validation metrics {name: (S, N)}, test errors {scenario: mean}) of one actor (1, ...)."""
        val, test = jax.device_get(ready("evaluate")(jax.device_put(actor, on_all), key_groups, param_groups))
        val = {k: np.asarray(v)[:, 0] for k, v in val.items()}
        return val, {s: float(np.mean(np.asarray(test["mean_error"])[i, 0])) for i, s in enumerate(TEST_SCENARIOS)}

    def measure_yardstick() -> None:
        """The strongest classical test errors and (relative rule) the prior alone on the same episodes, once."""
        baseline_errors = ready("baselines")
        yardstick.update(baseline_errors=baseline_errors, best=strongest_baselines(baseline_errors),
                         pd_errors={s: baseline_errors[s][PD_TUNED] for s in TEST_SCENARIOS}, prior={})
        log(f"compiles done ({clock.totals['compile_s']:.1f} s waited); strongest classical test error "
            + ", ".join(f"{s} {b['mean_error']:.4f} ({b['name']})" for s, b in yardstick["best"].items()))
        if rule == "relative":  # the prior alone (output layer zeroed) on the same validation and test episodes
            tick = time.perf_counter()
            val, test = score(prior_actor(initial_actor))
            factors = classical_factors(tuned, prior_gains, scenarios)  # as uavjax.select
            yardstick["prior"] = {
                "validation_errors": (val["mean_error"].mean(axis=1) * np.asarray([factors[s] for s in scenarios])
                                      ).tolist(), "test_errors": test, "classical_factors": factors}
            clock.add("eval_s", time.perf_counter() - tick)

    scores: dict[str, list] = {"arrival_time_s": [], "hold_fraction": [], "mean_error": [], "worst_ratio_to_prior": []}
    test_errors: list[dict] = []
    curve: list[dict] = []
    outcome = {"solved": None, "hindsight": None}  # hindsight: the first snapshot beating them all, selected or not
    per_epoch = config.train.num_envs * config.train.vector_steps_per_epoch

    def on_epoch(record: EpochRecord) -> None:
        clock.add("epochs_s", record.elapsed_s)

    # the judgements, in snapshot order, on one thread: the evaluator's episodes fill the core a training epoch or
    # refinement step leaves idle (the CPU run used 154% of 2 cores with the judgement inline)
    judging = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="uavjax-judge")
    judgements: list[concurrent.futures.Future] = []  # result() re-raises a judgement's error at the end

    def submit_judgement(actor_params, *where) -> bool:
        """Judges a snapshot (host copy: the next epoch donates the state) inline or on the judging thread; True
        when the run should stop (solved by a judgement done so far, or past the time cap)."""
        actor = jax.tree.map(lambda x: np.asarray(x)[None], jax.device_get(actor_params))
        if judge_inline:
            return judge(actor, *where)
        judgements.append(judging.submit(judge, actor, *where))
        return should_stop()

    def should_stop() -> bool:
        """Solved (and stopping when solved), or past the time cap."""
        return ((outcome["solved"] is not None and stop_when_solved)
                or (time_cap_s is not None and time.perf_counter() - LAUNCH > time_cap_s))

    def on_snapshot(snapshot: Snapshot, record: EpochRecord) -> bool:
        return submit_judgement(record.state.td3.averaged_actor_params, record.position.epoch, record.stage.name,
                                record.position.epoch * per_epoch, float(record.metrics["image_error"]))

    def judge(actor, epoch: int, stage_name: str, env_steps: int, train_image_error: float) -> bool:
        """Scores one snapshot (1, ...), updates the selection and the curve; True when the run should stop."""
        if not yardstick:
            measure_yardstick()
        best, prior = yardstick["best"], yardstick["prior"]
        tick = time.perf_counter()
        val, test = score(actor)
        clock.add("eval_s", time.perf_counter() - tick)
        tick = time.perf_counter()
        per_scenario = [{name: val[name][i].mean() for name in ("arrival_time_s", "hold_fraction", "mean_error")}
                        for i in range(len(scenarios))]
        for name, value in combine_scenarios(per_scenario, scenarios).items():
            if name in scores:
                scores[name].append(float(value))
        test_errors.append(test)
        if rule == "relative":
            errors = val["mean_error"].mean(axis=1)  # (S,)
            scores["worst_ratio_to_prior"].append(float(worst_ratio(errors[:, None], prior["validation_errors"])[0]))
            chosen = int(np.argmin(scores["worst_ratio_to_prior"]))  # first of the least on a tie
        else:
            chosen, _ = choose({k: np.asarray(v) for k, v in scores.items() if k != "worst_ratio_to_prior"})
        selected = test_errors[chosen]
        wall = time.perf_counter() - LAUNCH
        solved, beats = verdict(selected, best)
        entry = {"epoch": epoch, "stage": stage_name, "env_steps": env_steps, "wall_s": wall,
                 "train_wall_s": clock.totals["compile_s"] + clock.totals["epochs_s"] + clock.totals.get("refine_s", 0.0),
                 "train_image_error": train_image_error, "latest": test_errors[-1],
                 "selected": selected, "selected_index": chosen, "beats_best_classical": beats}
        if rule == "relative":
            entry["latest_worst_ratio_to_prior"] = scores["worst_ratio_to_prior"][-1]
            entry["selected_worst_ratio_to_prior"] = scores["worst_ratio_to_prior"][chosen]
        curve.append(entry)
        if outcome["hindsight"] is None and verdict(test_errors[-1], best)[0]:
            outcome["hindsight"] = entry
        if outcome["solved"] is None and solved:
            outcome["solved"] = entry
            log(f"SOLVED at epoch {epoch} ({entry['env_steps']} env steps): {wall:.1f} s from launch")
        clock.add("host_s", time.perf_counter() - tick)
        log(f"epoch {epoch:4d} {stage_name:14s} {entry['env_steps']:9d} steps  {wall:7.1f} s  latest "
            + " ".join(f"{s} {entry['latest'][s]:.4f}" for s in TEST_SCENARIOS) + f"  selected #{chosen} "
            + " ".join(f"{s} {selected[s]:.4f}" for s in TEST_SCENARIOS))
        return should_stop()

    # the training loop's snapshot rule: every eval_every epochs of a stage and at each stage's end
    result = run_loop(LoopFns(compiled["epoch"], lambda s, p: ready("restart")(s, p)), plan, stage_params, epochs,
                      state, snapshot_every=eval_every, on_epoch=on_epoch, on_snapshot=on_snapshot)
    count = result.position.epoch
    if config.refine.iterations and not result.stopped:  # then the refinement, each chunk judged as a snapshot
        def on_chunk(done: int, losses, seconds: float, actor_params) -> bool:
            clock.add("refine_s", seconds)
            return submit_judgement(actor_params, count, "refine",
                                    count * per_epoch + refined_env_steps(config, env, done), float(losses.mean()))

        refine(env, config, jax.device_get(result.state.td3.averaged_actor_params), key0, on_chunk,
               lambda: ready("refine"), log)  # the wait, if its compile still runs, counts as compile
    tick = time.perf_counter()
    judging.shutdown(wait=True)  # the judgements still running (each sorted into the curve in snapshot order)
    for judgement in judgements:
        judgement.result()
    clock.add("judge_wait_s", time.perf_counter() - tick)
    if not yardstick:  # no snapshot was judged (a cap hit first): the result still carries the yardstick
        measure_yardstick()
    best, prior, pd_errors, baseline_errors = (yardstick[k] for k in ("best", "prior", "pd_errors", "baseline_errors"))
    solved, hindsight = outcome["solved"], outcome["hindsight"]
    total = time.perf_counter() - LAUNCH
    overlapped = () if judge_inline else ("eval_s", "host_s")  # spent on the judging thread, beside training
    accounted = sum(v for k, v in clock.totals.items() if k not in overlapped)
    clock.add("other_host_s", max(0.0, total - accounted))
    return {"label": run_label(config), "device": jax.devices()[0].device_kind, "backend": jax.default_backend(),
            "jax": jax.__version__, "seed": config.train.seed, "selection_rule": rule,
            "validation_episodes": validation_episodes, "test_scenarios": list(TEST_SCENARIOS),
            "pd_gains": pd_gains.tolist(), "pd_errors": pd_errors,
            "prior_gains": None if prior_gains is None else np.asarray(prior_gains).tolist(), "prior": prior,
            "baseline_errors": baseline_errors, "best_classical": best,
            "solved": solved, "first_snapshot_beating_best_classical": hindsight, "epochs_run": count,
            "env_steps_run": count * per_epoch, "total_wall_s": total, "timing": clock.totals, "curve": curve,
            "config": {"num_envs": config.train.num_envs, "total_env_steps": config.train.total_env_steps,
                       "vector_steps_per_epoch": config.train.vector_steps_per_epoch,
                       "updates_per_step": config.train.updates_per_step, "batch_size": config.td3.batch_size,
                       "hidden_sizes": list(config.td3.hidden_sizes), "actor_prior": config.train.actor_prior,
                       "schedule": config.curriculum.schedule, "eval_every_epochs": eval_every,
                       "eval_episodes": config.eval.episodes, "compile_threads": compile_threads,
                       "judge_inline": judge_inline}}


def _errors(values: dict) -> str:
    """'a / b / c': errors on the test scenarios."""
    return " / ".join(f"{values[k]:.4f}" for k in TEST_SCENARIOS)


def summary_table(result: dict) -> str:
    """Markdown: the outcome and the wall-clock split."""
    s, t, h = result["solved"], result["timing"], result.get("first_snapshot_beating_best_classical")
    names = " / ".join(TEST_SCENARIOS)
    best = result["best_classical"]
    hindsight = "none" if h is None else f"{h['env_steps']:,} env steps, {h['wall_s']:.1f} s from launch: {_errors(h['latest'])}"
    rows = [("agent type", result["label"]), ("device", f"{result['device']} ({result['backend']}, jax {result['jax']})"),
            ("config", ", ".join(f"{k} {v}" for k, v in result["config"].items())),
            ("seed", str(result["seed"])),
            ("selection", f"{result['selection_rule']} on {result['validation_episodes']} validation episodes per scenario"),
            (f"strongest classical test error {names}",
             " / ".join(f"{best[k]['mean_error']:.4f} ({best[k]['name']})" for k in TEST_SCENARIOS)),
            (f"run's PD test error {names}", _errors(result["pd_errors"]))]
    if result["prior"]:
        rows.append((f"prior (PD+FF) alone test error {names}", _errors(result["prior"]["test_errors"])))
    rows += [("solved (beats the strongest classical on every one)",
              "no" if s is None else f"yes, at {s['env_steps']:,} env steps (epoch {s['epoch']})"),
             ("time to solve from launch s", "-" if s is None else f"{s['wall_s']:.1f}"),
             ("  the same less the baselines' tuning (the yardstick, cached) s",
              "-" if s is None else f"{s['wall_s'] - t.get('baseline_tuning_s', 0.0):.1f}"),
             (f"selected agent test error {names} at solve", "-" if s is None else _errors(s["selected"])),
             (f"selected agent test error {names} at the end", _errors(result["curve"][-1]["selected"])
              if result["curve"] else "-"),
             ("first snapshot beating the strongest classical on all (hindsight on the test episodes; selected or not)",
              hindsight),
             ("env steps run", f"{result['env_steps_run']:,}"), ("total wall s", f"{result['total_wall_s']:.1f}")]
    rows += [(f"  {name}", f"{value:.1f}") for name, value in t.items()]
    return "\n".join(["| quantity | value |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows])


def curve_table(result: dict) -> str:
    """Markdown: the learning curve (test errors of the latest and the selected snapshot)."""
    columns = [f"{who} {s}" for who in ("latest", "selected") for s in TEST_SCENARIOS]
    lines = ["| env steps | wall s | train-only wall s | " + " | ".join(columns) + " |",
             "|---" * (3 + len(columns)) + "|"]
    for r in result["curve"]:
        cells = [f"{r[who][s]:.4f}" for who in ("latest", "selected") for s in TEST_SCENARIOS]
        lines.append(f"| {r['env_steps']:,} | {r['wall_s']:.1f} | {r['train_wall_s']:.1f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    """CLI: run, print the tables, write --json."""
    parser = cli.Parser("python benchmarks/time_to_solve.py", __doc__.split("\n\n")[0])
    parser.add_argument("--size", choices=sorted(SIZES), default=None, help="default: gpu on a GPU, else cpu")
    parser.add_argument("--smoke", action="store_true", help="size smoke, XLA optimisations off")
    parser.add_argument("--method", action="store_true", help="the method's agent type (plain TD3, FM-multistage, "
                        "achievement reward) at the experiment size instead of the size's preset")
    parser.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE")
    parser.add_argument("--eval-every", type=int, default=None, help="epochs between evaluations")
    parser.add_argument("--pd-gains", default=",".join(map(str, TUNED_PD_GAINS)), help="'kp,kd' or 'tune'")
    parser.add_argument("--time-cap", type=float, default=None, help="stop after this many seconds from launch")
    parser.add_argument("--no-stop", action="store_true", help="train the whole budget (full learning curve)")
    parser.add_argument("--compile-threads", type=int, default=4, help="AOT-compile the loop's functions in "
                        "this many threads (1: one after another)")
    parser.add_argument("--compile-cache", help="directory of a persistent XLA compilation cache (a second launch "
                        "loads instead of compiling); default: none, every launch compiles")
    parser.add_argument("--judge-inline", action="store_true", help="judge each snapshot in the training thread, "
                        "training waiting (default: on a thread of its own while training goes on)")
    parser.add_argument("--json", help="write the result here")
    args = parser.parse_args(argv)
    size = "smoke" if args.smoke else args.size
    make_config = method_config if args.method else build_config
    try:  # before JAX starts (the default size asks it for the backend); a CPU's flags change nothing on a GPU
        apply_xla_flags(make_config(size or "cpu", args.set))
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    size = size or ("gpu" if jax.default_backend() == "gpu" else "cpu")
    if args.smoke:
        jax.config.update("jax_disable_most_optimizations", True)
    if args.compile_cache:  # set directly: UAVJAX_COMPILATION_CACHE=off must not silently disable it here
        pathlib.Path(args.compile_cache).mkdir(parents=True, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", args.compile_cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    try:
        config = make_config(size, args.set)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"# time to solve  size {size}  {run_label(config)}  jax {jax.__version__}  {jax.devices()[0].device_kind}",
          flush=True)
    result = run(config, args.pd_gains, args.eval_every or EVAL_EVERY[size], not args.no_stop, args.time_cap,
                 args.compile_threads, args.judge_inline, log=lambda m: print(m, flush=True))
    result["compile_cache"] = args.compile_cache
    result["size"] = size
    result["argv"] = sys.argv[1:] if argv is None else list(argv)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(result, indent=2))
    print()
    print(summary_table(result))
    print()
    print(curve_table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
