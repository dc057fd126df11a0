"""Data-parallel layout over a 1-axis device mesh: env batch, replay slots and minibatch sharded.

One code path for one and many devices: a `Mesh` over the first `train.devices` devices (0 = all
of jax.devices(), which spans every host after jax.distributed.initialize) with one axis "data".

    env_state leaves   (num_envs, ...)   P("data")   each device steps num_envs / D envs
    replay data leaves (capacity, ...)   P("data")   each device stores capacity / D slots
    TD3 minibatch      (batch, ...)      P("data")   forward/backward on batch / D rows per device
    networks, optimiser state, keys, counters        replicated

The epoch is jitted with these shardings and XLA's SPMD partitioner inserts the collectives:
the minibatch gather from the sharded buffer, the all-reduce that averages the per-device
gradient sums (the loss is a mean over the global batch), and the means of the logged metrics.
The program is the same on 1 and D devices (threefry random bits do not depend on sharding),
so results agree up to float reduction order. docs/multi_device.md says why and what was tested.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from uavjax.config import Config, ConfigError

AXIS = "data"


def device_count(requested: int) -> int:
    """Devices a run uses: `requested`, or every device of jax.devices() for 0."""
    available = len(jax.devices())
    if isinstance(requested, bool) or not isinstance(requested, int) or requested < 0:
        raise ConfigError(f"devices must be a whole number >= 0 (0 = all {available} devices), got {requested!r}")
    if requested > available:
        raise ConfigError(f"config train.devices={requested} but only {available} devices are present "
                          f"({jax.default_backend()})")
    return available if requested == 0 else requested


def check_sizes(config: Config, devices: int) -> None:
    """One-line ConfigError unless num_envs, the TD3 batch, the buffer and the window's episodes divide over `devices`."""
    sizes = {"train.num_envs": config.train.num_envs, "td3.batch_size": config.td3.batch_size,
             "td3.buffer_size": config.td3.buffer_size}
    if config.learner.actor_gradient != "critic":
        sizes["learner.window_envs"] = config.learner.window_envs or config.train.num_envs
    _check_divisible(sizes, devices, f"train.devices={config.train.devices}")


def _check_divisible(sizes: dict[str, int], devices: int, setting: str) -> None:
    for name, value in sizes.items():
        if value % devices:
            raise ConfigError(f"config {name}={value} is not divisible by the {devices} devices of the mesh "
                              f"({setting})")


def make_mesh(devices: int) -> Mesh:
    """A 1-axis ("data") mesh over the first `devices` devices of jax.devices()."""
    return Mesh(jax.devices()[:devices], (AXIS,))


def mesh_for(config: Config) -> Mesh:
    """The run's mesh from train.devices, after checking the sizes divide (before anything compiles)."""
    devices = device_count(config.train.devices)
    check_sizes(config, devices)
    return make_mesh(devices)


def refine_mesh(config: Config) -> Mesh:
    """The refinement's mesh from refine.devices, after checking its episode counts divide."""
    devices = device_count(config.refine.devices)
    _check_divisible({"refine.episodes": config.refine.episodes,
                      "refine.reference_episodes": config.refine.reference_episodes}, devices,
                     f"refine.devices={config.refine.devices}")
    return make_mesh(devices)


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Leading axis split over the mesh, the rest whole."""
    return NamedSharding(mesh, PartitionSpec(AXIS))


def replicated(mesh: Mesh) -> NamedSharding:
    """The whole array on every device."""
    return NamedSharding(mesh, PartitionSpec())


def constrain_batch(tree: Any, mesh: Mesh | None) -> Any:
    """Inside jit: every leaf's leading axis sharded over the mesh (identity without a mesh)."""
    if mesh is None:
        return tree
    return jax.lax.with_sharding_constraint(tree, batch_sharding(mesh))


def train_state_shardings(state: Any, mesh: Mesh) -> Any:
    """Shardings for a TrainState (or its abstract shape): env, window episodes and replay slots split, the rest
    replicated."""
    split, whole = batch_sharding(mesh), replicated(mesh)
    shardings = jax.tree.map(lambda _: whole, state)
    shardings = shardings.replace(env_state=jax.tree.map(lambda _: split, state.env_state))
    if state.buffer is not None:
        shardings = shardings.replace(buffer=shardings.buffer.replace(
            data=jax.tree.map(lambda _: split, state.buffer.data)))
    if getattr(state, "window", None) is not None:  # the window learner's episodes are split like the env batch
        shardings = shardings.replace(window=shardings.window.replace(
            env_state=jax.tree.map(lambda _: split, state.window.env_state)))
    return shardings


def place(tree: Any, shardings: Any) -> Any:
    """Puts host or single-device arrays (e.g. a restored checkpoint) onto the mesh layout."""
    return jax.device_put(tree, shardings)


class ShardedTrainer(NamedTuple):
    """A Trainer's init / epoch / restart jitted for one mesh; `shardings` is the TrainState layout."""

    init: Any  # (key, stage) -> TrainState
    epoch: Any  # (TrainState, stage) -> (TrainState, metrics); donates the state
    restart: Any  # (TrainState, stage, clear_buffer: static bool) -> TrainState
    shardings: Any
    mesh: Mesh
    state_shape: Any  # the TrainState's jax.ShapeDtypeStruct tree (jax.eval_shape of init)


def jit_trainer(trainer: Any, mesh: Mesh, key: jax.Array, stage: Any) -> ShardedTrainer:
    """jit of trainer (built by make_train with this mesh) with the TrainState layout as in/out shardings."""
    abstract = jax.eval_shape(trainer.init, key, stage)
    shardings = train_state_shardings(abstract, mesh)
    whole = replicated(mesh)
    stage_sharding = jax.tree.map(lambda _: whole, stage)
    init = jax.jit(trainer.init, in_shardings=(whole, stage_sharding), out_shardings=shardings)
    epoch = jax.jit(trainer.epoch, in_shardings=(shardings, stage_sharding), out_shardings=(shardings, whole),
                    donate_argnums=0)
    restart = jax.jit(trainer.restart, in_shardings=(shardings, stage_sharding), out_shardings=shardings,
                      static_argnums=2)
    return ShardedTrainer(init=init, epoch=epoch, restart=restart, shardings=shardings, mesh=mesh,
                          state_shape=abstract)
