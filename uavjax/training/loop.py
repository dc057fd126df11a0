"""The one host training loop: stages -> epochs -> snapshots -> pool, with the caller's hooks.

    result = run_loop(LoopFns(epoch, restart), plan, stage_params, epochs, state,
                      snapshot_every=config.train.snapshot_every_epochs,
                      on_epoch=..., on_snapshot=..., checkpointer=RunCheckpointer(run_dir, config))

One host sync per epoch (the device_get of the epoch's metrics); the caller's hooks see the host
metrics (on_epoch) and every actor snapshot (on_snapshot) and may stop the loop by returning
True (brax's progress_fn / policy_params_fn idea). train, experiments/run_experiment.py and
benchmarks/time_to_solve.py all run this loop. Snapshot rule: every snapshot_every epochs of a
stage and at the end of each stage. Ctrl-C (with a checkpointer) is taken at the next epoch
boundary: the epoch in flight finishes, is logged and checkpointed, so a resume continues with
exactly the next epoch; a second Ctrl-C stops at once (then, as after a kill, a resume starts from
the newest checkpoint and drops the metrics of the epochs after it).

A checkpoint holds the TrainState (by field name), the loop position and every actor snapshot
taken so far, in one atomic orbax step; pool/stage<k>/ is published from it after each save, and
again on resume, so no kill loses a snapshot.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import signal
import sys
import threading
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from uavjax.config import Config
from uavjax.training import checkpoint as ckpt
from uavjax.training.curriculum import Stage
from uavjax.training.rundir import truncate_metrics


class TrainingError(RuntimeError):
    """Training cannot go on (non-finite loss or parameters); the last good checkpoint is kept."""


@dataclasses.dataclass
class Position:
    """Where the loop is: stage index, epochs done in it and in total, wall-clock so far."""

    stage: int = 0
    epoch_in_stage: int = 0
    epoch: int = 0
    wall_s: float = 0.0


class LoopFns(NamedTuple):
    """The compiled pieces the loop calls."""

    epoch: Callable  # (state, stage_params) -> (state, metrics)
    restart: Callable  # (state, stage_params) -> state: fresh episodes of the next stage


class EpochRecord(NamedTuple):
    """What on_epoch sees after each epoch."""

    position: Position  # a copy, after the epoch
    stage: Stage
    metrics: dict  # host values (numpy scalars, or arrays for vmapped seeds)
    elapsed_s: float  # wall-clock of the epoch's dispatch + host sync
    state: Any  # the state after the epoch (on device)


class Snapshot(NamedTuple):
    """One pool entry: a host copy of the actor and where it was taken."""

    actor_params: Any
    info: dict  # stage (1-based), stage_name, epoch, env_steps


class LoopResult(NamedTuple):
    """The loop's end: final state and position, the pool, and whether a hook stopped it early."""

    state: Any
    position: Position
    pool: list
    stopped: bool


def epochs_per_stage(config: Config, plan: list[Stage]) -> list[int]:
    """Epoch count of each stage from the env-step budget."""
    per_epoch = config.train.num_envs * config.train.vector_steps_per_epoch
    return [max(1, math.ceil(stage.fraction * config.train.total_env_steps / per_epoch)) for stage in plan]


def planned_pool_stages(epochs: list[int], snapshot_every: int) -> list[int]:
    """The stage number (1-based) of every snapshot run_loop will take: every snapshot_every epochs and at each
    stage's end."""
    return [index + 1 for index, count in enumerate(epochs)
            for _ in range(count // snapshot_every + (1 if count % snapshot_every else 0))]


def check_finite(metrics: dict, epoch: int, checkpoint_dir: pathlib.Path) -> None:
    """Raises TrainingError if a loss or parameter norm of the epoch is NaN/inf (nothing of it is saved)."""
    bad = [name for name, value in metrics.items() if name.startswith("td3/") and not np.all(np.isfinite(value))]
    if bad:
        last = ckpt.latest_step(checkpoint_dir)
        kept = f"last good checkpoint {checkpoint_dir}/{last} kept" if last is not None else "no checkpoint written yet"
        raise TrainingError(f"non-finite {', '.join(bad)} at epoch {epoch}; training stopped, {kept}")


def stack_pool(pool: list[Snapshot]) -> tuple[Any, list[dict]]:
    """The snapshots' actors stacked on a leading axis, and their infos."""
    return jax.tree.map(lambda *xs: np.stack(xs), *[s.actor_params for s in pool]), [s.info for s in pool]


class RunCheckpointer:
    """Checkpoints of one run directory: save (state + position + pool, atomic), restore, publish pool/."""

    def __init__(self, run_dir: pathlib.Path, config: Config, max_to_keep: int = 3):
        self.run_dir = pathlib.Path(run_dir)
        self.directory = self.run_dir / "checkpoints"
        self.every = config.train.checkpoint_every_epochs
        self.keep_buffer = config.train.checkpoint_buffer
        self.max_to_keep = max_to_keep

    def _saved_state(self, state):
        return state if self.keep_buffer else state.replace(buffer=None)

    def save(self, state, position: Position, pool: list[Snapshot]) -> None:
        """One atomic checkpoint of everything a resume needs, then pool/ published from it."""
        tree = {"train": self._saved_state(state)}
        if pool:
            tree["pool"] = stack_pool(pool)[0]
        meta = {"position": dataclasses.asdict(position), "pool": [s.info for s in pool]}
        ckpt.save_state(self.directory, position.epoch, tree, self.max_to_keep, meta=meta)
        self.publish(pool)

    def publish(self, pool: list[Snapshot]) -> None:
        """Writes pool/stage<k>/ for every stage with snapshots (unchanged stages are skipped)."""
        for stage in sorted({s.info["stage"] for s in pool}):
            members = [s for s in pool if s.info["stage"] == stage]
            ckpt.save_pool(self.run_dir, stage, [s.actor_params for s in members], [s.info for s in members])

    def restore(self, fresh_state) -> tuple[Any, Position, list[Snapshot]]:
        """The newest checkpoint's state, position and pool (the fresh state at epoch 0 if none); metrics.jsonl
        cut to the checkpoint's epoch and pool/ republished."""
        if ckpt.latest_step(self.directory) is None:
            truncate_metrics(self.run_dir, 0)
            return fresh_state, Position(), []
        _, (state, position, pool) = ckpt.restore_newest_intact(
            self.directory, lambda step: self._restore_step(step, fresh_state))
        truncate_metrics(self.run_dir, position.epoch)
        self.publish(pool)
        return state, position, pool

    def _restore_step(self, step: int, fresh_state) -> tuple[Any, Position, list[Snapshot]]:
        """Checkpoint `step`'s state, position and pool (CheckpointDamaged where its files do not read)."""
        _, meta = ckpt.restore_meta(self.directory, step)
        try:
            position = Position(**meta["position"])
            infos = list(meta["pool"])
        except (KeyError, TypeError) as error:
            raise ckpt.CheckpointDamaged(f"checkpoint {self.directory}/{step} has no valid position/pool "
                                         f"({error})") from None
        like = {"train": self._saved_state(fresh_state)}
        if infos:
            actor = jax.device_get(fresh_state.td3.actor_params)
            like["pool"] = jax.tree.map(lambda x: np.zeros((len(infos),) + np.shape(x), np.asarray(x).dtype), actor)
        _, saved = ckpt.restore_state(self.directory, like, step)
        train = jax.tree.map(jnp.asarray, saved["train"])
        state = train if self.keep_buffer else train.replace(buffer=fresh_state.buffer)
        pool = [Snapshot(jax.tree.map(lambda x, i=i: x[i], saved["pool"]), info) for i, info in enumerate(infos)]
        return state, position, pool


class _DeferredInterrupt:
    """While active (main thread only), the first Ctrl-C only sets `requested`; a second one interrupts at once."""

    def __init__(self, enabled: bool):
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.requested = False
        self.previous = None

    def _handler(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print("\ninterrupt: finishing the epoch in flight, then a checkpoint (Ctrl-C again to stop at once)",
              file=sys.stderr, flush=True)

    def __enter__(self):
        if self.enabled:
            self.previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc):
        if self.enabled:
            signal.signal(signal.SIGINT, self.previous)


def run_loop(fns: LoopFns, plan: list[Stage], stage_params: list, epochs: list[int], state, *,
             snapshot_every: int, position: Position | None = None, pool: list[Snapshot] | None = None,
             on_epoch: Callable[[EpochRecord], bool | None] | None = None,
             on_snapshot: Callable[[Snapshot, EpochRecord], bool | None] | None = None,
             checkpointer: RunCheckpointer | None = None) -> LoopResult:
    """Runs the stages' remaining epochs from `position`; returns the final state, position and pool.

    With a checkpointer: a checkpoint every checkpoint_every_epochs epochs, at the end, and at the
    epoch boundary after a Ctrl-C (then KeyboardInterrupt is raised). A hook's exception stops the
    loop without saving (the newest checkpoint stays the last good one).
    """
    position = dataclasses.replace(position) if position is not None else Position()
    pool = list(pool or [])
    start_wall = time.time() - position.wall_s
    stopped = False

    def save() -> None:
        position.wall_s = time.time() - start_wall
        checkpointer.save(state, position, pool)

    with _DeferredInterrupt(checkpointer is not None) as interrupt:
        for stage_index in range(position.stage, len(plan)):
            stage, params = plan[stage_index], stage_params[stage_index]
            if stage_index > position.stage or (position.epoch_in_stage == 0 and stage_index > 0):
                position.stage, position.epoch_in_stage = stage_index, 0
                state = fns.restart(state, params)
            while position.epoch_in_stage < epochs[stage_index]:
                tick = time.time()
                state, metrics = fns.epoch(state, params)
                metrics = jax.device_get(metrics)  # the epoch's one host sync
                elapsed = time.time() - tick
                position.epoch += 1
                position.epoch_in_stage += 1
                position.wall_s = time.time() - start_wall
                record = EpochRecord(dataclasses.replace(position), stage, metrics, elapsed, state)
                stopped = bool(on_epoch(record)) if on_epoch is not None else False
                if position.epoch_in_stage % snapshot_every == 0 or position.epoch_in_stage == epochs[stage_index]:
                    env_steps = int(np.max(np.asarray(metrics["env_steps"])))
                    snapshot = Snapshot(jax.device_get(state.td3.averaged_actor_params),
                                        {"stage": stage_index + 1, "stage_name": stage.name,
                                         "epoch": position.epoch, "env_steps": env_steps})
                    pool.append(snapshot)
                    if on_snapshot is not None:
                        stopped = bool(on_snapshot(snapshot, record)) or stopped
                if checkpointer is not None and (position.epoch % checkpointer.every == 0 or interrupt.requested):
                    save()
                if interrupt.requested:  # only ever set with a checkpointer: the checkpoint is written
                    raise KeyboardInterrupt(f"interrupted: checkpoint saved at epoch {position.epoch}")
                if stopped:
                    break
            if stopped:
                break
        if checkpointer is not None:
            save()
            if interrupt.requested:  # Ctrl-C during the final save: stop before the caller's evaluation
                raise KeyboardInterrupt(f"interrupted: checkpoint saved at epoch {position.epoch}")
    return LoopResult(state, position, pool, stopped)
