"""The 30 g micro quadrotor (mjcf/micro_quadrotor.xml, body-wrench actuators) under the same flight stack.

Expected constants come from the MJCF text (ElementTree), not from uavjax. The rollouts share
test_physics's jitted scan (one more MJX compilation, for this model); the C engine checks the
wrench MuJoCo applies and the MJX trajectory. Training, export and the C-engine closed loop on this
plant are in test_export.py.
"""

import math
import pathlib
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

import test_physics as phys
from uavjax.config import Config, override
from uavjax.control.pd import pd_action
from uavjax.env.observation import obs_field
from uavjax.deploy.fly_c_engine import draw_episodes, fly, scenario_ranges
from uavjax.sim.model import load_quadrotor

MJCF = pathlib.Path(__file__).resolve().parents[1] / "mjcf" / "micro_quadrotor.xml"
XML = ET.parse(MJCF).getroot()
TIMESTEP = float(XML.find("option").get("timestep"))
INERTIAL = XML.find(".//body[@name='quadrotor']/inertial")
MASS = float(INERTIAL.get("mass"))
INERTIA = [float(v) for v in INERTIAL.get("diaginertia").split()]
ACTUATORS = list(XML.find("actuator"))
TAU = [float(a.get("dynprm")) for a in ACTUATORS]
CTRLRANGE = np.array([[float(v) for v in a.get("ctrlrange").split()] for a in ACTUATORS])
HOVER = np.array([MASS * 9.81, 0.0, 0.0, 0.0])  # collective thrust N, roll, pitch, yaw moment N m
QPOS0 = np.concatenate([phys.START, [1.0, 0.0, 0.0, 0.0]])
ROLLOUTS = {
    "open_loop": (np.array([0.05, -0.02, 1.5, 0.99993, 0.005, -0.005, 0.01]), np.array([0.1, -0.2, 0.05, 0.05, -0.03, 0.05]),
                  HOVER * 0.95, HOVER * 0.98 + np.array([0.0, 2e-6, -1.5e-6, 1e-6]), True, np.zeros(2)),
    "motor_step": (QPOS0, np.zeros(6), HOVER, np.array([0.45, 0.004, -0.003, 0.001]), True, np.zeros(2)),
    "hover": (QPOS0, np.zeros(6), HOVER, np.zeros(4), False, np.zeros(2)),
    "step_y": (QPOS0, np.zeros(6), HOVER, np.zeros(4), False, np.array([0.5, 0.0])),
    "step_z": (QPOS0, np.zeros(6), HOVER, np.zeros(4), False, np.array([0.0, 0.5])),
}


@pytest.fixture(scope="module")
def rollouts():
    return phys.run_rollouts(MJCF, ROLLOUTS)


def test_micro_is_a_wrench_layout_with_the_mjcf_constants():
    quad = load_quadrotor(MJCF)
    big = load_quadrotor(phys.MJCF)
    assert quad.layout == "wrench" and big.layout == "rotors"
    assert quad.mass_kg == pytest.approx(MASS) and big.mass_kg / quad.mass_kg > 10  # clearly a different size
    np.testing.assert_allclose(quad.inertia_kg_m2, INERTIA)
    np.testing.assert_allclose(quad.motor_time_constant_s, TAU)
    np.testing.assert_allclose(quad.ctrl_range, CTRLRANGE)
    np.testing.assert_allclose(quad.hover_ctrl, HOVER, atol=1e-12)  # gears are unit axes: ctrl = wrench
    assert quad.rotor_positions_m.shape == (0, 3)


def test_allocation_matches_the_wrench_mujoco_applies():
    """allocation @ ctrl is [collective, roll, pitch, yaw] as the C engine applies it, for both MJCFs."""
    rng = np.random.default_rng(1)
    for mjcf in (MJCF, phys.MJCF):
        quad = load_quadrotor(mjcf)
        model, data = quad.mj_model, mujoco.MjData(quad.mj_model)
        for _ in range(3):
            ctrl = rng.uniform(quad.ctrl_range[:, 0], quad.ctrl_range[:, 1])
            mujoco.mj_resetData(model, data)
            data.act[:] = ctrl  # filter actuators apply their activation
            mujoco.mj_forward(model, data)
            wrench = np.concatenate([[data.qfrc_actuator[2]], data.qfrc_actuator[3:6]])
            np.testing.assert_allclose(quad.allocation @ ctrl, wrench, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(data.qfrc_actuator[:2], 0, atol=1e-12)


def test_mjx_matches_the_c_engine(rollouts):
    quad = load_quadrotor(MJCF)
    qpos0, qvel0, act0, ctrl, _, _ = ROLLOUTS["open_loop"]
    ref_qpos, ref_act = phys.c_engine_rollout(quad.mj_model, qpos0, qvel0, act0, ctrl, 2.0)
    qpos, _, act = (x[:len(ref_qpos)] for x in rollouts["open_loop"])
    tilt_deg = np.degrees(2 * np.arccos(np.clip(np.abs(ref_qpos[-1, 3]), 0, 1)))
    assert tilt_deg > 10.0 and np.linalg.norm(ref_qpos[-1, :3] - qpos0[:3]) > 0.1
    phys.assert_matches_c_engine(qpos, act, ref_qpos, ref_act, atol=2e-4)


def test_micro_hovers_in_place(rollouts):
    qpos, qvel, _ = rollouts["hover"]
    drift = np.linalg.norm(qpos[:, :3] - phys.START, axis=1)
    assert drift.max() < 0.01, f"hover drifted {drift.max():.4f} m"
    assert np.abs(qvel).max() < 0.01


@pytest.mark.parametrize("name,axis", [("step_y", 1), ("step_z", 2)])
def test_micro_velocity_step_response(rollouts, name, axis):
    qpos, qvel, _ = rollouts[name]
    phys.assert_step_response(qpos, qvel, axis, 0.5, TIMESTEP)


def test_micro_actuator_lag_is_the_mjcf_time_constant(rollouts):
    _, _, act = rollouts["motor_step"]
    _, _, act0, ctrl, _, _ = ROLLOUTS["motor_step"]
    fraction = (act - act0) / (ctrl - act0)
    t = (np.arange(len(act)) + 1) * TIMESTEP
    for index, tau in enumerate(TAU):
        assert np.interp(tau, t, fraction[:, index]) == pytest.approx(1 - math.exp(-1), abs=0.01)


def test_pd_tracker_centres_fixed_targets_on_the_micro_quad():
    """The PD tracker + flight stack on the micro plant (C engine, numpy): every target centred within 2 cm."""
    config = override(Config(), [f"env.mjcf_path={MJCF}", "env.episode_seconds=6", "env.lost_seconds=2"])
    gains = np.array([6.0, 0.3])
    policy = lambda obs: pd_action(gains, obs_field(obs, "image_offset"), obs_field(obs, "offset_rate"))  # noqa: E731
    start, targets = draw_episodes(config, "fixed", 6, 3, scenario_ranges(config))
    target = targets.fixed_yz_m + np.array([0.0, config.env.hover_height_m])
    assert np.median(np.linalg.norm(target - start, axis=1)) > 0.3  # targets start well away
    metrics, trace = fly(policy, config, start, targets)
    error_m = np.linalg.norm(trace.target_yz_m - trace.uav_yz_m, axis=-1)  # (T, N)
    settled = int(round(config.env.policy_rate_hz))  # the last second
    assert error_m[-settled:].max() < 0.02, error_m[-settled:].max(axis=0)
    assert np.all(metrics["failed"] == 0) and np.all(metrics["arrived"] == 1)
