"""Learning curves of residual_sweep.py results: validation error / prior's error per snapshot and scenario.

    python benchmarks/learning_curves.py RESULTS.json [MORE.json ...] --png curves.png

One panel per scenario, one line per (variant, seed): the ratio of each pool snapshot's validation mean
image error to the PD+FF prior's on the same episodes (1 = the prior; below 1 = better than it). The text
table prints each line's first, minimum and last ratio.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys


def curves(paths) -> list[tuple[str, dict]]:
    """[(label, {scenario: [ratio per snapshot]})] of every result that recorded its validation ratios."""
    out = []
    for path in paths:
        for result in json.loads(pathlib.Path(path).read_text())["results"]:
            if "validation_ratio" in result:
                out.append((f"{result['variant']} s{result['seed']}", result["validation_ratio"]))
    return out


def plot(lines, path: pathlib.Path) -> None:
    """One panel per scenario of the ratio curves."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = list(lines[0][1])
    figure, axes = plt.subplots(1, len(scenarios), figsize=(4.2 * len(scenarios), 3.6), dpi=110, sharey=True)
    for axis, scenario in zip(axes, scenarios):
        for label, ratios in lines:
            axis.plot(ratios[scenario], lw=1.2, label=label)
        axis.axhline(1.0, color="k", lw=1, ls="--")
        axis.set_title(scenario)
        axis.set_xlabel("snapshot")
        axis.set_ylim(0.9, 1.6)
    axes[0].set_ylabel("validation error / PD+FF prior's")
    axes[-1].legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)


def main(argv=None) -> int:
    """CLI entry point."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", nargs="+", help="residual_sweep.py --json files")
    parser.add_argument("--png", help="write the figure here")
    args = parser.parse_args(argv)
    lines = curves(args.results)
    if not lines:
        print("error: no result with validation_ratio (residual_sweep.py records it since 2026-12-15)", file=sys.stderr)
        return 2
    print("| variant, seed | scenario | first | min | last |\n|---|---|---|---|---|")
    for label, ratios in lines:
        for scenario, values in ratios.items():
            print(f"| {label} | {scenario} | {values[0]:.3f} | {min(values):.3f} | {values[-1]:.3f} |")
    if args.png:
        plot(lines, pathlib.Path(args.png))
        print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
