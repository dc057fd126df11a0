"""TrackingEnv API: shapes, observation layout, termination vs truncation, auto-reset, one compile.

Every rollout comes from the shared harness (test_env_common): one jitted, vmapped rollout whose
episodes each get their own behaviour (see GROUPS there). Expected values are computed here from
geometry (the C engine's quaternion -> matrix, the MJCF's camera site), from the config and from
the recorded physics state, never copied from the env's output.
"""

import xml.etree.ElementTree as ET

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import test_env_common as h
from uavjax.config import SCENARIOS
from uavjax.env.observation import OBS_FIELDS, obs_field

pytestmark = h.ONE_WORKER  # the shared rollout compiles and runs once, on one worker

DT = 1.0 / h.CONFIG.env.policy_rate_hz
STEPS = int(round(h.EPISODE_SECONDS * h.CONFIG.env.policy_rate_hz))
CAMERA = np.array([float(v) for v in ET.parse(h.MJCF).getroot().find(".//site[@name='camera']").get("pos").split()])
TAN_HALF = np.tan(np.radians([h.CONFIG.env.camera_hfov_deg, h.CONFIG.env.camera_vfov_deg]) / 2)
CENTRE = np.array([0.0, h.CONFIG.env.hover_height_m])


@pytest.fixture(scope="module")
def mixed():
    return h.run("mixed")


def _rotation(quat):
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(quat, np.float64))
    return m.reshape(3, 3)


def _first_done(records):
    done = records["done"] > 0
    assert done.any(axis=1).all(), "every episode of this group should end"
    return np.argmax(done, axis=1)


# ----------------------------------------------------------------------------- smoke


def test_jit_reset_and_step_shapes():
    env = h.env()
    assert env.observation_size == 13 and env.action_size == 2
    state = jax.jit(env.reset)(jax.random.PRNGKey(3))
    assert state.obs.shape == (13,) and state.obs.dtype == jnp.float32
    assert np.all(np.isfinite(state.obs))
    assert float(state.done) == 0 and float(state.reward) == 0
    assert set(state.metrics) == set(h.run("mixed")[1]["metrics"])  # step (jitted in the rollout) logs the same


def test_rollout_shapes_and_no_nan(mixed):
    first, r = mixed
    assert first["obs"].shape == (h.EPISODES, 13)
    assert r["obs"].shape == (h.EPISODES, STEPS, 13)
    assert r["reward"].shape == r["done"].shape == (h.EPISODES, STEPS)
    assert all(v.shape == (h.EPISODES, STEPS) for v in r["metrics"].values())
    for name in ("obs", "next_obs", "reward"):
        assert np.all(np.isfinite(r[name])), name
    for name, value in r["metrics"].items():
        assert np.all(np.isfinite(value)), name


# ----------------------------------------------------------------------------- observation


def test_obs_field_names_and_slices():
    assert [name for name, _ in OBS_FIELDS] == [
        "image_offset", "offset_rate", "velocity", "target_velocity", "acceleration", "previous_action", "in_view"]
    assert [size for _, size in OBS_FIELDS] == [2, 2, 2, 2, 2, 2, 1]
    obs = jnp.arange(2 * 3 * 13, dtype=jnp.float32).reshape(2, 3, 13)  # batched
    start = 0
    for name, size in OBS_FIELDS:
        np.testing.assert_array_equal(obs_field(obs, name), obs[..., start:start + size])
        start += size
    assert start == 13


def test_observation_fields_match_the_physics(mixed):
    _, r = mixed
    g = h.group(r, "placed")
    obs, qpos, qvel = g["obs"], g["qpos"], g["qvel"]
    target = np.array([h.CONFIG.env.standoff_m, *(CENTRE + h.PLACED_YZ)])
    np.testing.assert_allclose(g["target_position_m"], np.broadcast_to(target, g["target_position_m"].shape), atol=1e-6)
    expected = np.zeros(obs.shape[:2] + (2,))
    for e in range(obs.shape[0]):
        for t in range(obs.shape[1]):
            rotation = _rotation(qpos[e, t, 3:7])
            camera = qpos[e, t, :3] + rotation @ CAMERA
            heading = rotation[:2, 0] / np.linalg.norm(rotation[:2, 0])  # stabilized camera: yaw only
            yaw = np.array([[heading[0], -heading[1], 0], [heading[1], heading[0], 0], [0, 0, 1]])
            d = yaw.T @ (target - camera)
            expected[e, t] = d[1:] / d[0] / TAN_HALF
    assert np.abs(expected).max() < 1 and np.abs(expected[:, -1]).min() > 0.05  # in view, away from the centre
    np.testing.assert_allclose(obs_field(obs, "image_offset"), expected, atol=2e-5)
    np.testing.assert_array_equal(obs_field(obs, "in_view"), 1.0)
    np.testing.assert_allclose(obs_field(obs, "velocity"), qvel[..., 1:3] / h.CONFIG.env.max_speed_m_s, atol=1e-6)
    velocity = np.concatenate([np.zeros((obs.shape[0], 1, 2)), qvel[..., 1:3]], axis=1)
    np.testing.assert_allclose(obs_field(obs, "acceleration"), np.diff(velocity, axis=1) / DT / 5.0, atol=1e-4)
    offsets = obs_field(obs, "image_offset")
    np.testing.assert_allclose(obs_field(obs, "offset_rate")[:, 1:], np.diff(offsets, axis=1) / DT, atol=1e-3)
    # the target-velocity estimate: clipped rate x metres per offset at the nominal depth + own velocity
    scale_m = (h.CONFIG.env.standoff_m - CAMERA[0]) * TAN_HALF
    estimate_m_s = obs_field(obs, "offset_rate") * scale_m + qvel[..., 1:3]
    np.testing.assert_allclose(obs_field(obs, "target_velocity"), estimate_m_s / h.CONFIG.env.max_speed_m_s, atol=1e-5)
    pd = h.group(r, "pd")  # the PD tracker moves: a real rate, clipped at +-5
    rate = np.clip(np.diff(obs_field(pd["obs"], "image_offset"), axis=1) / DT, -5.0, 5.0)
    fresh = (pd["done"][:, :-1] > 0)[..., None]  # the step after a reset compares two episodes
    np.testing.assert_allclose(np.where(fresh, 0, obs_field(pd["obs"], "offset_rate")[:, 1:]), np.where(fresh, 0, rate),
                               atol=2e-3)
    assert np.abs(rate).max() > 0.5


def test_previous_action_is_the_clipped_action(mixed):
    _, r = mixed
    fly = h.group(r, "fly_out")
    np.testing.assert_array_equal(fly["action"], np.broadcast_to([1.5, 0.0], (32, STEPS, 2)))
    np.testing.assert_array_equal(obs_field(fly["obs"], "previous_action"), np.broadcast_to([1.0, 0.0], (32, STEPS, 2)))
    # clipped to +1, so the UAV flies at max speed, not 1.5 x max speed
    speed = fly["qvel"][:, 40:60, 1]  # 1.6 .. 2.4 s: settled, still inside the volume
    np.testing.assert_allclose(speed, h.CONFIG.env.max_speed_m_s, atol=0.02)
    pd = h.group(r, "pd")
    np.testing.assert_allclose(obs_field(pd["obs"], "previous_action"), pd["action"], atol=1e-7)


def test_in_view_flag_is_zero_outside_the_field_of_view(mixed):
    _, r = mixed
    g = h.group(r, "out_of_view")
    target = np.array([h.CONFIG.env.standoff_m, *(CENTRE + h.OUT_OF_VIEW_YZ)])
    relative = target - g["qpos"][..., :3]
    assert np.all(np.abs(relative[..., 1]) / relative[..., 0] > TAN_HALF[0])  # geometry: outside the half-FOV
    np.testing.assert_array_equal(obs_field(g["obs"], "in_view"), 0.0)
    np.testing.assert_array_equal(g["metrics"]["in_view"], 0.0)
    # held image offset while out of view: never changes, and no rate
    held = obs_field(g["obs"], "image_offset")
    np.testing.assert_array_equal(held, np.broadcast_to(held[:, :1], held.shape))
    np.testing.assert_array_equal(obs_field(g["obs"], "offset_rate"), 0.0)


# ----------------------------------------------------------------------------- episode end


def test_time_limit_is_truncation_not_termination(mixed):
    _, r = mixed
    g = h.group(r, "zero")
    assert STEPS == 150
    np.testing.assert_array_equal(g["done"][:, :-1], 0.0)
    np.testing.assert_array_equal(g["done"][:, -1], 1.0)
    np.testing.assert_array_equal(g["truncation"][:, -1], 1.0)
    np.testing.assert_array_equal(g["terminated"], 0.0)
    np.testing.assert_array_equal(g["truncation"][:, :-1], 0.0)
    np.testing.assert_allclose(g["time_s"][:, -1], h.EPISODE_SECONDS, atol=1e-4)
    np.testing.assert_array_equal(g["metrics"]["reward/termination"], 0.0)


def test_flying_out_of_the_volume_terminates_with_the_penalty(mixed):
    _, r = mixed
    g = h.group(r, "fly_out")
    k = _first_done(g)
    rows = np.arange(len(k))
    half_y = h.CONFIG.env.flight_half_extent_m[0]
    y = g["qpos"][..., 1]
    assert np.all(y[rows, k] > half_y) and np.all(y[rows, k - 1] <= half_y)  # ends exactly when it leaves
    fastest = 1.1 * h.CONFIG.env.max_speed_m_s  # the velocity loop overshoots by a few percent at most
    assert np.all((k + 1) * DT > (half_y - h.CONFIG.env.start_jitter_m) / fastest)
    np.testing.assert_array_equal(g["terminated"][rows, k], 1.0)
    np.testing.assert_array_equal(g["truncation"][rows, k], 0.0)
    np.testing.assert_array_equal(g["metrics"]["out_of_bounds"][rows, k], 1.0)
    np.testing.assert_array_equal(g["metrics"]["lost"][rows, k], 0.0)
    penalty = h.CONFIG.reward.termination_penalty
    np.testing.assert_allclose(g["metrics"]["reward/termination"][rows, k], -penalty)
    before = np.arange(STEPS)[None, :] < k[:, None]
    np.testing.assert_array_equal(g["metrics"]["reward/termination"][before], 0.0)
    terms = sum(g["metrics"][f"reward/{t}"][rows, k] for t in ("error", "velocity", "acceleration", "achievement"))
    np.testing.assert_allclose(g["reward"][rows, k], terms - penalty, rtol=1e-6, atol=1e-6)
    assert np.all(g["reward"][rows, k] < -penalty + 1.0)


def test_target_lost_after_lost_seconds(mixed):
    _, r = mixed
    g = h.group(r, "out_of_view")
    k = _first_done(g)
    rows = np.arange(len(k))
    t_end = (k + 1) * DT
    # lost_s is accumulated in float32 steps of dt, so allow one policy step
    assert np.all(np.abs(t_end - h.LOST_SECONDS) <= DT + 1e-6), np.unique(t_end)
    np.testing.assert_array_equal(g["terminated"][rows, k], 1.0)
    np.testing.assert_array_equal(g["metrics"]["lost"][rows, k], 1.0)
    np.testing.assert_array_equal(g["metrics"]["out_of_bounds"][rows, k], 0.0)
    np.testing.assert_allclose(g["metrics"]["reward/termination"][rows, k], -h.CONFIG.reward.termination_penalty)


def test_step_autoreset_starts_fresh_episodes(mixed):
    first, r = mixed
    g = h.group(r, "fly_out_reset")
    start_qpos = first["qpos"][h.GROUPS["fly_out_reset"]]
    start_yz = first["fixed_yz_m"][h.GROUPS["fly_out_reset"]]
    jitter = h.CONFIG.env.start_jitter_m
    for e in range(g["done"].shape[0]):
        ends = np.nonzero(g["done"][e] > 0)[0]
        assert len(ends) >= 2, "flying out at full speed should end at least two episodes in 6 s"
        assert np.all(g["terminated"][e, ends] == 1.0)
        # steps count up, restart from 0 after each end
        expected_steps, count = [], 0
        for t in range(STEPS):
            count += 1
            expected_steps.append(count)
            if t in ends:
                count = 0
        np.testing.assert_array_equal(g["steps"][e], expected_steps)
        np.testing.assert_array_equal(g["next_steps"][e, ends], 0)
        # the fresh state is at the start area again, the final state is not
        fresh_pos = g["next_qpos"][e, ends, :3]
        assert np.all(np.abs(fresh_pos[:, 1] - CENTRE[0]) <= jitter + 1e-6)
        assert np.all(np.abs(fresh_pos[:, 2] - CENTRE[1]) <= jitter + 1e-6)
        assert np.all(g["qpos"][e, ends, 1] > h.CONFIG.env.flight_half_extent_m[0])
        # every episode gets its own target and start: no replay of an earlier one
        targets = np.concatenate([start_yz[e][None], g["next_fixed_yz_m"][e, ends]])
        starts = np.concatenate([start_qpos[e][None, :3], fresh_pos])
        for i in range(len(targets)):
            for j in range(i):
                assert np.abs(targets[i] - targets[j]).max() > 1e-4, (e, i, j, targets)
                assert np.abs(starts[i] - starts[j]).max() > 1e-5, (e, i, j, starts)
        # the fresh target is where the env puts it, and the new episode really runs with it
        np.testing.assert_allclose(g["next_target_position_m"][e, ends, 1:], CENTRE + g["next_fixed_yz_m"][e, ends],
                                   atol=1e-6)
        after = ends[0] + 1
        np.testing.assert_allclose(g["target_position_m"][e, after, 1:], CENTRE + g["next_fixed_yz_m"][e, ends[0]],
                                   atol=1e-6)
    # where not done, the carried state is the stepped state
    not_done = g["done"] == 0
    np.testing.assert_array_equal(g["next_steps"][not_done], g["steps"][not_done])
    np.testing.assert_array_equal(g["next_obs"][not_done], g["obs"][not_done])


def test_nan_action_gives_finite_obs_and_acts_as_zero(mixed):
    _, r = mixed
    nan = h.group(r, "nan")
    assert np.all(np.isnan(nan["action"]))
    assert np.all(np.isfinite(nan["obs"])) and np.all(np.isfinite(nan["qpos"]))
    np.testing.assert_array_equal(obs_field(nan["obs"], "previous_action"), 0.0)
    np.testing.assert_array_equal(nan["metrics"]["diverged"], 0.0)
    np.testing.assert_array_equal(nan["terminated"], 0.0)
    first, _ = mixed
    start = first["qpos"][h.GROUPS["nan"], None, :3]
    assert np.abs(nan["qpos"][..., :3] - start).max() < 0.01  # hovers in place, like action 0


# ----------------------------------------------------------------------------- one compile


def test_rollout_compiles_once_for_all_scenarios_and_reward_kinds():
    signature = (h.EPISODES, STEPS)
    outputs = [h.run("mixed")] + [h.run("mixed", *combo) for combo in h.COMBOS]
    assert h.TRACES[signature] == 1, dict(h.TRACES)
    # compiles too, not only traces: jit's executable cache (private, used by JAX's own tests; fail, not skip,
    # if a JAX release drops it, so the check is moved to another counter rather than lost)
    assert hasattr(h.rollout_fn(), "_cache_size"), "jax.jit functions lost _cache_size(): count compiles another way"
    assert h.rollout_fn()._cache_size() == len([s for s in h.TRACES if h.TRACES[s]])
    # ...and the parameters really reached the traced code
    zero = h.GROUPS["zero"]
    scenarios = ["fixed"] + [combo[0][0][0] for combo in h.COMBOS]
    assert scenarios == ["fixed", "square", "circle", "blinking"]
    for name, (first, _) in zip(scenarios, outputs):
        np.testing.assert_array_equal(first["scenario_id"][zero], SCENARIOS.index(name))
    default, linear, staged, exponential = (out[1]["metrics"] for out in outputs)
    nonzero = lambda m, t: np.abs(m[f"reward/{t}"]).max() > 0  # noqa: E731
    assert [nonzero(default, t) for t in ("error", "velocity", "achievement")] == [False, True, True]
    assert [nonzero(linear, t) for t in ("error", "velocity", "achievement")] == [True, False, False]
    assert [nonzero(staged, t) for t in ("error", "velocity", "achievement")] == [False, False, True]
    assert [nonzero(exponential, t) for t in ("error", "velocity", "achievement")] == [True, True, False]


def test_brax_training_wrappers_run_the_env():
    """brax's own wrapper stack (episode limit, vmap, auto-reset) accepts the env unchanged."""
    from brax.envs.wrappers import training

    from uavjax.config import Config
    from uavjax.env.tracking import TrackingEnv

    env = TrackingEnv(Config())
    wrapped = training.wrap(env, episode_length=5)
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), 3))
    step = jax.jit(wrapped.step)
    for _ in range(6):
        state = step(state, jnp.ones((3, 2)) * 0.3)
    assert state.obs.shape == (3, env.observation_size)
    assert np.all(np.isfinite(np.asarray(state.obs)))
    assert np.all(np.asarray(state.info["steps"]) == 1)  # brax's counter restarted after its 5-step limit
