"""Issue 14's classical yardstick: per-scenario test error of the shipped PD and the widened-grid baselines.

    python benchmarks/classical_yardstick.py                        # 64 test episodes, default config (CPU: ~10 min)
    python benchmarks/classical_yardstick.py --episodes 4 --set env.episode_seconds=2 pd.tune_episodes=2

Tunes the PD and PD+FF (uavjax.evaluation.baselines: on the tuning episodes, grid widened where a best
gain sits on its edge), then flies every baseline on the same test episodes of each scenario
(uavjax.evaluation.compare) and prints a markdown table of the mean error and the steady-phase error.
"""

from __future__ import annotations

import json
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from uavjax import cli  # noqa: E402
from uavjax.config import Config, override  # noqa: E402
from uavjax.env.tracking import TrackingEnv  # noqa: E402
from uavjax.evaluation.baselines import BASELINE_SCENARIOS, baseline_rows, tune_baselines  # noqa: E402
from uavjax.evaluation.compare import compare, summarise  # noqa: E402
from uavjax.reporting import markdown  # noqa: E402
from uavjax.training.compile_cache import enable_compilation_cache  # noqa: E402

SHIPPED_PD_GAINS = "12,1.2"  # tune_pd's result on the default plant while its grid ended at kd 1.2 (it widens now)


def main(argv=None) -> int:
    """CLI entry point."""
    parser = cli.Parser("python benchmarks/classical_yardstick.py", __doc__)
    parser.add_argument("--episodes", type=int, default=64, help="test episodes per scenario")
    parser.add_argument("--pd-gains", default=SHIPPED_PD_GAINS, help="the shipped tuned PD's kp,kd")
    parser.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE")
    parser.add_argument("--json", help="write the tuned gains and the summary to this file")
    args = parser.parse_args(argv)
    enable_compilation_cache()
    config = override(Config(), args.set)
    env = TrackingEnv(config)
    start = time.time()
    tuned = tune_baselines(env, config, BASELINE_SCENARIOS, log=print)
    tune_s = time.time() - start
    shipped = [float(g) for g in args.pd_gains.split(",")]
    comparison = compare(env, config, BASELINE_SCENARIOS, {},
                         lambda s: baseline_rows(tuned, s, (config.pd.kp, config.pd.kd), shipped), args.episodes)
    summary = summarise(comparison, config, env.dt)
    test_s = time.time() - start - tune_s
    print(f"tuning: {tuned['points']} grid points x {len(BASELINE_SCENARIOS)} scenarios x {tuned['episodes']} episodes, "
          f"axes {tuned['axes']}, extensions {tuned['extensions']}: {tune_s:.0f} s; test: {test_s:.0f} s")
    for family in ("pd", "ff"):
        print(family, {t: (e["gains"], e["at_edge"]) for t, e in tuned[family].items()})
    for metric in ("mean_error", "steady_error"):
        print(f"\n{metric} ({args.episodes} test episodes per scenario):")
        print("\n".join(markdown.comparison_table(summary, metric)))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({"tuned": tuned, "summary": summary}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
