"""Every file the project reads, damaged by hand: one `error: <file>: <what>` line and exit code 2, or the right result.

The files are built from small arrays (no training): a policy.npz, metrics.jsonl, selection.json
and checkpoints; plus Ctrl-C at the moments a command used to print a traceback or exit 0.
"""

import json
import os
import pathlib
import signal
import subprocess
import sys

import numpy as np
import pytest

from uavjax import cli
from uavjax.config import ConfigError, override, to_dict
from uavjax.deploy import export
from uavjax.deploy import fly_c_engine
from uavjax.deploy.numpy_policy import PolicyFileError, load_policy
from uavjax.memory import MEMORY_OVERRIDE, RUNTIME_BYTES, available_memory, check_memory, train_parts
from uavjax.presets import PRESETS, build_config, preset
from uavjax.reporting import report
from uavjax.training import checkpoint as ckpt
from uavjax.training.run_state import missing_parts, warn_if_unfinished
from uavjax.training.rundir import RunDir, pool_fingerprint, write_run_config

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _error_line(capsys, path=None) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    if path is not None:
        assert err[0].startswith(f"error: {path}: "), err
    return err[0]


# ----------------------------------------------------------------------------- policy.npz


def _policy_arrays(config=None) -> dict:
    rng = np.random.default_rng(0)
    metadata = {"action": {"max_speed_m_s": 1.0, "size": 2, "squash": "tanh"}, "observation": {"size": 13},
                "config": to_dict(config or preset("tiny")), "source": {"agent": 0}}
    return {"kernel_0": rng.normal(size=(13, 4)).astype(np.float32), "bias_0": np.zeros(4, np.float32),
            "kernel_1": rng.normal(size=(4, 2)).astype(np.float32), "bias_1": np.zeros(2, np.float32),
            "metadata": np.asarray(json.dumps(metadata))}


def _write_policy(path: pathlib.Path, **changes) -> pathlib.Path:
    arrays = {k: v for k, v in {**_policy_arrays(), **changes}.items() if v is not None}
    np.savez(path, **arrays)
    return path


def _flip_a_weight_byte(path: pathlib.Path) -> None:
    data = bytearray(path.read_bytes())
    where = data.find(_policy_arrays()["kernel_0"].tobytes())
    assert where > 0
    data[where + 7] ^= 0x10  # one bit of kernel_0's stored bytes: its CRC no longer matches
    path.write_bytes(bytes(data))


def test_a_valid_hand_made_policy_loads_and_acts(tmp_path):
    policy = load_policy(_write_policy(tmp_path / "policy.npz"))
    action = policy(np.zeros((3, 13), np.float32))
    assert action.shape == (3, 2) and np.all(np.abs(action) <= 1)


@pytest.mark.parametrize("damage,needle", [
    (lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]), "not a readable policy archive"),
    (_flip_a_weight_byte, "not a readable policy archive"),
    (lambda p: p.write_text("kernel_0 = [1, 2, 3]\n"), "not a readable policy archive"),
    (lambda p: np.save(open(p, "wb"), np.zeros(3)), "a single array"),
    (lambda p: _write_policy(p, kernel_1=np.full((4, 2), np.nan, np.float32)), "kernel_1 holds non-finite"),
    (lambda p: _write_policy(p, metadata=None), "no 'metadata' entry"),
    (lambda p: _write_policy(p, metadata=np.asarray("{not json")), "'metadata' is not JSON"),
    (lambda p: _write_policy(p, metadata=np.asarray("{}")), "action.max_speed_m_s"),
    (lambda p: _write_policy(p, kernel_0=np.zeros((12, 4), np.float32)), "kernel_0 (12, 4)"),
    (lambda p: _write_policy(p, bias_1=None), "missing bias_1"),
    (lambda p: _write_policy(p, metadata=np.asarray(json.dumps({"action": {"max_speed_m_s": 1.0}}))),
     "metadata has no run config"),
])
def test_a_damaged_policy_is_one_line_naming_the_file(tmp_path, capsys, damage, needle):
    path = tmp_path / "policy.npz"
    _write_policy(path)
    damage(path)
    assert fly_c_engine.main([str(path), "--episodes", "1", "--scenario", "fixed"]) == 2
    assert needle in _error_line(capsys, path)


def test_a_missing_policy_and_a_folder(tmp_path):
    with pytest.raises(PolicyFileError, match="no such file"):
        load_policy(tmp_path / "none.npz")
    with pytest.raises(PolicyFileError, match="a folder"):
        load_policy(tmp_path)


# ----------------------------------------------------------------------------- run directory files


def _run(tmp_path: pathlib.Path, epochs: int = 20, checkpoint: int | None = 20, finished: bool = True,
         agents: int = 3, config=None) -> pathlib.Path:
    """A run directory by hand: config, metrics of `epochs` epochs, a checkpoint, a pool of `agents` snapshots."""
    run = tmp_path / "run"
    write_run_config(run, config or preset("tiny"), "tiny")
    (run / "metrics.jsonl").write_text("".join(json.dumps({"epoch": e, "env_steps": 40 * e}) + "\n"
                                               for e in range(1, epochs + 1)))
    if checkpoint is not None:
        ckpt.save_state(run / "checkpoints", checkpoint, {"a": np.zeros(2)})
    actor = {"params": {"MLP_0": {"Dense_0": {"kernel": np.ones((13, 2), np.float32), "bias": np.zeros(2, np.float32)}}}}
    ckpt.save_pool(run, 1, [actor] * agents, [{"stage": 1, "epoch": 2 * i + 2, "env_steps": 80 * i} for i in range(agents)])
    if finished:
        ckpt.write_json(run / "summary.json", {"env_steps": 800})
    return run


def test_metrics_cut_mid_line_or_short_of_the_checkpoints_is_damaged(tmp_path, capsys):
    run = _run(tmp_path)
    path = run / "metrics.jsonl"
    lines = path.read_text().splitlines(True)
    path.write_text("".join(lines[:5]) + lines[5][:7])  # the case: cut in line 6 of 20
    assert report.main([str(run), "--no-video"]) == 2
    line = _error_line(capsys, path)
    assert "epochs 1..5" in line and "epoch 20" in line and "cut mid-record" in line
    path.write_text("".join(lines) + '{"epo')  # torn after every epoch, in a finished run
    with pytest.raises(ckpt.CheckpointError, match="cut mid-record in a finished run"):
        RunDir(run).metrics()
    path.write_text("".join(lines[:3] + lines[4:]))  # an epoch missing in the middle
    with pytest.raises(ckpt.CheckpointError, match="position 4 is epoch 5"):
        RunDir(run).metrics()


def test_a_binary_line_in_metrics_names_file_and_line(tmp_path, capsys):
    run = _run(tmp_path)
    path = run / "metrics.jsonl"
    lines = path.read_bytes().splitlines(True)
    path.write_bytes(b"".join(lines[:2]) + b"\xff\xfe\x00binary\n" + b"".join(lines[3:]))
    assert report.main([str(run), "--no-video"]) == 2
    assert "line 3 is not UTF-8" in _error_line(capsys, path)


def test_a_torn_last_line_of_an_unfinished_run_is_left_out(tmp_path):
    run = _run(tmp_path, epochs=12, checkpoint=10, finished=False)
    with (run / "metrics.jsonl").open("a") as handle:
        handle.write('{"epoch": 13, "env_')
    assert [r["epoch"] for r in RunDir(run).metrics()] == list(range(1, 13))


@pytest.mark.parametrize("chosen,needle", [(999, "chooses agent 999, the pool of"), ("abc", "must be a pool index"),
                                           (True, "must be a pool index"), (1.5, "must be a pool index")])
def test_a_selection_of_no_pool_agent_is_one_line(tmp_path, capsys, chosen, needle):
    run = _run(tmp_path)
    ckpt.write_json(run / "selection.json", {"chosen": chosen, "pool": pool_fingerprint(run)})
    assert export.main([str(run), "--no-onnx"]) == 2
    assert needle in _error_line(capsys, run / "selection.json")
    assert not (run / "export").exists()


def test_a_selection_made_for_another_pool_is_redone(tmp_path, monkeypatch, capsys):
    run = _run(tmp_path)
    ckpt.write_json(run / "selection.json", {"chosen": 1, "pool": pool_fingerprint(run)})
    assert RunDir(run).selection_is_current()
    ckpt.save_pool(run, 2, [{"w": np.zeros(2)}], [{"stage": 2, "stage_name": "refine", "epoch": 20}])  # refined later
    assert not RunDir(run).selection_is_current()
    from uavjax.evaluation import selection

    redone = []
    monkeypatch.setattr(selection, "select", lambda path, episodes=None: redone.append(path) or ckpt.write_json(
        run / "selection.json", {"chosen": 3, "pool": pool_fingerprint(run)}))
    assert selection.ensure_selection(run)["chosen"] == 3 and redone == [run]
    assert "made for a pool of 3 agents, the pool now has 4" in capsys.readouterr().out


def test_an_unfinished_run_says_what_is_missing(tmp_path, capsys):
    run = _run(tmp_path, epochs=12, checkpoint=10, finished=False)
    assert missing_parts(RunDir(run))[0] == "TD3 epochs 11..20 (newest checkpoint: epoch 10)"
    assert warn_if_unfinished(RunDir(run))
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is unfinished" in err[0] and f"--resume {run}" in err[0]
    refining = override(preset("tiny"), {"refine": {"iterations": 40}})
    run = _run(tmp_path / "refining", checkpoint=20, finished=False, config=refining)
    assert missing_parts(RunDir(run)) == ["the refinement (0 of 2 snapshots in the pool)",
                                          "the final comparison (summary.json)"]
    assert missing_parts(RunDir(_run(tmp_path / "done"))) == []


# ----------------------------------------------------------------------------- checkpoints


def _truncate_largest(step_dir: pathlib.Path) -> None:
    largest = max((p for p in step_dir.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
    largest.write_bytes(largest.read_bytes()[: largest.stat().st_size // 2])


def test_a_damaged_newest_checkpoint_falls_back_to_the_newest_intact_one(tmp_path):
    like = {"a": np.zeros(20_000)}
    noise = np.random.default_rng(0).normal(size=20_000)  # incompressible: the data file is the largest
    for step in (1, 2, 3):
        ckpt.save_state(tmp_path, step, {"a": noise + step})
    _truncate_largest(tmp_path / "3")
    said = []
    step, restored = ckpt.restore_newest_intact(tmp_path, lambda s: ckpt.restore_state(tmp_path, like, s)[1], said.append)
    assert step == 2 and np.all(restored["a"] == noise + 2)
    assert len(said) == 2 and f"{tmp_path}/3" in said[0] and "newest intact" in said[1]
    _truncate_largest(tmp_path / "2")
    _truncate_largest(tmp_path / "1")
    with pytest.raises(ckpt.CheckpointDamaged, match="every checkpoint"):
        ckpt.restore_newest_intact(tmp_path, lambda s: ckpt.restore_state(tmp_path, like, s), said.append)


def test_a_checkpoint_of_another_config_is_refused_not_skipped(tmp_path):
    for step in (1, 2):
        ckpt.save_state(tmp_path, step, {"a": np.zeros(4)})
    with pytest.raises(ckpt.CheckpointError, match="has shape") as error:
        ckpt.restore_newest_intact(tmp_path, lambda s: ckpt.restore_state(tmp_path, {"a": np.zeros(5)}, s))
    assert not isinstance(error.value, ckpt.CheckpointDamaged)


# ----------------------------------------------------------------------------- Ctrl-C


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the swallowed interrupt, shown
def test_a_ctrl_c_swallowed_inside_a_callback_is_still_exit_130(capsys):
    class Callback:  # Python runs a __del__ from C: an exception raised in it is printed, not propagated
        def __del__(self):
            os.kill(os.getpid(), signal.SIGINT)
            sum(range(1000))  # the handler runs here, inside the callback

    finished = []

    def body(args):
        Callback()
        finished.append(True)
        return 0

    assert cli.run(cli.Parser("prog"), body, []) == 130
    assert finished == [True]  # the body went on: only the recorded interrupt stops it
    assert capsys.readouterr().err.strip().splitlines()[-1] == "interrupted (Ctrl-C)"


def test_ctrl_c_while_the_command_imports_is_one_line_and_130():
    """A real SIGINT sent while `uavjax.select` imports jax (its module's imports), not a 35-line traceback."""
    code = ("import importlib.abc, os, signal, sys\n"
            "class Trip(importlib.abc.MetaPathFinder):\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name == 'jax':\n"
            "            os.kill(os.getpid(), signal.SIGINT)\n"
            "sys.meta_path.insert(0, Trip())\n"
            "from uavjax.select import main\n"
            "sys.exit(main(['nowhere']))\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 130, done.stderr
    assert done.stderr.strip().splitlines() == ["interrupted (Ctrl-C)"]


def test_ctrl_c_during_the_gain_tuning_says_how_to_resume(tmp_path, monkeypatch, capsys):
    from uavjax import train as train_module

    def ctrl_c(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)
        sum(range(1000))

    monkeypatch.setattr(train_module, "tune_pd", ctrl_c)
    run_dir = tmp_path / "run"
    assert train_module.main(["--preset", "tiny", "--run-dir", str(run_dir), "--no-progress"]) == 130
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last == (f"interrupted: during the tuning of the baselines, PD and prior gains; continue with "
                    f"python -m uavjax.train --resume {run_dir}")


# ----------------------------------------------------------------------------- memory preflight


@pytest.mark.parametrize("changes,needles", [
    (["td3.buffer_size=1e8"], ["the largest part is the replay buffer", "td3.buffer_size at most"]),
    ([f"td3.hidden_sizes={','.join(['4096'] * 8)}"], ["networks, optimiser states and agent pool",
                                                       "td3.hidden_sizes (width) at most"]),
    (["train.num_envs=1048576", "td3.buffer_size=1048576"], ["env batch", "train.num_envs at most"]),
])
def test_a_run_too_big_for_the_machine_is_refused_before_anything_is_written(tmp_path, monkeypatch, capsys, changes,
                                                                             needles):
    from uavjax import train as train_module

    monkeypatch.setenv(MEMORY_OVERRIDE, "4e9")  # a 4 GB machine
    run_dir = tmp_path / "run"
    assert train_module.main(["--preset", "tiny", "--run-dir", str(run_dir), "--no-progress", "--set", *changes]) == 2
    line = _error_line(capsys)
    assert all(needle in line for needle in needles) and "UAVJAX_MEMORY_BYTES has 4 GB" in line, line
    assert not run_dir.exists()


def test_the_largest_value_said_to_fit_fits_and_one_more_does_not():
    config = build_config("cpu", None, [f"td3.hidden_sizes={','.join(['4096'] * 8)}"])
    parts = train_parts(config)
    with pytest.raises(ConfigError) as error:
        check_memory(parts, "the run", (8e9, "RAM"))
    networks = max(parts, key=lambda part: part.bytes)
    width = int(str(error.value).rsplit("at most ", 1)[1].split()[0])
    rest = RUNTIME_BYTES + sum(part.bytes for part in parts) - networks.bytes
    assert rest + networks.bytes_of(width) <= 8e9 < rest + networks.bytes_of(width + 1)


def test_every_preset_fits_a_4_gb_machine_and_the_machine_has_memory():
    for name in PRESETS:
        assert check_memory(train_parts(build_config(name, None, [])), name, (4e9, "RAM")) < 4e9
    assert available_memory()[0] > 0


def test_an_evaluation_of_too_many_episodes_is_refused_before_selecting(tmp_path, monkeypatch, capsys):
    from uavjax.evaluation import evaluate

    run = _run(tmp_path)
    monkeypatch.setenv(MEMORY_OVERRIDE, "23e9")  # the 23 GB host
    assert evaluate.main([str(run), "--episodes", "600000", "--no-video"]) == 2
    line = _error_line(capsys)
    assert "evaluation traces (7 controllers x 5 scenarios)" in line and "--episodes at most" in line, line
    assert not (run / "selection.json").exists() and not (run / "evaluation").exists()


# ----------------------------------------------------------------------------- output paths


def test_output_paths_are_checked_before_the_work(tmp_path, capsys):
    from uavjax import train as train_module
    from uavjax.evaluation import evaluate

    run = _run(tmp_path)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert export.main([str(run), "--no-onnx", "--out", str(blocker / "export")]) == 2
    assert "--out cannot be made: " in _error_line(capsys, blocker / "export")
    assert evaluate.main([str(run), "--out", str(blocker), "--no-video"]) == 2
    assert "--out is a file, not a folder" in _error_line(capsys, blocker)
    assert not (run / "selection.json").exists()  # refused before selecting
    policy = _write_policy(tmp_path / "policy.npz")
    assert fly_c_engine.main([str(policy), "--json", str(tmp_path), "--episodes", "1"]) == 2
    assert "--json is a folder" in _error_line(capsys, tmp_path)
    assert train_module.main(["--preset", "tiny", "--run-dir", str(blocker / "run"), "--no-progress"]) == 2
    assert "--run-dir cannot be made" in _error_line(capsys, blocker / "run")


def test_a_failed_write_names_the_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    def full_disk(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full_disk)
    with pytest.raises(OSError, match="summary.json: cannot write it: No space left on device"):
        ckpt.write_json(tmp_path / "summary.json", {"a": 1})
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- MJCF and CSV parsing


def test_an_mjcf_parse_error_names_the_file_and_line(tmp_path, capsys):
    from uavjax.sim.model import ModelError, load_quadrotor
    from uavjax.sim.wrap import main as wrap_main

    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco>\n<worldbody>\n<body name='a'>\n</worldbody>\n</mujoco>\n")
    with pytest.raises(ModelError, match=r"bad.xml: XML parse error .* Line number=3"):
        load_quadrotor(bad)
    assert wrap_main([str(bad), str(tmp_path / "out.xml")]) == 2
    line = _error_line(capsys)
    assert str(bad) in line and "Line number=3" in line and "XMLElement name=body" in line, line
    nan_mass = tmp_path / "nan_mass.xml"
    nan_mass.write_text((ROOT / "mjcf" / "quadrotor.xml").read_text().replace('<freejoint', '<inertial pos="0 0 0" '
                                                                              'mass="nan" diaginertia="1 1 1"/><freejoint', 1))
    assert wrap_main([str(nan_mass), str(tmp_path / "out.xml")]) == 2
    line = _error_line(capsys)
    assert str(nan_mass) in line and "mass" in line.lower(), line
    assert wrap_main([str(ROOT / "mjcf" / "quadrotor.xml"), str(tmp_path / "new" / "out.xml")]) == 0  # folder made
    assert (tmp_path / "new" / "out.xml").is_file()


def test_a_csv_with_a_byte_order_mark_and_windows_line_ends_is_read(tmp_path):
    from uavjax.env.target_paths import load_trajectory_csv

    path = tmp_path / "path.csv"
    path.write_bytes(b"\xef\xbb\xbft,y,z\r\n0,0.1,0.2\r\n1,0.3,0.4\r\n")
    times, yz = load_trajectory_csv(path)
    assert times.tolist() == [0.0, 1.0]
    np.testing.assert_allclose(yz, [[0.1, 0.2], [0.3, 0.4]], rtol=1e-6)
