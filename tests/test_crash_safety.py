"""Run directories survive Ctrl-C and kills: a real `python -m uavjax.train --preset tiny` is signalled at
known moments (mid-epoch, inside a checkpoint write, between a checkpoint and its pool), then resumed;
metrics and pool must equal the uninterrupted run's (slow: each starts and compiles a trainer process; the
default suite's real-SIGINT case is tests/test_train.py's in-process one). Also: the run lock, and --resume
of a finished run."""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys

import jax
import numpy as np
import pytest

from uavjax import train as train_module
from uavjax.presets import preset
from uavjax.training import checkpoint as ckpt
from uavjax.training.rundir import RunDir, read_metrics, write_run_config

ROOT = pathlib.Path(__file__).resolve().parents[1]
TIMING_FIELDS = ("wall_s", "env_steps_per_s")
CACHE = os.environ.get("UAVJAX_TEST_CACHE", str(ROOT / ".pytest_cache" / "xla"))


def _environment() -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
            "UAVJAX_COMPILATION_CACHE": CACHE}


def _snapshot(run_dir: pathlib.Path) -> dict:
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted tiny run (what `python -m uavjax.train --preset tiny` trains), in this process."""
    run_dir = tmp_path_factory.mktemp("crash") / "reference"
    train_module.train(preset("tiny"), run_dir, progress=False)
    return run_dir


def _interrupt(run_dir: pathlib.Path, how: signal.Signals, marker: str) -> int:
    """Starts the marked trainer, sends `how` right after stdout line `marker`, returns its exit code."""
    command = [sys.executable, str(ROOT / "tests" / "_marked_train.py"), "--preset", "tiny", "--no-progress",
               "--run-dir", str(run_dir)]
    trainer = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                               env=_environment())
    seen = []
    try:
        for line in trainer.stdout:
            seen.append(line.strip())
            if line.strip() == marker:
                trainer.send_signal(how)
                break
        trainer.wait(timeout=300)
    finally:
        trainer.kill()
        trainer.wait()
    assert marker in seen, f"{marker!r} never printed: {seen[-5:]}"
    return trainer.returncode


def _assert_same_run(reference: pathlib.Path, resumed: pathlib.Path) -> None:
    a, b = read_metrics(reference), read_metrics(resumed)
    assert [r["epoch"] for r in b] == [r["epoch"] for r in a] == list(range(1, len(a) + 1))
    for ra, rb in zip(a, b):
        for name in ra:
            if name not in TIMING_FIELDS and name != "stage":
                assert ra[name] == pytest.approx(rb[name], rel=1e-5, abs=1e-6), (ra["epoch"], name)
    pool_a, info_a = RunDir(reference).pool()
    pool_b, info_b = RunDir(resumed).pool()
    assert info_a == info_b
    for x, y in zip(jax.tree.leaves(pool_a), jax.tree.leaves(pool_b)):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
    assert RunDir(resumed).summary()["env_steps"] == RunDir(reference).summary()["env_steps"]


def _kill_and_resume(reference, tmp_path, how, marker, code):
    run_dir = tmp_path / "run"
    assert _interrupt(run_dir, how, marker) == code
    assert not (run_dir / "summary.json").exists()
    assert train_module.main(["--resume", str(run_dir), "--no-progress"]) == 0
    _assert_same_run(reference, run_dir)
    return run_dir


@pytest.mark.slow  # ~1 min on an idle 2-core CPU (a fresh trainer process compiles), 5 min under load
def test_sigkill_between_a_checkpoint_and_its_pool_loses_no_snapshot(reference, tmp_path):
    """The kill of issue 16 (pool written after the checkpoint): the checkpoint carries the pool."""
    _kill_and_resume(reference, tmp_path, signal.SIGKILL, "begin pool 2", -signal.SIGKILL)


@pytest.mark.slow
@pytest.mark.parametrize("how,marker,code", [
    (signal.SIGINT, "epoch 7", 130),  # mid-run: the epoch in flight finishes and is checkpointed
    (signal.SIGINT, "begin checkpoint 2", 130),  # inside the write of checkpoint 2 (epoch 10)
    (signal.SIGKILL, "begin checkpoint 1", -signal.SIGKILL),  # inside the first checkpoint write
    (signal.SIGKILL, "epoch 13", -signal.SIGKILL),  # between checkpoints: metrics of 11..13 dropped on resume
])
def test_signal_then_resume_equals_the_uninterrupted_run(reference, tmp_path, how, marker, code):
    _kill_and_resume(reference, tmp_path, how, marker, code)


def test_resume_of_a_finished_run_says_so_and_changes_nothing(tmp_path, capsys):
    run_dir = tmp_path / "finished"
    write_run_config(run_dir, preset("tiny"), "F-exp")
    ckpt.write_json(run_dir / "summary.json", {"env_steps": 800})
    before = _snapshot(run_dir)
    assert train_module.main(["--resume", str(run_dir), "--no-progress"]) == 0
    assert "finished already" in capsys.readouterr().out
    assert _snapshot(run_dir) == before
    with pytest.raises(ckpt.CheckpointError, match="finished already"):
        train_module.train(preset("tiny"), run_dir, resume=True, progress=False)
    assert _snapshot(run_dir) == before


def _hold_lock(run_dir: pathlib.Path) -> subprocess.Popen:
    code = ("import sys, time\nfrom uavjax.training.rundir import RunLock\n"
            f"with RunLock({str(run_dir)!r}):\n    print('locked', flush=True)\n    time.sleep(120)\n")
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=_environment())
    assert holder.stdout.readline().strip() == "locked"
    return holder


def test_a_second_trainer_and_an_overwrite_of_a_live_run_are_refused(tmp_path, capsys):
    run_dir = tmp_path / "live"
    write_run_config(run_dir, preset("tiny"), "F-exp")
    ckpt.write_json(run_dir / "pd.json", {"tuned_gains": [4.0, 0.2]})
    holder = _hold_lock(run_dir)
    try:
        before = _snapshot(run_dir)
        for argv in (["--resume", str(run_dir)], ["--preset", "tiny", "--run-dir", str(run_dir), "--overwrite"]):
            assert train_module.main(argv + ["--no-progress"]) == 2
            message = capsys.readouterr().err.strip()
            assert f"in use by another trainer (pid {holder.pid})" in message and "\n" not in message, message
            assert _snapshot(run_dir) == before
    finally:
        holder.kill()
        holder.wait()
