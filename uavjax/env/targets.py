"""Target scenarios: pure functions of time and per-episode random parameters.

The target moves in the vertical plane x = standoff in front of the UAV. Positions here are
(y, z) offsets in metres from the centre of the tracking area. Every scenario is evaluated and
the episode's scenario id picks one, so choosing a scenario never recompiles.
"""

from __future__ import annotations

import csv
import pathlib

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from uavjax.config import SCENARIOS, ConfigError

SCENARIO_IDS = {name: index for index, name in enumerate(SCENARIOS)}
RANDOM_COMPONENTS = 3  # sinusoids per axis of a `random` path (static: the shape of TargetParams)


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
    blink_key: jax.Array  # key data for the blinking positions
    random_amplitude_m: jnp.ndarray  # (RANDOM_COMPONENTS, 2) of the random path, speed and acceleration limits met
    random_frequency_hz: jnp.ndarray  # (RANDOM_COMPONENTS, 2)
    random_phase: jnp.ndarray  # (RANDOM_COMPONENTS, 2) radians


def scenario_weights_array(weights: dict[str, float]) -> np.ndarray:
    """Dense weight vector over SCENARIOS from a {name: weight} dict."""
    for name in weights:
        if name not in SCENARIO_IDS:
            raise ConfigError(f"unknown scenario '{name}' (known: {', '.join(SCENARIOS)})")
    return np.array([float(weights.get(name, 0.0)) for name in SCENARIOS], np.float32)


def load_trajectory_csv(path: str | pathlib.Path) -> tuple[np.ndarray, np.ndarray]:
    """Reads (t, y, z) waypoints from a CSV with a header row; returns t (N,), yz (N, 2)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise ConfigError(f"trajectory CSV not found: {path}")
    with path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        columns = [c.strip() for c in (reader.fieldnames or [])]
        missing = [c for c in ("t", "y", "z") if c not in columns]
        if missing:
            raise ConfigError(f"trajectory CSV {path}: missing column(s) {', '.join(missing)} (need a header t,y,z)")
        rows = []
        for line_number, row in enumerate(reader, start=2):
            row = {k.strip(): v for k, v in row.items() if k is not None}
            try:
                rows.append([float(row["t"]), float(row["y"]), float(row["z"])])
            except (TypeError, ValueError):
                raise ConfigError(f"trajectory CSV {path}: line {line_number} is not numeric: {row}") from None
    data = np.asarray(rows, np.float64).reshape(-1, 3)
    if len(data) < 2:
        raise ConfigError(f"trajectory CSV {path}: needs at least 2 waypoints, got {len(data)}")
    if not np.all(np.isfinite(data)):
        raise ConfigError(f"trajectory CSV {path}: contains non-finite values")
    if np.any(np.diff(data[:, 0]) <= 0):
        line = int(np.argmax(np.diff(data[:, 0]) <= 0)) + 3
        raise ConfigError(f"trajectory CSV {path}: time must be strictly increasing (line {line})")
    return data[:, 0].astype(np.float32), data[:, 1:].astype(np.float32)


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
        direction=jnp.where(jax.random.bernoulli(keys[6]), 1.0, -1.0),
        blink_period_s=uniform(keys[7], ranges.blink_period_s),
        blink_key=jax.random.key_data(jax.random.fold_in(key, 99)),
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
    amplitude = weights / weights.sum(axis=0) * ranges.random_half_range_m
    frequency = jax.random.uniform(key_frequency, shape, minval=ranges.random_frequency_hz[0],
                                   maxval=ranges.random_frequency_hz[1])
    omega = 2.0 * jnp.pi * frequency
    speed_bound = jnp.linalg.norm(jnp.sum(amplitude * omega, axis=0))
    accel_bound = jnp.linalg.norm(jnp.sum(amplitude * omega ** 2, axis=0))
    scale = jnp.minimum(1.0, jnp.minimum(ranges.random_max_speed_m_s / speed_bound,
                                         ranges.random_max_accel_m_s2 / accel_bound))
    phase = jax.random.uniform(key_phase, shape, maxval=2.0 * jnp.pi)
    return amplitude * scale, frequency, phase


def _in_range(fraction, value_range) -> jnp.ndarray:
    return value_range[0] + fraction * (value_range[1] - value_range[0])


def square_position(t_s, side_m, speed_m_s, phase, direction) -> jnp.ndarray:
    """Constant-speed path along a square of the given side centred on the origin."""
    perimeter = 4.0 * side_m
    s = jnp.mod(phase * perimeter + direction * speed_m_s * t_s, perimeter)
    edge = jnp.clip(jnp.floor(s / side_m), 0, 3).astype(jnp.int32)
    along = s - edge * side_m
    half = 0.5 * side_m
    corners = jnp.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * half
    directions = jnp.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    return corners[edge] + along * directions[edge]


def circle_position(t_s, radius_m, speed_m_s, phase, direction) -> jnp.ndarray:
    """Constant-speed path along a circle of the given radius centred on the origin."""
    angle = 2.0 * jnp.pi * phase + direction * speed_m_s / radius_m * t_s
    return radius_m * jnp.stack([jnp.cos(angle), jnp.sin(angle)])


def blinking_position(t_s, period_s, key_data, half_range_m) -> jnp.ndarray:
    """Jumps to a new uniform random position every period_s seconds."""
    jump = jnp.floor(t_s / period_s).astype(jnp.int32)
    key = jax.random.fold_in(jax.random.wrap_key_data(key_data), jump)
    return jax.random.uniform(key, (2,), minval=-1.0, maxval=1.0) * half_range_m


def trajectory_position(t_s, times_s, yz_m) -> jnp.ndarray:
    """Linear interpolation of CSV waypoints; holds the first and last waypoint outside them."""
    return jnp.stack([jnp.interp(t_s, times_s, yz_m[:, 0]), jnp.interp(t_s, times_s, yz_m[:, 1])])


def random_path_position(t_s, amplitude_m, frequency_hz, phase) -> jnp.ndarray:
    """Sum of sinusoids per axis: sum_k a_k sin(2 pi f_k t + phase_k)."""
    return jnp.sum(amplitude_m * jnp.sin(2.0 * jnp.pi * frequency_hz * t_s + phase), axis=0)


def target_position(t_s, params: TargetParams, ranges: ScenarioRanges) -> jnp.ndarray:
    """The target's (y, z) offset from the centre at time t_s, for the episode's scenario."""
    side = _in_range(params.size_fraction, ranges.square_side_m)
    radius = _in_range(params.size_fraction, ranges.circle_radius_m)
    candidates = jnp.stack([
        params.fixed_yz_m,
        square_position(t_s, side, params.speed_m_s, params.phase, params.direction),
        circle_position(t_s, radius, params.speed_m_s, params.phase, params.direction),
        blinking_position(t_s, params.blink_period_s, params.blink_key, ranges.blink_half_range_m),
        trajectory_position(t_s, ranges.trajectory_t_s, ranges.trajectory_yz_m),
        random_path_position(t_s, params.random_amplitude_m, params.random_frequency_hz, params.random_phase),
    ])
    return candidates[params.scenario_id]
