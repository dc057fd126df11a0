"""Robustness curves: a run's chosen agent and the tuned PD under growing disturbances.

    python experiments/robustness.py RUN_DIR [--episodes 16] [--scenario fixed] [--out DIR]

For each disturbance (steady wind force, gust strength, image-offset noise, dropped detections)
and each level, both controllers fly the same episodes; the mean image error is plotted against
the level (robustness.png) and tabulated (robustness.md, robustness.json). The levels are
DisturbanceParams leaves, so each controller's evaluator compiles once.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import jax
import jax.numpy as jnp

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from uavjax import checkpoint as ckpt  # noqa: E402
from uavjax.compile_cache import enable_compilation_cache  # noqa: E402
from uavjax.pd_baseline import pd_evaluator, scenario_keys  # noqa: E402
from uavjax.select import actor_evaluator, load_run  # noqa: E402

SWEEPS = {
    "wind_force_n": ("steady wind (N)", [0.0, 0.25, 0.5, 1.0, 1.5]),
    "gust_force_std_n": ("gust std (N)", [0.0, 0.25, 0.5, 1.0]),
    "offset_noise_std": ("offset noise std (image units)", [0.0, 0.01, 0.02, 0.05, 0.1]),
    "dropout_probability": ("dropped detections (probability)", [0.0, 0.2, 0.4, 0.6]),
}


def disturbed(params, name: str, level: float):
    """EnvParams with one disturbance at a level (wind as a fixed magnitude)."""
    value = jnp.asarray([level, level] if name == "wind_force_n" else level, jnp.float32)
    return params.replace(disturbance=params.disturbance.replace(**{name: value}))


def curves(run_dir: pathlib.Path, episodes: int, scenario: str) -> dict:
    """Mean image error of the chosen agent and the tuned PD at every level of every disturbance."""
    config, env = load_run(run_dir)
    selection = ckpt.read_json(run_dir / "selection.json")
    actors, _ = ckpt.load_pool(run_dir)
    chosen = jax.tree.map(lambda x: x[selection["chosen"]][None], actors)
    pd_gains = jnp.asarray([ckpt.read_json(run_dir / "pd.json")["tuned_gains"]], jnp.float32)
    rl_eval = actor_evaluator(env, config)
    pd_eval = pd_evaluator(env)
    keys = scenario_keys(config.eval.seed, scenario, episodes)
    base = env.make_params(scenario_weights={scenario: 1.0})
    result = {"run": str(run_dir), "scenario": scenario, "episodes": episodes, "sweeps": {}}
    for name, (_, levels) in SWEEPS.items():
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
    figure, axes = plt.subplots(1, len(SWEEPS), figsize=(3.2 * len(SWEEPS), 3.0), dpi=100)
    lines = [f"# Robustness: {result['run']}, {result['scenario']} target, {result['episodes']} episodes per level", ""]
    for axis, (name, rows) in zip(axes, result["sweeps"].items()):
        levels = [r["level"] for r in rows]
        axis.plot(levels, [r["rl"] for r in rows], "o-", label="RL (chosen)")
        axis.plot(levels, [r["pd_tuned"] for r in rows], "s--", label="PD tuned")
        axis.set_xlabel(SWEEPS[name][0], fontsize=8)
        axis.set_ylabel("mean image error", fontsize=8)
        axis.grid(alpha=0.3)
        lines += [f"## {SWEEPS[name][0]}", "", "| level | RL | PD tuned | RL failed | PD failed |", "|---|---|---|---|---|"]
        lines += [f"| {r['level']} | {r['rl']:.4f} | {r['pd_tuned']:.4f} | {r['rl_failed']:.2f} | {r['pd_failed']:.2f} |"
                  for r in rows] + [""]
    axes[0].legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(out / "robustness.png")
    plt.close(figure)
    (out / "robustness.md").write_text("\n".join(lines))


def main(argv=None) -> int:
    """CLI entry point."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir")
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--scenario", default="fixed")
    parser.add_argument("--out", help="default RUN_DIR/robustness")
    args = parser.parse_args(argv)
    enable_compilation_cache()
    run_dir = pathlib.Path(args.run_dir)
    result = curves(run_dir, args.episodes, args.scenario)
    write(result, pathlib.Path(args.out) if args.out else run_dir / "robustness")
    print((pathlib.Path(args.out) if args.out else run_dir / "robustness") / "robustness.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
