"""Run-directory file primitives: atomic JSON, checkpoints keyed by field name, agent pools (orbax).

The layout of a run directory and its one reader are in uavjax/training/rundir.py.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import pathlib
import re
import sys
import tempfile
from typing import Any, Callable

import jax
import numpy as np
import orbax.checkpoint as ocp

from uavjax import cli


class CheckpointError(ValueError):
    """A checkpoint or run directory that cannot be used; the message says why."""


class CheckpointDamaged(CheckpointError):
    """A checkpoint whose files cannot be read (truncated, bit-flipped, missing parts)."""


@contextlib.contextmanager
def _quiet_absl():
    """orbax logs a failed read as absl ERROR lines before raising; the one-line error says it instead."""
    logger = logging.getLogger("absl")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(level)


def write_json(path: pathlib.Path, value: Any) -> None:
    """Writes JSON atomically (temporary file in the same folder, then rename)."""
    path = pathlib.Path(path)
    temporary = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
        with os.fdopen(handle, "w") as stream:
            json.dump(value, stream, indent=2)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except OSError as error:  # a full disk or a read-only folder: named, and no temporary file left behind
        if temporary is not None and os.path.exists(temporary):
            os.unlink(temporary)
        raise OSError(f"{path}: cannot write it: {error.strerror or error}") from None


def read_json(path: pathlib.Path) -> Any:
    """Reads a JSON file, with a one-line error if it is missing or corrupt."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise CheckpointError(f"missing file {path}")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise CheckpointError(f"corrupt JSON in {path}: {error}") from None


def _manager(directory: pathlib.Path, max_to_keep: int | None) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True, enable_async_checkpointing=False)
    return ocp.CheckpointManager(pathlib.Path(directory).absolute(), options=options)


def _key_name(entry) -> str:
    """One path entry (attribute, dict key, index) as a storage-safe name."""
    raw = getattr(entry, "name", getattr(entry, "key", getattr(entry, "idx", entry)))
    return re.sub(r"[^A-Za-z0-9_]", "_", str(raw))


def field_path(path) -> str:
    """A leaf's field path as written in error messages, e.g. td3.actor_params.params.MLP_0.Dense_0.bias."""
    return ".".join(_key_name(entry) for entry in path)


def named_leaves(tree: Any) -> dict:
    """The pytree as a nested dict keyed by field names (orbax cannot store zero-size arrays: left out)."""
    named: dict = {}
    for path, leaf in jax.tree_util.tree_flatten_with_path(jax.device_get(tree))[0]:
        if np.size(leaf) == 0:
            continue
        *parents, last = [_key_name(entry) for entry in path] or ["value"]
        node = named
        for name in parents:
            node = node.setdefault(name, {})
        if last in node:
            raise CheckpointError(f"two fields share the checkpoint name {field_path(path)}")
        node[last] = np.asarray(leaf)
    return named


def fill_named(like: Any, named: dict, where: str) -> Any:
    """The pytree `like` with every leaf taken by field name from `named` (shapes checked)."""
    paths, treedef = jax.tree_util.tree_flatten_with_path(jax.device_get(like))
    leaves = []
    for path, want in paths:
        if np.size(want) == 0:
            leaves.append(want)
            continue
        node = named
        for entry in path:
            node = node.get(_key_name(entry)) if isinstance(node, dict) else None
        if node is None or isinstance(node, dict):
            raise CheckpointError(f"cannot restore {where}: it has no field {field_path(path)} "
                                  "(a checkpoint of another config or uavjax?)")
        if np.shape(node) != np.shape(want):  # orbax restores the saved shape whatever it is asked for
            raise CheckpointError(f"cannot restore {where}: field {field_path(path)} has shape {np.shape(node)}, "
                                  f"the config needs {np.shape(want)} (a checkpoint of another config?)")
        leaves.append(np.asarray(node))
    return jax.tree.unflatten(treedef, leaves)


def save_state(directory: pathlib.Path, step: int, state: Any, max_to_keep: int = 3, meta: dict | None = None) -> None:
    """Saves a pytree (by field name) and a JSON dict as checkpoint `step`, as one atomic orbax step."""
    with _manager(directory, max_to_keep) as manager:
        if step in manager.all_steps():  # the same epoch's state is already saved
            return
        manager.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(named_leaves(state)),
                                                   meta=ocp.args.JsonSave(meta or {})), force=True)
        manager.wait_until_finished()


def latest_step(directory: pathlib.Path) -> int | None:
    """The newest complete checkpoint step in a directory, or None."""
    if not pathlib.Path(directory).is_dir():
        return None
    with _quiet_absl(), _manager(directory, None) as manager:
        return manager.latest_step()


def all_steps(directory: pathlib.Path) -> list[int]:
    """Every complete checkpoint step in a directory, oldest first."""
    if not pathlib.Path(directory).is_dir():
        return []
    with _quiet_absl(), _manager(directory, None) as manager:
        return sorted(manager.all_steps())


def _restore(directory: pathlib.Path, step: int, **items) -> dict:
    try:
        with _quiet_absl(), _manager(directory, None) as manager:
            return manager.restore(step, args=ocp.args.Composite(**items))
    except Exception as error:  # orbax raises many types for truncated or mismatched files
        message = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise CheckpointDamaged(f"cannot restore checkpoint {directory}/{step}: {message[:300]}") from None


def restore_newest_intact(directory: pathlib.Path, restore_step: Callable[[int], Any], warn=None) -> tuple[int, Any]:
    """(step, restore_step(step)) of the newest checkpoint that reads; each damaged newer one is skipped, saying so.

    Only damage is skipped: a checkpoint of another config (a CheckpointError that is not
    CheckpointDamaged) is refused at once, as every older one would be."""
    warn = warn or (lambda line: print(line, file=sys.stderr))
    steps = all_steps(directory)
    if not steps:
        raise CheckpointError(f"no checkpoint in {directory}")
    newest_error = None
    for step in reversed(steps):
        try:
            restored = restore_step(step)
        except CheckpointDamaged as error:
            newest_error = newest_error or error
            warn(f"warning: {cli.one_line(error)}; trying the next older checkpoint")
            continue
        if step != steps[-1]:
            warn(f"warning: using checkpoint {directory}/{step}, the newest intact one")
        return step, restored
    raise CheckpointDamaged(f"every checkpoint in {directory} is damaged; the newest: {newest_error}")


def restore_meta(directory: pathlib.Path, step: int | None = None) -> tuple[int, dict]:
    """The JSON dict saved with checkpoint `step` (default newest)."""
    step = latest_step(directory) if step is None else step
    if step is None:
        raise CheckpointError(f"no checkpoint in {directory}")
    return step, _restore(directory, step, meta=ocp.args.JsonRestore())["meta"]


def restore_state(directory: pathlib.Path, like: Any, step: int | None = None) -> tuple[int, Any]:
    """Restores checkpoint `step` (default newest) into the pytree `like`, leaf by field name."""
    step = latest_step(directory) if step is None else step
    if step is None:
        raise CheckpointError(f"no checkpoint in {directory}")
    named = _restore(directory, step, state=ocp.args.StandardRestore())["state"]
    return step, fill_named(like, named, f"checkpoint {directory}/{step}")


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
        with _quiet_absl(), _manager(directory, None) as manager:
            restored = manager.restore(step, args=ocp.args.StandardRestore())
    except Exception as error:  # orbax raises many types for truncated files
        message = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise CheckpointDamaged(f"cannot read agent pool {directory}: {message[:200]}") from None
    path = pathlib.Path(directory) / "pool.json"
    info = read_json(path)
    agents = info.get("agents") if isinstance(info, dict) else None
    leaves = jax.tree.leaves(restored.get("actors", {}))
    count = leaves[0].shape[0] if leaves else 0
    if not isinstance(agents, list) or len(agents) != count:
        raise CheckpointError(f"{path} does not describe the {count} snapshots of {directory}")
    return restored["actors"], agents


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
