"""Robustness curves: a run's chosen agent and the tuned PD under growing disturbances.

    python experiments/robustness.py RUN_DIR [--episodes 16] [--scenario fixed] [--out DIR]

For each disturbance (steady wind force, gust strength, image-offset noise, dropped detections),
plant error (true mass / nominal mass, control latency in policy steps) and camera fault (image
bias, mount pitch error) and each level, both controllers fly the same episodes; the mean image
error is plotted against the level (robustness.png) and tabulated (robustness.md,
robustness.json). The levels are DisturbanceParams / RandomizationParams leaves, so each
controller's evaluator compiles once. A level is applied exactly (range (level, level)); the
camera bias direction and the pitch error sign are drawn per episode.
"""

from __future__ import annotations

import json
import pathlib
import sys

import jax
import jax.numpy as jnp

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from uavjax import cli  # noqa: E402
from uavjax.training.compile_cache import enable_compilation_cache  # noqa: E402
from uavjax.config import SCENARIOS, ConfigError, check_episode_batch  # noqa: E402
from uavjax.evaluation import conditions  # noqa: E402
from uavjax.evaluation.pd_tuning import pd_evaluator, scenario_keys  # noqa: E402
from uavjax.env.tracking import make_env  # noqa: E402
from uavjax.evaluation.selection import actor_evaluator  # noqa: E402
from uavjax.training.checkpoint import CheckpointError  # noqa: E402
from uavjax.training.rundir import RunDir  # noqa: E402

SWEEPS = {  # name: (EnvParams section, axis label, levels)
    "wind_force_n": ("disturbance", "steady wind (N)", [0.0, 0.25, 0.5, 1.0, 1.5]),
    "gust_force_std_n": ("disturbance", "gust std (N)", [0.0, 0.25, 0.5, 1.0]),
    "offset_noise_std": ("disturbance", "offset noise std (image units)", [0.0, 0.01, 0.02, 0.05, 0.1]),
    "dropout_probability": ("disturbance", "dropped detections (probability)", [0.0, 0.2, 0.4, 0.6]),
    "mass_scale": ("randomization", "true mass / nominal mass", [0.7, 0.85, 1.0, 1.15, 1.3]),
    "latency_steps": ("randomization", "control latency (policy steps)", [0, 1, 2, 3, 4]),
    "camera_bias": ("randomization", "camera bias (image units)", [0.0, 0.05, 0.1, 0.2]),
    "camera_pitch_error_deg": ("randomization", "camera mount pitch error (deg)", [0.0, 2.0, 5.0]),
}


def disturbed(params, name: str, level: float):
    """EnvParams with one disturbance or plant/camera error at a level (a range is set to (level, level))."""
    section_name = SWEEPS[name][0]
    section = getattr(params, section_name)
    old = getattr(section, name)
    value = jnp.full(old.shape, level, old.dtype)
    return params.replace(**{section_name: section.replace(**{name: value})})


def nominal(params):
    """EnvParams without any disturbance or randomisation (a run trained with them is judged from zero)."""
    return conditions.apply(params, conditions.explicit(conditions.NOMINAL))


def curves(run_dir: pathlib.Path, episodes: int, scenario: str) -> dict:
    """Mean image error of the chosen agent and the tuned PD at every level of every disturbance."""
    run = RunDir(run_dir)
    config, env = run.config, make_env(run.config)
    check_episode_batch("--episodes", episodes, config.env)
    if scenario not in SCENARIOS or scenario == "csv":
        raise ConfigError(f"--scenario must be one of {', '.join(s for s in SCENARIOS if s != 'csv')}, got {scenario!r}")
    selection = run.selection()
    actors, _ = run.pool()
    chosen = jax.tree.map(lambda x: x[selection["chosen"]][None], actors)
    pd_gains = jnp.asarray([run.pd_gains()], jnp.float32)
    rl_eval = actor_evaluator(env, config)
    pd_eval = pd_evaluator(env)
    keys = scenario_keys(config.eval.seed, scenario, episodes)
    base = nominal(env.make_params(scenario_weights={scenario: 1.0}))
    result = {"run": str(run_dir), "scenario": scenario, "episodes": episodes, "sweeps": {}}
    for name, (_, _, levels) in SWEEPS.items():
        rows = []
        for level in levels:
            params = disturbed(base, name, level)
            rl = jax.device_get(rl_eval(chosen, keys, params))
            pd = jax.device_get(pd_eval(pd_gains, keys, params))
            rows.append({"level": level, "rl": float(rl["mean_error"].mean()), "pd_tuned": float(pd["mean_error"].mean()),
                         "rl_failed": float(rl["failed"].mean()), "pd_failed": float(pd["failed"].mean())})
        result["sweeps"][name] = rows
    return result


def write(result: dict, out: pathlib.Path) -> None:
    """robustness.json, robustness.md and robustness.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    (out / "robustness.json").write_text(json.dumps(result, indent=2))
    columns = min(4, len(result["sweeps"]))
    rows_count = -(-len(result["sweeps"]) // columns)
    figure, axes = plt.subplots(rows_count, columns, figsize=(3.2 * columns, 3.0 * rows_count), dpi=100,
                                squeeze=False)
    axes = axes.ravel()
    for axis in axes[len(result["sweeps"]):]:
        axis.set_visible(False)
    lines = [f"# Robustness: {result['run']}, {result['scenario']} target, {result['episodes']} episodes per level", ""]
    for axis, (name, rows) in zip(axes, result["sweeps"].items()):
        levels = [r["level"] for r in rows]
        axis.plot(levels, [r["rl"] for r in rows], "o-", label="RL (chosen)")
        axis.plot(levels, [r["pd_tuned"] for r in rows], "s--", label="PD tuned")
        axis.set_xlabel(SWEEPS[name][1], fontsize=8)
        axis.set_ylabel("mean image error", fontsize=8)
        axis.grid(alpha=0.3)
        lines += [f"## {SWEEPS[name][1]}", "", "| level | RL | PD tuned | RL failed | PD failed |", "|---|---|---|---|---|"]
        lines += [f"| {r['level']} | {r['rl']:.4f} | {r['pd_tuned']:.4f} | {r['rl_failed']:.2f} | {r['pd_failed']:.2f} |"
                  for r in rows] + [""]
    axes[0].legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(out / "robustness.png")
    plt.close(figure)
    (out / "robustness.md").write_text("\n".join(lines))


def main(argv=None) -> int:
    """CLI entry point."""
    parser = cli.Parser("python experiments/robustness.py", __doc__)
    parser.add_argument("run_dir")
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--scenario", default="fixed")
    parser.add_argument("--out", help="default RUN_DIR/robustness")
    args = parser.parse_args(argv)
    enable_compilation_cache()
    run_dir = pathlib.Path(args.run_dir)
    try:
        result = curves(run_dir, args.episodes, args.scenario)
    except (ConfigError, CheckpointError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    write(result, pathlib.Path(args.out) if args.out else run_dir / "robustness")
    print((pathlib.Path(args.out) if args.out else run_dir / "robustness") / "robustness.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
