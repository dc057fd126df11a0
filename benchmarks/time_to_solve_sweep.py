"""Time-to-solve over seeds and budgets: one fresh launch of time_to_solve.py per (variant, seed).

    python benchmarks/time_to_solve_sweep.py --time-cap 60 --json OUT.json          # one GPU, ~6 min
    python benchmarks/time_to_solve_sweep.py --smoke                                # this CPU, tiny
    python benchmarks/time_to_solve_sweep.py --size cpu --time-cap 600 \
        --variant "fixed-heavy=curriculum.moving_weights=fixed:0.5,square:0.3,circle:0.1,blinking:0.1"

Each launch is its own process (so "from launch" includes imports and compile, as a user sees it)
and shares one persistent XLA cache with the others, so only the first launch of each shape
compiles. Prints one row per launch: solved or not, seconds from launch to the solve, the env
steps it took, the selected agent's test errors at the end and the strongest classical baseline's.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]

# name -> --set overrides on top of time_to_solve's gpu size (preset gpu: 1024 envs, 3M env steps, one stage;
# the stage1_fraction of the multistage variants matters only with curriculum.schedule=multistage)
VARIANTS = {
    "base-2M": [],
    # the same 1M-step stage 1, then 5M steps of moving targets (more snapshots to choose from)
    "long-stage2-6M": ["train.total_env_steps=6000000", "curriculum.stage1_fraction=0.1667"],
    # 4x the envs, same updates per epoch: 4x the data per update, 8M env steps (2M in stage 1)
    "wide-4096envs-8M": ["train.num_envs=4096", "train.total_env_steps=8000000", "curriculum.stage1_fraction=0.25",
                         "train.updates_per_step=2.0", "train.warmup_env_steps=200000"],
}
SMOKE_VARIANTS = {"smoke": [], "smoke-long": ["train.total_env_steps=480"]}


def parse_variant(text: str) -> tuple[str, list[str]]:
    """'NAME=section.field=value;section.field=value' -> (NAME, [overrides]); 'NAME=' has none."""
    name, equals, sets = text.partition("=")
    if not name or not equals:
        raise ValueError(f"--variant {text!r}: expected NAME=section.field=value[;section.field=value ...]")
    return name, [item for item in sets.split(";") if item]


def launch(variant: str, sets: list[str], seed: int, time_cap: float, cache: str, size: str, out: pathlib.Path):
    """Run one time_to_solve.py process; its JSON result (None if it failed), with the variant named."""
    args = [sys.executable, str(ROOT / "benchmarks" / "time_to_solve.py"), "--compile-cache", cache,
            "--json", str(out), "--time-cap", str(time_cap), "--set", f"train.seed={seed}", *sets]
    args += ["--smoke"] if size == "smoke" else ["--size", size]
    print(f"== {variant} seed {seed}: {' '.join(args[1:])}", flush=True)
    completed = subprocess.run(args, capture_output=True, text=True, timeout=time_cap + 120)
    print(completed.stdout[-1500:], completed.stderr[-800:] if completed.returncode else "", flush=True)
    if completed.returncode or not out.is_file():
        return None
    result = json.loads(out.read_text())
    result.update(variant=variant, seed=seed)
    return result


def row(result: dict) -> str:
    """One markdown row of the sweep table."""
    solved = result["solved"]
    scenarios = result.get("test_scenarios", ["fixed", "square"])
    best = result.get("best_classical") or {s: {"mean_error": e} for s, e in result["pd_errors"].items()}
    last = result["curve"][-1]["selected"] if result["curve"] else {s: float("nan") for s in scenarios}
    to_solve = f"yes | {solved['wall_s']:.1f} | {solved['env_steps']:,}" if solved else "no | - | -"
    key = next((k for k in ("first_snapshot_beating_best_classical", "first_snapshot_beating_pd") if k in result), None)
    hindsight = result.get(key) if key else None
    unselected = f"{hindsight['env_steps']:,} / {hindsight['wall_s']:.1f} s" if hindsight else (
        "none" if key else "-")  # "-": a result from before the field
    selected = " / ".join(f"{last[s]:.4f}" for s in scenarios)
    classical = " / ".join(f"{best[s]['mean_error']:.4f}" for s in scenarios)
    return (f"| {result['variant']} | {result['seed']} | {to_solve} | {result['env_steps_run']:,} "
            f"| {result['total_wall_s']:.1f} | {selected} | {classical} | {unselected} |")


def main(argv=None) -> int:
    """CLI: every variant x seed, then the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--variants", default=None, help="comma-separated names of the built-in variants "
                        "(default: all)")
    parser.add_argument("--variant", action="append", default=[], metavar="NAME=SETS",
                        help="a variant of your own, 'NAME=section.field=value;...' or 'NAME=' for the size "
                        "as it is (repeatable; replaces the built-in ones)")
    parser.add_argument("--size", choices=("gpu", "cpu"), default="gpu", help="time_to_solve.py size")
    parser.add_argument("--seeds", default="0,1", help="comma-separated train seeds")
    parser.add_argument("--time-cap", type=float, default=60.0, help="seconds from launch per run")
    parser.add_argument("--smoke", action="store_true")
    parser.add_argument("--json", help="write every run's result here")
    args = parser.parse_args(argv)
    table = SMOKE_VARIANTS if args.smoke else VARIANTS
    if args.variant:
        try:
            table = dict(parse_variant(text) for text in args.variant)
        except ValueError as error:
            parser.error(str(error))
    names = args.variants.split(",") if args.variants else list(table)
    unknown = [n for n in names if n not in table]
    if unknown:
        parser.error(f"unknown variant(s) {unknown}; known: {sorted(table)}")
    results = []
    with tempfile.TemporaryDirectory() as scratch:
        for name in names:
            for seed in (int(s) for s in args.seeds.split(",")):
                out = pathlib.Path(scratch) / f"{name}-{seed}.json"
                result = launch(name, table[name], seed, args.time_cap, f"{scratch}/xla",
                                "smoke" if args.smoke else args.size, out)
                if result is None:
                    print(f"{name} seed {seed}: failed")
                    continue
                results.append(result)
                if args.json:  # after every run: a cut-off sweep keeps what finished
                    pathlib.Path(args.json).write_text(json.dumps(results, indent=1))
    print(f"\n# time to solve sweep  time cap {args.time_cap:.0f} s from launch  "
          f"{results[0]['device'] if results else '-'}\n")
    print("| variant | seed | solved | s from launch | env steps to solve | env steps run | wall s "
          "| selected fixed / square / blinking at end | strongest classical fixed / square / blinking "
          "| any snapshot beating it on all: env steps / s from launch |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for result in results:
        print(row(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
