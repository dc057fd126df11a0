"""Wind, gusts, offset noise and dropped detections: physics and sensing effects, no recompiles."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavjax.config import Config, ConfigError, override
from uavjax.env.disturbances import DisturbanceParams, gust_step
from uavjax.env.tracking import TrackingEnv

STEPS = 50  # 2 s at 25 Hz
f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731


@pytest.fixture(scope="module")
def rollout():
    config = override(Config(), {"env": {"start_jitter_m": 0.0, "lost_seconds": 1.0},
                                 "disturbance": {"gust_time_constant_s": 0.5}})
    env = TrackingEnv(config)
    traces = []

    @jax.jit
    def run(keys, params):
        traces.append(1)

        def episode(key):
            state = env.reset(key, params)

            def body(state, _):
                state = env.step(state, jnp.zeros(2), params)
                return state, (state.pipeline_state.qpos[1:3], state.obs, state.info["image_offset"],
                               state.info["terminated"], state.metrics["lost"])

            return state.info["wind_n"], jax.lax.scan(body, state, None, length=STEPS)[1]

        return jax.vmap(episode)(keys)

    def call(**strengths):
        base = env.params.disturbance
        disturbance = base.replace(**{k: f32(v) for k, v in strengths.items()})
        return jax.device_get(run(jax.random.split(jax.random.PRNGKey(0), 8), env.params.replace(disturbance=disturbance)))

    call.env, call.traces = env, traces
    return call


def test_steady_wind_pushes_the_uav_downwind_at_the_velocity_loop_droop(rollout):
    wind, (position, *_rest) = rollout(wind_force_n=[0.5, 0.5])
    env = rollout.env
    np.testing.assert_allclose(np.linalg.norm(wind, axis=1), 0.5, rtol=1e-5)
    drift = position[:, -1] - position[:, -10]  # over the last 9 steps (0.36 s), steady state
    direction = np.sum(drift * wind, axis=1) / (np.linalg.norm(drift, axis=1) * 0.5)
    assert np.all(direction > 0.95)
    # P velocity loop: steady velocity error = F / (m * velocity_gain)
    expected_speed = 0.5 / (env.quad.mass_kg * env.config.flight.velocity_gain)
    speed = np.linalg.norm(drift, axis=1) / (9 * env.dt)
    np.testing.assert_allclose(speed, expected_speed, rtol=0.15)
    _, (calm, *_rest) = rollout()
    assert np.abs(calm[:, -1] - calm[:, 0]).max() < 1e-4  # the default is no wind at all
    assert len(rollout.traces) == 1  # strengths are leaves: one compile


def test_dropped_detections_clear_the_flag_hold_the_offset_and_lose_the_target(rollout):
    _, (_, obs, true_offset, terminated, lost) = rollout(dropout_probability=1.0)
    in_view_flag = obs[..., -1]
    assert np.all(in_view_flag == 0)
    np.testing.assert_allclose(obs[:, :, 0:2], np.broadcast_to(obs[:, :1, 0:2], obs[:, :, 0:2].shape))
    first_lost = np.argmax(lost > 0, axis=1)
    assert np.all(lost.max(axis=1) == 1) and np.all(first_lost == 24)  # 1 s = 25 steps, the 25th step
    _, (_, obs_half, *_rest) = rollout(dropout_probability=0.5)
    assert 0.3 < obs_half[:, :20, -1].mean() < 0.7


def test_offset_noise_has_the_configured_spread(rollout):
    _, (_, obs, true_offset, *_rest) = rollout(offset_noise_std=0.05)
    noise = obs[:, :, 0:2] - true_offset
    assert abs(noise.std() - 0.05) < 0.005
    assert abs(noise.mean()) < 0.01


def test_gust_process_is_stationary_with_the_configured_std():
    params = DisturbanceParams(wind_force_n=f32([0.0, 0.0]), gust_force_std_n=f32(0.3),
                               gust_time_constant_s=f32(0.5), offset_noise_std=f32(0.0), dropout_probability=f32(0.0))

    def body(gust, key):
        gust = gust_step(key, gust, params, 0.04)
        return gust, gust

    _, gusts = jax.lax.scan(body, jnp.zeros(2), jax.random.split(jax.random.PRNGKey(1), 40_000))
    gusts = np.asarray(gusts)
    assert abs(gusts.std() - 0.3) < 0.03
    lag = int(0.5 / 0.04)  # correlation exp(-1) one time constant apart
    correlation = np.corrcoef(gusts[:-lag, 0], gusts[lag:, 0])[0, 1]
    assert abs(correlation - np.exp(-0.04 * lag / 0.5)) < 0.05


@pytest.mark.parametrize("change, field", [("disturbance.dropout_probability=1.5", "dropout_probability"),
                                           ("disturbance.gust_time_constant_s=0", "gust_time_constant_s"),
                                           ("disturbance.wind_force_n=1,0.5", "wind_force_n")])
def test_bad_disturbance_values_are_one_line_errors(change, field):
    with pytest.raises(ConfigError) as error:
        override(Config(), [change])
    assert field in str(error.value) and "\n" not in str(error.value)
