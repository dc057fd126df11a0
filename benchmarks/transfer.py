"""Transfer check: the run's chosen agent, its tuned PD and PD+FF behind vehicles they were not trained behind.

    python benchmarks/transfer.py RUN_DIR                       # every variant x scenario, 16 episodes each
    python benchmarks/transfer.py RUN_DIR --episodes 8 --variant nominal --variant overshoot_60
    python benchmarks/transfer.py --classical-only --episodes 16   # the default plant's shipped PD and PD+FF alone

Flies selection's agent of RUN_DIR (selected first where missing), the PD with the run's tuned gains
(RUN_DIR/pd.json) and the PD+FF tuned on the scenarios' average (RUN_DIR/baselines.json; else the
prior's gains, RUN_DIR/prior.json; left out where neither exists) in the JAX env behind each
vehicle variant of uavjax/env/variants.py (autopilot responses: overshoot_60, overshoot_30,
half_bandwidth, slow_attitude; command latency: double_latency, latency_2, latency_3; caps:
no_tilt_cap, no_caps; plant: double_motor_lag), the same test episodes for every controller
(uavjax/evaluation/transfer.py says what each number is). --classical-only flies the default
config's shipped classical baselines (the PD and PD+FF tuned on the average) without a run.
Prints the variant table (velocity step response, latency margins) and the per-scenario table
(mean error, crashes, gain near the centre); --json writes every number. The same tables:
`python -m uavjax.evaluate RUN_DIR --transfer`.
"""

from __future__ import annotations

import json
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import jax  # noqa: E402

from uavjax import cli  # noqa: E402
from uavjax.config import ConfigError  # noqa: E402
from uavjax.deploy.fly_c_engine import DEFAULT_SCENARIOS  # noqa: E402
from uavjax.env.tracking import make_env  # noqa: E402
from uavjax.env.variants import VARIANTS  # noqa: E402
from uavjax.evaluation import transfer as tr  # noqa: E402
from uavjax.evaluation.baselines import load_or_tune_baselines  # noqa: E402
from uavjax.evaluation.selection import ensure_selection  # noqa: E402
from uavjax.presets import build_config  # noqa: E402
from uavjax.training import checkpoint as ckpt  # noqa: E402
from uavjax.training.rundir import RunDir  # noqa: E402


def run_controllers(run_dir: pathlib.Path):
    """(config, {"RL": chosen actor}, classical rows, agent index) of a run."""
    run = RunDir(run_dir)
    chosen = int(ensure_selection(run.path)["chosen"])
    pool, _ = run.pool()
    return run.config, {"RL": jax.tree.map(lambda x: x[chosen], pool)}, tr.classical_rows(run.pd_gains(), tr.pd_ff_gains(run.path)), chosen


def shipped_controllers():
    """(config, {}, classical rows, None): the default config's PD and PD+FF tuned on the average (the shipped store)."""
    config = build_config()
    tuned = load_or_tune_baselines(make_env(config), config, None)
    return config, {}, tr.classical_rows(tuned["pd"]["average"]["gains"][:2], tuned["ff"]["average"]["gains"]), None


def main(argv=None) -> int:
    """CLI entry point."""
    parser = cli.Parser("python benchmarks/transfer.py", __doc__)
    parser.add_argument("run_dir", nargs="?")
    parser.add_argument("--classical-only", action="store_true", help="the default config's shipped PD and PD+FF")
    parser.add_argument("--episodes", type=int, default=16, help="episodes per scenario and variant (default 16)")
    parser.add_argument("--variant", action="append", choices=list(VARIANTS), help="repeatable (default: all)")
    parser.add_argument("--scenario", action="append", help=f"repeatable (default: {', '.join(DEFAULT_SCENARIOS)})")
    parser.add_argument("--max-extra-latency", type=int, default=tr.MAX_EXTRA_LATENCY_STEPS,
                        help="the latency margin's search limit, policy steps")
    parser.add_argument("--json", help="write every number here")
    args = parser.parse_args(argv)
    if (args.run_dir is None) != args.classical_only:
        parser.error("give RUN_DIR or --classical-only")
    start = time.perf_counter()
    try:
        config, actors, classical, chosen = (shipped_controllers() if args.classical_only
                                             else run_controllers(pathlib.Path(args.run_dir)))
        report = tr.transfer(make_env(config), config, actors, classical, args.variant or list(VARIANTS),
                             args.scenario or list(DEFAULT_SCENARIOS), args.episodes, args.max_extra_latency)
    except (ConfigError, ckpt.CheckpointError, OSError, KeyError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    gains = ", ".join(f"{name} {[round(float(g), 3) for g in row]}" for name, row in classical.items())
    who = "the default config's shipped baselines" if chosen is None else f"{args.run_dir} agent {chosen} (RL)"
    print(f"transfer of {who}, {gains} (kp, kd, kff), {args.episodes} episodes per cell in the JAX env "
          f"({time.perf_counter() - start:.0f} s); {tr.MARGIN_NOTE}:")
    print(tr.variant_table(report))
    print()
    print(tr.table(report))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
