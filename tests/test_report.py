"""`python -m uavjax.report`: every figure and table of a run, first computing selection / evaluation, then from files."""

from __future__ import annotations

import shutil

import pytest
from _tiny_run import tiny_run_dir

from uavjax.reporting import report
from uavjax.evaluation.evaluate import TEST_SCENARIOS

pytestmark = pytest.mark.xdist_group("tiny_run")  # one worker trains the shared tiny run (pytest -n 2)


def expected_files(label_stem: str = "F-exp+ach") -> set[str]:
    """Every file report writes for the tiny run (no video)."""
    figures = {f"evaluation/{kind}_{s}.png" for kind in ("boxplot", "time_response", "path") for s in TEST_SCENARIOS}
    figures |= {f"evaluation/policy_surface_{label_stem}.png", f"evaluation/policy_evolution_{label_stem}.png"}
    return figures | {"training_curves.png", "selection.png", "selection.json", "evaluation/evaluation.json",
                      "evaluation/evaluation.md", "report.md"}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    copy = tmp_path_factory.mktemp("report") / "run"
    shutil.copytree(tiny_run_dir(tmp_path_factory), copy)  # the shared run stays as the other tests expect it
    for name in ("selection.json", "selection.png"):
        (copy / name).unlink(missing_ok=True)
    return copy


@pytest.mark.slow  # ~60 s with its trained run
def test_report_computes_what_is_missing_and_writes_every_file(run_dir, capsys):
    # default episodes (eval.episodes): select compiles as in test_select (a persistent-cache hit in the suite)
    assert report.main([str(run_dir), "--no-video"]) == 0
    out = capsys.readouterr().out
    assert "running uavjax.select" in out and "running uavjax.evaluate" in out
    for name in expected_files():
        assert (run_dir / name).stat().st_size > 0, name
    text = (run_dir / "report.md").read_text()
    for section in ("## Training", "## Selection", "## Evaluation", "training_curves.png", "selection.png",
                    "evaluation/boxplot_square.png"):
        assert section in text, section


@pytest.mark.slow  # shares the trained run above
def test_report_regenerates_figures_and_tables_from_the_saved_files(run_dir, capsys):
    removed = [p for p in run_dir.rglob("*") if p.suffix in (".png", ".md")]
    assert len(removed) == len(expected_files()) - 2  # every figure and table, not the two JSON files
    for path in removed:
        path.unlink()
    written = report.report(run_dir, video=False)
    assert "running" not in capsys.readouterr().out  # nothing recomputed: drawn from the saved files
    assert {str(p.relative_to(run_dir)) for p in written} == expected_files() - {"selection.json",
                                                                                 "evaluation/evaluation.json"}
    for path in removed:
        assert path.stat().st_size > 0, path


def test_report_of_a_folder_without_metrics_is_a_one_line_error(tmp_path, capsys):
    assert report.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: missing file") and "config.json" in err and err.count("\n") == 1
