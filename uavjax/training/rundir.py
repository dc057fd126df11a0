"""The one reader of a run directory (RunDir), its format version, and the trainer's exclusive lock.

Every consumer (train --resume, select, evaluate, report, export, the experiment scripts) opens a
run through RunDir, which checks config.json's format version first; a missing or corrupt file
(config.json, pd.json, metrics.jsonl, pool, checkpoint, selection.json) is a one-line
CheckpointError naming the file. Layout (also in the README):

    config.json            the full Config, the uavjax version and run-directory format that wrote it
    model.xml              a copy of the MJCF the run was trained on (what its readers load)
    metrics.jsonl          one line per epoch (epochs after the newest checkpoint are dropped on resume)
    checkpoints/<epoch>/   full training state by field name + position + the agent pool so far (orbax, atomic)
    pool/stage<k>/         stacked actor snapshots of stage k (orbax) + pool.json, published from each checkpoint
    pd.json                the tuned PD gains and their search
    summary.json           final evaluation (RL vs PD); its presence marks the run finished
    lock                   pid of the trainer holding the run's exclusive lock (fcntl)
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import pathlib
from typing import Any

import numpy as np

import uavjax
from uavjax.config import Config, ConfigError, from_dict, override, to_dict
from uavjax.sim.model import copy_mjcf_into, run_mjcf
from uavjax.training.checkpoint import CheckpointError, latest_step, load_pool, read_json, write_json

FORMAT_VERSION = 3  # run-directory layout; bump when a saved file changes meaning (2: checkpoints by field name,
# 3: the learner state holds the averaged actor)
LOCK_FILE = "lock"


def run_header() -> dict:
    """What a run directory records about the code that wrote it."""
    return {"uavjax_version": uavjax.__version__, "format_version": FORMAT_VERSION}


def write_run_config(run_dir: pathlib.Path, config: Config, label: str) -> None:
    """Writes RUN_DIR/config.json (the header, the run's label and its full config) and RUN_DIR/model.xml."""
    write_json(pathlib.Path(run_dir) / "config.json", {**run_header(), "label": label, "config": to_dict(config)})
    copy_mjcf_into(run_dir, config.env.mjcf_path)  # RUN_DIR/model.xml: what every reader of the run loads


class RunDir:
    """A trained (or training) run directory, opened after its config.json's format version is checked."""

    def __init__(self, path):
        self.path = pathlib.Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise CheckpointError(f"{self.path} is a file, not a run directory")
        config_path = self.path / "config.json"
        saved = read_json(config_path)
        if not isinstance(saved, dict) or not isinstance(saved.get("config"), dict):
            raise CheckpointError(f"{config_path} holds no saved config (not a uavjax run directory?)")
        format_version = saved.get("format_version", 1)  # runs from before the field was added are format 1
        if format_version != FORMAT_VERSION:
            raise CheckpointError(f"run {self.path} has run-directory format {format_version}, this uavjax reads "
                                  f"format {FORMAT_VERSION} (train it again with this uavjax)")
        self.header = saved
        try:
            config = from_dict(saved["config"])
        except ConfigError as error:
            raise CheckpointError(f"{config_path} is not a config this uavjax accepts: {error}") from None
        # env.mjcf_path: the run's own MJCF copy (model.xml) where it has one, so the run works from any directory
        self.config: Config = override(config, {"env": {"mjcf_path": run_mjcf(self.path, config.env.mjcf_path)}})

    @property
    def label(self) -> str:
        """The run's agent-type label (its directory name if none was saved)."""
        return str(self.header.get("label") or self.path.name)

    def check_same_version(self) -> None:
        """Refuses (one line) a run that another uavjax version wrote: training cannot continue across versions."""
        if self.header.get("uavjax_version") != uavjax.__version__:
            raise CheckpointError(f"run {self.path} was written by uavjax {self.header.get('uavjax_version')}, "
                                  f"this is {uavjax.__version__}")

    def file(self, name: str) -> pathlib.Path:
        """The path of a file in the run."""
        return self.path / name

    def has(self, name: str) -> bool:
        """Whether the run holds this file."""
        return (self.path / name).is_file()

    def json(self, name: str) -> dict:
        """A JSON object file of the run (one-line error if missing, corrupt or not an object)."""
        value = read_json(self.path / name)
        if not isinstance(value, dict):
            raise CheckpointError(f"{self.path / name} holds {type(value).__name__}, not a JSON object")
        return value

    def metrics(self) -> list[dict]:
        """The records of metrics.jsonl, one per epoch (at least one), checked complete against the checkpoints."""
        records, torn = _metrics_records(self.path)
        if not records:
            raise CheckpointError(f"{self.path / 'metrics.jsonl'} has no records (training stopped before epoch 1?)")
        check_metrics_complete(self.path, records, torn, self.latest_checkpoint(), self.finished)
        return records

    def pd_gains(self) -> np.ndarray:
        """The tuned PD gains (kp, kd) of pd.json."""
        return read_pd_gains(self.path)

    def pool(self) -> tuple[Any, list[dict]]:
        """All stages' actor snapshots stacked in order, and their info (stage, epoch, env_steps)."""
        return load_pool(self.path)

    def selection(self) -> dict:
        """selection.json (written by uavjax.select), its choice checked to be an agent of the pool on disk."""
        selection = self.json("selection.json")
        path, chosen = self.path / "selection.json", selection.get("chosen")
        if isinstance(chosen, bool) or not isinstance(chosen, int):
            raise CheckpointError(f"{path}: \"chosen\" must be a pool index (a whole number), got {chosen!r}")
        count = pool_fingerprint(self.path)["agents"]
        if not 0 <= chosen < count:
            raise CheckpointError(f"{path}: chooses agent {chosen}, the pool of {self.path} has {count} "
                                  f"(0..{count - 1})")
        return selection

    def selection_is_current(self) -> bool:
        """Whether selection.json was made for the pool now on disk (its stored pool fingerprint matches)."""
        return self.has("selection.json") and read_json(self.path / "selection.json").get("pool") == \
            pool_fingerprint(self.path)

    def summary(self) -> dict:
        """summary.json (written when training finished)."""
        return self.json("summary.json")

    @property
    def finished(self) -> bool:
        """Whether training completed (summary.json written)."""
        return self.has("summary.json")

    def latest_checkpoint(self) -> int | None:
        """The newest complete checkpoint's epoch, or None."""
        return latest_step(self.path / "checkpoints")


def pool_infos(run_dir: pathlib.Path) -> list[dict]:
    """Every snapshot's info (stage, epoch, env_steps, ...) of RUN_DIR/pool/stage*/pool.json, in pool order."""
    infos = []
    for path in sorted(pathlib.Path(run_dir).glob("pool/stage*/pool.json")):
        saved = read_json(path)
        agents = saved.get("agents") if isinstance(saved, dict) else None
        if not isinstance(agents, list):
            raise CheckpointError(f"{path}: no agent list (\"agents\")")
        infos.extend(agents)
    return infos


def pool_fingerprint(run_dir: pathlib.Path) -> dict:
    """What identifies the pool a selection was made for: its agent count and a hash of every snapshot's info."""
    infos = pool_infos(run_dir)
    digest = hashlib.sha256(json.dumps(infos, sort_keys=True).encode()).hexdigest()[:16]
    return {"agents": len(infos), "sha256": digest}


def read_pd_gains(run_dir: pathlib.Path) -> np.ndarray:
    """The tuned PD gains (kp, kd) of RUN_DIR/pd.json (one-line error if missing or malformed)."""
    path = pathlib.Path(run_dir) / "pd.json"
    saved = read_json(path)
    gains = saved.get("tuned_gains") if isinstance(saved, dict) else None
    if not (isinstance(gains, list) and len(gains) == 2 and all(isinstance(g, (int, float)) for g in gains)
            and np.all(np.isfinite(gains))):
        raise CheckpointError(f"{path} has no valid tuned_gains [kp, kd] (got {gains!r})")
    return np.asarray(gains, np.float32)


def read_metrics(run_dir: pathlib.Path) -> list[dict]:
    """The records of RUN_DIR/metrics.jsonl (a torn last line, from a kill mid-write, is left out)."""
    return _metrics_records(run_dir)[0]


def _metrics_records(run_dir: pathlib.Path) -> tuple[list[dict], bool]:
    """(records, whether the last line was torn: cut without its newline and not JSON); any other unreadable
    line (not UTF-8, not JSON, not an epoch record) is a CheckpointError naming it."""
    path = pathlib.Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        raise CheckpointError(f"{run_dir} has no metrics.jsonl (not a training run directory?)")
    data = path.read_bytes()
    lines = data.split(b"\n")
    records, torn = [], False
    for number, raw in enumerate(lines, 1):
        if not raw.strip():
            continue
        try:
            record = json.loads(raw.decode("utf-8"))
        except UnicodeDecodeError:
            raise CheckpointError(f"{path}: line {number} is not UTF-8 text (binary bytes in the file)") from None
        except json.JSONDecodeError:
            if number == len(lines):  # no newline after it: torn by a kill while it was written
                torn = True
                break
            raise CheckpointError(f"{path}: corrupt line {number} (not a JSON record)") from None
        if not isinstance(record, dict) or not isinstance(record.get("epoch"), int):
            raise CheckpointError(f"{path}: line {number} is not an epoch record")
        records.append(record)
    return records, torn


def check_metrics_complete(run_dir: pathlib.Path, records: list[dict], torn: bool, newest_epoch: int | None,
                           finished: bool) -> None:
    """Refuses a metrics log with a gap in its epochs, or (where a checkpoint says how far training went) fewer
    epochs than the newest checkpoint's: a log cut short, not a run stopped early."""
    path = pathlib.Path(run_dir) / "metrics.jsonl"
    epochs = [record["epoch"] for record in records]
    if epochs != list(range(1, len(epochs) + 1)):
        gap = next(i + 1 for i, epoch in enumerate(epochs) if epoch != i + 1)
        raise CheckpointError(f"{path}: damaged: the record on epoch position {gap} is epoch {epochs[gap - 1]} "
                              f"(expected epochs 1..{len(epochs)} in order)")
    if newest_epoch is not None and len(epochs) < newest_epoch:
        cut = ", its last line cut mid-record" if torn else ""
        raise CheckpointError(f"{path}: damaged: it holds epochs 1..{len(epochs)}, the newest checkpoint is epoch "
                              f"{newest_epoch}{cut}")
    if torn and finished:
        raise CheckpointError(f"{path}: damaged: its last line is cut mid-record in a finished run")


def truncate_metrics(run_dir: pathlib.Path, epoch: int) -> None:
    """Keeps the metrics.jsonl records of epochs 1..epoch (those a resume from checkpoint `epoch` does not redo)."""
    path = pathlib.Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        return
    kept = [record for record in read_metrics(run_dir) if record["epoch"] <= epoch]
    text = "".join(json.dumps(record) + "\n" for record in kept)
    if text != path.read_text():
        temporary = path.with_name(f".{path.name}.resume")
        temporary.write_text(text)
        os.replace(temporary, path)


_HELD: dict[str, list] = {}  # resolved run dir -> [fd, depth]: the lock is re-entrant within this process


class RunLock:
    """Exclusive lock on a run directory (fcntl on RUN_DIR/lock); a second holder is refused in one line."""

    def __init__(self, run_dir: pathlib.Path):
        self.run_dir = pathlib.Path(run_dir)
        self.key = str(self.run_dir.resolve())

    def __enter__(self) -> "RunLock":
        held = _HELD.get(self.key)
        if held is not None:
            held[1] += 1
            return self
        self.run_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.run_dir / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise CheckpointError(f"run directory {self.run_dir} is in use by another trainer (pid {holder}); "
                                  "wait for it or stop it first") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        _HELD[self.key] = [fd, 1]
        return self

    def __exit__(self, *exc) -> None:
        held = _HELD[self.key]
        held[1] -= 1
        if held[1] == 0:
            del _HELD[self.key]
            os.close(held[0])  # closing the descriptor releases the flock


def clear_run_dir(run_dir: pathlib.Path) -> None:
    """Deletes everything in a run directory but its lock file (call while holding the lock)."""
    import shutil

    for entry in pathlib.Path(run_dir).iterdir():
        if entry.name == LOCK_FILE:
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()


def is_empty_run_dir(run_dir: pathlib.Path) -> bool:
    """True for a missing directory or one holding nothing but a lock file."""
    run_dir = pathlib.Path(run_dir)
    return not run_dir.exists() or all(entry.name == LOCK_FILE for entry in run_dir.iterdir())
