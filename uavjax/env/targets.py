"""Target scenarios: per-episode random parameters (JAX sampler) and CSV waypoints.

The target moves in the vertical plane x = standoff in front of the UAV. Positions are (y, z)
offsets in metres from the centre of the tracking area. The paths themselves are pure functions
of time written once for numpy and jax.numpy in uavjax/env/target_paths.py (re-exported here);
every scenario is evaluated and the episode's scenario id picks one, so choosing a scenario
never recompiles.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from uavjax.config import SCENARIOS, ConfigError
from uavjax.env.target_paths import (RANDOM_COMPONENTS, blinking_position, circle_position,  # noqa: F401
                                     load_trajectory_csv, random_path_amplitudes,
                                     random_path_position, square_position, target_position, trajectory_position)

SCENARIO_IDS = {name: index for index, name in enumerate(SCENARIOS)}


@flax.struct.dataclass
class ScenarioRanges:
    """Per-episode randomisation ranges (pytree leaves: can change between stages)."""

    scenario_weights: jnp.ndarray  # (len(SCENARIOS),) unnormalised
    fixed_half_range_m: jnp.ndarray  # (2,) +-y, +-z
    square_side_m: jnp.ndarray  # (2,) low, high
    circle_radius_m: jnp.ndarray  # (2,)
    target_speed_m_s: jnp.ndarray  # (2,)
    blink_period_s: jnp.ndarray  # (2,)
    blink_half_range_m: jnp.ndarray  # (2,) +-y, +-z of the blinking positions
    trajectory_t_s: jnp.ndarray  # (N,) increasing waypoint times
    trajectory_yz_m: jnp.ndarray  # (N, 2)
    random_half_range_m: jnp.ndarray  # (2,) |y|, |z| bound of a random path
    random_frequency_hz: jnp.ndarray  # (2,) low, high
    random_max_speed_m_s: jnp.ndarray  # ()
    random_max_accel_m_s2: jnp.ndarray  # ()


@flax.struct.dataclass
class TargetParams:
    """One episode's target: which scenario and its drawn parameters."""

    scenario_id: jnp.ndarray  # int32
    fixed_yz_m: jnp.ndarray  # (2,) fixed position, also the blinking target's range
    size_fraction: jnp.ndarray  # in [0, 1): square side or circle radius within its range
    speed_m_s: jnp.ndarray
    phase: jnp.ndarray  # in [0, 1): where on the path the episode starts
    direction: jnp.ndarray  # +1 or -1
    blink_period_s: jnp.ndarray
    blink_key: jax.Array  # (2,) uint32 seed of the blinking positions (target_paths.hashed_uniform)
    random_amplitude_m: jnp.ndarray  # (RANDOM_COMPONENTS, 2) of the random path, speed and acceleration limits met
    random_frequency_hz: jnp.ndarray  # (RANDOM_COMPONENTS, 2)
    random_phase: jnp.ndarray  # (RANDOM_COMPONENTS, 2) radians


def scenario_weights_array(weights: dict[str, float]) -> np.ndarray:
    """Dense weight vector over SCENARIOS from a {name: weight} dict."""
    for name in weights:
        if name not in SCENARIO_IDS:
            raise ConfigError(f"unknown scenario '{name}' (known: {', '.join(SCENARIOS)})")
    return np.array([float(weights.get(name, 0.0)) for name in SCENARIOS], np.float32)


def sample_target(key: jax.Array, ranges: ScenarioRanges) -> TargetParams:
    """Draws one episode's scenario and its parameters."""
    keys = jax.random.split(key, 8)
    logits = jnp.log(jnp.maximum(ranges.scenario_weights, 0.0))
    uniform = lambda k, r: jax.random.uniform(k, (), minval=r[0], maxval=r[1])  # noqa: E731
    amplitude, frequency, phase = sample_random_path(jax.random.fold_in(key, 123), ranges)
    return TargetParams(
        scenario_id=jax.random.categorical(keys[0], logits).astype(jnp.int32),
        fixed_yz_m=jax.random.uniform(keys[1], (2,), minval=-1.0, maxval=1.0) * ranges.fixed_half_range_m,
        size_fraction=jax.random.uniform(keys[2], ()),
        speed_m_s=uniform(keys[4], ranges.target_speed_m_s),
        phase=jax.random.uniform(keys[5], ()),
        direction=jnp.where(jax.random.bernoulli(keys[6]), 1.0, -1.0).astype(jnp.float32),  # strong: as restored
        blink_period_s=uniform(keys[7], ranges.blink_period_s),
        blink_key=jax.random.bits(jax.random.fold_in(key, 99), (2,), jnp.uint32),
        random_amplitude_m=amplitude,
        random_frequency_hz=frequency,
        random_phase=phase,
    )


def sample_random_path(key: jax.Array, ranges: ScenarioRanges):
    """(amplitude (K, 2), frequency (K, 2), phase (K, 2)) of a sum of sinusoids within the range, speed, accel limits.

    Per axis the amplitudes sum to the half range (so |y|, |z| stay inside it); all amplitudes are then
    scaled by one factor <= 1 so that the bounds sum(a w) on |v| and sum(a w^2) on |a| meet the limits.
    """
    key_amplitude, key_frequency, key_phase = jax.random.split(key, 3)
    shape = (RANDOM_COMPONENTS, 2)
    weights = jax.random.uniform(key_amplitude, shape, minval=0.1, maxval=1.0)
    frequency = jax.random.uniform(key_frequency, shape, minval=ranges.random_frequency_hz[0],
                                   maxval=ranges.random_frequency_hz[1])
    phase = jax.random.uniform(key_phase, shape, maxval=2.0 * jnp.pi)
    amplitude = random_path_amplitudes(weights, frequency, ranges.random_half_range_m, ranges.random_max_speed_m_s,
                                       ranges.random_max_accel_m_s2)
    return amplitude, frequency, phase
