"""Time-to-solve: wall-clock from launch until the selected agent beats the tuned PD on fixed AND square.

    python benchmarks/time_to_solve.py --size gpu                  # one H100: 1024 envs, 2M env steps budget
    python benchmarks/time_to_solve.py --size cpu --time-cap 180   # this CPU, capped
    python benchmarks/time_to_solve.py --smoke                     # tiny, for the test suite

The training loop is uavjax's (uavjax.training.loop.run_loop over learner.make_train's compiled
epoch of collect + TD3 updates, one host sync per epoch) over the config's curriculum (default FM-multistage, achievement reward, the
type that beat the tuned PD on all three scenarios in the GPU experiment). Every --eval-every
epochs of a stage, and at each stage's end (the loop's snapshot rule), the actor is snapshotted and scored in ONE compiled call on the validation episodes
(fixed, square, blinking; uavjax.select's seeds) and on the test episodes (fixed, square; the same
keys as the PD's). The selected agent is uavjax.evaluation.selection.choose over all snapshots so far (Pareto
front of arrival time and hold %, then lowest mean error on validation); "solved" = its mean test
image error is below the tuned PD's on both fixed and square.

Every jitted function is compiled ahead of time (AOT lower + compile) right after start-up, in
--compile-threads threads (XLA compiles with the GIL released), together with the PD baseline's
test episodes (its own compile + run), so the report splits the wall-clock into start-up, PD
tuning (only with --pd-gains tune), compile (+ PD baseline), training epochs, evaluation and host. Learning-curve records (env steps, wall-clock, training-only wall-clock, test errors
of the latest and of the selected snapshot) go to --json; the markdown tables print at the end.
"""

from __future__ import annotations

import time

LAUNCH = time.perf_counter()  # before the heavy imports: "from launch" includes them

import argparse  # noqa: E402
import concurrent.futures  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import pathlib  # noqa: E402
import sys  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from uavjax.config import Config  # noqa: E402
from uavjax.training.curriculum import run_label, stages  # noqa: E402
from uavjax.env.tracking import TrackingEnv  # noqa: E402
from uavjax.evaluation.rollout import run_episodes  # noqa: E402
from uavjax.evaluation.tracking_metrics import episode_metrics  # noqa: E402
from uavjax.training.learner import make_stage, make_train  # noqa: E402
from uavjax.evaluation.baselines import PD_TUNED, pd_gains3  # noqa: E402
from uavjax.evaluation.compare import compare, summarise  # noqa: E402
from uavjax.evaluation.episode_keys import episode_keys  # noqa: E402
from uavjax.evaluation.pd_tuning import tune_pd  # noqa: E402
from uavjax.presets import SIZES, sized  # noqa: E402, F401  (SIZES: the --size choices, also of the scripts built on this)
from uavjax.evaluation.selection import (actor_policy_for, choose, combine_scenarios, validation_keys,  # noqa: E402
                                         validation_scenarios, validation_seed)
from uavjax.training.loop import EpochRecord, LoopFns, Snapshot, epochs_per_stage, run_loop  # noqa: E402

TEST_SCENARIOS = ("fixed", "square")
TUNED_PD_GAINS = (12.0, 1.2)  # tune_pd's result here, fixed grid (RESULTS.md); --pd-gains tune re-tunes

# the benchmark's agent type (the one that beat the tuned PD on all three scenarios in the GPU experiment) and
# its env-step budgets, on top of the experiment sizes of uavjax.presets.SIZES
AGENT_TYPE = {"curriculum": {"training_type": "FM", "schedule": "multistage"}, "reward": {"kind": "achievement"}}
BUDGETS = {"gpu": {"train": {"total_env_steps": 2_000_000}}, "cpu": {"eval": {"episodes": 16}},
           "smoke": {"train": {"total_env_steps": 240}}}
EVAL_EVERY = {"gpu": 5, "cpu": 20, "smoke": 1}  # gpu: the GPU experiment's snapshot cadence


def build_config(size: str, sets: list[str]) -> Config:
    """The experiment size's config with this benchmark's agent type and budget, then --set overrides."""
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


def episode_sets(env: TrackingEnv, config: Config) -> tuple[list[str], jax.Array, object]:
    """Names, keys (K, N) and stacked env params of the validation sets, then the test sets."""
    names, keys, params = [], [], []
    for index, scenario in enumerate(validation_scenarios(config)):  # uavjax.select's validation keys
        names.append(f"val/{scenario}")
        keys.append(validation_keys(validation_seed(config), index, config.eval.episodes))
        params.append(env.make_params(scenario_weights={scenario: 1.0}))
    for scenario in TEST_SCENARIOS:  # the PD's test keys
        names.append(f"test/{scenario}")
        keys.append(episode_keys(config, "test", scenario))
        params.append(env.make_params(scenario_weights={scenario: 1.0}))
    return names, jnp.stack(keys), jax.tree.map(lambda *xs: jnp.stack(xs), *params)


def pd_test_errors(env: TrackingEnv, config: Config, gains: np.ndarray) -> dict:
    """Mean test image error of PD gains on each test scenario (uavjax.evaluation.compare on the test keys)."""
    comparison = compare(env, config, TEST_SCENARIOS, {}, lambda _: {PD_TUNED: pd_gains3(gains)})
    return {s: entry["controllers"][PD_TUNED]["mean_error"] for s, entry in summarise(comparison, config, env.dt).items()}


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
    """Named wall-clock accumulators (seconds)."""

    def __init__(self):
        self.totals: dict[str, float] = {}

    def add(self, name: str, seconds: float) -> None:
        """Adds seconds to a named total."""
        self.totals[name] = self.totals.get(name, 0.0) + seconds


def run(config: Config, pd_gains_arg: str = ",".join(map(str, TUNED_PD_GAINS)), eval_every: int = 10,
        stop_when_solved: bool = True, time_cap_s: float | None = None, compile_threads: int = 4,
        log=print) -> dict:
    """Trains until solved (or budget / time cap); returns the timing split, curve and outcome."""
    clock = Clock()
    clock.add("startup_s", time.perf_counter() - LAUNCH)
    tick = time.perf_counter()
    env = TrackingEnv(config)
    plan = stages(config)
    epochs = epochs_per_stage(config, plan)
    trainer = make_train(config, env)
    clock.add("startup_s", time.perf_counter() - tick)

    tick = time.perf_counter()
    pd_gains = pd_gains_from(env, config, pd_gains_arg)  # given gains: instant; 'tune': the grid search
    clock.add("pd_baseline_s", time.perf_counter() - tick)

    stage_params = [make_stage(config, env, s.scenario_weights, pd_gains, s.dynamic_terms) for s in plan]
    names, key_sets, param_sets = episode_sets(env, config)
    td3 = trainer.td3
    policy = actor_policy_for(config, env)

    # ---- AOT compile of everything the loop calls (timed apart); in threads: XLA compiles with the GIL released
    tick = time.perf_counter()
    key0 = jax.random.PRNGKey(config.train.seed)
    state_shape = jax.eval_shape(trainer.init, key0, stage_params[0])
    actor_shape = jax.eval_shape(lambda p: jax.tree.map(lambda x: x[None], p), state_shape.td3.actor_params)
    jobs = {
        "epoch": lambda: jax.jit(trainer.epoch, donate_argnums=0).lower(state_shape, stage_params[0]).compile(),
        "evaluate": lambda: jax.jit(make_set_evaluator(env, policy)).lower(actor_shape, key_sets, param_sets).compile(),
        "init": lambda: jax.jit(trainer.init).lower(key0, stage_params[0]).compile(),
        "restart": lambda: jax.jit(functools.partial(trainer.restart, clear_buffer=not config.curriculum.keep_buffer)
                                   ).lower(state_shape, stage_params[0]).compile(),
    }
    jobs["pd"] = lambda: pd_test_errors(env, config, pd_gains)  # the PD's test errors (compile + run)
    if compile_threads > 1:
        with concurrent.futures.ThreadPoolExecutor(compile_threads) as pool:
            futures = {name: pool.submit(job) for name, job in jobs.items()}
            compiled = {name: future.result() for name, future in futures.items()}
    else:
        compiled = {name: job() for name, job in jobs.items()}
    init, epoch, restart, evaluate = (compiled[k] for k in ("init", "epoch", "restart", "evaluate"))
    pd_errors = compiled.pop("pd")
    clock.add("compile_s", time.perf_counter() - tick)
    log(f"compiled init, epoch, restart, evaluator and ran the PD baseline in {clock.totals['compile_s']:.1f} s "
        f"({compile_threads} threads); PD kp={pd_gains[0]:.2f} kd={pd_gains[1]:.2f} test error "
        + ", ".join(f"{s} {e:.4f}" for s, e in pd_errors.items()))
    del td3

    state = init(key0, stage_params[0])
    scenarios = validation_scenarios(config)
    validation = [names.index(f"val/{s}") for s in scenarios]
    tests = {s: names.index(f"test/{s}") for s in TEST_SCENARIOS}
    scores: dict[str, list] = {"arrival_time_s": [], "hold_fraction": [], "mean_error": []}
    test_errors: list[dict] = []
    curve: list[dict] = []
    outcome = {"solved": None, "hindsight": None}  # hindsight: the first snapshot beating the PD, selected or not
    per_epoch = config.train.num_envs * config.train.vector_steps_per_epoch

    def on_epoch(record: EpochRecord) -> None:
        clock.add("epochs_s", record.elapsed_s)

    def on_snapshot(snapshot: Snapshot, record: EpochRecord) -> bool:
        tick = time.perf_counter()
        actor = jax.tree.map(lambda x: x[None], record.state.td3.averaged_actor_params)  # evaluated where it lives
        result = {k: np.asarray(v)[:, 0] for k, v in jax.device_get(evaluate(actor, key_sets, param_sets)).items()}
        clock.add("eval_s", time.perf_counter() - tick)
        tick = time.perf_counter()
        per_scenario = [{name: result[name][i].mean() for name in scores} for i in validation]
        for name, value in combine_scenarios(per_scenario, scenarios).items():
            if name in scores:
                scores[name].append(float(value))
        test_errors.append({s: float(np.mean(result["mean_error"][i])) for s, i in tests.items()})
        chosen, _ = choose({k: np.asarray(v) for k, v in scores.items()})
        selected = test_errors[chosen]
        wall = time.perf_counter() - LAUNCH
        epoch = record.position.epoch
        entry = {"epoch": epoch, "stage": record.stage.name, "env_steps": epoch * per_epoch, "wall_s": wall,
                 "train_wall_s": clock.totals["compile_s"] + clock.totals["epochs_s"],
                 "train_image_error": float(record.metrics["image_error"]), "latest": test_errors[-1],
                 "selected": selected, "selected_index": chosen,
                 "beats_pd": {s: selected[s] < pd_errors[s] for s in TEST_SCENARIOS}}
        curve.append(entry)
        if outcome["hindsight"] is None and all(test_errors[-1][s] < pd_errors[s] for s in TEST_SCENARIOS):
            outcome["hindsight"] = entry
        if outcome["solved"] is None and all(entry["beats_pd"].values()):
            outcome["solved"] = entry
            log(f"SOLVED at epoch {epoch} ({entry['env_steps']} env steps): {wall:.1f} s from launch")
        clock.add("host_s", time.perf_counter() - tick)
        log(f"epoch {epoch:4d} {record.stage.name:14s} {entry['env_steps']:9d} steps  {wall:7.1f} s  "
            f"latest fixed {entry['latest']['fixed']:.4f} square {entry['latest']['square']:.4f}  "
            f"selected #{chosen} fixed {selected['fixed']:.4f} square {selected['square']:.4f}")
        return (outcome["solved"] is not None and stop_when_solved) or (time_cap_s is not None and wall > time_cap_s)

    # the training loop's snapshot rule: every eval_every epochs of a stage and at each stage's end
    result = run_loop(LoopFns(epoch, restart), plan, stage_params, epochs, state, snapshot_every=eval_every,
                      on_epoch=on_epoch, on_snapshot=on_snapshot)
    count = result.position.epoch
    solved, hindsight = outcome["solved"], outcome["hindsight"]
    total = time.perf_counter() - LAUNCH
    accounted = sum(clock.totals.values())
    clock.add("other_host_s", max(0.0, total - accounted))
    return {"label": run_label(config), "device": jax.devices()[0].device_kind, "backend": jax.default_backend(),
            "jax": jax.__version__, "pd_gains": pd_gains.tolist(), "pd_errors": pd_errors,
            "solved": solved, "first_snapshot_beating_pd": hindsight, "epochs_run": count, "env_steps_run": count * per_epoch,
            "total_wall_s": total, "timing": clock.totals, "curve": curve,
            "config": {"num_envs": config.train.num_envs, "total_env_steps": config.train.total_env_steps,
                       "vector_steps_per_epoch": config.train.vector_steps_per_epoch,
                       "updates_per_step": config.train.updates_per_step, "batch_size": config.td3.batch_size,
                       "hidden_sizes": list(config.td3.hidden_sizes), "eval_every_epochs": eval_every,
                       "eval_episodes": config.eval.episodes, "compile_threads": compile_threads}}


def summary_table(result: dict) -> str:
    """Markdown: the outcome and the wall-clock split."""
    s, t, h = result["solved"], result["timing"], result.get("first_snapshot_beating_pd")
    hindsight = ("-" if "first_snapshot_beating_pd" not in result else "none") if h is None else (f"{h['env_steps']:,} env steps, {h['wall_s']:.1f} s from launch: "
                                          + " / ".join(f"{h['latest'][k]:.4f}" for k in TEST_SCENARIOS))
    rows = [("agent type", result["label"]), ("device", f"{result['device']} ({result['backend']}, jax {result['jax']})"),
            ("config", ", ".join(f"{k} {v}" for k, v in result["config"].items())),
            ("tuned PD test error fixed / square", " / ".join(f"{result['pd_errors'][k]:.4f}" for k in TEST_SCENARIOS)),
            ("solved", "no" if s is None else f"yes, at {s['env_steps']:,} env steps (epoch {s['epoch']})"),
            ("time to solve from launch s", "-" if s is None else f"{s['wall_s']:.1f}"),
            ("selected agent test error fixed / square at solve",
             "-" if s is None else " / ".join(f"{s['selected'][k]:.4f}" for k in TEST_SCENARIOS)),
            ("first snapshot beating the PD on both (hindsight on the test episodes; selected or not)", hindsight),
            ("env steps run", f"{result['env_steps_run']:,}"), ("total wall s", f"{result['total_wall_s']:.1f}")]
    rows += [(f"  {name}", f"{value:.1f}") for name, value in t.items()]
    return "\n".join(["| quantity | value |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows])


def curve_table(result: dict) -> str:
    """Markdown: the learning curve (test errors of the latest and the selected snapshot)."""
    lines = ["| env steps | wall s | train-only wall s | latest fixed | latest square | selected fixed | selected square |",
             "|---|---|---|---|---|---|---|"]
    for r in result["curve"]:
        lines.append(f"| {r['env_steps']:,} | {r['wall_s']:.1f} | {r['train_wall_s']:.1f} | {r['latest']['fixed']:.4f} "
                     f"| {r['latest']['square']:.4f} | {r['selected']['fixed']:.4f} | {r['selected']['square']:.4f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    """CLI: run, print the tables, write --json."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", choices=sorted(SIZES), default=None, help="default: gpu on a GPU, else cpu")
    parser.add_argument("--smoke", action="store_true", help="size smoke, XLA optimisations off")
    parser.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE")
    parser.add_argument("--eval-every", type=int, default=None, help="epochs between evaluations")
    parser.add_argument("--pd-gains", default=",".join(map(str, TUNED_PD_GAINS)), help="'kp,kd' or 'tune'")
    parser.add_argument("--time-cap", type=float, default=None, help="stop after this many seconds from launch")
    parser.add_argument("--no-stop", action="store_true", help="train the whole budget (full learning curve)")
    parser.add_argument("--compile-threads", type=int, default=4, help="AOT-compile the loop's functions in "
                        "this many threads (1: one after another)")
    parser.add_argument("--compile-cache", help="directory of a persistent XLA compilation cache (a second launch "
                        "loads instead of compiling); default: none, every launch compiles")
    parser.add_argument("--json", help="write the result here")
    args = parser.parse_args(argv)
    size = "smoke" if args.smoke else (args.size or ("gpu" if jax.default_backend() == "gpu" else "cpu"))
    if args.smoke:
        jax.config.update("jax_disable_most_optimizations", True)
    if args.compile_cache:  # set directly: UAVJAX_COMPILATION_CACHE=off must not silently disable it here
        pathlib.Path(args.compile_cache).mkdir(parents=True, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", args.compile_cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    config = build_config(size, args.set)
    print(f"# time to solve  size {size}  {run_label(config)}  jax {jax.__version__}  {jax.devices()[0].device_kind}",
          flush=True)
    result = run(config, args.pd_gains, args.eval_every or EVAL_EVERY[size], not args.no_stop, args.time_cap,
                 args.compile_threads, log=lambda m: print(m, flush=True))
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
