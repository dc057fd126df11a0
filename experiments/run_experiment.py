"""The method's experiment: training type x schedule x reward, several seeds, selection, test, report.

    python experiments/run_experiment.py --out experiments/report            # sizes for this backend
    python experiments/run_experiment.py --smoke --out /tmp/report           # seconds-scale check

Agent types: F-<reward> (fixed target only) and FM-multistage-<reward>, FM-one-stage-<reward>
for reward in {linear, exponential, achievement, exponential+achievement}. For each type the
seeds train together under vmap (train is a pure function of (config, key)); all types share
one compiled epoch because the type only changes leaves (stage params, reward weights). Every
seed's pool goes through the two-objective selection (uavjax.select), and the chosen agents are
tested against every classical baseline (uavjax.evaluation.compare: the tuned and default PD, the
PD and PD+FF tuned on the widening grid on average and per scenario) on fixed, square, blinking, circle
and random targets, the same episode keys for every controller. Writes results.json, report.md and PNG figures into --out.
"""

from __future__ import annotations

import argparse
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
from uavjax.training.compile_cache import enable_compilation_cache  # noqa: E402
from uavjax.config import REWARDS, Config, override  # noqa: E402
from uavjax.training.curriculum import run_label, stages  # noqa: E402
from uavjax.env.tracking import TrackingEnv  # noqa: E402
from uavjax.training.learner import make_stage, make_train  # noqa: E402
from uavjax.evaluation.baselines import (FF_AVG, FF_PER_SCENARIO, PD_AVG, PD_DEFAULT, PD_PER_SCENARIO,  # noqa: E402
                                         PD_TUNED, baseline_rows, load_or_tune_baselines)
from uavjax.evaluation.compare import compare, load_stored_bound, per_episode_metrics  # noqa: E402
from uavjax.evaluation.episode_keys import episode_keys  # noqa: E402
from uavjax.evaluation.pd_tuning import tune_pd  # noqa: E402
from uavjax.presets import preset  # noqa: E402
from uavjax.evaluation.selection import VALIDATION_SEED_OFFSET, actor_evaluator, choose  # noqa: E402
from uavjax.train import epochs_per_stage  # noqa: E402

TEST_SCENARIOS = ("fixed", "square", "blinking", "circle", "random")
CONTROLLER_KEYS = {PD_TUNED: "pd_tuned", PD_DEFAULT: "pd_default", PD_AVG: "pd_avg", PD_PER_SCENARIO: "pd_per_scenario",
                   FF_AVG: "pd_ff_avg", FF_PER_SCENARIO: "pd_ff_per_scenario"}  # results.json names
VALIDATION_SCENARIOS = ("fixed", "square", "blinking")

SIZES = {
    "gpu": {"td3": {"hidden_sizes": [256, 256], "batch_size": 1024, "buffer_size": 1_000_000},
            "train": {"num_envs": 1024, "total_env_steps": 3_000_000, "steps_per_epoch": 10, "updates_per_step": 8.0,
                      "warmup_env_steps": 50_000, "pd_mix_steps": 1_000_000, "snapshot_every_epochs": 5},
            "pd": {"tune_episodes": 64}, "eval": {"episodes": 64}},
    "cpu": {"td3": {"hidden_sizes": [64, 64], "batch_size": 256, "buffer_size": 200_000},
            "train": {"num_envs": 32, "total_env_steps": 300_000, "steps_per_epoch": 25, "updates_per_step": 4.0,
                      "warmup_env_steps": 5_000, "pd_mix_steps": 150_000, "snapshot_every_epochs": 10},
            "eval": {"episodes": 32}},
    "smoke": {"td3": {"hidden_sizes": [16, 16], "batch_size": 32, "buffer_size": 4096},
              "train": {"num_envs": 4, "total_env_steps": 160, "steps_per_epoch": 10, "warmup_env_steps": 40,
                        "pd_mix_steps": 100, "snapshot_every_epochs": 1},
              "env": {"episode_seconds": 2.0},
              "pd": {"tune_kp": [4.0, 8.0], "tune_kd": [0.2], "tune_episodes": 2}, "eval": {"episodes": 3}},
}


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
    """Trains all seeds of one agent type together (vmap); returns the pool (P, S, ...) and its info."""
    plan = stages(config)
    epochs = epochs_per_stage(config, plan)
    # the env is shared by every agent type, so the type's reward kind is passed explicitly
    params = [make_stage(config, env, s.scenario_weights, pd_gains, s.dynamic_terms, reward_kind=config.reward.kind)
              for s in plan]
    keys = jax.vmap(jax.random.PRNGKey)(np.asarray(seeds))
    init = _compiled(trainer, "init")
    epoch = _compiled(trainer, "epoch")
    restart = _compiled(trainer, "restart", not config.curriculum.keep_buffer)
    state = init(keys, params[0])
    snapshots, info, count = [], [], 0
    for stage_index, (stage, stage_params, stage_epochs) in enumerate(zip(plan, params, epochs)):
        if stage_index > 0:
            state = restart(state, stage_params)
        for index in range(stage_epochs):
            state, metrics = epoch(state, stage_params)
            error, reward = (float(v.mean()) for v in jax.device_get((metrics["image_error"], metrics["reward"])))
            count += 1
            if (index + 1) % config.train.snapshot_every_epochs == 0 or index + 1 == stage_epochs:
                snapshots.append(jax.device_get(state.td3.actor_params))
                info.append({"stage": stage_index + 1, "epoch": count, "train_image_error": error,
                             "train_reward": reward})
        log(f"    {stage.name}: {stage_epochs} epochs, last training image error {error:.4f}")
    pool = jax.tree.map(lambda *xs: np.stack(xs), *snapshots)  # (P, S, ...)
    return pool, info


@functools.lru_cache(maxsize=None)
def _compiled(trainer, name: str, clear_buffer: bool = False):
    if name in ("init", "epoch"):
        return jax.jit(jax.vmap(getattr(trainer, name), in_axes=(0, None)))
    return jax.jit(jax.vmap(functools.partial(trainer.restart, clear_buffer=clear_buffer), in_axes=(0, None)))


def score_pool(evaluate, env: TrackingEnv, pool, episodes: int, seed: int) -> dict:
    """Validation scores (P, S) of every agent of every seed, averaged over scenarios and episodes."""
    count, seeds = jax.tree.leaves(pool)[0].shape[:2]
    flat = jax.tree.map(lambda x: x.reshape((count * seeds,) + x.shape[2:]), pool)
    per_scenario = []
    for index, scenario in enumerate(VALIDATION_SCENARIOS):
        keys = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(seed), index), episodes)
        metrics = jax.device_get(evaluate(flat, keys, env.make_params(scenario_weights={scenario: 1.0})))
        per_scenario.append({k: v.mean(axis=1).reshape(count, seeds) for k, v in metrics.items()})
    return {k: np.mean([s[k] for s in per_scenario], axis=0) for k in per_scenario[0]}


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


def stored_bounds(config: Config) -> dict:
    """{scenario: mean stored optimal-control bound on the test episodes, or None where none is stored}."""
    bounds = {s: load_stored_bound(config, s, episode_keys(config, "test", s)) for s in TEST_SCENARIOS}
    return {s: None if b is None else float(np.mean(b)) for s, b in bounds.items()}


def run(size: str, seeds: list[int], out: pathlib.Path, smoke: bool, log=print, env_steps: int | None = None) -> dict:
    """The whole experiment; returns the results dict also written to out/results.json."""
    out.mkdir(parents=True, exist_ok=True)
    sizes = json.loads(json.dumps(SIZES[size]))
    if env_steps:
        sizes["train"]["total_env_steps"] = env_steps
    base = override(preset("cpu"), sizes)
    env = TrackingEnv(base)
    trainer = make_train(base, env)
    start = time.time()
    pd_gains, _ = tune_pd(env, base)
    log(f"tuned PD gains kp={pd_gains[0]:.2f} kd={pd_gains[1]:.2f} ({time.time() - start:.1f} s)")
    tuned = load_or_tune_baselines(env, base, out / "baselines.json", TEST_SCENARIOS)
    log(f"tuned the classical baselines ({tuned['points']} grid points, {time.time() - start:.1f} s)")
    evaluate = actor_evaluator(env, base)
    results = {"size": size, "seeds": seeds, "device": jax.devices()[0].device_kind, "jax": jax.__version__,
               "pd_gains": pd_gains.tolist(), "pd_default": [base.pd.kp, base.pd.kd], "config": sizes,
               "baselines": {k: tuned[k] for k in ("axes", "extensions", "pd", "ff")},
               "bound": stored_bounds(base), "agents": {}}
    for overrides in agent_types(smoke):
        config = override(base, overrides)
        label = run_label(config)
        tick = time.time()
        log(f"  {label}: training {len(seeds)} seeds")
        pool, info = train_seeds(config, env, trainer, pd_gains, seeds, log)
        train_s = time.time() - tick
        scores = score_pool(evaluate, env, pool, config.eval.episodes, config.eval.seed + VALIDATION_SEED_OFFSET)
        chosen_index = [choose({k: v[:, s] for k, v in scores.items()})[0] for s in range(len(seeds))]
        chosen = jax.tree.map(lambda x: np.stack([x[c, s] for s, c in enumerate(chosen_index)]), pool)
        tests = test_controllers(env, config, chosen, pd_gains, tuned)
        results["agents"][label] = {
            "train_s": train_s, "pool_size": len(info), "chosen": chosen_index,
            "last_train_reward": info[-1]["train_reward"],
            "chosen_epoch": [info[c]["epoch"] for c in chosen_index],
            "test": {sc: {ctrl: {k: v.tolist() for k, v in m.items()} for ctrl, m in d.items()}
                     for sc, d in tests.items()},
        }
        fixed = np.mean(tests["fixed"]["rl"]["mean_error"])
        log(f"  {label}: {train_s:.0f} s, pool {len(info)}, chosen epochs {results['agents'][label]['chosen_epoch']}, "
            f"fixed-target test error {fixed:.4f} (tuned PD {np.mean(tests['fixed']['pd_tuned']['mean_error']):.4f})")
        results["wall_s"] = time.time() - start
        (out / "results.json").write_text(json.dumps(results))
        write_report(results, out)  # after every agent type: a cut-off run still leaves a report
    return results


def main(argv=None) -> int:
    """CLI entry point."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="experiments/report")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--size", choices=sorted(SIZES), help="default: gpu on a GPU, else cpu")
    parser.add_argument("--smoke", action="store_true", help="tiny sizes and a reduced grid (tests)")
    parser.add_argument("--env-steps", type=int, help="env steps per seed and agent type (default: the size's)")
    args = parser.parse_args(argv)
    enable_compilation_cache()
    size = "smoke" if args.smoke else (args.size or ("gpu" if jax.default_backend() == "gpu" else "cpu"))
    run(size, list(range(args.seeds)), pathlib.Path(args.out), args.smoke, env_steps=args.env_steps)
    print(f"wrote {args.out}/report.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
