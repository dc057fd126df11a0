"""experiments/robustness.py on the session's tiny run: curves, table and figure are written."""

import json

import pytest
from _tiny_run import tiny_run_dir

from experiments import robustness
from uavjax.evaluation.selection import select

pytestmark = pytest.mark.xdist_group("tiny_run")  # one worker trains the shared tiny run (pytest -n 2)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    run = tiny_run_dir(tmp_path_factory)
    if not (run / "selection.json").is_file():
        select(run, episodes=2)
    return run


@pytest.mark.slow  # ~45 s of sweeps over disturbance levels
def test_robustness_curves_are_written(run_dir, tmp_path, monkeypatch):
    sweeps = {name: robustness.SWEEPS[name][:2] + (levels,) for name, levels in (
        ("wind_force_n", [0.0, 1.0]), ("dropout_probability", [0.0, 0.5]), ("mass_scale", [1.0, 1.3]),
        ("latency_steps", [0, 3]), ("camera_bias", [0.0, 0.2]))}
    monkeypatch.setattr(robustness, "SWEEPS", sweeps)
    result = robustness.curves(run_dir, episodes=2, scenario="fixed")
    robustness.write(result, tmp_path)
    saved = json.loads((tmp_path / "robustness.json").read_text())
    assert [r["level"] for r in saved["sweeps"]["wind_force_n"]] == [0.0, 1.0]
    calm, windy = saved["sweeps"]["wind_force_n"]
    assert windy["pd_tuned"] > calm["pd_tuned"]  # 1 N of wind costs the PD tracking accuracy
    for name in ("mass_scale", "latency_steps", "camera_bias"):  # plant and camera errors cost it too
        nominal, wrong = saved["sweeps"][name]
        assert wrong["pd_tuned"] > nominal["pd_tuned"], name
    assert (tmp_path / "robustness.png").stat().st_size > 1000
    assert "| level | RL | PD tuned |" in (tmp_path / "robustness.md").read_text()
