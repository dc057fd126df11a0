"""Target scenarios: geometry of square and circle, blink timing, CSV interpolation, scenario draws.

The path functions are pure, so they are checked directly on fine time grids (one jit each); the
in-env checks reuse the shared rollout of test_env_common (no extra compile).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import test_env_common as h
from uavjax.config import SCENARIOS, ConfigError
from uavjax.env.targets import (ScenarioRanges, blinking_position, circle_position, load_trajectory_csv,
                                sample_target, scenario_weights_array, square_position, target_position,
                                trajectory_position)

pytestmark = h.ONE_WORKER  # the shared rollout compiles and runs once, on one worker

random_on_grid = jax.jit(jax.vmap(jax.vmap(target_position, in_axes=(0, None, None)), in_axes=(None, 0, None)))

path_on_grid = jax.jit(jax.vmap(square_position, in_axes=(0, None, None, None, None)))
circle_on_grid = jax.jit(jax.vmap(circle_position, in_axes=(0, None, None, None, None)))
blink_on_grid = jax.jit(jax.vmap(blinking_position, in_axes=(0, None, None, None)))
csv_on_grid = jax.jit(jax.vmap(trajectory_position, in_axes=(0, None, None)))


# ----------------------------------------------------------------------------- square


@pytest.mark.parametrize("side,speed,direction", [(1.0, 0.4, 1.0), (0.6, 0.25, -1.0)])
def test_square_corners_and_constant_speed(side, speed, direction):
    half = side / 2
    lap_s = 4 * side / speed
    dt = lap_s / 4000
    t = np.arange(0, 2 * lap_s, dt, dtype=np.float32)
    p = np.asarray(path_on_grid(jnp.asarray(t), side, speed, 0.0, direction))
    # on the square's outline, never inside it, never outside
    np.testing.assert_allclose(np.abs(p).max(axis=1), half, atol=1e-5)
    # starts at a corner and passes a corner every side / speed seconds
    corner_times = np.arange(9) * side / speed
    corners = np.asarray(path_on_grid(jnp.asarray(corner_times, jnp.float32), side, speed, 0.0, direction))
    np.testing.assert_allclose(np.abs(corners), half, atol=1e-5)
    visited = {tuple(np.sign(c).astype(int)) for c in corners[:4]}
    assert visited == {(-1, -1), (1, -1), (1, 1), (-1, 1)}
    np.testing.assert_allclose(corners[4:8], corners[:4], atol=1e-5)  # periodic, one lap = 4 sides
    # speed is constant except in the sample straddling a corner (where the chord cuts it)
    speeds = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
    near_corner = np.min(np.abs(t[:-1, None] + dt / 2 - corner_times[None, :]), axis=1) < dt
    np.testing.assert_allclose(speeds[~near_corner], speed, rtol=1e-3)
    assert np.all(speeds[near_corner] <= speed * (1 + 1e-3))
    # one direction of travel: y increases first for +1, z for -1 (from the (-, -) corner)
    first_move = p[10] - p[0]
    assert (first_move[0] > 0) == (direction > 0) and (first_move[1] > 0) == (direction < 0)


def test_square_phase_shifts_the_start_along_the_path():
    side, speed = 1.0, 0.5
    p = np.asarray(path_on_grid(jnp.array([0.0, 0.5]), side, speed, 0.25, 1.0))
    np.testing.assert_allclose(p[0], [0.5, -0.5], atol=1e-6)  # a quarter of the perimeter: the next corner
    np.testing.assert_allclose(p[1], [0.5, -0.25], atol=1e-6)  # 0.25 m up the right edge


# ----------------------------------------------------------------------------- circle


@pytest.mark.parametrize("radius,speed,direction", [(0.5, 0.3, 1.0), (0.3, 0.5, -1.0)])
def test_circle_radius_and_angular_speed(radius, speed, direction):
    period = 2 * math.pi * radius / speed
    t = np.linspace(0, 1.5 * period, 3001, dtype=np.float32)
    p = np.asarray(circle_on_grid(jnp.asarray(t), radius, speed, 0.125, direction))
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), radius, rtol=1e-5)
    angle = np.unwrap(np.arctan2(p[:, 1], p[:, 0]))
    assert angle[0] == pytest.approx(2 * math.pi * 0.125, abs=1e-5)
    omega = np.diff(angle) / np.diff(t)
    np.testing.assert_allclose(omega, direction * speed / radius, rtol=1e-3)


# ----------------------------------------------------------------------------- blinking


def test_blink_holds_within_a_period_and_jumps_at_multiples():
    period = 2.5
    half_range = jnp.array([0.8, 0.5])
    key = jax.random.key_data(jax.random.PRNGKey(7))
    eps = 1e-3
    t = np.concatenate([np.linspace(k * period + eps, (k + 1) * period - eps, 50) for k in range(6)])
    p = np.asarray(blink_on_grid(jnp.asarray(t, jnp.float32), period, key, half_range)).reshape(6, 50, 2)
    np.testing.assert_array_equal(p, np.broadcast_to(p[:, :1], p.shape))  # constant inside each period
    jumps = np.linalg.norm(np.diff(p[:, 0], axis=0), axis=1)
    assert np.all(jumps > 1e-3)  # a new position in every period
    assert np.all(np.abs(p) <= np.asarray(half_range) + 1e-6)
    # the change happens exactly at k * period
    edges = np.array([[k * period - eps, k * period + eps] for k in range(1, 6)], np.float32)
    q = np.asarray(blink_on_grid(jnp.asarray(edges.ravel()), period, key, half_range)).reshape(5, 2, 2)
    assert np.all(np.abs(q[:, 0] - q[:, 1]).max(axis=1) > 1e-3)
    np.testing.assert_array_equal(q[:, 0], p[:5, 0])
    np.testing.assert_array_equal(q[:, 1], p[1:, 0])


def test_blink_positions_cover_the_range():
    key = jax.random.key_data(jax.random.PRNGKey(1))
    t = jnp.arange(2000, dtype=jnp.float32) + 0.5
    p = np.asarray(blink_on_grid(t, 1.0, key, jnp.array([0.8, 0.5])))
    assert np.abs(p[:, 0]).max() > 0.78 and np.abs(p[:, 1]).max() > 0.48
    np.testing.assert_allclose(p.mean(axis=0), 0.0, atol=0.05)


# ----------------------------------------------------------------------------- CSV


def _write(path, text):
    path.write_text(text)
    return path


def test_csv_interpolation_and_hold_beyond_the_ends(tmp_path):
    path = _write(tmp_path / "path.csv", "t, y, z\n1.0, 0.0, 0.0\n2.0, 0.4, -0.2\n4.0, -0.4, 0.2\n")
    times, yz = load_trajectory_csv(path)
    np.testing.assert_array_equal(times, [1.0, 2.0, 4.0])
    np.testing.assert_allclose(yz, [[0, 0], [0.4, -0.2], [-0.4, 0.2]])
    query = jnp.array([0.0, 1.0, 1.5, 2.0, 3.0, 3.5, 4.0, 10.0])
    p = np.asarray(csv_on_grid(query, jnp.asarray(times), jnp.asarray(yz)))
    expected = [[0, 0], [0, 0], [0.2, -0.1], [0.4, -0.2], [0.0, 0.0], [-0.2, 0.1], [-0.4, 0.2], [-0.4, 0.2]]
    np.testing.assert_allclose(p, expected, atol=1e-6)


def test_csv_scenario_through_target_position(tmp_path):
    path = _write(tmp_path / "path.csv", "t,y,z\n0,0.1,0.1\n2,0.5,-0.3\n")
    times, yz = load_trajectory_csv(path)
    ranges = _ranges({"csv": 1.0}, times, yz)
    targets = draw_many(_draw_keys(2), ranges)
    np.testing.assert_array_equal(targets.scenario_id, SCENARIOS.index("csv"))
    target = jax.tree.map(lambda x: x[0], targets)
    at = jax.jit(jax.vmap(target_position, in_axes=(0, None, None)))
    np.testing.assert_allclose(at(jnp.array([-1.0, 1.0, 5.0]), target, ranges), [[0.1, 0.1], [0.3, -0.1], [0.5, -0.3]],
                               atol=1e-6)


# ----------------------------------------------------------------------------- scenario draws


def _ranges(weights, times=np.array([0.0, 1.0]), yz=np.zeros((2, 2))):
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return ScenarioRanges(scenario_weights=f(scenario_weights_array(weights)), fixed_half_range_m=f([0.8, 0.5]),
                          square_side_m=f([0.6, 1.2]), circle_radius_m=f([0.3, 0.6]), target_speed_m_s=f([0.2, 0.5]),
                          blink_period_s=f([2.0, 3.0]), blink_half_range_m=f([0.6, 0.45]), trajectory_t_s=f(times), trajectory_yz_m=f(yz),
                          random_half_range_m=f(RANDOM_HALF_RANGE_M), random_frequency_hz=f([0.05, 0.3]),
                          random_max_speed_m_s=f(RANDOM_MAX_SPEED_M_S), random_max_accel_m_s2=f(RANDOM_MAX_ACCEL_M_S2))


RANDOM_HALF_RANGE_M, RANDOM_MAX_SPEED_M_S, RANDOM_MAX_ACCEL_M_S2 = [0.6, 0.45], 0.3, 0.4


draw_many = jax.jit(jax.vmap(sample_target, in_axes=(0, None)))


def _draw_keys(seed, n=4000):  # one batch size for every draw: one compile
    return jax.random.split(jax.random.PRNGKey(seed), n)


@pytest.mark.parametrize("name", ["fixed", "square", "circle", "blinking", "random"])
def test_single_weight_always_draws_that_scenario(name):
    targets = draw_many(_draw_keys(0), _ranges({name: 1.0}))
    np.testing.assert_array_equal(targets.scenario_id, SCENARIOS.index(name))


def test_weights_set_the_scenario_frequencies():
    targets = draw_many(_draw_keys(1), _ranges({"fixed": 1.0, "circle": 3.0}))
    ids = np.asarray(targets.scenario_id)
    assert set(np.unique(ids)) == {SCENARIOS.index("fixed"), SCENARIOS.index("circle")}
    assert np.mean(ids == SCENARIOS.index("circle")) == pytest.approx(0.75, abs=0.03)
    # drawn parameters within their ranges
    assert np.all(np.abs(np.asarray(targets.fixed_yz_m)) <= [0.8, 0.5])
    assert np.all((targets.speed_m_s >= 0.2) & (targets.speed_m_s <= 0.5))
    assert np.all((targets.blink_period_s >= 2.0) & (targets.blink_period_s <= 3.0))
    assert set(np.unique(targets.direction)) == {-1.0, 1.0}


def test_random_paths_are_smooth_bounded_and_differ_between_keys():
    ranges = _ranges({"random": 1.0})
    targets = jax.tree.map(lambda x: x[:64], draw_many(_draw_keys(3), ranges))
    dt = 0.01
    t = jnp.arange(0.0, 20.0, dt)
    p = np.asarray(random_on_grid(t, targets, ranges))  # (episodes, T, 2)
    assert np.all(np.abs(p) <= np.asarray(RANDOM_HALF_RANGE_M) + 1e-5)
    speed = np.linalg.norm(np.diff(p, axis=1), axis=-1) / dt
    accel = np.linalg.norm(np.diff(p, n=2, axis=1), axis=-1) / dt ** 2
    assert speed.max() <= RANDOM_MAX_SPEED_M_S * 1.01 and accel.max() <= RANDOM_MAX_ACCEL_M_S2 * 1.01
    assert speed.max() > 0.5 * RANDOM_MAX_SPEED_M_S  # the limits bind: paths are not all crawling
    assert np.min(np.abs(p[1:, :, :] - p[:1, :, :]).max(axis=(1, 2))) > 0.05  # every path differs from the first


def test_unknown_scenario_weight_raises():
    with pytest.raises(ConfigError, match="unknown scenario 'zigzag'"):
        scenario_weights_array({"zigzag": 1.0})


# ----------------------------------------------------------------------------- in the env


def test_fixed_target_held_constant_in_the_env():
    first, r = h.run("mixed")
    g = h.group(r, "zero")
    env_cfg = h.CONFIG.env
    target = g["target_position_m"]
    np.testing.assert_array_equal(target, np.broadcast_to(target[:, :1], target.shape))
    np.testing.assert_allclose(target[:, 0, :], first["target_position_m"][h.GROUPS["zero"]], atol=1e-6)
    np.testing.assert_allclose(target[..., 0], env_cfg.standoff_m)
    offsets = target[:, 0, 1:] - [0.0, env_cfg.hover_height_m]
    assert np.all(np.abs(offsets) <= np.asarray(env_cfg.fixed_half_range_m) + 1e-6)
    assert np.abs(offsets).max(axis=0).min() > 0.2  # different episodes, different positions
    np.testing.assert_allclose(g["mocap_pos"], target, atol=1e-6)  # the rendered target is where it is tracked


def test_square_target_in_the_env_runs_along_a_square():
    combo = h.COMBOS[0]
    assert combo[0] == (("square", 1.0),)
    _, r = h.run("mixed", *combo)
    g = h.group(r, "zero")
    env_cfg = h.CONFIG.env
    yz = g["target_position_m"][..., 1:] - [0.0, env_cfg.hover_height_m]
    half = np.abs(yz).max(axis=2)  # (episodes, steps): half side, constant per episode
    np.testing.assert_allclose(half, np.broadcast_to(half[:, :1], half.shape), atol=1e-5)
    low, high = env_cfg.square_side_m
    assert np.all((2 * half[:, 0] >= low - 1e-5) & (2 * half[:, 0] <= high + 1e-5))
    step = np.linalg.norm(np.diff(yz, axis=1), axis=2) / (1 / env_cfg.policy_rate_hz)
    median = np.median(step, axis=1)
    assert np.all((median >= env_cfg.target_speed_m_s[0] - 1e-4) & (median <= env_cfg.target_speed_m_s[1] + 1e-4))
