"""The run-directory reader: format version, and one-line errors naming the file for missing or corrupt files;
checkpoints restore by field name (two fields of equal shape cannot swap)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uavjax.presets import preset
from uavjax.training import checkpoint as ckpt
from uavjax.training.rundir import FORMAT_VERSION, RunDir, read_metrics, truncate_metrics, write_run_config


def _one_line(error) -> str:
    message = str(error.value)
    assert message and "\n" not in message, repr(message)
    return message


@pytest.fixture
def run_dir(tmp_path):
    path = tmp_path / "run"
    write_run_config(path, preset("tiny"), "FM-multistage-exp")
    return path


@pytest.mark.parametrize("content,needle", [
    ("{}", "holds no saved config"), ("[]", "holds no saved config"), ("", "corrupt JSON"),
    ('{"format_version": 1, "config": {}}', "format 1"),
])
def test_bad_config_json_is_one_line_naming_the_file(tmp_path, content, needle):
    (tmp_path / "config.json").write_text(content)
    with pytest.raises(ckpt.CheckpointError) as error:
        RunDir(tmp_path)
    message = _one_line(error)
    assert needle in message and ("config.json" in message or f"format {FORMAT_VERSION}" in message), message


def test_missing_and_file_run_dirs(tmp_path):
    with pytest.raises(ckpt.CheckpointError) as error:
        RunDir(tmp_path / "nothing")
    assert "config.json" in _one_line(error)
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(ckpt.CheckpointError) as error:
        RunDir(tmp_path / "a_file")
    assert "is a file" in _one_line(error)


@pytest.mark.parametrize("content", ["", "{}", '{"tuned_gains": [1.0]}', '{"tuned_gains": [1.0, NaN]}', "[1, 2]"])
def test_bad_pd_json(run_dir, content):
    (run_dir / "pd.json").write_text(content)
    with pytest.raises(ckpt.CheckpointError) as error:
        RunDir(run_dir).pd_gains()
    assert "pd.json" in _one_line(error)


def test_metrics_empty_corrupt_and_torn(run_dir):
    path = run_dir / "metrics.jsonl"
    path.write_text("")
    with pytest.raises(ckpt.CheckpointError) as error:
        RunDir(run_dir).metrics()
    assert "metrics.jsonl" in _one_line(error)
    path.write_text('{"epoch": 1}\n{"epo\n{"epoch": 3}\n')
    with pytest.raises(ckpt.CheckpointError) as error:
        read_metrics(run_dir)
    assert "corrupt line 2" in _one_line(error) and "metrics.jsonl" in str(error.value)
    path.write_text('{"epoch": 1}\n{"epoch": 2}\n{"epoch": 3}\n{"epo')  # torn by a kill: left out, then cut
    assert [r["epoch"] for r in read_metrics(run_dir)] == [1, 2, 3]
    truncate_metrics(run_dir, 2)
    assert path.read_text() == '{"epoch": 1}\n{"epoch": 2}\n'


def test_missing_and_inconsistent_pool(run_dir):
    with pytest.raises(ckpt.CheckpointError) as error:
        RunDir(run_dir).pool()
    assert "no agent pool" in _one_line(error)
    actor = {"params": {"w": np.ones((2, 3), np.float32)}}
    ckpt.save_pool(run_dir, 1, [actor, actor], [{"stage": 1, "epoch": 2}, {"stage": 1, "epoch": 4}])
    assert len(RunDir(run_dir).pool()[1]) == 2
    pool_json = run_dir / "pool" / "stage1" / "pool.json"
    pool_json.write_text(json.dumps({"stage": 1, "agents": [{"stage": 1, "epoch": 2}]}))
    with pytest.raises(ckpt.CheckpointError) as error:
        RunDir(run_dir).pool()
    assert "pool.json" in _one_line(error)


def test_checkpoint_leaves_restore_by_name_not_position(tmp_path):
    saved = {"a": np.zeros(3, np.float32), "b": np.ones(3, np.float32), "reward/x": np.full(2, 7.0)}
    ckpt.save_state(tmp_path, 1, saved, meta={"note": "x"})
    like = {"reward/x": np.zeros(2), "b": np.zeros(3, np.float32), "a": np.zeros(3, np.float32)}  # other order
    _, restored = ckpt.restore_state(tmp_path, like)
    assert restored["a"].sum() == 0 and restored["b"].sum() == 3 and restored["reward/x"][0] == 7
    assert ckpt.restore_meta(tmp_path)[1] == {"note": "x"}
    with pytest.raises(ckpt.CheckpointError) as error:
        ckpt.restore_state(tmp_path, {"c": np.zeros(3, np.float32)})
    assert "has no field c" in _one_line(error)
