"""Packaging: the MJCF files as package data, console scripts, quiet imports, files of uavjax/ run as scripts."""

from __future__ import annotations

import importlib
import os
import pathlib
import shutil
import subprocess
import sys
import tomllib

import pytest
from _venv import outside_env, overlay_venv, pip_install

from uavjax.sim import model as sim_model

ROOT = pathlib.Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _python(code_or_args: list[str], cwd: pathlib.Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    return subprocess.run([sys.executable, *code_or_args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)


def test_every_subpackage_and_the_mjcf_files_are_listed():
    setuptools = PYPROJECT["tool"]["setuptools"]
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "uavjax").rglob("__init__.py")}
    assert set(setuptools["packages"]) == found | {"uavjax.mjcf"}
    assert setuptools["package-dir"] == {"uavjax.mjcf": "mjcf"}
    assert setuptools["package-data"]["uavjax.mjcf"] == ["*.xml"] and list((ROOT / "mjcf").glob("*.xml"))


def test_console_scripts_name_cli_entry_points():
    scripts = PYPROJECT["project"]["scripts"]
    assert {"uavjax-train", "uavjax-select", "uavjax-evaluate", "uavjax-report", "uavjax-export"} <= set(scripts)
    for target in scripts.values():
        module, function = target.split(":")
        assert callable(getattr(importlib.import_module(module), function)), target


def test_mjcf_resolves_in_the_working_directory_first_then_the_packaged_files(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    packaged = sim_model.resolve_mjcf("mjcf/quadrotor.xml")
    assert packaged.is_file() and packaged == sim_model.packaged_mjcf_dir() / "quadrotor.xml"
    assert sim_model.resolve_mjcf("micro_quadrotor.xml") == sim_model.packaged_mjcf_dir() / "micro_quadrotor.xml"
    (tmp_path / "mjcf").mkdir()
    shutil.copy(packaged, tmp_path / "mjcf" / "quadrotor.xml")
    assert sim_model.resolve_mjcf("mjcf/quadrotor.xml") == pathlib.Path("mjcf/quadrotor.xml")  # cwd wins
    assert sim_model.resolve_mjcf("mjcf/other.xml") == pathlib.Path("mjcf/other.xml")  # not found: as given
    with pytest.raises(sim_model.ModelError, match="not found: mjcf/other.xml"):
        sim_model.load_quadrotor("mjcf/other.xml")


def test_run_directory_copy_of_the_mjcf(tmp_path):
    copy = sim_model.copy_mjcf_into(tmp_path, "mjcf/micro_quadrotor.xml")
    assert copy == tmp_path / sim_model.RUN_MJCF
    assert copy.read_bytes() == (ROOT / "mjcf" / "micro_quadrotor.xml").read_bytes()
    assert sim_model.run_mjcf(tmp_path, "mjcf/quadrotor.xml") == str(copy.resolve())
    assert sim_model.run_mjcf(tmp_path / "older_run", "mjcf/quadrotor.xml") == "mjcf/quadrotor.xml"
    with_mesh = tmp_path / "src" / "mesh.xml"  # loads a file by relative path: the copy could not stand alone
    with_mesh.parent.mkdir()
    (with_mesh.parent / "box.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    with_mesh.write_text('<mujoco><asset><mesh file="box.obj"/></asset><worldbody><geom type="mesh" mesh="box"/>'
                         '</worldbody></mujoco>')
    run = tmp_path / "mesh_run"
    run.mkdir()
    assert sim_model.copy_mjcf_into(run, with_mesh) is None and not list(run.iterdir())


def test_imports_print_nothing_about_warp(tmp_path):
    bare = _python(["-c", "import mujoco.mjx"], tmp_path)
    if "warp" not in bare.stdout:
        pytest.skip("warp-lang is installed here: MJX prints nothing to silence")
    modules = ["uavjax.train", "uavjax.select", "uavjax.evaluate", "uavjax.report", "uavjax.export",
               "uavjax.fly_c_engine", "uavjax.pd_baseline", "uavjax.interop.brax_training", "brax.envs"]
    quiet = _python(["-c", f"import uavjax, {', '.join(modules)}; import mujoco.mjx; print('imported')"], tmp_path)
    assert quiet.returncode == 0, quiet.stderr[-2000:]
    assert quiet.stdout == "imported\n"


def test_a_file_of_uavjax_runs_as_a_script(tmp_path):
    # uavjax/select.py must not shadow the standard library's select (which jax's subprocess imports)
    done = _python([str(ROOT / "uavjax" / "evaluate.py"), "--help"], tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "usage: python -m uavjax.evaluate" in done.stdout and "warp" not in done.stdout


def test_every_cli_answers_bad_input_with_one_line_and_exit_code_2(tmp_path, capsys):
    from uavjax import train
    from uavjax.deploy import export, fly_c_engine
    from uavjax.evaluation import evaluate, pd_tuning, selection
    from uavjax.reporting import report
    from uavjax.sim import wrap

    missing = str(tmp_path / "missing")
    calls = {
        "train --set": (train.main, ["--set", "nope.x=1"]),
        "train --resume --devices": (train.main, ["--resume", missing, "--devices", "2"]),
        "select": (selection.main, [missing]),
        "evaluate": (evaluate.main, [missing]),
        "report": (report.main, [missing]),
        "export": (export.main, [missing]),
        "fly_c_engine": (fly_c_engine.main, [missing + ".npz"]),
        "pd_baseline": (pd_tuning.main, ["--set", "nope.x=1"]),
        "wrap": (wrap.main, [missing + ".xml", str(tmp_path / "out.xml")]),
    }
    for name, (main, argv) in calls.items():
        assert main(argv) == 2, name
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (name, captured.err)


@pytest.mark.slow  # pip builds the wheel (~10 s), then train (PD tuning included), select, evaluate, export, fly
def test_non_editable_install_works_outside_the_checkout(tmp_path):
    source = tmp_path / "source"  # a copy, so the build writes nothing into the checkout; removed after installing
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    for name in ("uavjax", "mjcf"):
        shutil.copytree(ROOT / name, source / name, ignore=shutil.ignore_patterns("__pycache__"))
    python = overlay_venv(tmp_path / "venv")
    installed = pip_install(python, str(source))
    assert installed.returncode == 0, installed.stdout[-2000:] + installed.stderr[-2000:]
    shutil.rmtree(source)
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = outside_env(UAVJAX_COMPILATION_CACHE=str(ROOT / ".pytest_cache" / "xla"))

    def command(*argv: str) -> str:
        done = subprocess.run([str(python.parent / argv[0]), *argv[1:]], cwd=work, env=env, capture_output=True,
                              text=True, timeout=1200)
        assert done.returncode == 0, (argv, done.stdout[-2000:], done.stderr[-2000:])
        assert "warp" not in done.stdout, argv
        return done.stdout

    where = command("python", "-c", "import uavjax.sim.model as m; print(m.__file__, m.packaged_mjcf_dir())").split()
    assert all(pathlib.Path(p).is_relative_to(tmp_path / "venv") for p in where), where
    command("uavjax-train", "--preset", "tiny", "--set", "curriculum.training_type=F", "train.total_env_steps=480",
            "--run-dir", "run", "--no-progress")
    assert (work / "run" / "model.xml").read_bytes() == (ROOT / "mjcf" / "quadrotor.xml").read_bytes()
    assert "chosen agent" in command("uavjax-select", "run", "--episodes", "2")
    command("uavjax-evaluate", "run", "--episodes", "2", "--scenarios", "fixed", "--no-video")
    assert (work / "run" / "evaluation" / "evaluation.json").is_file()
    command("uavjax-export", "run", "--no-onnx")
    flown = command("uavjax-fly-c-engine", "run/export/policy.npz", "--episodes", "2")
    assert "episodes per scenario on the MuJoCo C engine" in flown and "fixed" in flown and "random" in flown
