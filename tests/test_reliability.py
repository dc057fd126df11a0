"""Reliability: diverged episodes stay local, non-finite training stops cleanly, runs are deterministic,
bad input is a one-line error that loses nothing saved, and a checkpoint write killed by SIGKILL
leaves the previous checkpoint loadable."""

from __future__ import annotations

import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks import determinism
from uavjax.training import checkpoint as ckpt
from uavjax import train as train_module
from uavjax.config import Config, ConfigError, override
from uavjax.env.tracking import TrackingEnv
from uavjax.training.learner import make_stage, make_train
from uavjax.presets import preset
from uavjax.training.loop import RunCheckpointer
from uavjax.training.rundir import FORMAT_VERSION, read_metrics
from uavjax.sim.model import ModelError, load_quadrotor

GAINS = [4.0, 0.2]
ROOT = pathlib.Path(__file__).resolve().parents[1]
MJCF = ROOT / "mjcf" / "quadrotor.xml"
TIMING_FIELDS = determinism.TIMING_FIELDS


def _one_line(error) -> str:
    message = str(error)
    assert message and "\n" not in message, repr(message)
    return message


def _tiny():
    """Tiny preset, fixed targets, 6 epochs of 40 transitions (learning starts in epoch 2), a checkpoint each."""
    return override(preset("tiny"), {"curriculum": {"training_type": "F"},
                                     "train": {"total_env_steps": 240, "checkpoint_every_epochs": 1}})


def _run(run_dir: pathlib.Path, config) -> pathlib.Path:
    ckpt.write_json(run_dir / "pd.json", {"tuned_gains": GAINS})
    train_module.train(config, run_dir, progress=False, evaluate=False)
    return run_dir


def _metrics(run_dir):
    return read_metrics(run_dir)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """One finished tiny run (also the first of the determinism pair)."""
    return _run(tmp_path_factory.mktemp("reliability") / "run", _tiny())


# ----------------------------------------------------------------------------- numerical safety


def test_one_diverged_env_resets_alone_and_spares_the_others_and_the_networks():
    config = _tiny()
    env = TrackingEnv(config)
    trainer = make_train(config, env)
    stage = make_stage(config, env, {"fixed": 1.0}, GAINS)
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0), stage)
    physics = state.env_state.pipeline_state
    poisoned = state.replace(env_state=state.env_state.replace(
        pipeline_state=physics.replace(qpos=physics.qpos.at[0].set(jnp.nan))))
    epoch = jax.jit(trainer.epoch)

    def two_epochs(start):  # epoch 1 collects only, epoch 2 also learns from the buffer
        first, metrics_1 = epoch(start, stage)
        second, metrics_2 = epoch(first, stage)
        return jax.device_get((second, metrics_1, metrics_2))

    clean, clean_1, clean_2 = two_epochs(state)
    bad, bad_1, bad_2 = two_epochs(poisoned)
    assert clean_1["episodes_diverged"] == 0 and bad_1["episodes_diverged"] == 1
    assert bad_1["episodes_terminated"] == clean_1["episodes_terminated"] + 1
    assert bad.env_state.info["episode_step"][0] == 2 * config.train.steps_per_epoch - 1  # restarted after step 1
    for tree in (bad.env_state.pipeline_state.qpos, bad.env_state.obs, bad.td3, bad.buffer.data):
        assert all(np.all(np.isfinite(leaf)) for leaf in jax.tree.leaves(tree)
                   if np.issubdtype(np.asarray(leaf).dtype, np.floating))
    # the other envs flew exactly as without the NaN
    np.testing.assert_array_equal(bad.env_state.pipeline_state.qpos[1:], clean.env_state.pipeline_state.qpos[1:])
    np.testing.assert_array_equal(bad.env_state.obs[1:], clean.env_state.obs[1:])
    assert bad_2["updates"] > 0 and np.isfinite(bad_2["td3/critic_loss"]) and np.isfinite(bad_2["td3/actor_param_norm"])


def test_non_finite_loss_stops_training_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    config = _tiny()
    original = train_module.make_stage

    def nan_reward_stage(*args, **kwargs):  # a reward scale gone NaN (a leaf: the compiled epoch is reused)
        stage = original(*args, **kwargs)
        reward = stage.env.reward.replace(weights=stage.env.reward.weights * jnp.nan)
        return stage.replace(env=stage.env.replace(reward=reward))

    monkeypatch.setattr(train_module, "make_stage", nan_reward_stage)
    run_dir = tmp_path / "run"
    ckpt.write_json(run_dir / "pd.json", {"tuned_gains": GAINS})
    with pytest.raises(train_module.TrainingError) as error:
        train_module.train(config, run_dir, progress=False, evaluate=False)
    message = _one_line(error.value)
    assert "non-finite" in message and "td3/critic_loss" in message and "td3/critic_param_norm" in message
    assert "epoch 2" in message and f"{run_dir / 'checkpoints'}/1 kept" in message
    assert ckpt.latest_step(run_dir / "checkpoints") == 1  # the bad epoch 2 was not written
    assert len(_metrics(run_dir)) == 1 and not (run_dir / "pool").exists()
    env = TrackingEnv(config)
    state = jax.jit(make_train(config, env).init)(jax.random.PRNGKey(0), original(config, env, {"fixed": 1.0}, GAINS))
    saved, position, _ = RunCheckpointer(run_dir, config).restore(state)
    assert position.epoch == 1 and len(_metrics(run_dir)) == 1
    assert all(np.all(np.isfinite(leaf)) for leaf in jax.tree.leaves(saved.td3))  # networks good


def test_check_finite_names_each_bad_metric(tmp_path):
    train_module.check_finite({"td3/critic_loss": 1.0, "reward": float("nan")}, 3, tmp_path)  # env metrics: not losses
    with pytest.raises(train_module.TrainingError) as error:
        train_module.check_finite({"td3/critic_loss": float("inf"), "td3/critic_param_norm": float("nan"),
                                   "td3/actor_loss": 0.5}, 3, tmp_path)
    message = _one_line(error.value)
    assert "td3/critic_loss, td3/critic_param_norm" in message and "no checkpoint written yet" in message


def test_nan_learning_rate_is_refused_by_the_config():
    with pytest.raises(ConfigError) as error:
        override(Config(), ["td3.actor_lr=nan"])
    assert "td3.actor_lr" in _one_line(error.value)


# ----------------------------------------------------------------------------- determinism


def test_same_config_and_seed_give_identical_metrics_on_cpu(tiny_run, tmp_path):
    again = _run(tmp_path / "again", _tiny())
    first, second = _metrics(tiny_run), _metrics(again)
    assert len(first) == len(second) == 6
    strip = lambda records: [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in records]  # noqa: E731
    assert strip(first) == strip(second)
    assert first[-1]["updates"] > 0
    comparison = determinism.compare(first, second)  # the GPU tolerance script's own comparison
    assert comparison["identical"] and comparison["epochs"] == 6 and "td3/critic_loss" in comparison["fields"]
    assert "wall_s" not in comparison["fields"]


# ----------------------------------------------------------------------------- bad input


def _edited_mjcf(tmp_path, pattern: str) -> pathlib.Path:
    text, count = re.subn(pattern, "", MJCF.read_text())
    assert count == 1, pattern
    path = tmp_path / "edited.xml"
    path.write_text(text)
    return path


def test_mjcf_without_a_gyro_sensor_still_loads(tmp_path):
    """The flight stack reads state, not sensors: a model without the gyro is a valid plant."""
    path = _edited_mjcf(tmp_path, r'\s*<gyro name="gyro"[^>]*/>')
    assert load_quadrotor(path).layout == "rotors"


def test_mjcf_with_a_rotor_site_but_no_actuator(tmp_path):
    path = _edited_mjcf(tmp_path, r'\s*<general name="thrust2"[^>]*/>')
    with pytest.raises(ModelError) as error:
        load_quadrotor(path)
    message = _one_line(error.value)
    assert "found 3 thrust (thrust1, thrust3, thrust4)" in message and "actuators" in message


def test_truncated_checkpoint_is_a_one_line_error(tmp_path):
    state = {"a": np.arange(50_000.0)}
    ckpt.save_state(tmp_path, 1, state)
    files = sorted((p for p in (tmp_path / "1").rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
    largest = files[-1]
    largest.write_bytes(largest.read_bytes()[: largest.stat().st_size // 2])
    with pytest.raises(ckpt.CheckpointError) as error:
        ckpt.restore_state(tmp_path, state)
    assert "cannot restore checkpoint" in _one_line(error.value)


def _copy_run(source: pathlib.Path, target: pathlib.Path) -> pathlib.Path:
    import shutil

    shutil.copytree(source, target)
    return target


def _snapshot(run_dir: pathlib.Path) -> dict:
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("edit,needles", [
    (lambda saved: saved.update(format_version=99), ["format 99", f"format {FORMAT_VERSION}"]),
    (lambda saved: saved.pop("format_version"), ["format 1", f"format {FORMAT_VERSION}"]),  # runs before named leaves
    (lambda saved: saved["config"]["td3"].update(hidden_layers=[8]), ["unknown config key 'td3.hidden_layers'"]),
    (lambda saved: saved["config"]["td3"].update(hidden_sizes=[8, 8]), ["cannot restore checkpoint"]),
    (lambda saved: saved.pop("config"), ["no saved config"]),
])
def test_resume_refuses_a_run_from_another_format_or_config_and_loses_nothing(tiny_run, tmp_path, capsys, edit,
                                                                              needles):
    run_dir = _copy_run(tiny_run, tmp_path / "copy")
    (run_dir / "summary.json").unlink()  # an unfinished run: --resume of a finished one stops before any check
    saved = json.loads((run_dir / "config.json").read_text())
    edit(saved)
    ckpt.write_json(run_dir / "config.json", saved)
    before = _snapshot(run_dir)
    assert train_module.main(["--resume", str(run_dir), "--no-progress"]) == 2
    message = capsys.readouterr().err.strip().splitlines()[-1]
    for needle in needles:
        assert needle in message, (needle, message)
    assert _snapshot(run_dir) == before  # nothing saved was touched


def test_new_run_writes_the_format_version(tiny_run):
    saved = json.loads((tiny_run / "config.json").read_text())
    assert saved["format_version"] == FORMAT_VERSION and saved["config"]["randomization"]["mass_scale"] == [1, 1]


# ----------------------------------------------------------------------------- crash safety


def test_sigkill_during_a_checkpoint_write_keeps_the_previous_one_loadable(tmp_path):
    from _checkpoint_writer import payload

    directory = tmp_path / "checkpoints"
    environment = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    writer = subprocess.Popen([sys.executable, str(ROOT / "tests" / "_checkpoint_writer.py"), str(directory), "128"],
                              stdout=subprocess.PIPE, text=True, env=environment)
    try:
        for line in writer.stdout:
            if line.startswith("saving 2"):  # checkpoint 1 is complete; 2 (128 MB) is about to be written
                deadline = time.monotonic() + 60
                while not any("tmp" in p.name for p in directory.iterdir()) and time.monotonic() < deadline:
                    time.sleep(0.005)  # kill as soon as orbax's temporary folder of checkpoint 2 exists
                writer.send_signal(signal.SIGKILL)
                break
    finally:
        writer.kill()
        writer.wait()
    assert writer.returncode == -signal.SIGKILL
    leftovers = [p.name for p in directory.iterdir() if "tmp" in p.name]
    assert ckpt.latest_step(directory) == 1, (sorted(p.name for p in directory.iterdir()))
    assert leftovers, "the kill did not land inside the write of checkpoint 2"
    like = payload(0, 128)
    step, restored = ckpt.restore_state(directory, like)
    assert step == 1 and all(np.all(v == 1) for v in restored.values())
    # the run goes on: the next save succeeds beside the leftover and becomes the newest
    ckpt.save_state(directory, 2, payload(2, 1) | {k: np.full_like(v, 2) for k, v in like.items()})
    step, restored = ckpt.restore_state(directory, like)
    assert step == 2 and all(np.all(v == 2) for v in restored.values())


def test_existing_run_dir_without_resume_or_overwrite_loses_nothing(tiny_run, tmp_path, capsys):
    run_dir = _copy_run(tiny_run, tmp_path / "copy")
    before = _snapshot(run_dir)
    assert train_module.main(["--preset", "tiny", "--run-dir", str(run_dir), "--no-progress"]) == 2
    assert "--overwrite" in _one_line(capsys.readouterr().err.strip())
    assert _snapshot(run_dir) == before


def test_resume_beside_a_leftover_of_a_killed_checkpoint_write(tiny_run, tmp_path):
    run_dir = _copy_run(tiny_run, tmp_path / "copy")
    (run_dir / "summary.json").unlink()  # killed after the last checkpoint, before the summary
    leftover = run_dir / "checkpoints" / "7.orbax-checkpoint-tmp" / "default.orbax-checkpoint-tmp"
    leftover.mkdir(parents=True)
    (leftover / "partial").write_bytes(b"\x00" * 100)
    assert ckpt.latest_step(run_dir / "checkpoints") == 6
    summary = train_module.train(_tiny(), run_dir, resume=True, progress=False, evaluate=False)
    assert summary["env_steps"] == 240 and ckpt.latest_step(run_dir / "checkpoints") == 6
