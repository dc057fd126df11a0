"""Domain randomisation: each per-episode draw reaches the plant or the camera, ranges never recompile."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavjax.config import MAX_LATENCY_STEPS, Config, ConfigError, override
from uavjax.env import observation as ob
from uavjax.control.step_response import step_metrics
from uavjax.env.randomization import draw_dynamics, episode_flight, episode_model
from uavjax.env.variants import VARIANTS
from uavjax.env.tracking import TrackingEnv
from uavjax.presets import PRESETS, preset

STEPS = 50  # 2 s at 25 Hz
ENVS = 4
# The y velocity (m/s) after each policy step of a 0.2 m/s y command step from hover, flown by the env before the
# autopilot's response was drawn (float32 as the env computes it, under tests/conftest.py's XLA flags)
TODAYS_STEP_RESPONSE = np.float32([
    0.00120165967, 0.0147997048, 0.0446016155, 0.0756978765, 0.100548871, 0.124412149, 0.14828594, 0.167120293,
    0.180174142, 0.190660924, 0.199148461, 0.204323247, 0.206837103, 0.208298951, 0.208943382, 0.208473623,
    0.207386002, 0.206296206, 0.205202922, 0.203998685, 0.202882379, 0.20201391, 0.20131436, 0.200715721,
    0.200268567, 0.199985847, 0.199801698, 0.199678466, 0.199624121, 0.199626878, 0.199653387, 0.19968988,
    0.199738815, 0.199793518, 0.199842498, 0.199884027, 0.199920997, 0.199952006, 0.19997479, 0.199990943,
    0.200002834, 0.200010642, 0.200014517, 0.200015858, 0.200015843, 0.200014725, 0.200012743, 0.200010493,
    0.200008392, 0.200006381,
])


@pytest.fixture(scope="module")
def rollout():
    config = override(Config(), {"env": {"start_jitter_m": 0.0}})
    env = TrackingEnv(config)
    traces = []

    @jax.jit
    def run(keys, params, actions):
        traces.append(1)

        def episode(key):
            state = env.reset(key, params)

            def body(state, action):
                state = env.step(state, action, params)
                return state, (state.pipeline_state.qpos[:3], state.pipeline_state.qvel[:3], state.obs,
                               state.info["image_offset"])

            return state.obs, state.info["dynamics"], jax.lax.scan(body, state, actions)[1]

        return jax.vmap(episode)(keys)

    def call(actions=None, **ranges):
        actions = jnp.zeros((STEPS, 2)) if actions is None else jnp.asarray(actions, jnp.float32)
        base = env.params.randomization
        changed = base.replace(**{k: jnp.asarray(v, getattr(base, k).dtype) for k, v in ranges.items()})
        keys = jax.random.split(jax.random.PRNGKey(0), ENVS)
        return jax.device_get(run(keys, env.params.replace(randomization=changed), actions))

    call.env, call.traces = env, traces
    return call


def _step_command(axis: int, value: float = 0.5) -> np.ndarray:
    actions = np.zeros((STEPS, 2), np.float32)
    actions[:, axis] = value
    return actions


def test_defaults_are_the_nominal_plant_and_camera(rollout):
    first_obs, dynamics, (position, _, obs, offset) = rollout()
    assert np.all(dynamics.mass_scale == 1) and np.all(dynamics.inertia_scale == 1)
    assert np.all(dynamics.thrust_scale == 1) and np.all(dynamics.motor_time_constant_scale == 1)
    assert np.all(dynamics.latency_steps == 0) and np.all(dynamics.linear_drag_n_s_m == 0)
    assert np.all(dynamics.camera_bias == 0) and np.all(dynamics.camera_pitch_error_rad == 0)
    np.testing.assert_array_equal(ob.obs_field(obs, "image_offset"), offset)  # the seen offset is the true one
    env = rollout.env
    np.testing.assert_allclose(position[:, -1, 2], env.config.env.hover_height_m, atol=2e-3)  # hovers


def test_nominal_autopilot_draw_is_todays_step_response_bit_for_bit(rollout):
    *_, (_, velocity, *_v) = rollout(actions=_step_command(0, 0.2))
    np.testing.assert_array_equal(velocity[:, :, 1], np.broadcast_to(TODAYS_STEP_RESPONSE, (ENVS, STEPS)))
    env = rollout.env
    flight = episode_flight(env.params.flight, draw_dynamics(jax.random.PRNGKey(2), env.params.randomization))
    for drawn, nominal in zip(flight, env.params.flight):  # the same flight stack values, bit for bit
        np.testing.assert_array_equal(drawn, nominal)


def test_the_overshoot_60_autopilot_rings_with_a_one_second_period(rollout):
    env = rollout.env
    nominal = step_metrics(rollout(actions=_step_command(0, 0.1))[2][1][0, :, 1], env.dt, 0.1)
    ranges = {name: [value, value] for name, value in VARIANTS["overshoot_60"][1].items()}
    _, dynamics, (_, velocity, *_v) = rollout(actions=_step_command(0, 0.1), **ranges)
    np.testing.assert_allclose(dynamics.velocity_gain_scale, 3.0)
    ringing = step_metrics(velocity[0, :, 1], env.dt, 0.1)
    assert nominal["overshoot"] < 0.08 and nominal["period_s"] is None, nominal  # today's: about 4%
    assert 0.5 < ringing["overshoot"] < 0.7 and 0.85 < ringing["period_s"] < 1.15, ringing
    slow = {name: [value, value] for name, value in VARIANTS["half_bandwidth"][1].items()}
    halved = step_metrics(rollout(actions=_step_command(0, 0.1), **slow)[2][1][0, :, 1], env.dt, 0.1)
    assert 0.4 < halved["bandwidth_hz"] / nominal["bandwidth_hz"] < 0.6, (halved, nominal)


def test_tilt_and_acceleration_caps_bound_the_velocity_loop(rollout):
    command = _step_command(0, 1.0)
    *_, (_, free, *_f) = rollout(actions=command)
    *_, (_, tilted, *_t) = rollout(actions=command, tilt_cap_scale=[0.3, 0.3])  # about 10 deg
    *_, (_, pushed, *_p) = rollout(actions=command, max_accel_scale=[0.4, 0.4])  # 2 m/s^2
    # after 0.2 s, accelerating at the cap from rest: at most g tan(10 deg) or 2 m/s^2 times 0.2 s
    assert np.all(tilted[:, 4, 1] < 9.81 * 0.3 * math.tan(math.radians(30)) * 0.2 + 0.02) and np.all(free[:, 4, 1] > 0.4)
    assert np.all(pushed[:, 4, 1] < 2.0 * 0.2 + 0.02)


def test_heavier_plant_sinks_under_the_nominal_flight_stack(rollout):
    *_, (nominal, *_r) = rollout()
    _, dynamics, (heavy, *_h) = rollout(mass_scale=[1.3, 1.3])
    np.testing.assert_allclose(dynamics.mass_scale, 1.3, rtol=1e-6)
    sink = nominal[:, -1, 2] - heavy[:, -1, 2]
    assert np.all(sink > 0.1), sink  # the stack's P velocity loop lacks 30% of the weight


def test_stronger_thrust_coefficient_climbs(rollout):
    *_, (nominal, *_r) = rollout()
    *_, (strong, *_s) = rollout(thrust_scale=[1.2, 1.2])
    assert np.all(strong[:, -1, 2] - nominal[:, -1, 2] > 0.05)


def test_linear_drag_slows_the_commanded_velocity(rollout):
    command = _step_command(0)
    *_, (_, free, *_r) = rollout(actions=command)
    *_, (_, dragged, *_d) = rollout(actions=command, linear_drag_n_s_m=[1.0, 1.0])
    env = rollout.env
    # steady state of the P velocity loop against drag: v = v_cmd * k m / (k m + c)
    km = env.config.flight.velocity_gain * env.quad.mass_kg
    expected = free[:, -1, 1] * km / (km + 1.0)
    np.testing.assert_allclose(dragged[:, -1, 1], expected, rtol=0.1)
    assert np.all(dragged[:, -1, 1] < 0.95 * free[:, -1, 1])


def test_latency_delays_the_response_by_whole_policy_steps(rollout):
    command = _step_command(0)
    *_, (_, prompt, *_p) = rollout(actions=command)
    _, dynamics, (_, late, *_l) = rollout(actions=command, latency_steps=[2, 2])
    assert np.all(dynamics.latency_steps == 2)
    np.testing.assert_allclose(late[:, :2, 1], 0.0, atol=1e-4)  # the first two steps still fly hover
    np.testing.assert_allclose(late[:, 2:, 1], prompt[:, :-2, 1], atol=2e-3)


def test_motor_time_constant_inertia_and_mass_reach_the_mjx_model(rollout):
    env = rollout.env
    params = env.params.randomization.replace(motor_time_constant_scale=jnp.array([2.0, 2.0]),
                                              inertia_scale=jnp.array([0.5, 1.5]), mass_scale=jnp.array([0.9, 0.9]))
    dynamics = draw_dynamics(jax.random.PRNGKey(3), params)
    model = episode_model(env.mjx_model, env.quad.body_id, dynamics)
    body = env.quad.body_id
    np.testing.assert_allclose(model.actuator_dynprm[:, 0], 2.0 * env.mjx_model.actuator_dynprm[:, 0], rtol=1e-6)
    np.testing.assert_allclose(model.body_mass[body], 0.9 * env.quad.mass_kg, rtol=1e-6)
    ratio = np.asarray(model.body_inertia[body]) / env.quad.inertia_kg_m2
    assert np.all((ratio >= 0.5) & (ratio <= 1.5)) and np.ptp(ratio) > 0  # one draw per axis
    np.testing.assert_array_equal(model.body_mass[:body], env.mjx_model.body_mass[:body])  # other bodies kept


def test_slower_motors_lag_more(rollout):
    command = _step_command(1)  # a climb: collective thrust through the motor lag
    *_, (_, quick, *_q) = rollout(actions=command)
    *_, (_, slow, *_s) = rollout(actions=command, motor_time_constant_scale=[4.0, 4.0])
    assert np.all(slow[:, 1, 2] < quick[:, 1, 2] - 1e-3)


def test_camera_bias_shifts_only_the_seen_offset(rollout):
    first_obs, dynamics, (_, _, obs, offset) = rollout(camera_bias=[0.1, 0.1])
    np.testing.assert_allclose(np.linalg.norm(dynamics.camera_bias, axis=-1), 0.1, rtol=1e-5)
    seen = ob.obs_field(obs, "image_offset")
    np.testing.assert_allclose(seen - offset, np.broadcast_to(dynamics.camera_bias[:, None], seen.shape), atol=1e-5)


def test_camera_pitch_error_shifts_the_vertical_offset(rollout):
    *_, (_, _, nominal_obs, _) = rollout()
    _, dynamics, (_, _, obs, _) = rollout(camera_pitch_error_deg=[3.0, 3.0])
    np.testing.assert_allclose(np.abs(np.rad2deg(dynamics.camera_pitch_error_rad)), 3.0, rtol=1e-5)
    shift = ob.obs_field(obs, "image_offset")[:, 0] - ob.obs_field(nominal_obs, "image_offset")[:, 0]
    env = rollout.env
    expected = -np.tan(dynamics.camera_pitch_error_rad) / math.tan(math.radians(env.config.env.camera_vfov_deg) / 2)
    np.testing.assert_allclose(shift[:, 1], expected, rtol=0.05, atol=2e-3)  # + pitch looks up: target lower
    np.testing.assert_allclose(shift[:, 0], 0.0, atol=1e-2)  # off-axis targets: small


def test_draws_cover_each_range_and_differ_per_episode():
    env_params = TrackingEnv(preset("robust")).params.randomization
    draws = jax.vmap(draw_dynamics, in_axes=(0, None))(jax.random.split(jax.random.PRNGKey(1), 512), env_params)
    for name, low, high in (("mass_scale", 0.8, 1.2), ("thrust_scale", 0.9, 1.1), ("linear_drag_n_s_m", 0.0, 0.3)):
        values = np.asarray(getattr(draws, name))
        assert values.min() >= low and values.max() <= high and np.ptp(values) > 0.8 * (high - low), name
    assert set(np.asarray(draws.latency_steps).tolist()) == {0, 1, 2}
    envelope = preset("envelope").randomization
    response = jax.vmap(draw_dynamics, in_axes=(0, None))(
        jax.random.split(jax.random.PRNGKey(1), 512), TrackingEnv(preset("envelope")).params.randomization)
    for name in ("velocity_gain_scale", "attitude_time_constant_scale", "max_accel_scale", "tilt_cap_scale"):
        low, high = getattr(envelope, name)
        values = np.asarray(getattr(response, name))
        assert values.min() >= low and values.max() <= high * (1 + 1e-6) and np.ptp(values) > 0.8 * (high - low), name
    np.testing.assert_array_equal(response.mass_scale, 1.0)  # its own keys: the other draws stay as they were
    assert np.all(np.linalg.norm(draws.camera_bias, axis=-1) <= 0.03 + 1e-6)
    signs = np.sign(np.asarray(draws.camera_pitch_error_rad))
    assert (signs > 0).any() and (signs < 0).any()


def test_every_range_change_reuses_one_compiled_rollout(rollout):
    rollout()
    rollout(mass_scale=[0.7, 1.3], latency_steps=[0, 3], linear_drag_n_s_m=[0.0, 0.5], camera_bias=[0.0, 0.2])
    assert len(rollout.traces) == 1


def test_randomization_is_off_in_the_method_preset_and_on_in_robust():
    for name in ("method", "cpu", "gpu", "tiny"):
        assert preset(name).randomization == Config().randomization, name
    assert "randomization" not in PRESETS["method"] and "disturbance" not in PRESETS["method"]
    robust = preset("robust")
    assert robust.randomization.mass_scale == (0.8, 1.2) and robust.randomization.latency_steps == (0, 2)
    assert robust.disturbance.gust_force_std_n > 0 and robust.td3 == preset("cpu").td3


@pytest.mark.parametrize("change,field", [
    ("randomization.mass_scale=0,1.2", "randomization.mass_scale"),
    ("randomization.thrust_scale=1.2,0.9", "randomization.thrust_scale"),
    ("randomization.latency_steps=0,99", "randomization.latency_steps"),
    ("randomization.latency_steps=0.5,1", "randomization.latency_steps"),
    ("randomization.linear_drag_n_s_m=-1,0", "randomization.linear_drag_n_s_m"),
    ("randomization.camera_pitch_error_deg=0,60", "randomization.camera_pitch_error_deg"),
    ("randomization.inertia_scale=nan,1", "randomization.inertia_scale"),
    ("randomization.mass_kg=1", "randomization.mass_kg"),
])
def test_bad_randomization_values_are_one_line_errors(change, field):
    with pytest.raises(ConfigError) as error:
        override(Config(), [change])
    assert field in str(error.value) and "\n" not in str(error.value)
    assert MAX_LATENCY_STEPS == 8
