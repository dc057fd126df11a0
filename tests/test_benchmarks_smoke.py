"""The benchmark scripts run end to end in their --smoke modes (tiny sizes, XLA optimisations off).

Each test checks that the script exits 0, prints its markdown table(s) with their columns and
writes a JSON with the expected rows: no timing assertions (the CI machine's speed is not what
these tests are about). crazyflow's smoke builds its own venv over this one (tests/_venv.py); it,
the profile and the brax head-to-head (minutes of compiling on 2 cores) are marked slow.
"""

import json
import os
import pathlib
import subprocess
import sys

import pytest
from _benchmark_module import benchmark_module
from _venv import overlay_venv, pip_install

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "env_throughput.py"
COLUMNS = ("batch", "env compile s", "env steps/s", "env physics steps/s", "bare mjx physics steps/s",
           "ratio env/bare", "C rollout physics steps/s")


def test_env_throughput_smoke(tmp_path):
    out = tmp_path / "env.json"
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = subprocess.run([sys.executable, str(SCRIPT), "--smoke", "--json", str(out)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    header = next(line for line in lines if line.startswith("| batch"))
    cells = [c.strip() for c in header.strip("|").split("|")]
    for column in COLUMNS:
        assert column in cells, (column, header)
    rows = [line for line in lines if line.startswith("| ") and not line.startswith("| batch")]
    assert [row.split("|")[1].strip() for row in rows] == ["4"]
    for row in rows:  # every column filled for this small batch (C rollout included)
        assert "-" not in [c.strip() for c in row.strip("|").split("|")], row
    result = json.loads(out.read_text())
    assert [r["batch"] for r in result["rows"]] == [4] and not result["errors"]
    assert all(r["env_finite"] and r["bare_finite"] and r["c_finite"] for r in result["rows"])


def _run_script(name: str, *args, python=sys.executable, timeout=600):
    """Runs benchmarks/<name> --smoke with args; returns stdout (asserting exit 0)."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = subprocess.run([python, str(ROOT / "benchmarks" / name), "--smoke", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.stdout


def _table_header(stdout: str, first: str) -> list[str]:
    line = next(line for line in stdout.splitlines() if line.startswith(f"| {first}"))
    return [c.strip() for c in line.strip("|").split("|")]


def _time_to_solve_module():
    """benchmarks/time_to_solve.py imported as a module (its heavy imports, no run)."""
    return benchmark_module("time_to_solve")


def test_time_to_solve_solved_needs_the_strongest_baseline_on_every_scenario():
    tts = _time_to_solve_module()
    assert tts.TEST_SCENARIOS == ("fixed", "square", "blinking")
    table = {"fixed": {"PD tuned": 0.030, "PD+FF avg": 0.031, "PD per-scenario": 0.029},
             "square": {"PD tuned": 0.050, "PD+FF per-scenario": 0.035},
             "blinking": {"PD tuned": 0.110, "PD+FF avg": 0.112}}
    best = tts.strongest_baselines(table)
    assert {s: b["name"] for s, b in best.items()} == {"fixed": "PD per-scenario", "square": "PD+FF per-scenario",
                                                       "blinking": "PD tuned"}
    beats_pd_everywhere = {"fixed": 0.025, "square": 0.045, "blinking": 0.100}  # loses to the PD+FF on square
    solved, beats = tts.verdict(beats_pd_everywhere, best)
    assert all(beats_pd_everywhere[s] < table[s]["PD tuned"] for s in table)
    assert not solved and beats == {"fixed": True, "square": False, "blinking": True}
    assert tts.verdict({**beats_pd_everywhere, "square": 0.034}, best) == (True, dict.fromkeys(table, True))
    assert not tts.verdict({**beats_pd_everywhere, "square": 0.034, "blinking": 0.110}, best)[0]  # a tie is no win


def test_time_to_solve_configs_are_the_presets():
    tts = _time_to_solve_module()
    from uavjax.presets import preset

    for size in ("gpu", "cpu"):
        assert tts.build_config(size, []) == preset(size)
    smoke = tts.build_config("smoke", ["train.seed=3"])
    assert smoke.train.actor_prior == "pd_ff" and smoke.td3.critic_layer_norm and smoke.train.seed == 3
    assert tts.method_config("smoke", []).train.actor_prior == "none"


@pytest.mark.slow  # ~2 min on 2 cores (baseline and prior tuning + the loop's compiles); the GPU session runs the real thing
def test_time_to_solve_smoke(tmp_path):
    out = tmp_path / "tts.json"
    stdout = _run_script("time_to_solve.py", "--no-stop", "--json", str(out), "--set",
                         f"pd.baseline_store={tmp_path / 'store'}")
    assert "| quantity | value |" in stdout and "| env steps | wall s |" in stdout
    result = json.loads(out.read_text())
    assert result["selection_rule"] == "relative" and result["validation_episodes"] == 4  # the residual smoke run
    assert list((tmp_path / "store").glob("*.json"))  # the baselines were tuned once and cached
    assert result["env_steps_run"] == 240 and result["epochs_run"] == 6
    assert len(result["curve"]) == 6 + 2 and [p["stage"] for p in result["curve"][6:]] == ["refine"] * 2  # 2 chunks
    assert set(result["timing"]) >= {"startup_s", "pd_tuning_s", "prior_tuning_s", "baseline_tuning_s", "compile_s",
                                     "epochs_s", "eval_s", "host_s", "refine_s"}
    scenarios = ("fixed", "square", "blinking")
    best = result["best_classical"]
    for s in scenarios:  # the strongest classical row is the least of every baseline flown on the test keys
        assert best[s]["mean_error"] == min(result["baseline_errors"][s].values())
        assert {"PD tuned", "PD+FF avg", "PD+FF per-scenario"} <= set(result["baseline_errors"][s])
    for point in result["curve"]:  # finite errors of the latest and the selected snapshot on the test scenarios
        assert all(0.0 <= point[w][s] < 10 for w in ("latest", "selected") for s in scenarios)
        ratios = [p["latest_worst_ratio_to_prior"] for p in result["curve"][:result["curve"].index(point) + 1]]
        assert point["selected_index"] == ratios.index(min(ratios))  # the best ratio over the snapshots so far
        assert point["selected"] == result["curve"][point["selected_index"]]["latest"]
        assert point["beats_best_classical"] == {s: point["selected"][s] < best[s]["mean_error"] for s in scenarios}
    refine_transitions = 2 * 50  # refine.episodes x the 2 s episode's 50 steps, per refine step
    assert [p["env_steps"] for p in result["curve"]] == [40 * (i + 1) for i in range(6)] + [
        240 + refine_transitions * k for k in (1, 2)]
    solved = result["solved"]
    assert solved is None or all(solved["selected"][s] < best[s]["mean_error"] for s in scenarios)
    hindsight = result["first_snapshot_beating_best_classical"]  # None, or a curve point beating them on all
    assert hindsight is None or all(hindsight["latest"][s] < best[s]["mean_error"] for s in scenarios)


@pytest.mark.slow  # 35 s; the GPU session runs the real thing
def test_scaling_smoke(tmp_path):
    out = tmp_path / "scaling.json"
    stdout = _run_script("scaling.py", "--json", str(out))
    for first in ("batch", "buffer", "agents"):
        assert _table_header(stdout, first)
    result = json.loads(out.read_text())
    assert not result["errors"]
    assert [r["batch_size"] for r in result["rows"]["batch"]] == [8, 16]
    assert [r["pool_size"] for r in result["rows"]["pool"]] == [1, 2]
    assert all(r["buffer_bytes"] > 0 for r in result["rows"]["buffer"])


# crazyflow 0.4.0 and the dependencies the shared environment lacks; --no-deps because it declares jax != 0.10.2
# (it runs on 0.10.2: 5.9e3 physics steps/s at batch 4 here) and casadi (a 91 MB wheel) is stubbed
CRAZYFLOW_PACKAGES = ("crazyflow==0.4.0", "einops", "ml_collections", "array-api-compat", "array-api-extra", "imageio")


@pytest.mark.slow  # builds its own venv over this one (pip, ~10 s with a reachable registry) and compiles crazyflow
def test_crazyflow_smoke(tmp_path):
    python = os.environ.get("CRAZYFLOW_PYTHON")  # a ready venv, else one built here
    if not python:
        python = overlay_venv(tmp_path / "venv")
        installed = pip_install(python, *CRAZYFLOW_PACKAGES)
        assert installed.returncode == 0, installed.stdout[-2000:] + installed.stderr[-2000:]
    out = tmp_path / "cf.json"
    stdout = _run_script("crazyflow_throughput.py", "--casadi", "stub", "--json", str(out), python=str(python))
    assert "crazyflow physics steps/s" in _table_header(stdout, "batch")
    result = json.loads(out.read_text())
    assert [r["batch"] for r in result["rows"]] == [1, 4] and all(r["finite"] for r in result["rows"])
    assert result["meta"]["casadi"] == "stub" and all(r["freq_hz"] == 200 for r in result["rows"])


@pytest.mark.slow
def test_profile_stages_smoke(tmp_path):
    out = tmp_path / "profile.json"
    stdout = _run_script("profile_stages.py", "--json", str(out))
    assert "learn share" in _table_header(stdout, "variant")
    row = json.loads(out.read_text())["rows"]["base"]
    assert all(row[k]["s"] > 0 for k in ("full_epoch", "collect_only", "learn_only", "evaluation"))


@pytest.mark.slow
def test_brax_head_to_head_smoke(tmp_path):
    out = tmp_path / "h2h.json"
    stdout = _run_script("brax_head_to_head.py", "--algos", "ours,sac", "--json", str(out))
    assert "to PD both: steps / s" in _table_header(stdout, "algorithm")
    results = json.loads(out.read_text())["results"]
    assert set(results) == {"ours", "sac"} and all("error" not in r and r["curve"] for r in results.values())


@pytest.mark.slow  # two fresh launches of time_to_solve (~90 s of compiling on 2 cores)
def test_time_to_solve_sweep_smoke(tmp_path):
    out = tmp_path / "sweep.json"
    stdout = _run_script("time_to_solve_sweep.py", "--seeds", "0", "--time-cap", "300", "--json", str(out))
    assert "s from launch" in _table_header(stdout, "variant")
    results = json.loads(out.read_text())
    assert [(r["variant"], r["seed"]) for r in results] == [("smoke", 0), ("smoke-long", 0)]
    assert [r["env_steps_run"] for r in results] == [240, 480]


@pytest.mark.slow  # two fresh processes, each compiling the tiny run
def test_determinism_across_processes_smoke(tmp_path):
    out = tmp_path / "det.json"
    stdout = _run_script("determinism.py", "--processes", "--json", str(out))
    assert "two fresh processes" in stdout
    result = json.loads(out.read_text())
    assert result["identical"] and result["processes"] == "two fresh processes" and result["epochs"] > 0


@pytest.mark.slow  # two compiles of the bound's gradient program (~1-2 min on 2 cores)
def test_bound_cost_smoke(tmp_path):
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "OUT": str(tmp_path),
           "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bound_cost.py"), "--smoke"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "| episodes | compile s | compile CPU s | s / Adam step |" in proc.stdout
    result = json.loads((tmp_path / "bound_cost.json").read_text())
    assert [r["episodes"] for r in result["rows"]] == [1, 2]
    assert all(r["compile_s"] > 0 and r["step_s"] > 0 for r in result["rows"])
