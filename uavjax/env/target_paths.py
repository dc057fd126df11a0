"""Target paths as pure functions of time, written once for two backends (jax.numpy in the env, numpy on the C engine).

Positions are (y, z) offsets in metres from the centre of the tracking area. `target_position`
evaluates every scenario's path and the episode's scenario id picks one (no Python branch on a
traced value). The blinking target's positions come from a counter-based integer hash of
(episode seed, jump index), so numpy and jax.numpy draw the same positions bit for bit; this
module imports no JAX. The per-episode parameters (`TargetParams`, `ScenarioRanges`) and their
JAX sampler live in uavjax/env/targets.py; any object with the same fields works here.
"""

from __future__ import annotations

import csv
import pathlib

import numpy as np

from uavjax.arrays import array_module
from uavjax.config import ConfigError, EnvConfig, visible_half_extent_m

MAX_WAYPOINTS = 100_000  # rows of a trajectory CSV

_HASH_MULTIPLIERS = (0x7FEB352D, 0x846CA68B)  # Wellons' lowbias32 integer hash


def hash_uint32(xp, x):
    """lowbias32 hash of uint32 arrays (wrapping arithmetic, identical in numpy and jax.numpy)."""
    x = xp.asarray(x, np.uint32)
    x = x ^ (x >> np.uint32(16))
    x = x * np.uint32(_HASH_MULTIPLIERS[0])
    x = x ^ (x >> np.uint32(15))
    x = x * np.uint32(_HASH_MULTIPLIERS[1])
    return x ^ (x >> np.uint32(16))


def hashed_uniform(seed, counter):
    """(2,) uniforms in [0, 1) from a (2,) uint32 seed and an integer counter (float32, 24-bit)."""
    xp = array_module(seed, counter)
    seed = xp.asarray(seed, np.uint32)
    lanes = xp.asarray(counter, np.uint32) * np.uint32(2) + xp.arange(2, dtype=np.uint32)  # (2,)
    bits = hash_uint32(xp, hash_uint32(xp, lanes ^ seed[0]) ^ seed[1])
    return xp.asarray(bits >> np.uint32(8), np.float32) * np.float32(2.0**-24)


def load_trajectory_csv(path: str | pathlib.Path, env: EnvConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Reads (t, y, z) waypoints from a CSV with a header row; returns t (N,), yz (N, 2).

    Values must be finite in float32, time strictly increasing; given the env config, every waypoint must be
    visible from inside the flight volume (visible_half_extent_m) and the path must overlap the episode.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise ConfigError(f"trajectory CSV not found: {path}" + (" (a directory)" if path.is_dir() else ""))
    try:
        with path.open(newline="", encoding="utf-8-sig") as handle:  # the byte-order mark spreadsheets write
            reader = csv.DictReader(handle)
            columns = [c.strip() for c in (reader.fieldnames or []) if c is not None]
            missing = [c for c in ("t", "y", "z") if c not in columns]
            if missing:
                raise ConfigError(f"trajectory CSV {path}: missing column(s) {', '.join(missing)} (need a header t,y,z)")
            rows = []
            for line_number, row in enumerate(reader, start=2):
                row = {k.strip(): v for k, v in row.items() if k is not None}
                try:
                    rows.append([float(row["t"]), float(row["y"]), float(row["z"])])
                except (TypeError, ValueError):
                    raise ConfigError(f"trajectory CSV {path}: line {line_number} is not numeric: {row}"[:300]) from None
                if len(rows) > MAX_WAYPOINTS:
                    raise ConfigError(f"trajectory CSV {path}: more than {MAX_WAYPOINTS} waypoints (each is "
                                      "interpolated on the device at every step)")
    except (UnicodeDecodeError, csv.Error) as error:
        raise ConfigError(f"trajectory CSV {path}: cannot read ({str(error).splitlines()[0]})") from None
    data = np.asarray(rows, np.float64).reshape(-1, 3)
    if len(data) < 2:
        raise ConfigError(f"trajectory CSV {path}: needs at least 2 waypoints, got {len(data)}")
    with np.errstate(over="ignore"):
        finite = np.isfinite(data.astype(np.float32))  # 1e39 is finite in float64, inf in float32
    if not np.all(finite):
        line = int(np.argmax(~finite.all(axis=1))) + 2
        raise ConfigError(f"trajectory CSV {path}: line {line} is not finite in float32 (|value| < 3.4e38): "
                          f"{data[line - 2].tolist()}")
    if np.any(np.diff(data[:, 0]) <= 0):
        line = int(np.argmax(np.diff(data[:, 0]) <= 0)) + 3
        raise ConfigError(f"trajectory CSV {path}: time must be strictly increasing (line {line})")
    if np.any(np.diff(data[:, 0].astype(np.float32)) <= 0):
        raise ConfigError(f"trajectory CSV {path}: waypoint times closer than float32 resolves")
    if env is not None:
        _check_trajectory_fits(path, data, env)
    return data[:, 0].astype(np.float32), data[:, 1:].astype(np.float32)


def _check_trajectory_fits(path: pathlib.Path, data: np.ndarray, env: EnvConfig) -> None:
    """Refuses waypoints no camera inside the flight volume can see, and a path outside the episode's time."""
    limit = np.asarray(visible_half_extent_m(env))
    outside = np.abs(data[:, 1:]) > limit
    if outside.any():
        line = int(np.argmax(outside.any(axis=1))) + 2
        raise ConfigError(f"trajectory CSV {path}: line {line} (y, z) = {data[line - 2, 1:].tolist()} m is outside "
                          f"what the camera sees from inside the flight volume at the standoff: |y| <= {limit[0]:.3g}, "
                          f"|z| <= {limit[1]:.3g} m (env.flight_half_extent_m + standoff x tan(fov / 2))")
    start, end = (float(np.float32(t)) for t in (data[0, 0], data[-1, 0]))  # as the env reads them (1e-125 -> 0)
    if start >= env.episode_seconds or end <= 0:
        raise ConfigError(f"trajectory CSV {path}: the path runs from t = {start:g} to {end:g} s, outside the "
                          f"episode (0 to {env.episode_seconds:g} s): the target would stand still the whole episode")


def square_position(t_s, side_m, speed_m_s, phase, direction):
    """Constant-speed path along a square of the given side centred on the origin."""
    xp = array_module(t_s, side_m, speed_m_s, phase, direction)
    perimeter = 4.0 * side_m
    s = xp.mod(phase * perimeter + direction * speed_m_s * t_s, perimeter)
    edge = xp.clip(xp.floor(s / side_m), 0, 3).astype(np.int32)
    along = s - edge * side_m
    half = 0.5 * side_m
    corners = xp.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]], np.float32) * half
    directions = xp.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]], np.float32)
    return corners[edge] + along * directions[edge]


def circle_position(t_s, radius_m, speed_m_s, phase, direction):
    """Constant-speed path along a circle of the given radius centred on the origin."""
    xp = array_module(t_s, radius_m, speed_m_s, phase, direction)
    angle = 2.0 * np.pi * phase + direction * speed_m_s / radius_m * t_s
    return radius_m * xp.stack([xp.cos(angle), xp.sin(angle)])


def blinking_position(t_s, period_s, seed, half_range_m):
    """Jumps to a new uniform random position every period_s seconds (seed: (2,) uint32 per episode)."""
    xp = array_module(t_s, period_s, seed, half_range_m)
    jump = xp.floor(t_s / period_s).astype(np.int32)
    return (2.0 * hashed_uniform(seed, jump) - 1.0) * half_range_m


def trajectory_position(t_s, times_s, yz_m):
    """Linear interpolation of CSV waypoints; holds the first and last waypoint outside them."""
    xp = array_module(t_s, times_s, yz_m)
    return xp.stack([xp.interp(t_s, times_s, yz_m[:, 0]), xp.interp(t_s, times_s, yz_m[:, 1])])


RANDOM_COMPONENTS = 3  # sinusoids per axis of a `random` path (static: the shape of TargetParams)


def random_path_amplitudes(weights, frequency_hz, half_range_m, max_speed_m_s, max_accel_m_s2):
    """Amplitudes (K, 2) from component weights (K, 2): per axis summing to the half range, then scaled by one
    factor <= 1 so that the bounds sum(a w) on |v| and sum(a w^2) on |a| meet the limits (numpy or jax.numpy)."""
    xp = array_module(weights, frequency_hz)
    amplitude = weights / weights.sum(axis=0) * half_range_m
    omega = 2.0 * np.pi * frequency_hz
    speed_bound = xp.linalg.norm(xp.sum(amplitude * omega, axis=0))
    accel_bound = xp.linalg.norm(xp.sum(amplitude * omega ** 2, axis=0))
    return amplitude * xp.minimum(1.0, xp.minimum(max_speed_m_s / speed_bound, max_accel_m_s2 / accel_bound))


def random_path_position(t_s, amplitude_m, frequency_hz, phase):
    """Sum of sinusoids per axis: sum_k a_k sin(2 pi f_k t + phase_k); arrays (K, 2)."""
    xp = array_module(t_s, amplitude_m, frequency_hz, phase)
    return xp.sum(amplitude_m * xp.sin(2.0 * np.pi * frequency_hz * t_s + phase), axis=0)


def in_range(fraction, value_range):
    """value_range[0] + fraction (value_range[1] - value_range[0])."""
    return value_range[0] + fraction * (value_range[1] - value_range[0])


def target_position(t_s, params, ranges):
    """The target's (y, z) offset from the centre at time t_s, for the episode's scenario (SCENARIOS order)."""
    xp = array_module(t_s, params.fixed_yz_m, params.phase, ranges.square_side_m, ranges.trajectory_yz_m)
    side = in_range(params.size_fraction, ranges.square_side_m)
    radius = in_range(params.size_fraction, ranges.circle_radius_m)
    candidates = xp.stack([
        xp.asarray(params.fixed_yz_m, np.float32),
        square_position(t_s, side, params.speed_m_s, params.phase, params.direction),
        circle_position(t_s, radius, params.speed_m_s, params.phase, params.direction),
        blinking_position(t_s, params.blink_period_s, params.blink_key, ranges.blink_half_range_m),
        trajectory_position(t_s, ranges.trajectory_t_s, ranges.trajectory_yz_m),
        random_path_position(t_s, params.random_amplitude_m, params.random_frequency_hz, params.random_phase),
    ])
    return candidates[params.scenario_id]


TARGET_FIELDS = ("scenario_id", "fixed_yz_m", "size_fraction", "speed_m_s", "phase", "direction", "blink_period_s",
                 "blink_key", "random_amplitude_m", "random_frequency_hz", "random_phase")  # uavjax.env.targets.TargetParams
RANGE_FIELDS = ("fixed_half_range_m", "square_side_m", "circle_radius_m", "target_speed_m_s", "blink_period_s",
                "blink_half_range_m", "random_half_range_m", "random_frequency_hz", "random_max_speed_m_s",
                "random_max_accel_m_s2")  # the EnvConfig fields behind uavjax.env.targets.ScenarioRanges
