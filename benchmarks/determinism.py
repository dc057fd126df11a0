"""Run-to-run determinism: train the same config and seed twice, compare metrics.jsonl field by field.

    python benchmarks/determinism.py [--preset gpu] [--set section.field=value ...] [--json OUT]
    python benchmarks/determinism.py --smoke          # tiny preset, 3 epochs (the test suite's CPU check)
    python benchmarks/determinism.py --processes ...  # each run in a fresh process (compiled anew)

Both runs use fixed PD gains (pd.json written first, no PD search) and no final evaluation.
Prints and writes, per logged metric, the largest absolute and relative difference between the
runs over all epochs (timing fields left out), and whether the runs were identical. On CPU they
are (tests/test_reliability.py); on GPU this measures the tolerance.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402

from uavjax import cli  # noqa: E402
from uavjax.training import checkpoint as ckpt  # noqa: E402
from uavjax.training.rundir import read_metrics  # noqa: E402
from uavjax.training.compile_cache import enable_compilation_cache  # noqa: E402
from uavjax.config import override  # noqa: E402
from uavjax.presets import preset  # noqa: E402
from uavjax.train import train  # noqa: E402

TIMING_FIELDS = ("wall_s", "env_steps_per_s")
PD_GAINS = [12.0, 1.2]


def train_once(config, run_dir: pathlib.Path) -> list[dict]:
    """metrics.jsonl records of one run in run_dir (fixed PD gains, no final evaluation)."""
    ckpt.write_json(run_dir / "pd.json", {"tuned_gains": PD_GAINS})
    train(config, run_dir, progress=False, evaluate=False)
    return read_metrics(run_dir)


def train_twice(config, argv_for_child: list[str] | None = None) -> tuple[list[dict], list[dict]]:
    """metrics.jsonl records of two runs of the same config in fresh directories.

    With argv_for_child, each run is a fresh process (this script with --single DIR and those
    arguments), so nothing compiled by the first run is reused by the second.
    """
    runs = []
    with tempfile.TemporaryDirectory() as scratch:
        for name in ("first", "second"):
            run_dir = pathlib.Path(scratch) / name
            if argv_for_child is None:
                runs.append(train_once(config, run_dir))
                continue
            env = {**os.environ, "UAVJAX_COMPILATION_CACHE": "off"}
            subprocess.run([sys.executable, __file__, "--single", str(run_dir), *argv_for_child], check=True, env=env)
            runs.append(read_metrics(run_dir))
    return runs[0], runs[1]


def compare(first: list[dict], second: list[dict]) -> dict:
    """Largest absolute / relative difference per numeric metric over the epochs."""
    fields = {}
    for a, b in zip(first, second):
        for name, x in a.items():
            if name in TIMING_FIELDS or not isinstance(x, (int, float)):
                continue
            y = b[name]
            diff = abs(x - y)
            relative = diff / max(abs(x), abs(y), 1e-12)
            old = fields.get(name, {"max_abs": 0.0, "max_rel": 0.0})
            fields[name] = {"max_abs": max(old["max_abs"], diff), "max_rel": max(old["max_rel"], relative)}
    identical = len(first) == len(second) and all(f["max_abs"] == 0 for f in fields.values())
    return {"epochs": len(first), "identical": identical, "fields": fields}


def main(argv=None) -> int:
    """CLI entry point."""
    parser = cli.Parser("python benchmarks/determinism.py", __doc__)
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE")
    parser.add_argument("--smoke", action="store_true", help="tiny preset, 120 env steps")
    parser.add_argument("--json", help="write the comparison here")
    parser.add_argument("--processes", action="store_true", help="each run in a fresh process, persistent "
                        "compilation cache off (otherwise both runs share one process)")
    parser.add_argument("--single", metavar="RUN_DIR", help=argparse.SUPPRESS)  # one run, for --processes
    args = parser.parse_args(argv)
    if args.smoke:
        config = override(preset("tiny"), {"curriculum": {"training_type": "F"}, "train": {"total_env_steps": 120}})
    else:
        config = override(preset(args.preset), args.set)
    if args.single:
        train_once(config, pathlib.Path(args.single))
        return 0
    enable_compilation_cache()
    child_argv = None
    if args.processes:
        child_argv = ["--smoke"] if args.smoke else ["--preset", args.preset, "--set", *args.set]
    result = compare(*train_twice(config, child_argv))
    result["processes"] = "two fresh processes" if args.processes else "one process"
    result.update(backend=jax.default_backend(), device=str(jax.devices()[0]), jax=jax.__version__,
                  python=platform.python_version(), preset="tiny (smoke)" if args.smoke else args.preset,
                  overrides=args.set)
    worst = sorted(result["fields"].items(), key=lambda item: -item[1]["max_rel"])[:8]
    print(f"{result['epochs']} epochs on {result['device']} ({result['processes']}): identical={result['identical']}")
    for name, values in worst:
        print(f"  {name:28s} max abs {values['max_abs']:.3g}  max rel {values['max_rel']:.3g}")
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
