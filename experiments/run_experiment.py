"""The method's experiment: training type x schedule x reward, several seeds, selection, test, report.

    python experiments/run_experiment.py --out experiments/report            # sizes for this backend
    python experiments/run_experiment.py --smoke --out /tmp/report           # seconds-scale check

Agent types: the project's own learner (LEARNER_LABEL: uavjax.presets.learner_config at the size, i.e. what
`python -m uavjax.train` trains: the residual actor on the PD+FF prior, the refinement through the
simulator, the relative selection; one uavjax.train run per seed under --out/learner/), then the method's
F-<reward> (fixed target only) and FM-multistage-<reward>, FM-one-stage-<reward>
for reward in {linear, exponential, achievement, exponential+achievement}. For each method type the
seeds train together under vmap (train is a pure function of (config, key)); all types share
one compiled epoch because the type only changes leaves (stage params, reward weights). Every
seed's pool goes through uavjax.select's scorer and two-objective selection (F types validated on
fixed targets only, as select does), and the chosen agents are
tested against every classical baseline (uavjax.evaluation.compare: the tuned and default PD, the
PD and PD+FF tuned on the widening grid on average and per scenario) on fixed, square, blinking, circle
and random targets, the same episode keys for every controller, beside the optimal-control bound where one is
stored for the plant and these test episodes (uavjax.bound; the report's "headroom closed"). Writes results.json,
report.md and PNG figures into --out. --types runs a subset (labels, comma-separated).
"""

from __future__ import annotations

import functools
import json
import pathlib
import sys
import time

import jax
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from experiments.report import write_report  # noqa: E402
from uavjax import cli  # noqa: E402
from uavjax.training.compile_cache import enable_compilation_cache  # noqa: E402
from uavjax.config import REWARDS, Config, ConfigError, override, to_dict  # noqa: E402
from uavjax.training.curriculum import run_label, stages  # noqa: E402
from uavjax.env.tracking import TrackingEnv, make_env  # noqa: E402
from uavjax.training.learner import make_stage, make_train  # noqa: E402
from uavjax.evaluation.baselines import (FF_AVG, FF_PER_SCENARIO, PD_AVG, PD_DEFAULT, PD_PER_SCENARIO,  # noqa: E402
                                         PD_TUNED, baseline_rows, load_or_tune_baselines)
from uavjax.evaluation.bound import causal_config, load_stored_bound  # noqa: E402
from uavjax.evaluation.compare import compare, per_episode_metrics  # noqa: E402
from uavjax.evaluation.episode_keys import episode_keys  # noqa: E402
from uavjax.evaluation.mpc import MPC, ORACLE_MPC  # noqa: E402
from uavjax.evaluation.pd_tuning import tune_pd  # noqa: E402
from uavjax.presets import LEARNER_SIZES, SIZES, learner_config, sized  # noqa: E402
from uavjax.train import train  # noqa: E402
from uavjax.training import checkpoint as ckpt  # noqa: E402
from uavjax.evaluation.evaluate import load_run_agent  # noqa: E402
from uavjax.evaluation.selection import choose, score_pool  # noqa: E402
from uavjax.training.loop import EpochRecord, LoopFns, Snapshot, epochs_per_stage, run_loop, stack_pool  # noqa: E402
from uavjax.training.xla_flags import apply_xla_flags  # noqa: E402

TEST_SCENARIOS = ("fixed", "square", "blinking", "circle", "random")
LEARNER_LABEL = "uavjax-default"  # the project's learner (presets.learner_config), first in the report
CONTROLLER_KEYS = {PD_TUNED: "pd_tuned", PD_DEFAULT: "pd_default", PD_AVG: "pd_avg", PD_PER_SCENARIO: "pd_per_scenario",
                   FF_AVG: "pd_ff_avg", FF_PER_SCENARIO: "pd_ff_per_scenario", MPC: "mpc",
                   ORACLE_MPC: "mpc_oracle"}  # results.json names (MPC's with mpc.enabled)
def agent_types(smoke: bool) -> list[dict]:
    """Curriculum/reward overrides of every agent type of the experiment."""
    # exp+ach and linear first: a run cut short by a time limit still has the main comparison
    rewards = ("linear", "exponential+achievement") if smoke else (
        "exponential+achievement", "linear", "exponential", "achievement")
    assert set(rewards) <= set(REWARDS)
    types = []
    for reward in rewards:
        types.append({"curriculum": {"training_type": "F"}, "reward": {"kind": reward}})
        for schedule in (("multistage",) if smoke else ("multistage", "one-stage")):
            types.append({"curriculum": {"training_type": "FM", "schedule": schedule}, "reward": {"kind": reward}})
    return types


def train_seeds(config: Config, env: TrackingEnv, trainer, pd_gains, seeds: list[int], log) -> tuple:
    """Trains all seeds of one agent type together (vmap) in the training loop; returns the pool (P, S, ...)
    and its info."""
    plan = stages(config)
    epochs = epochs_per_stage(config, plan)
    # the env is shared by every agent type, so the type's reward kind is passed explicitly
    params = [make_stage(config, env, s.scenario_weights, pd_gains, s.dynamic_terms, reward_kind=config.reward.kind)
              for s in plan]
    keys = jax.vmap(jax.random.PRNGKey)(np.asarray(seeds))
    fns = LoopFns(_compiled(trainer, "epoch"), _compiled(trainer, "restart", not config.curriculum.keep_buffer))
    training = []  # per snapshot: the seeds' mean training image error and reward of its epoch

    def on_epoch(record: EpochRecord) -> None:
        if record.position.epoch_in_stage == epochs[record.position.stage]:
            log(f"    {record.stage.name}: {epochs[record.position.stage]} epochs, last training image error "
                f"{float(np.mean(record.metrics['image_error'])):.4f}")

    def on_snapshot(snapshot: Snapshot, record: EpochRecord) -> None:
        training.append({"train_image_error": float(np.mean(record.metrics["image_error"])),
                         "train_reward": float(np.mean(record.metrics["reward"]))})

    result = run_loop(fns, plan, params, epochs, _compiled(trainer, "init")(keys, params[0]),
                      snapshot_every=config.train.snapshot_every_epochs, on_epoch=on_epoch, on_snapshot=on_snapshot)
    pool, infos = stack_pool(result.pool)  # (P, S, ...)
    return pool, [{**info, **extra} for info, extra in zip(infos, training)]


@functools.lru_cache(maxsize=None)
def _compiled(trainer, name: str, clear_buffer: bool = False):
    if name in ("init", "epoch"):
        return jax.jit(jax.vmap(getattr(trainer, name), in_axes=(0, None)))
    return jax.jit(jax.vmap(functools.partial(trainer.restart, clear_buffer=clear_buffer), in_axes=(0, None)))


def learner_seed_config(size: str, base: Config, seed: int) -> Config:
    """The project's learner at the size for one seed, tested on the experiment's test episodes (base.eval)."""
    return learner_config(size, {"eval": {"episodes": base.eval.episodes}}, {"train": {"seed": seed}})


def train_learner(size: str, base: Config, seeds: list[int], out: pathlib.Path, log) -> tuple:
    """uavjax.train for each seed into out/learner/seed_<s> (a finished run is reused, a cut-off one resumed);
    returns (the seed-0 config, the selected actors stacked (S, ...), per-seed run records)."""
    actors, records = [], []
    for seed in seeds:
        config = learner_seed_config(size, base, seed)
        run_dir = out / "learner" / f"seed_{seed}"
        if not (run_dir / "summary.json").is_file():
            resume = (run_dir / "config.json").is_file() and ckpt.latest_step(run_dir / "checkpoints") is not None
            log(f"    seed {seed}: {'resuming' if resume else 'training'} {run_dir}")
            train(config, run_dir, resume=resume, progress=False)
        summary = ckpt.read_json(run_dir / "summary.json")
        agent = load_run_agent(run_dir)
        actors.append(agent.actor)
        records.append({"train_s": float(summary["wall_s"]) + float(summary.get("refine_s", 0.0)),
                        "pool_size": len(agent.pool_info), "chosen": agent.chosen,
                        "chosen_epoch": agent.chosen_info.get("epoch"), "stage": agent.chosen_info.get("stage")})
    chosen = jax.tree.map(lambda *xs: np.stack(xs), *actors)
    return learner_seed_config(size, base, seeds[0]), chosen, records


def score_seed_pools(env: TrackingEnv, config: Config, pool) -> dict:
    """Validation scores (P, S) of every agent of every seed: uavjax.select's scorer on the flattened pool."""
    count, seeds = jax.tree.leaves(pool)[0].shape[:2]
    flat = jax.tree.map(lambda x: x.reshape((count * seeds,) + x.shape[2:]), pool)
    return {k: v.reshape(count, seeds) for k, v in score_pool(env, config, flat).items()}


def test_controllers(env: TrackingEnv, config: Config, chosen, pd_gains, tuned: dict) -> dict:
    """Per-episode test metrics of the chosen agents (S, N) and of every classical baseline (N,) (evaluation.compare)."""
    seeds = jax.tree.leaves(chosen)[0].shape[0]
    actors = {f"rl/{s}": jax.tree.map(lambda x, s=s: np.asarray(x[s]), chosen) for s in range(seeds)}
    comparison = compare(env, config, TEST_SCENARIOS, actors,
                         lambda scenario: baseline_rows(tuned, scenario, (config.pd.kp, config.pd.kd), pd_gains))
    metrics = per_episode_metrics(comparison, config.env.tolerance, env.dt)
    out = {}
    for scenario, rows in metrics.items():
        out[scenario] = {"rl": {k: np.stack([rows[name][k] for name in actors]) for k in rows[next(iter(actors))]}}
        out[scenario].update({CONTROLLER_KEYS[name]: rows[name] for name in comparison[scenario]["classical"]})
    return out


def rounded(value, digits: int = 6):
    """value with every float rounded to `digits` significant digits (results.json: errors ~1e-2 to 1e-4, seconds)."""
    if isinstance(value, float):
        return float(f"{value:.{digits}g}")
    if isinstance(value, dict):
        return {k: rounded(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [rounded(v, digits) for v in value]
    return value


def stored_bounds(config: Config, causal: bool = False) -> dict:
    """{scenario: mean stored optimal-control bound (causal: the causal bound) on the test episodes, or None where
    none is stored}."""
    config = causal_config(config) if causal else config
    bounds = {s: load_stored_bound(config, s, episode_keys(config, "test", s)) for s in TEST_SCENARIOS}
    return {s: None if b is None else float(np.mean(b)) for s, b in bounds.items()}


def run(size: str, seeds: list[int], out: pathlib.Path, smoke: bool, log=print, env_steps: int | None = None,
        types: list[str] | None = None, command: str = "") -> dict:
    """The whole experiment (or the agent types named in types); returns the results dict also written to
    out/results.json (command: the command line, quoted in the report)."""
    base = sized(size, {"train": {"total_env_steps": env_steps}} if env_steps else {})
    method_types = {run_label(override(base, overrides)): overrides for overrides in agent_types(smoke)}
    known = [LEARNER_LABEL, *method_types]
    wanted = known if types is None else list(types)
    unknown = [name for name in wanted if name not in known]
    if unknown:
        raise ConfigError(f"unknown agent type {', '.join(unknown)} (known: {', '.join(known)})")
    out.mkdir(parents=True, exist_ok=True)
    env = make_env(base)
    trainer = make_train(base, env)
    start = time.time()
    pd_gains, _ = tune_pd(env, base)
    log(f"tuned PD gains kp={pd_gains[0]:.2f} kd={pd_gains[1]:.2f} ({time.time() - start:.1f} s)")
    tuned = load_or_tune_baselines(env, base, out / "baselines.json", TEST_SCENARIOS)
    log(f"tuned the classical baselines ({tuned['points']} grid points, {time.time() - start:.1f} s)")
    results = {"command": command, "size": size, "seeds": seeds, "device": jax.devices()[0].device_kind,
               "jax": jax.__version__,
               "pd_gains": pd_gains.tolist(), "pd_default": [base.pd.kp, base.pd.kd],
               "config": {section: to_dict(base)[section] for section in SIZES[size]},
               "baselines": {k: tuned[k] for k in ("axes", "extensions", "pd", "ff")},
               "bound": stored_bounds(base), "causal_bound": stored_bounds(base, causal=True), "agents": {}}

    def record(label: str, entry: dict, tests: dict) -> None:
        results["agents"][label] = {**entry, "test": {sc: {ctrl: {k: v.tolist() for k, v in m.items()}
                                                            for ctrl, m in d.items()} for sc, d in tests.items()}}
        log(f"  {label}: {entry['train_s']:.0f} s, chosen epochs {entry['chosen_epoch']}, fixed-target test error "
            f"{np.mean(tests['fixed']['rl']['mean_error']):.4f} (tuned PD "
            f"{np.mean(tests['fixed']['pd_tuned']['mean_error']):.4f})")
        results["wall_s"] = time.time() - start
        (out / "results.json").write_text(json.dumps(rounded(results)))
        write_report(results, out)  # after every agent type: a cut-off run still leaves a report

    if LEARNER_LABEL in wanted:
        results["learner"] = {"label": LEARNER_LABEL, "preset": LEARNER_SIZES[size][0], "runs": str(out / "learner")}
        log(f"  {LEARNER_LABEL}: training {len(seeds)} seeds with uavjax.train")
        config, chosen, runs = train_learner(size, base, seeds, out, log)
        tests = test_controllers(make_env(config), config, chosen, pd_gains, tuned)
        record(LEARNER_LABEL, {"train_s": float(sum(r["train_s"] for r in runs)), "pool_size": runs[0]["pool_size"],
                               "chosen": [r["chosen"] for r in runs], "chosen_epoch": [r["chosen_epoch"] for r in runs],
                               "chosen_stage": [r["stage"] for r in runs]}, tests)
    for label, overrides in method_types.items():
        if label not in wanted:
            continue
        config = override(base, overrides)
        tick = time.time()
        log(f"  {label}: training {len(seeds)} seeds")
        pool, info = train_seeds(config, env, trainer, pd_gains, seeds, log)
        train_s = time.time() - tick
        scores = score_seed_pools(env, config, pool)
        chosen_index = [choose({k: v[:, s] for k, v in scores.items()})[0] for s in range(len(seeds))]
        chosen = jax.tree.map(lambda x: np.stack([x[c, s] for s, c in enumerate(chosen_index)]), pool)
        tests = test_controllers(env, config, chosen, pd_gains, tuned)
        record(label, {"train_s": train_s, "pool_size": len(info), "chosen": chosen_index,
                       "last_train_reward": info[-1]["train_reward"],
                       "chosen_epoch": [info[c]["epoch"] for c in chosen_index]}, tests)
    return results


def main(argv=None) -> int:
    """CLI entry point."""
    parser = cli.Parser("python experiments/run_experiment.py", __doc__)
    parser.add_argument("--out", default="experiments/report")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--size", choices=sorted(SIZES), help="default: gpu on a GPU, else cpu")
    parser.add_argument("--smoke", action="store_true", help="tiny sizes and a reduced grid (tests)")
    parser.add_argument("--env-steps", type=int, help="env steps per seed and method agent type (default: the size's)")
    parser.add_argument("--types", help=f"comma-separated agent types to run (default: all; {LEARNER_LABEL} is the "
                                        "project's learner, the others the method's labels, e.g. FM-multistage-exp+ach)")
    return cli.run(parser, _experiment_cli, argv)


def _experiment_cli(args) -> int:
    enable_compilation_cache()
    size = "smoke" if args.smoke else args.size
    # the learner's XLA flags (train.host_devices: its refinement on both CPU cores) before JAX starts (the default
    # size asks it for the backend); a CPU's flags change nothing on a GPU
    apply_xla_flags(learner_config(size or "cpu"))
    size = size or ("gpu" if jax.default_backend() == "gpu" else "cpu")
    types = None if args.types is None else [name.strip() for name in args.types.split(",") if name.strip()]
    run(size, list(range(args.seeds)), pathlib.Path(args.out), args.smoke, env_steps=args.env_steps, types=types,
        command=" ".join(["python experiments/run_experiment.py", *sys.argv[1:]]))
    print(f"wrote {args.out}/report.md")
    return 0

if __name__ == "__main__":
    sys.exit(main())
