"""The gain and saturation report of uavjax.evaluation.command_gain on policies whose answer is known."""

import numpy as np
import pytest

from uavjax.control.pd import pd_ff_action
from uavjax.env.observation import OBS_SIZE, obs_field
from uavjax.evaluation.command_gain import action_rate, command_gain_report, offset_gain


def pd_ff(gains):
    """A PD+FF on the observation: its offset gain is kp on both axes until it saturates."""
    gains = np.asarray(gains)
    return lambda obs: pd_ff_action(gains, obs_field(obs, "image_offset"), obs_field(obs, "offset_rate"),
                                    obs_field(obs, "target_velocity"))


def observations(offsets):
    """Observations (N, D) with the given image offsets (N, 2), the rest zero but in_view."""
    obs = np.zeros((len(offsets), OBS_SIZE))
    obs[:, :2] = offsets
    obs[:, -1] = 1.0
    return obs


def test_offset_gain_is_kp_of_a_pd_ff_and_zero_where_saturated():
    obs = observations([[0.01, -0.02], [0.5, 0.5]])
    obs[0, 2:4] = 0.3  # an offset rate: the kd term shifts the action, not the offset gain
    gains = offset_gain(pd_ff([12.0, 2.0, 1.0]), obs)
    np.testing.assert_allclose(gains[0], [12.0, 12.0], rtol=1e-6)
    np.testing.assert_allclose(gains[1], [0.0, 0.0], atol=1e-9)  # 12 * 0.5 + ... clipped at 1


def test_report_converts_to_m_s_per_m_and_counts_saturated_live_steps():
    offsets = np.array([[0.01, 0.0], [0.0, -0.02], [0.3, 0.0], [0.0, 0.0]])
    obs = observations(offsets)
    policy = pd_ff([4.0, 0.0, 0.0])
    action = policy(obs)
    alive = np.array([1.0, 1.0, 1.0, 0.0])  # the saturated step (4 * 0.3 -> 1) is live, the last is not
    scale_m = np.array([1.4, 1.0])
    report = command_gain_report(policy, obs, action, alive, scale_m, max_speed_m_s=2.0)
    np.testing.assert_allclose(report["gain_m_s_per_m"], [4.0 * 2.0 / 1.4, 4.0 * 2.0 / 1.0], rtol=1e-6)
    np.testing.assert_allclose(report["full_scale_error_m"], [1.4 / 4.0, 1.0 / 4.0], rtol=1e-6)
    assert report["saturated_fraction"] == pytest.approx(1 / 3)
    assert (report["centred_steps"], report["live_steps"]) == (2, 3)


def test_report_refuses_mismatched_steps():
    obs = observations(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="different steps"):
        command_gain_report(pd_ff([1.0, 0.0, 0.0]), obs, np.zeros((2, 2)), np.ones(3), [1.0, 1.0], 1.0)


def test_action_rate_counts_only_consecutive_live_steps():
    action = np.array([[[0.0, 0.0]], [[0.3, -0.4]], [[0.3, -0.4]], [[-1.0, 1.0]]])  # (T=4, N=1, 2)
    alive = np.array([[1.0], [1.0], [1.0], [0.0]])  # the jump to the dead last step does not count
    assert action_rate(action, alive) == pytest.approx((0.25 + 0.0) / 2)
