"""Physics: MJX against the C engine, hover, velocity step responses, motor lag, the mixer.

Expected values come from the MJCF text itself (read with ElementTree, not through uavjax) and
from physics (m g, 1 - 1/e), never from uavjax's own output. All closed- and open-loop rollouts
run through one jitted, vmapped scan (compiled once per session), so the whole file costs a
single MJX compilation.
"""

import functools
import math
import pathlib
import xml.etree.ElementTree as ET

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from uavjax.config import FlightStackConfig
from uavjax.control.flight_stack import make_flight_stack_params, rotor_thrusts, velocity_command
from uavjax.sim.model import load_quadrotor

MJCF = pathlib.Path(__file__).resolve().parents[1] / "mjcf" / "quadrotor.xml"
XML = ET.parse(MJCF).getroot()
TIMESTEP = float(XML.find("option").get("timestep"))
GRAVITY = -float(XML.find("option").get("gravity").split()[2])
MASS = float(XML.find(".//body[@name='quadrotor']/inertial").get("mass"))
TAU = [float(a.get("dynprm")) for a in XML.find("actuator")]
START = np.array([0.0, 0.0, 1.5])
HORIZON_S = 10.0  # every rollout of the shared scan runs this long


@functools.lru_cache(maxsize=None)
def _plant(mjcf=MJCF):
    quad = load_quadrotor(mjcf)
    return quad, mjx.put_model(quad.mj_model), make_flight_stack_params(quad, FlightStackConfig())


@functools.lru_cache(maxsize=None)
def _rollout_fn(mjcf=MJCF):
    """jit(vmap(scan)): per rollout an initial (qpos, qvel, act), a fixed ctrl or a velocity command."""
    quad, model, flight = _plant(mjcf)
    template = mjx.make_data(model)
    steps = int(round(HORIZON_S / quad.timestep_s))

    def one(qpos, qvel, act, ctrl, open_loop, command_yz):
        data = template.replace(qpos=qpos, qvel=qvel, act=act, ctrl=ctrl)

        def body(data, _):
            cmd = velocity_command(flight, data.qpos[:3], command_yz, jnp.zeros(()))
            closed = rotor_thrusts(flight, data.qpos[3:7], data.qvel[:3], data.qvel[3:6], cmd)
            data = mjx.step(model, data.replace(ctrl=jnp.where(open_loop, ctrl, closed)))
            return data, (data.qpos, data.qvel, data.act)

        return jax.lax.scan(body, data, None, length=steps)[1]

    return jax.jit(jax.vmap(one))


# rollouts: name -> (qpos, qvel, act, ctrl, open_loop, command_yz)
HOVER_F = MASS * GRAVITY / 4
QPOS0 = np.concatenate([START, [1.0, 0.0, 0.0, 0.0]])
UNEQUAL = HOVER_F * np.array([1.001, 0.9997, 0.9993, 1.0003])  # roll, pitch and yaw torques at once
ROLLOUTS = {
    "open_loop": (np.array([0.05, -0.02, 1.5, 0.99993, 0.005, -0.005, 0.01]), np.array([0.1, -0.2, 0.05, 0.05, -0.03, 0.05]),
                  np.full(4, HOVER_F * 0.95), UNEQUAL, True, np.zeros(2)),
    "motor_step": (QPOS0, np.zeros(6), np.full(4, HOVER_F), np.array([2.0, 2.5, 1.0, 0.5]), True, np.zeros(2)),
    "hover": (QPOS0, np.zeros(6), np.full(4, HOVER_F), np.zeros(4), False, np.zeros(2)),
    "step_y": (QPOS0, np.zeros(6), np.full(4, HOVER_F), np.zeros(4), False, np.array([0.5, 0.0])),
    "step_z": (QPOS0, np.zeros(6), np.full(4, HOVER_F), np.zeros(4), False, np.array([0.0, 0.5])),
}


def run_rollouts(mjcf, rollouts: dict) -> dict:
    """name -> (qpos, qvel, act) (T, ...) of every rollout, in one call of the shared scan."""
    names = list(rollouts)
    args = [np.stack([rollouts[n][i] for n in names]) for i in range(6)]
    args = [jnp.asarray(a, jnp.float32) if a.dtype != bool else jnp.asarray(a) for a in args]
    qpos, qvel, act = jax.device_get(_rollout_fn(mjcf)(*args))
    return {n: (qpos[i], qvel[i], act[i]) for i, n in enumerate(names)}


def c_engine_rollout(model, qpos0, qvel0, act0, ctrl, seconds: float):
    """(qpos, act) after each mj_step of an open-loop rollout on the C engine."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos0
    data.qvel[:] = qvel0
    data.act[:] = act0
    data.ctrl[:] = ctrl
    ref_qpos, ref_act = [], []
    for _ in range(int(round(seconds / model.opt.timestep))):
        mujoco.mj_step(model, data)
        ref_qpos.append(data.qpos.copy())
        ref_act.append(data.act.copy())
    return np.array(ref_qpos), np.array(ref_act)


def assert_matches_c_engine(qpos, act, ref_qpos, ref_act, atol=1e-4):
    """MJX and C-engine trajectories agree (quaternions up to sign)."""
    np.testing.assert_allclose(act, ref_act, atol=atol)
    np.testing.assert_allclose(qpos[:, :3], ref_qpos[:, :3], atol=atol)
    quat, ref_quat = qpos[:, 3:], ref_qpos[:, 3:]
    quat = quat * np.sign(np.sum(quat * ref_quat, axis=1, keepdims=True))  # q and -q are the same rotation
    np.testing.assert_allclose(quat, ref_quat, atol=atol)


def assert_step_response(qpos, qvel, axis, command, timestep):
    """Rise to 90 % in (0.1, 1] s, < 10 % overshoot, settled after 3 s, other axes and x held."""
    velocity = qvel[:, axis]
    t = (np.arange(len(velocity)) + 1) * timestep
    reached = np.nonzero(velocity >= 0.9 * command)[0]
    assert len(reached), f"axis {axis} never reached 90% of the command"
    rise_s = t[reached[0]]
    assert rise_s <= 1.0, f"axis {axis}: 90% after {rise_s:.3f} s"
    assert rise_s > 0.1  # not instantaneous: attitude and motor dynamics sit in the loop
    overshoot = velocity.max() / command - 1
    assert overshoot < 0.10, f"axis {axis}: overshoot {100 * overshoot:.1f}%"
    np.testing.assert_allclose(velocity[t > 3.0], command, atol=0.01)
    other = [a for a in (1, 2) if a != axis][0]
    assert np.abs(qvel[:, other]).max() < 0.02
    assert np.abs(qpos[:, 0]).max() < 0.02  # the stack holds x


@pytest.fixture(scope="module")
def rollouts():
    return run_rollouts(MJCF, ROLLOUTS)


def test_plant_constants_read_from_the_mjcf():
    quad, _, _ = _plant()
    assert quad.timestep_s == pytest.approx(TIMESTEP)
    assert quad.mass_kg == pytest.approx(MASS)
    np.testing.assert_allclose(quad.motor_time_constant_s, TAU)


def test_mjx_step_matches_the_c_engine(rollouts):
    """2 s open loop with unequal thrusts (the vehicle rotates) and act != ctrl at the start."""
    quad, _, _ = _plant()
    qpos0, qvel0, act0, ctrl, _, _ = ROLLOUTS["open_loop"]
    ref_qpos, ref_act = c_engine_rollout(quad.mj_model, qpos0, qvel0, act0, ctrl, 2.0)
    qpos, _, act = (x[:len(ref_qpos)] for x in rollouts["open_loop"])

    # the test only means something if the vehicle really turned and moved
    tilt_deg = np.degrees(2 * np.arccos(np.clip(np.abs(ref_qpos[-1, 3]), 0, 1)))
    assert tilt_deg > 10.0
    assert np.linalg.norm(ref_qpos[-1, :3] - qpos0[:3]) > 0.1
    assert np.abs(ref_act[5] - act0).max() > 0.01  # the filter was still moving
    assert_matches_c_engine(qpos, act, ref_qpos, ref_act)


def test_hover_holds_position(rollouts):
    qpos, qvel, _ = rollouts["hover"]
    assert np.all(np.isfinite(qpos))
    assert len(qpos) * TIMESTEP == pytest.approx(10.0)
    drift = np.linalg.norm(qpos[:, :3] - START, axis=1)
    assert drift.max() < 0.01, f"hover drifted {drift.max():.4f} m"
    assert np.abs(qvel).max() < 0.01


@pytest.mark.parametrize("name,axis", [("step_y", 1), ("step_z", 2)])
def test_velocity_step_response(rollouts, name, axis):
    qpos, qvel, _ = rollouts[name]
    assert_step_response(qpos, qvel, axis, 0.5, TIMESTEP)


def test_motor_lag_is_first_order_with_the_mjcf_time_constant(rollouts):
    _, _, act = rollouts["motor_step"]
    _, _, act0, ctrl, _, _ = ROLLOUTS["motor_step"]
    fraction = (act - act0) / (ctrl - act0)  # (T, 4) share of the step completed after each physics step
    t = (np.arange(len(act)) + 1) * TIMESTEP
    for rotor in range(4):
        tau = TAU[rotor]
        at_tau = np.interp(tau, t, fraction[:, rotor])
        assert at_tau == pytest.approx(1 - math.exp(-1), abs=0.01)
        early = t <= 5 * tau
        np.testing.assert_allclose(fraction[early, rotor], 1 - np.exp(-t[early] / tau), atol=2e-3)
        # identified time constant from the response
        tau_fit = -t[early] / np.log(1 - fraction[early, rotor])
        np.testing.assert_allclose(tau_fit, tau, rtol=0.02)
        assert fraction[np.searchsorted(t, 10 * tau), rotor] > 0.999


def test_mixer_inverts_the_allocation():
    quad, _, _ = _plant()
    np.testing.assert_allclose(quad.allocation @ quad.mixer, np.eye(4), atol=1e-9)


def test_allocation_matches_the_wrench_mujoco_applies():
    """allocation @ thrusts is [collective, roll, pitch, yaw torque] as the C engine computes it."""
    quad, _, _ = _plant()
    model = quad.mj_model
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for _ in range(5):
        thrusts = rng.uniform(0.5, 2.5, 4)
        mujoco.mj_resetData(model, data)
        data.act[:] = thrusts  # filter actuators apply their activation
        mujoco.mj_forward(model, data)
        # free joint at identity attitude: qfrc[0:3] world force, qfrc[3:6] body torque
        wrench = np.concatenate([[data.qfrc_actuator[2]], data.qfrc_actuator[3:6]])
        np.testing.assert_allclose(quad.allocation @ thrusts, wrench, atol=1e-9)
        np.testing.assert_allclose(data.qfrc_actuator[:2], 0, atol=1e-12)
        np.testing.assert_allclose(quad.mixer @ wrench, thrusts, atol=1e-9)


def test_rotor_thrusts_at_hover_are_equal_and_carry_the_weight():
    _, _, flight = _plant()
    thrusts = np.asarray(jax.jit(rotor_thrusts)(flight, jnp.array([1.0, 0, 0, 0]), jnp.zeros(3), jnp.zeros(3), jnp.zeros(3)))
    np.testing.assert_allclose(thrusts, MASS * GRAVITY / 4, rtol=1e-5)
    assert thrusts.sum() == pytest.approx(MASS * GRAVITY, rel=1e-5)
