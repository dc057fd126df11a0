"""Evaluation of a tiny run: statistics and error reductions, figures, the episode video and its fallback."""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image
from _tiny_run import TUNED_GAINS, elsewhere, tiny_run_dir

from uavjax.evaluation import evaluate as ev
from uavjax.evaluation.baselines import TUNED_BASELINES
from uavjax.reporting import video

pytestmark = pytest.mark.xdist_group("tiny_run")  # one worker trains the shared tiny run (pytest -n 2)

EPISODES = 3
SCENARIOS = ("fixed", "square")
WAYPOINTS = np.array([[0.0, -0.3, 0.1], [1.0, 0.2, -0.1], [2.0, 0.3, 0.2]])  # t, y, z


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    run_dir = tiny_run_dir(tmp_path_factory)
    folder = tmp_path_factory.mktemp("evaluation")
    csv_path = folder / "trajectory.csv"
    csv_path.write_text("t,y,z\n" + "".join(f"{t},{y},{z}\n" for t, y, z in WAYPOINTS))
    out = folder / "out"
    with elsewhere(folder / "elsewhere", run_dir) as relative_run_dir:  # another cwd, the source MJCF changed
        evaluation = ev.evaluate([relative_run_dir], pathlib.Path("out"), episodes=EPISODES, scenarios=SCENARIOS,
                                 trajectory_csv=str(csv_path))
    shutil.move(folder / "elsewhere" / "out", out)
    return out, evaluation


def _mujoco_renders() -> bool:
    """Whether MuJoCo's offscreen renderer works here on one of the GL backends the video tries."""
    code = "import mujoco; mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 8, 8).close()"
    for backend in video.GL_BACKENDS:
        env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
        if subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, timeout=120).returncode == 0:
            return True
    return False


def test_every_figure_is_written(evaluated):
    out, evaluation = evaluated
    label = evaluation["rl_controllers"][0]
    expected = {f"{kind}_{s}.png" for kind in ("boxplot", "time_response", "path") for s in SCENARIOS + ("csv",)}
    expected |= {f"policy_surface_{ev.file_name(label)}.png", f"policy_evolution_{ev.file_name(label)}.png"}
    assert set(evaluation["figures"]) == expected
    for name in expected:
        assert (out / name).stat().st_size > 1000, name
    report = (out / "evaluation.md").read_text()
    assert all(f"## {s}" in report for s in SCENARIOS + ("csv",)) and "reduction vs PD tuned %" in report


def test_json_has_per_axis_statistics_and_error_reductions(evaluated):
    out, _ = evaluated
    evaluation = json.loads((out / "evaluation.json").read_text())
    label = evaluation["runs"][0]["label"]
    assert label == "F-exp+ach" and evaluation["runs"][0]["tuned_gains"] == pytest.approx(TUNED_GAINS)
    assert evaluation["controllers"] == [label, ev.PD_TUNED, ev.PD_DEFAULT] + list(TUNED_BASELINES)
    assert evaluation["scenarios"] == list(SCENARIOS) + ["csv"] and evaluation["episodes"] == EPISODES
    for scenario in evaluation["scenarios"]:
        rows = evaluation["results"][scenario]
        with np.load(out / evaluation["traces"][scenario]) as traces:
            errors = np.where(traces["alive"][..., None] > 0, np.abs(traces["image_offset"]), evaluation["failed_error"])
            np.testing.assert_array_equal(traces["target_yz_m"][0], traces["target_yz_m"][2])  # the same episodes
        assert errors.shape[:3] == (len(evaluation["controllers"]), evaluation["episode_steps"], EPISODES)
        for index, name in enumerate(evaluation["controllers"]):
            for axis_index, axis in enumerate(("y", "z")):
                stats = rows[name][f"error_{axis}"]
                assert set(stats) == set(ev.STATISTICS)
                values = errors[index, ..., axis_index]
                np.testing.assert_allclose([stats["mean"], stats["median"], stats["rms"], stats["max"], stats["p90"],
                                            stats["p95"]],
                                           [values.mean(), np.median(values), np.sqrt(np.mean(values ** 2)),
                                            values.max(), np.percentile(values, 90), np.percentile(values, 95)],
                                           rtol=1e-5, atol=1e-6)
            assert 0 <= rows[name]["hold_percent"] <= 100 and 0 <= rows[name]["failure_rate"] <= 1
            assert 0 < rows[name]["arrival_time_s"] <= evaluation["episode_steps"] * evaluation["dt_s"] + 1e-6
        reductions = rows[label]["error_reduction_percent"]
        assert set(reductions) == {ev.PD_TUNED, ev.PD_DEFAULT}
        for pd, reduction in reductions.items():
            for key in ("image_error", "error_y", "error_z"):
                pd_mean, rl_mean = rows[pd][key]["mean"], rows[label][key]["mean"]
                assert reduction[key] == pytest.approx(100 * (pd_mean - rl_mean) / pd_mean, rel=1e-6)
        assert "error_reduction_percent" not in rows[ev.PD_TUNED]


def test_comparison_lists_every_controller_the_best_baseline_and_no_bound(evaluated):
    out, evaluation = evaluated
    label = evaluation["rl_controllers"][0]
    classical = [ev.PD_TUNED, ev.PD_DEFAULT] + list(TUNED_BASELINES)
    for scenario in evaluation["scenarios"]:
        entry = evaluation["comparison"][scenario]
        assert entry["rl"] == [label] and entry["classical"] == classical
        means = {n: evaluation["results"][scenario][n]["image_error"]["mean"] for n in classical}
        assert entry["pd_best"] == min(means, key=means.get)
        for name in [label] + classical:
            assert entry["controllers"][name]["mean_error"] == pytest.approx(
                evaluation["results"][scenario][name]["image_error"]["mean"], rel=1e-5)
        assert entry["bound"] is None and entry["headroom_closed"] == {label: None}  # no bound stored for a tiny run
        gains = evaluation["classical_gains"][scenario]
        assert gains[ev.PD_TUNED] == pytest.approx(TUNED_GAINS + [0.0]) and gains["PD avg"][2] == 0.0
    report = (out / "evaluation.md").read_text()
    assert "## All controllers: mean image error" in report and "headroom closed" in report


def test_csv_scenario_follows_the_waypoints(evaluated):
    out, evaluation = evaluated
    with np.load(out / evaluation["traces"]["csv"]) as traces:
        target, dt_s = traces["target_yz_m"][0, :, 0], float(traces["dt_s"])
    time_s = (np.arange(len(target)) + 1) * dt_s
    expected = np.stack([np.interp(time_s, WAYPOINTS[:, 0], WAYPOINTS[:, 1]),
                         1.5 + np.interp(time_s, WAYPOINTS[:, 0], WAYPOINTS[:, 2])], axis=1)
    np.testing.assert_allclose(target, expected, atol=1e-5)


def test_episode_video_is_written(evaluated):
    out, evaluation = evaluated
    assert evaluation["video"]["scenario"] == "square"
    renderer = evaluation["video"]["renderer"]
    assert renderer.startswith("mujoco-" if _mujoco_renders() else "matplotlib")  # EGL/OSMesa where they work
    assert (out / evaluation["video"]["file"]).stat().st_size > 1000


def test_video_fallback_animation(evaluated, tmp_path, capsys):
    out, evaluation = evaluated
    with np.load(out / "traces" / "square.npz") as data:
        traces = {k: data[k] for k in data.files}
    names = (evaluation["rl_controllers"][0], ev.PD_TUNED)
    path, renderer = video.render_episode(tmp_path / "forced.gif", traces, names, 2.0, renderer="matplotlib")
    assert renderer == "matplotlib" and path.stat().st_size > 1000
    with Image.open(path) as gif:
        assert gif.n_frames == evaluation["episode_steps"]
    assert capsys.readouterr().out == ""  # asked for: no notice
    short = {k: (v[:, :8] if np.ndim(v) >= 3 else v) for k, v in traces.items()}  # 8 steps: the same path, faster
    path, renderer = video.render_episode(tmp_path / "no_model.gif", short, names, 2.0, model=None)
    assert renderer == "matplotlib" and path.stat().st_size > 1000
    assert capsys.readouterr().out.count("\n") == 1  # one notice line


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert ev.main([str(tmp_path), "--scenarios", "fixed,spiral"]) == 2
    assert "unknown scenario(s) spiral" in capsys.readouterr().err
    assert ev.main([str(tmp_path), "--scenarios", "csv"]) == 2
    assert "needs --trajectory" in capsys.readouterr().err
    assert ev.main([str(tmp_path / "missing")]) == 2
    assert "missing file" in capsys.readouterr().err
    assert ev.main([str(tmp_path), "--set", "disturbance.gust_force_std_n=0.1"]) == 2
    assert "--conditions nominal" in capsys.readouterr().err
    assert ev.main([str(tmp_path), "--conditions", "nominal", "--set", "env.standoff_m=3"]) == 2
    assert "sections disturbance, randomization only" in capsys.readouterr().err
    (tmp_path / "c.toml").write_text("[env]\nstandoff_m = 3.0\n")
    assert ev.main([str(tmp_path), "--conditions", str(tmp_path / "c.toml")]) == 2
    assert "only sections disturbance, randomization" in capsys.readouterr().err
    assert ev.main([str(tmp_path), "--transfer", "nominal,warp"]) == 2
    assert "--transfer: unknown vehicle variant 'warp'" in capsys.readouterr().err
    assert not (tmp_path / "evaluation").exists()


@pytest.mark.slow
def test_transfer_table_flies_the_agent_and_the_classical_trackers_behind_each_variant(tmp_path_factory, tmp_path,
                                                                                       capsys):
    run_dir = tiny_run_dir(tmp_path_factory)
    assert ev.main([str(run_dir), "--episodes", "2", "--scenarios", "fixed", "--no-video", "--out", str(tmp_path),
                    "--transfer", "nominal,overshoot_60"]) == 0
    printed = capsys.readouterr().out
    evaluation = json.loads((tmp_path / "evaluation.json").read_text())
    (label, report), = evaluation["transfer"].items()
    assert report["controllers"] == [label, "PD", "PD+FF"] and list(report["results"]) == ["nominal", "overshoot_60"]
    cell = report["results"]["overshoot_60"]["fixed"][label]
    assert cell["crashed"] in (0, 1, 2) and len(cell["gain_m_s_per_m"]) == 2
    assert 0.5 < report["variants"]["overshoot_60"]["velocity_step"]["overshoot"] < 0.7
    assert set(report["variants"]["nominal"]["latency_margin"]) == {label, "PD", "PD+FF"}
    assert "## Transfer across vehicles" in (tmp_path / "evaluation.md").read_text()
    assert "| overshoot_60 | fixed |" in printed and "latency margin" in printed


@pytest.mark.slow
def test_each_run_is_tested_under_its_own_conditions_or_given_ones(tmp_path_factory, tmp_path):
    """evaluate A B and evaluate B A test each run alike: under its training conditions, or the given ones."""
    import shutil

    from uavjax.evaluation import conditions
    from uavjax.evaluation.selection import ensure_selection

    run_a = tiny_run_dir(tmp_path_factory)
    ensure_selection(run_a)
    run_b = tmp_path / "windy"
    shutil.copytree(run_a, run_b)  # the same agent, trained (by its config) under wind and sensor noise
    saved = json.loads((run_b / "config.json").read_text())
    saved["config"]["disturbance"].update(wind_force_n=[0.3, 0.4], offset_noise_std=0.05)
    (run_b / "config.json").write_text(json.dumps(saved))
    options = {"episodes": 2, "scenarios": ("fixed",), "video": False}
    ab = ev.evaluate([run_a, run_b], tmp_path / "ab", **options)
    ba = ev.evaluate([run_b, run_a], tmp_path / "ba", **options)
    label_a, label_b = (next(r["label"] for r in ab["runs"] if r["run_dir"] == str(d)) for d in (run_a, run_b))
    mean = lambda evaluation, name: evaluation["results"]["fixed"][name]["image_error"]["mean"]  # noqa: E731
    for label in (label_a, label_b):
        assert mean(ab, label) == pytest.approx(mean(ba, label), rel=1e-6)
    assert mean(ab, label_a) != pytest.approx(mean(ab, label_b), rel=1e-3)  # same agent, other conditions
    groups = {g["name"]: g for g in ab["conditions"]["groups"]}
    assert set(groups) == {"C1", "C2"} and groups["C1"]["runs"] == [label_a]
    assert groups["C1"]["summary"].startswith("nominal") and "wind_force_n=[0.3, 0.4]" in groups["C2"]["summary"]
    own_b = next(r for r in ab["runs"] if r["label"] == label_b)
    assert own_b["conditions"] == "C2" and own_b["pd_default"] == "PD default [C2]"
    assert set(ab["results"]["fixed"][label_b]["error_reduction_percent"]) == {own_b["pd_tuned"], "PD default [C2]"}
    assert "each run under its own training conditions: C1" in (tmp_path / "ab" / "evaluation.md").read_text()

    nominal = ev.evaluate([run_b, run_a], tmp_path / "nominal", given_conditions=conditions.explicit("nominal"),
                          conditions_source="nominal", **options)
    assert nominal["conditions"]["description"] == "given explicitly (nominal) for every run"
    assert mean(nominal, label_b) == pytest.approx(mean(nominal, label_a), rel=1e-6)
    assert mean(nominal, label_b) == pytest.approx(mean(ab, label_a), rel=1e-5)
