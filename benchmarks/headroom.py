"""Headroom per scenario: the strongest classical tracker against the stored optimal-control bound, same episodes.

    python benchmarks/headroom.py --episodes 8                      # bounds stored by python -m uavjax.bound
    python benchmarks/headroom.py --episodes 8 --set pd.baseline_store=/tmp/store

For each scenario with a bound stored for this plant and the first --episodes test keys of the bound
(pd_tuning.scenario_keys(eval.seed, ...), as `python -m uavjax.bound` uses), every classical baseline
of uavjax.evaluation.baselines (tuned, or read from pd.baseline_store) flies the same episodes; the
table gives the best of them, the bound (a feasible trajectory that knows the future: an upper bound
on the optimum, flagged where the optimiser had not converged) and the room between them.
"""

from __future__ import annotations

import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from uavjax import cli  # noqa: E402
from uavjax.config import override  # noqa: E402
from uavjax.env.tracking import TrackingEnv  # noqa: E402
from uavjax.evaluation.baselines import baseline_rows, classical_metrics, load_or_tune_baselines  # noqa: E402
from uavjax.evaluation.bound import load_stored_result  # noqa: E402
from uavjax.evaluation.pd_tuning import scenario_keys  # noqa: E402
from uavjax.presets import preset  # noqa: E402

SCENARIOS = ("fixed", "square", "blinking", "circle", "random")


def main(argv=None) -> int:
    """CLI entry point."""
    parser = cli.Parser("python benchmarks/headroom.py", __doc__)
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--set", nargs="*", default=[], help="config overrides (on preset cpu)")
    args = parser.parse_args(argv)
    config = override(preset("cpu"), list(args.set))
    env = TrackingEnv(config)
    tuned = load_or_tune_baselines(env, config, None, SCENARIOS)
    print("| scenario | episodes | best classical | its error | bound | bound vs best classical | converged |")
    print("|---|---|---|---|---|---|---|")
    for scenario in SCENARIOS:
        keys = scenario_keys(config.eval.seed, scenario, args.episodes)
        stored = load_stored_result(config, scenario, keys)
        if stored is None:
            print(f"| {scenario} | {args.episodes} | - | - | not stored | - | - |")
            continue
        rows = baseline_rows(tuned, scenario, (config.pd.kp, config.pd.kd))
        metrics = classical_metrics(env, np.stack(list(rows.values())), keys,
                                    env.make_params(scenario_weights={scenario: 1.0}))
        errors = dict(zip(rows, metrics["mean_error"].mean(axis=1)))
        best = min(errors, key=errors.get)
        bound = float(np.mean(stored["bound"]))
        converged = np.asarray(stored.get("converged", []), bool)
        print(f"| {scenario} | {args.episodes} | {best} | {errors[best]:.4f} | {bound:.4f} | "
              f"{100 * (bound / errors[best] - 1):+.1f}% | {int(converged.sum())}/{converged.size} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
