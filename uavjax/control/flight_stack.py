"""The autopilot cascade, as on a camera drone: velocity -> attitude -> body rate -> actuator mixer.

Runs at physics rate. Input: a world-frame velocity command (the policy commands y and z; the
stack itself holds the forward standoff along x and yaw = 0). Output: actuator controls, saturated
to each actuator's ctrlrange: rotor thrusts (N) for a per-rotor layout, or (collective thrust N,
three body moments N m) for a body-wrench layout; the mixer read from the MJCF maps the desired
body wrench to either (uavjax/sim/model.py). Actuator lag is the plant's (MuJoCo actuator
dynamics), not modelled here. Knows nothing of targets or rewards.

Gains are per unit mass and inertia (accelerations per unit error), so one set of gains flies
plants of different size; the plant's mass, inertia and mixer scale them to forces and torques.

Backend-agnostic: every function runs on jax.numpy (inside the env, jit/vmap) and on numpy (the
C-engine reference loop), chosen by uavjax.arrays.array_module; this module imports no JAX.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from uavjax.arrays import array_module
from uavjax.config import FlightStackConfig

GRAVITY_M_S2 = 9.81


class FlightStackParams(NamedTuple):
    """Plant constants and cascade gains as arrays (a pytree: NamedTuples are, without registration)."""

    mass_kg: np.ndarray
    inertia_kg_m2: np.ndarray  # (3,) principal moments
    inertia_axes: np.ndarray  # (3, 3) principal axes in the body frame (columns)
    com_offset_m: np.ndarray  # (3,) centre of mass in the body frame (the free joint moves the body origin)
    mixer: np.ndarray  # (4, 4) body wrench [collective N, roll, pitch, yaw N m] -> actuator ctrl
    ctrl_low: np.ndarray  # (4,) actuator ctrlrange
    ctrl_high: np.ndarray  # (4,)
    velocity_gain: np.ndarray
    forward_position_gain: np.ndarray
    max_accel_m_s2: np.ndarray
    tan_max_command_tilt: np.ndarray
    attitude_gain: np.ndarray
    yaw_gain: np.ndarray
    max_rate_rad_s: np.ndarray
    rate_gain: np.ndarray

    def replace(self, **changes) -> "FlightStackParams":
        """A copy with some fields changed (as flax.struct dataclasses have)."""
        return self._replace(**changes)


def make_flight_stack_params(quad, gains: FlightStackConfig) -> FlightStackParams:
    """Collects the plant's constants (from the MJCF) and the cascade gains, as float32 numpy arrays."""
    f32 = lambda value: np.asarray(value, np.float32)  # noqa: E731
    return FlightStackParams(
        mass_kg=f32(quad.mass_kg),
        inertia_kg_m2=f32(quad.inertia_kg_m2),
        inertia_axes=f32(quad.inertia_axes),
        com_offset_m=f32(quad.com_offset_m),
        mixer=f32(quad.mixer),
        ctrl_low=f32(quad.ctrl_range[:, 0]),
        ctrl_high=f32(quad.ctrl_range[:, 1]),
        velocity_gain=f32(gains.velocity_gain),
        forward_position_gain=f32(gains.forward_position_gain),
        max_accel_m_s2=f32(gains.max_accel_m_s2),
        tan_max_command_tilt=f32(math.tan(math.radians(gains.max_command_tilt_deg))),
        attitude_gain=f32(gains.attitude_gain),
        yaw_gain=f32(gains.yaw_gain),
        max_rate_rad_s=f32(gains.max_rate_rad_s),
        rate_gain=f32(gains.rate_gain),
    )


RESPONSE_FACTORS = ("velocity_gain_scale", "attitude_time_constant_scale", "max_accel_scale", "tilt_cap_scale")


def with_response(params: FlightStackParams, velocity_gain_scale=1.0, attitude_time_constant_scale=1.0,
                  max_accel_scale=1.0, tilt_cap_scale=1.0) -> FlightStackParams:
    """The cascade with another response: velocity gain, attitude time constant (1 / gain) and both caps scaled.

    With the attitude loop a lag of time constant t behind a velocity loop of gain g, the velocity step
    response is second order, natural frequency sqrt(g / t), damping ratio 1 / (2 sqrt(g t)). Factors of
    1 return the same values (x * 1 and x / 1 are exact).
    """
    return params.replace(velocity_gain=params.velocity_gain * velocity_gain_scale,
                          attitude_gain=params.attitude_gain / attitude_time_constant_scale,
                          max_accel_m_s2=params.max_accel_m_s2 * max_accel_scale,
                          tan_max_command_tilt=params.tan_max_command_tilt * tilt_cap_scale)


def quat_to_matrix(quat):
    """Rotation matrix (body to world) of a unit quaternion (w, x, y, z)."""
    xp = array_module(quat)
    w, x, y, z = quat / xp.linalg.norm(quat)
    return xp.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _clip_norm(xp, vector, max_norm):
    squared = xp.sum(vector * vector)
    norm = xp.where(squared > 0, xp.sqrt(xp.where(squared > 0, squared, 1.0)), 0.0)  # a finite gradient at 0
    return vector * xp.minimum(1.0, max_norm / xp.maximum(norm, 1e-9))


def desired_force(params: FlightStackParams, velocity_m_s, velocity_command_m_s):
    """Velocity loop: the world-frame force (N) that the rotors should produce, tilt-limited."""
    xp = array_module(params, velocity_m_s, velocity_command_m_s)
    accel = _clip_norm(xp, params.velocity_gain * (velocity_command_m_s - velocity_m_s), params.max_accel_m_s2)
    force = params.mass_kg * (accel + xp.array([0.0, 0.0, GRAVITY_M_S2]))
    force_z = xp.maximum(force[2], 0.2 * params.mass_kg * GRAVITY_M_S2)
    horizontal = _clip_norm(xp, force[:2], force_z * params.tan_max_command_tilt)
    return xp.concatenate([horizontal, force_z[None]])


def desired_attitude(force_n, yaw_rad):
    """Rotation whose body z points along the force, with the given heading."""
    xp = array_module(force_n, yaw_rad)
    z_axis = force_n / xp.linalg.norm(force_n)
    heading = xp.array([xp.cos(yaw_rad), xp.sin(yaw_rad), 0.0])
    y_axis = xp.cross(z_axis, heading)
    y_axis = y_axis / xp.linalg.norm(y_axis)
    x_axis = xp.cross(y_axis, z_axis)
    return xp.stack([x_axis, y_axis, z_axis], axis=1)


def attitude_error(rotation, rotation_desired):
    """SO(3) attitude error vee(R_d^T R - R^T R_d) / 2, body frame (rad for small angles)."""
    xp = array_module(rotation, rotation_desired)
    e = 0.5 * (rotation_desired.T @ rotation - rotation.T @ rotation_desired)
    return xp.array([e[2, 1], e[0, 2], e[1, 0]])


def body_wrench(params: FlightStackParams, quat, velocity_m_s, angular_velocity_rad_s, velocity_command_m_s):
    """Velocity, attitude and rate loops: the desired [collective thrust N, body torque N m (3)].

    velocity_m_s is the body origin's (world frame, as MuJoCo's free joint gives it), angular
    velocity in the body frame; the velocity loop flies the centre of mass.
    """
    xp = array_module(params, quat, velocity_m_s, angular_velocity_rad_s, velocity_command_m_s)
    rotation = quat_to_matrix(quat)
    com_velocity = velocity_m_s + rotation @ xp.cross(angular_velocity_rad_s, params.com_offset_m)
    force = desired_force(params, com_velocity, velocity_command_m_s)
    rotation_desired = desired_attitude(force, xp.zeros(()))
    collective_n = force @ rotation[:, 2]
    error = attitude_error(rotation, rotation_desired)
    gains = xp.stack([params.attitude_gain, params.attitude_gain, params.yaw_gain])
    rate_command = xp.clip(-gains * error, -params.max_rate_rad_s, params.max_rate_rad_s)
    axes = params.inertia_axes
    inertia = axes @ (params.inertia_kg_m2[:, None] * axes.T)  # (3, 3) body-frame inertia tensor
    torque = inertia @ (params.rate_gain * (rate_command - angular_velocity_rad_s)) + xp.cross(
        angular_velocity_rad_s, inertia @ angular_velocity_rad_s
    )
    return xp.concatenate([collective_n[None], torque])


def mix(params: FlightStackParams, wrench):
    """Body wrench -> actuator ctrl within ctrlrange; on saturation the torque is scaled down, not clipped.

    The collective share is clipped to the limits first; the torque share is then scaled by the
    largest factor in [0, 1] that keeps every actuator in range, so a saturated demand keeps its
    torque direction and does not turn into extra (or missing) collective thrust, which per-actuator
    clipping does on plants with little angular authority (large quadrotors).
    """
    xp = array_module(params, wrench)
    collective = xp.clip(params.mixer[:, 0] * wrench[0], params.ctrl_low, params.ctrl_high)
    torque = params.mixer[:, 1:] @ wrench[1:]
    room = xp.where(torque > 0, params.ctrl_high - collective, params.ctrl_low - collective)
    moving = xp.abs(torque) > 1e-12
    ratio = xp.where(moving, room / xp.where(moving, torque, 1.0), 1.0)
    scale = xp.clip(xp.min(ratio), 0.0, 1.0)
    return xp.clip(collective + scale * torque, params.ctrl_low, params.ctrl_high)


def actuator_controls(params: FlightStackParams, quat, velocity_m_s, angular_velocity_rad_s, velocity_command_m_s):
    """The whole cascade: world velocity command (m/s) -> actuator ctrl (4,), within ctrlrange."""
    return mix(params, body_wrench(params, quat, velocity_m_s, angular_velocity_rad_s, velocity_command_m_s))


rotor_thrusts = actuator_controls  # the name for the per-rotor layout, where the controls are rotor thrusts


def velocity_command(params: FlightStackParams, position_m, image_plane_command_m_s, hold_x_m):
    """World velocity command: x holds the position hold_x_m, y and z come from the policy."""
    xp = array_module(params, position_m, image_plane_command_m_s, hold_x_m)
    forward = params.forward_position_gain * (hold_x_m - position_m[0])
    return xp.concatenate([forward[None], image_plane_command_m_s])
