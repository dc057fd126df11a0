"""Run-directory files: self-describing, atomically written checkpoints, agent pools and JSON.

Layout of a run directory (also in the README):

    config.json            the full Config, the uavjax version and run-directory format that wrote it
    model.xml              a copy of the MJCF the run was trained on (what its consumers load)
    metrics.jsonl          one line per epoch
    checkpoints/<epoch>/   full training state (orbax), the newest few kept
    pool/stage<k>/         stacked actor snapshots of stage k (orbax) + pool.json (their epochs)
    pd.json                the tuned PD gains and their search
    summary.json           final evaluation (RL vs PD)
"""

from __future__ import annotations

import json
import os
import pathlib
import tempfile
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

import uavjax
from uavjax.config import Config, ConfigError, from_dict, override
from uavjax.sim.model import run_mjcf


class CheckpointError(ValueError):
    """A checkpoint or run directory that cannot be used; the message says why."""


def write_json(path: pathlib.Path, value: Any) -> None:
    """Writes JSON atomically (temporary file in the same folder, then rename)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(handle, "w") as stream:
        json.dump(value, stream, indent=2)
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(temporary, path)


def read_json(path: pathlib.Path) -> Any:
    """Reads a JSON file, with a one-line error if it is missing or corrupt."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise CheckpointError(f"missing file {path}")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise CheckpointError(f"corrupt JSON in {path}: {error}") from None


def read_metrics(run_dir: pathlib.Path) -> list[dict]:
    """The records of RUN_DIR/metrics.jsonl, one per epoch."""
    path = pathlib.Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        raise CheckpointError(f"{run_dir} has no metrics.jsonl (not a training run directory?)")
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _manager(directory: pathlib.Path, max_to_keep: int | None) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True, enable_async_checkpointing=False)
    return ocp.CheckpointManager(pathlib.Path(directory).absolute(), options=options)


def _flat_leaves(tree: Any) -> dict:
    """Non-empty leaves by position ({"leaf00012": array}); orbax cannot store zero-size arrays."""
    leaves = jax.tree.leaves(jax.device_get(tree))
    return {f"leaf{index:05d}": np.asarray(leaf) for index, leaf in enumerate(leaves) if np.size(leaf) > 0}


def save_state(directory: pathlib.Path, step: int, state: Any, max_to_keep: int = 3) -> None:
    """Saves a pytree as checkpoint `step` (orbax writes to a temporary folder, then renames)."""
    with _manager(directory, max_to_keep) as manager:
        if step in manager.all_steps():  # the same epoch's state is already saved
            return
        manager.save(step, args=ocp.args.StandardSave(_flat_leaves(state)), force=True)
        manager.wait_until_finished()


def latest_step(directory: pathlib.Path) -> int | None:
    """The newest complete checkpoint step in a directory, or None."""
    if not pathlib.Path(directory).is_dir():
        return None
    with _manager(directory, None) as manager:
        return manager.latest_step()


def restore_state(directory: pathlib.Path, like: Any, step: int | None = None) -> tuple[int, Any]:
    """Restores checkpoint `step` (default newest) shaped like the pytree `like`."""
    step = latest_step(directory) if step is None else step
    if step is None:
        raise CheckpointError(f"no checkpoint in {directory}")
    leaves, treedef = jax.tree.flatten(jax.device_get(like))
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, _flat_leaves(like))
    try:
        with _manager(directory, None) as manager:
            restored = manager.restore(step, args=ocp.args.StandardRestore(abstract))
    except Exception as error:  # orbax raises many types for truncated or mismatched files
        message = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise CheckpointError(f"cannot restore checkpoint {directory}/{step}: {message[:300]}") from None
    filled = [restored.get(f"leaf{index:05d}", leaf) for index, leaf in enumerate(leaves)]
    for index, (got, want) in enumerate(zip(filled, leaves)):
        if np.shape(got) != np.shape(want):  # orbax restores the saved shape whatever it is asked for
            raise CheckpointError(f"cannot restore checkpoint {directory}/{step}: leaf {index} has shape "
                                  f"{np.shape(got)}, the config needs {np.shape(want)} (a checkpoint of another config?)")
    return step, jax.tree.unflatten(treedef, filled)


def save_pool(run_dir: pathlib.Path, stage: int, snapshots: list, info: list[dict]) -> None:
    """Saves one stage's actor snapshots stacked on a leading axis, with their epochs in pool.json."""
    if not snapshots:
        return
    stacked = jax.tree.map(lambda *xs: np.stack(xs), *snapshots)
    directory = pathlib.Path(run_dir) / "pool" / f"stage{stage}"
    with _manager(directory, 1) as manager:
        if len(snapshots) not in manager.all_steps():  # snapshots are only ever appended
            manager.save(len(snapshots), args=ocp.args.StandardSave({"actors": stacked}), force=True)
            manager.wait_until_finished()
    write_json(directory / "pool.json", {"stage": stage, "agents": info})


def load_pool_stage(directory: pathlib.Path) -> tuple[Any, list[dict]]:
    """One stage's stacked snapshots and their info."""
    step = latest_step(directory)
    if step is None:
        raise CheckpointError(f"no agent snapshots in {directory}")
    try:
        with _manager(directory, None) as manager:
            restored = manager.restore(step, args=ocp.args.StandardRestore())
    except Exception as error:  # orbax raises many types for truncated files
        raise CheckpointError(f"cannot read agent pool {directory}: {str(error).strip()[:200]}") from None
    return restored["actors"], read_json(pathlib.Path(directory) / "pool.json")["agents"]


def load_pool(run_dir: pathlib.Path) -> tuple[Any, list[dict]]:
    """All stages' snapshots of a run, stacked in order, and their info (stage, epoch, env_steps)."""
    pools, infos = [], []
    for directory in sorted((pathlib.Path(run_dir) / "pool").glob("stage*")):
        if latest_step(directory) is None:
            continue
        actors, info = load_pool_stage(directory)
        pools.append(actors)
        infos.extend(info)
    if not pools:
        raise CheckpointError(f"run {run_dir} has no agent pool (pool/stage*/)")
    return jax.tree.map(lambda *xs: np.concatenate(xs), *pools), infos


FORMAT_VERSION = 1  # run-directory layout; bump when a saved file changes meaning


def run_header() -> dict:
    """What a run directory records about the code that wrote it."""
    return {"uavjax_version": uavjax.__version__, "format_version": FORMAT_VERSION}


def load_run_config(run_dir: pathlib.Path) -> Config:
    """The Config saved in run_dir/config.json (env.mjcf_path: the run's MJCF copy), refused if another format wrote it."""
    path = pathlib.Path(run_dir) / "config.json"
    saved = read_json(path)
    if not isinstance(saved, dict) or not isinstance(saved.get("config"), dict):
        raise CheckpointError(f"{path} holds no saved config (not a uavjax run directory?)")
    if saved.get("uavjax_version") != uavjax.__version__:
        raise CheckpointError(f"run {run_dir} was written by uavjax {saved.get('uavjax_version')}, "
                              f"this is {uavjax.__version__}")
    if saved.get("format_version", 1) != FORMAT_VERSION:  # runs from before the field was added are format 1
        raise CheckpointError(f"run {run_dir} has run-directory format {saved.get('format_version')}, "
                              f"this uavjax reads format {FORMAT_VERSION}")
    try:
        config = from_dict(saved["config"])
    except ConfigError as error:
        raise CheckpointError(f"{path} is not a config this uavjax accepts: {error}") from None
    return override(config, {"env": {"mjcf_path": run_mjcf(run_dir, config.env.mjcf_path)}})  # the run's own MJCF copy
