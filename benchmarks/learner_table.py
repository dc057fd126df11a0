"""Finished runs side by side: each run's selected agent per scenario against the strongest classical tracker.

    python benchmarks/learner_table.py RUN_DIR [RUN_DIR ...] [--json OUT]

Reads each run's summary.json (written by `python -m uavjax.train`): the selected agent's mean image error per
scenario, the strongest classical row's (the lowest of the PD and PD+FF rows), the ratio of the two, and the run's
wall time and learner (learner.actor_gradient, window steps, refinement steps). Runs whose label (the part of the
run directory's name before `_s<seed>`) repeats are summarised as a mean and a range over their seeds.
"""

from __future__ import annotations

import json
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from uavjax import cli  # noqa: E402

SCENARIOS = ("fixed", "square", "blinking", "circle", "random")


def run_row(run_dir: pathlib.Path) -> dict:
    """One run's selected errors, strongest classical errors and wall seconds, from its summary.json."""
    path = run_dir / "summary.json"
    if not path.is_file():
        raise ValueError(f"{path}: no summary.json (the run has not finished)")
    summary = json.loads(path.read_text())
    comparison = summary.get("final_comparison")
    if not comparison:
        raise ValueError(f"{path}: no final_comparison (trained with evaluation off)")
    config = json.loads((run_dir / "config.json").read_text()) if (run_dir / "config.json").is_file() else {}
    config = config.get("config", config)
    learner, refine = config.get("learner", {}), config.get("refine", {})
    row = {"run": run_dir.name, "wall_s": summary.get("wall_s", 0.0) + summary.get("final_comparison_s", 0.0)
           + summary.get("tuning_s", 0.0) + summary.get("refine_s", 0.0),
           "learner": f"{learner.get('actor_gradient', 'critic')} H{learner.get('window_steps', '-')}"
                      f" refine {refine.get('iterations', 0)}"}
    for scenario in SCENARIOS:
        entry = comparison[scenario]
        agent = entry["controllers"].get("RL (selected)", entry["controllers"].get("RL (final)"))
        best = min(value["mean_error"] for name, value in entry["controllers"].items() if not name.startswith("RL"))
        row[scenario] = agent["mean_error"]
        row[f"{scenario} classical"] = best
    row["mean ratio"] = float(np.mean([row[s] / row[f"{s} classical"] for s in SCENARIOS]))
    row["worst ratio"] = float(np.max([row[s] / row[f"{s} classical"] for s in SCENARIOS]))
    return row


def label_of(name: str) -> str:
    """A run directory's variant label: its name without a trailing _s<seed>."""
    return re.sub(r"_s\d+$", "", name)


def table(rows: list[dict]) -> str:
    """Markdown: one line per variant (mean over its seeds, the range where more than one)."""
    groups: dict[str, list[dict]] = {}
    for row in rows:
        groups.setdefault(label_of(row["run"]), []).append(row)
    columns = list(SCENARIOS) + ["mean ratio", "worst ratio", "wall_s"]
    lines = ["| variant | seeds | " + " | ".join(columns) + " |", "|" + " --- |" * (len(columns) + 2)]
    for label, members in groups.items():
        cells = []
        for column in columns:
            values = np.array([member[column] for member in members])
            text = f"{values.mean():.4g}" if column != "wall_s" else f"{values.mean():.0f}"
            if len(values) > 1:
                text += f" ({values.min():.4g}-{values.max():.4g})" if column != "wall_s" else \
                    f" ({values.min():.0f}-{values.max():.0f})"
            cells.append(text)
        lines.append(f"| {label} | {len(members)} | " + " | ".join(cells) + " |")
    classical = " | ".join(f"{np.mean([r[f'{s} classical'] for r in rows]):.4g}" for s in SCENARIOS)
    lines.append(f"| strongest classical | | {classical} | 1 | 1 | |")
    return "\n".join(lines)


def _main(args) -> int:
    rows = [run_row(pathlib.Path(run)) for run in args.runs]
    print(table(rows))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


def main(argv=None) -> int:
    parser = cli.Parser("python benchmarks/learner_table.py", __doc__)
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--json", default="")
    return cli.run(parser, _main, argv)


if __name__ == "__main__":
    sys.exit(main())
