"""`python -m uavjax.report RUN_DIR`: regenerates every figure and table of a run from what it saved.

    python -m uavjax.report runs/F-exp+ach-20261213-031500
    python -m uavjax.report RUN_DIR --episodes 16 --no-video

Writes, from the run directory's files only (no training):
    training_curves.png      per-epoch metrics of metrics.jsonl (uavjax.reporting.plots.training_curves)
    selection.png            from selection.json (uavjax.select runs first where it is missing)
    evaluation/              figures, evaluation.md and the episode video from evaluation/evaluation.json
                             and its traces (uavjax.evaluate runs first where it is missing)
    report.md                the run's tables (training, final agent vs PD, selection) and every figure
--episodes is used only where selection or evaluation must first be computed.
"""

from __future__ import annotations

import pathlib
import sys

import jax

from uavjax import cli
from uavjax.training import checkpoint as ckpt
from uavjax.reporting import markdown, plots
from uavjax.training.compile_cache import enable_compilation_cache
from uavjax.evaluation.evaluate import evaluate, write_figures_and_report
from uavjax.evaluation.selection import ensure_selection, plot_saved_selection
from uavjax.training.rundir import RunDir
from uavjax.training.run_state import warn_if_unfinished

EVALUATION_DIR = "evaluation"


def markdown_summary(run_dir: pathlib.Path, records: list[dict], evaluation: dict) -> str:
    """report.md: training, final agent vs PD, selection and evaluation tables, with every figure."""
    run = RunDir(run_dir)
    summary = run.summary() if run.has("summary.json") else {}
    selection = run.selection()
    last = records[-1]
    lines = [f"# Run {run.label}: {run_dir.name}", "",
             f"uavjax {run.header.get('uavjax_version', '?')}; {last['epoch']} epochs, {int(last['env_steps'])} env steps, "
             f"{int(last['updates'])} updates, {last['wall_s']:.0f} s wall.", "",
             "## Training", "", "![training curves](training_curves.png)", ""]
    lines += markdown.table(["stage", "epochs", "last image error", "last reward", "last critic loss"],
                    [[stage, str(sum(r["stage"] == stage for r in records)),
                      f"{rec['image_error']:.4f}", f"{rec['reward']:.4f}", f"{rec['td3/critic_loss']:.4g}"]
                     for stage in dict.fromkeys(r["stage"] for r in records)
                     for rec in [[r for r in records if r["stage"] == stage][-1]]]) + [""]
    if "final_comparison" in summary:
        lines += ["## Final agent vs every classical baseline (summary.json)", "", "Mean image error:", ""]
        lines += markdown.comparison_table(summary["final_comparison"]) + ["", "Steady-phase error:", ""]
        lines += markdown.comparison_table(summary["final_comparison"], "steady_error") + [
            "", markdown.COMPARISON_NOTE, ""]
    elif "final_agent_vs_pd" in summary:
        lines += ["## Final agent vs PD (summary.json)", ""]
        lines += markdown.table(["scenario", "controller", "mean error", "position error m", "arrival s", "hold %", "failed"],
                        [[scenario, name, f"{m['mean_error']:.4f}", f"{m['mean_position_error_m']:.4f}",
                          f"{m['arrival_time_s']:.2f}", f"{100 * m['hold_fraction']:.1f}", f"{m['failed']:.2f}"]
                         for scenario, rows in summary["final_agent_vs_pd"].items() for name, m in rows.items()]) + [""]
    scores, chosen = selection["scores"], selection["chosen"]
    lines += ["## Selection (selection.json)", "",
              f"{selection['agents']} agents x {len(selection['scenarios'])} scenarios x {selection['episodes']} "
              f"episodes; chosen agent {chosen} (stage {selection['chosen_info']['stage']}, epoch "
              f"{selection['chosen_info']['epoch']}). Pareto front:", ""]
    lines += markdown.table(["agent", "stage", "epoch", "arrival s", "hold %", "mean error"],
                    [[f"**{i}**" if i == chosen else str(i), str(selection["info"][i]["stage"]),
                      str(selection["info"][i]["epoch"]), f"{scores['arrival_time_s'][i]:.2f}",
                      f"{100 * scores['hold_fraction'][i]:.1f}", f"{scores['mean_error'][i]:.4f}"]
                     for i in selection["pareto_front"]]) + ["", "![selection](selection.png)", ""]
    lines += [f"## Evaluation ([{EVALUATION_DIR}/evaluation.md]({EVALUATION_DIR}/evaluation.md))", ""]
    lines += markdown.table(["scenario", "controller", "mean error", "hold %", "failure %"],
                    [[scenario, name, f"{m['image_error']['mean']:.4f}", f"{m['hold_percent']:.1f}",
                      f"{100 * m['failure_rate']:.0f}"]
                     for scenario, rows in evaluation["results"].items() for name, m in rows.items()]) + [""]
    lines += [f"![{f}]({EVALUATION_DIR}/{f})" for f in evaluation["figures"]]
    if evaluation.get("video"):
        lines += ["", f"Episode video: [{evaluation['video']['file']}]({EVALUATION_DIR}/{evaluation['video']['file']})"]
    return "\n".join(lines) + "\n"


def report(run_dir, episodes: int | None = None, video: bool = True, video_renderer: str = "auto") -> list[pathlib.Path]:
    """Regenerates the run's figures and tables (running select / evaluate first where missing); returns the files."""
    run = RunDir(run_dir)
    run_dir = run.path
    records = run.metrics()
    written = [plots.training_curves(run_dir / "training_curves.png", records, f"{run.label}: training")]
    ensure_selection(run_dir, episodes)
    written.append(plot_saved_selection(run_dir))
    out = run_dir / EVALUATION_DIR
    if not (out / "evaluation.json").is_file():
        print(f"{run_dir}: no {EVALUATION_DIR}/evaluation.json, running uavjax.evaluate")
        evaluation = evaluate([run_dir], out, episodes, video=video, video_renderer=video_renderer)
    else:
        evaluation = ckpt.read_json(out / "evaluation.json")
        model = None
        if video:
            from uavjax.sim.model import load_quadrotor

            model = load_quadrotor(run.config.env.mjcf_path).mj_model
        evaluation = write_figures_and_report(out, evaluation, model, video_renderer)
    written += [out / f for f in evaluation["figures"]] + [out / "evaluation.md"]
    if evaluation.get("video"):
        written.append(out / evaluation["video"]["file"])
    (run_dir / "report.md").write_text(markdown_summary(run_dir, records, evaluation))
    return written + [run_dir / "report.md"]


def main(argv=None) -> int:
    """CLI entry point."""
    if not jax.config.jax_compilation_cache_dir:  # keep a cache the caller (e.g. the tests) already chose
        enable_compilation_cache()
    parser = cli.Parser("python -m uavjax.report", __doc__)
    parser.add_argument("run_dir", metavar="RUN_DIR")
    parser.add_argument("--episodes", type=int, help="episodes per scenario where select / evaluate must run")
    parser.add_argument("--no-video", action="store_true", help="skip the episode video")
    return cli.run(parser, _report_cli, argv)


def _report_cli(args) -> int:
    """The CLI's work on parsed arguments."""
    run = RunDir(args.run_dir)
    cli.writable_file(run.file("report.md"), "the run's report.md")
    warn_if_unfinished(run)
    written = report(args.run_dir, args.episodes, not args.no_video)
    print(f"wrote {len(written)} files; tables and figures: {pathlib.Path(args.run_dir) / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
