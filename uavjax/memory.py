"""The memory preflight: a command's footprint, estimated from its config before anything is allocated.

Each part (replay buffer, networks with their optimiser states and the agent pool, env batch, gain
tuning, evaluation traces) is a function of one config value. The sum is compared with the memory
of the device the work runs on: host RAM (MemAvailable) on CPU, free device memory on a GPU;
UAVJAX_MEMORY_BYTES overrides both (a smaller budget than the machine's, or a test). A refusal is
one line naming the largest part and the largest value of its field that fits beside the rest.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Callable

from uavjax.config import Config, ConfigError, episode_steps
from uavjax.env.observation import ACTION_SIZE, OBS_SIZE

FLOAT_BYTES = 4
ENV_STATE_BYTES = 3_400  # one env's MJX state (the 4-actuator quadrotor), as config.py's limits
TRACE_STEP_BYTES = 36  # one evaluation Trace step of one episode and controller
ENV_STEP_COPIES = 5  # an env in flight: its state, the next one and the step's temporaries (an estimate)
TRANSITION_BYTES = FLOAT_BYTES * (2 * OBS_SIZE + ACTION_SIZE + 2)  # obs, next obs, action, reward, terminated
RUNTIME_BYTES = 1e9  # the JAX runtime and its compiles, whatever the config
MEMORY_OVERRIDE = "UAVJAX_MEMORY_BYTES"


@dataclass(frozen=True)
class Part:
    """One part of a footprint: what it is, the config field that sizes it, its value, bytes as a function of it."""

    what: str
    field: str
    value: int
    bytes_of: Callable[[int], float]

    @property
    def bytes(self) -> float:
        """The part's estimated bytes at its value."""
        return self.bytes_of(self.value)


def mlp_parameters(sizes) -> int:
    """Weights and biases of a dense MLP with these layer widths (input first)."""
    return sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:]))


def _snapshots(config: Config) -> int:
    """Agent-pool snapshots a run keeps (an upper bound: one every snapshot_every_epochs, plus the refinement's)."""
    train = config.train
    epochs = math.ceil(train.total_env_steps / (train.num_envs * train.vector_steps_per_epoch)) + 3  # stage rounding
    refined = config.refine.iterations // config.refine.snapshot_every
    return epochs // train.snapshot_every_epochs + 3 + refined


def train_parts(config: Config) -> list[Part]:
    """The footprint of `python -m uavjax.train` with this config."""
    td3, train, pd = config.td3, config.train, config.pd
    depth, snapshots = len(td3.hidden_sizes), _snapshots(config)

    def networks(width: int) -> float:
        sizes = [width] * depth
        actor = mlp_parameters([OBS_SIZE, *sizes, ACTION_SIZE])
        critic = mlp_parameters([OBS_SIZE + ACTION_SIZE, *sizes, 1])
        # actor: params, target, average, 2 Adam moments, its pool snapshots (state and checkpoint copy); twin
        # critics: params, target, 2 moments; the update's activations and gradients on a batch
        weights = actor * (5 + 2 * snapshots) + 2 * critic * 4
        return FLOAT_BYTES * (weights + 12 * td3.batch_size * width * depth)

    buffer_copies = 1 + bool(train.checkpoint_buffer)  # a checkpoint copies the buffer to the host
    per_env = ENV_STEP_COPIES * ENV_STATE_BYTES + train.vector_steps_per_epoch * TRANSITION_BYTES  # + epoch's rows
    grid = len(pd.tune_kp) * len(pd.tune_kd) * (len(pd.tune_kff) if train.actor_prior != "none" else 1)
    per_tuning_episode = grid * (ENV_STATE_BYTES + episode_steps(config.env) * TRACE_STEP_BYTES)
    return [
        Part("replay buffer", "td3.buffer_size", td3.buffer_size, lambda n: n * TRANSITION_BYTES * buffer_copies),
        Part("networks, optimiser states and agent pool", "td3.hidden_sizes (width)", max(td3.hidden_sizes), networks),
        Part("env batch", "train.num_envs", train.num_envs, lambda n: n * per_env),
        Part("gain tuning episodes", "pd.tune_episodes", pd.tune_episodes, lambda n: n * per_tuning_episode),
    ]


def evaluation_parts(config: Config, episodes: int, controllers: int, scenarios: int) -> list[Part]:
    """The footprint of evaluating `controllers` controllers on `scenarios` scenarios of `episodes` episodes each."""
    per_episode = controllers * (scenarios * episode_steps(config.env) * TRACE_STEP_BYTES + ENV_STEP_COPIES * ENV_STATE_BYTES)
    return [Part(f"evaluation traces ({controllers} controllers x {scenarios} scenarios)", "--episodes", episodes,
                 lambda n: n * per_episode)]


def available_memory() -> tuple[float, str]:
    """(bytes free for the work, where): UAVJAX_MEMORY_BYTES, else the default JAX device's free memory on a
    GPU, else the host's available RAM."""
    override = os.environ.get(MEMORY_OVERRIDE)
    if override:
        return float(override), f"{MEMORY_OVERRIDE}"
    import jax

    device = jax.devices()[0]
    stats = device.memory_stats() if device.platform != "cpu" else None
    if stats and "bytes_limit" in stats:
        return float(stats["bytes_limit"] - stats.get("bytes_in_use", 0)), f"{device.device_kind} memory"
    try:
        with open("/proc/meminfo") as handle:
            fields = dict(line.split(":", 1) for line in handle)
        return float(fields["MemAvailable"].split()[0]) * 1024, "host RAM (available)"
    except (OSError, KeyError, ValueError):
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")), "host RAM (free)"


def largest_fitting(part: Part, budget: float) -> int:
    """The largest value of the part's field whose bytes fit in `budget` (0 if not even 1 does)."""
    low, high = 0, part.value
    while low < high:
        middle = (low + high + 1) // 2
        low, high = (middle, high) if part.bytes_of(middle) <= budget else (low, middle - 1)
    return low


def _gb(value: float) -> str:
    return f"{value / 1e9:.3g} GB"


def check_memory(parts: list[Part], work: str, available: tuple[float, str] | None = None) -> float:
    """The footprint's bytes; ConfigError (one line: the largest part, the largest value that fits) if it exceeds
    the memory available."""
    free, where = available or available_memory()
    total = RUNTIME_BYTES + sum(part.bytes for part in parts)
    if total <= free:
        return total
    largest = max(parts, key=lambda part: part.bytes)
    fits = largest_fitting(largest, free - (total - largest.bytes))
    advice = (f"{largest.field} at most {fits} fits" if fits else f"no {largest.field} fits beside the rest")
    raise ConfigError(f"{work} needs about {_gb(total)}, {where} has {_gb(free)}: the largest part is the "
                      f"{largest.what} ({largest.field} = {largest.value}: {_gb(largest.bytes)}); {advice}")
