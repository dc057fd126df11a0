"""Data-parallel training and selection on 4 fake CPU devices equal the 1-device results.

XLA_FLAGS=--xla_force_host_platform_device_count=4 must be set before jax is imported, so the
4-device work runs in a subprocess (tests/_multi_device_check.py), which writes what it measured.
Tolerance: every compared metric of every epoch within 1e-3 relative (seen: <= 2e-5, float
reduction order only); selection scores within 1e-5 absolute; a resumed 4-device run bit-equal.
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import pytest

from uavjax.training import sharding
from uavjax import train as train_module
from uavjax.config import ConfigError, override
from uavjax.presets import preset

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "tests" / "_multi_device_check.py"


def run_parts(tmp_path, *parts) -> dict:
    """Runs the check script's parts on 4 fake devices; returns its JSON."""
    out = tmp_path / "result.json"
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = subprocess.run([sys.executable, str(SCRIPT), str(out), *parts], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["devices"] == 4
    return result


def test_sizes_must_divide_over_the_devices():
    config = override(preset("tiny"), ["train.num_envs=6", "train.devices=4"])
    with pytest.raises(ConfigError) as error:
        sharding.check_sizes(config, 4)
    message = str(error.value)
    assert "train.num_envs=6" in message and "4 devices" in message and "\n" not in message
    with pytest.raises(ConfigError, match="td3.batch_size=30"):
        sharding.check_sizes(override(preset("tiny"), ["td3.batch_size=30"]), 4)
    sharding.check_sizes(preset("tiny"), 4)  # 4 envs, batch 32, buffer 4096
    with pytest.raises(ConfigError, match="train.devices"):
        override(preset("tiny"), ["train.devices=-1"])


def test_refinement_episodes_must_divide_over_its_devices(monkeypatch):
    monkeypatch.setattr(sharding, "device_count", lambda requested: 4)  # as if 4 were present
    with pytest.raises(ConfigError) as error:
        sharding.refine_mesh(override(preset("tiny"), ["refine.episodes=6", "refine.devices=0"]))
    assert "refine.episodes=6" in str(error.value) and "refine.devices=0" in str(error.value)
    with pytest.raises(ConfigError, match="refine.reference_episodes=10"):
        sharding.refine_mesh(override(preset("tiny"), ["refine.episodes=8", "refine.reference_episodes=10"]))


def test_more_devices_than_present_is_a_one_line_error(tmp_path, capsys):
    code = train_module.main(["--preset", "tiny", "--no-progress", "--run-dir", str(tmp_path / "run"),
                              "--set", "train.devices=64"])
    assert code == 2
    message = capsys.readouterr().err.strip()
    assert "train.devices=64" in message and "\n" not in message


def test_one_and_four_devices_agree_in_training_selection_and_refinement(tmp_path):
    result = run_parts(tmp_path, "sizes", "train", "select", "refine")
    sizes = result["sizes"]
    assert sizes["code"] == 2 and "train.num_envs=6" in sizes["message"] and "4 devices" in sizes["message"]

    train = result["train"]
    assert train["epochs"] == 8
    for name, difference in train["difference"].items():
        assert difference < 1e-3, (name, difference)
    one, four = train["layout"]["1"], train["layout"]["4"]
    assert (one["env_obs"], one["buffer_obs"]) == (1, 1)
    assert (four["env_obs"], four["buffer_obs"]) == (4, 4)  # really split: 1 of 4 envs, 1024 of 4096 slots each
    assert (four["env_obs_shard_rows"], four["buffer_obs_shard_rows"]) == (1, 1024)
    assert four["actor_replicated"] and one["actor_replicated"]

    select = result["select"]
    assert select["agents"] == 7  # padded to 8 on 4 devices, the padding dropped
    for name, difference in select["difference"].items():
        assert difference < 1e-5, (name, difference)

    refine = result["refine"]  # the refinement's episodes split over the devices: the same steps
    assert (refine["mesh_devices_one"], refine["mesh_devices"]) == (1, 4)  # the meshes the two runs refined on
    assert len(refine["losses"]) == 2 and refine["losses"][0] > 0
    assert refine["loss_difference"] < 1e-5 and refine["actor_difference"] < 1e-5, refine


@pytest.mark.slow
def test_resume_on_four_devices_matches_uninterrupted(tmp_path):
    resume = run_parts(tmp_path, "resume")["resume"]
    assert resume["saved_at"] == 5
    assert all(difference == 0.0 for difference in resume["difference"].values()), resume["difference"]
    assert resume["pool_difference"] == 0.0
