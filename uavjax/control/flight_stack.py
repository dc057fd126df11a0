"""The autopilot cascade, as on a camera drone: velocity -> attitude -> body rate -> rotor mixer.

Runs at physics rate. Input: a world-frame velocity command (the policy commands y and z; the
stack itself holds the forward standoff along x and yaw = 0). Output: rotor thrust commands (N),
saturated to each rotor's limits. The rotors' first-order lag is the plant's (MuJoCo actuator
dynamics), not modelled here. Knows nothing of targets or rewards.
"""

from __future__ import annotations

import math

import flax.struct
import jax.numpy as jnp

from uavjax.config import FlightStackConfig
from uavjax.leaves import f32
from uavjax.sim.model import QuadrotorModel

GRAVITY_M_S2 = 9.81


@flax.struct.dataclass
class FlightStackParams:
    """Plant constants and cascade gains as arrays (pytree leaves, so they can be swept)."""

    mass_kg: jnp.ndarray
    inertia_kg_m2: jnp.ndarray  # (3,)
    mixer: jnp.ndarray  # (4, 4)
    max_thrust_n: jnp.ndarray  # (4,)
    velocity_gain: jnp.ndarray
    forward_position_gain: jnp.ndarray
    max_accel_m_s2: jnp.ndarray
    tan_max_tilt: jnp.ndarray
    attitude_gain: jnp.ndarray
    yaw_gain: jnp.ndarray
    max_rate_rad_s: jnp.ndarray
    rate_gain: jnp.ndarray


def make_flight_stack_params(quad: QuadrotorModel, gains: FlightStackConfig) -> FlightStackParams:
    """Collects the plant's constants (from the MJCF) and the cascade gains."""
    return FlightStackParams(
        mass_kg=f32(quad.mass_kg),
        inertia_kg_m2=f32(quad.inertia_kg_m2),
        mixer=f32(quad.mixer),
        max_thrust_n=f32(quad.max_thrust_n),
        velocity_gain=f32(gains.velocity_gain),
        forward_position_gain=f32(gains.forward_position_gain),
        max_accel_m_s2=f32(gains.max_accel_m_s2),
        tan_max_tilt=f32(math.tan(math.radians(gains.max_tilt_deg))),
        attitude_gain=f32(gains.attitude_gain),
        yaw_gain=f32(gains.yaw_gain),
        max_rate_rad_s=f32(gains.max_rate_rad_s),
        rate_gain=f32(gains.rate_gain),
    )


def quat_to_matrix(quat: jnp.ndarray) -> jnp.ndarray:
    """Rotation matrix (body to world) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = quat / jnp.linalg.norm(quat)
    return jnp.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _clip_norm(vector: jnp.ndarray, max_norm: jnp.ndarray) -> jnp.ndarray:
    norm = jnp.linalg.norm(vector)
    return vector * jnp.minimum(1.0, max_norm / jnp.maximum(norm, 1e-9))


def desired_force(params: FlightStackParams, velocity_m_s, velocity_command_m_s) -> jnp.ndarray:
    """Velocity loop: the world-frame force (N) that the rotors should produce, tilt-limited."""
    accel = _clip_norm(params.velocity_gain * (velocity_command_m_s - velocity_m_s), params.max_accel_m_s2)
    force = params.mass_kg * (accel + jnp.array([0.0, 0.0, GRAVITY_M_S2]))
    force_z = jnp.maximum(force[2], 0.2 * params.mass_kg * GRAVITY_M_S2)
    horizontal = _clip_norm(force[:2], force_z * params.tan_max_tilt)
    return jnp.concatenate([horizontal, force_z[None]])


def desired_attitude(force_n: jnp.ndarray, yaw_rad: jnp.ndarray) -> jnp.ndarray:
    """Rotation whose body z points along the force, with the given heading."""
    z_axis = force_n / jnp.linalg.norm(force_n)
    heading = jnp.array([jnp.cos(yaw_rad), jnp.sin(yaw_rad), 0.0])
    y_axis = jnp.cross(z_axis, heading)
    y_axis = y_axis / jnp.linalg.norm(y_axis)
    x_axis = jnp.cross(y_axis, z_axis)
    return jnp.stack([x_axis, y_axis, z_axis], axis=1)


def attitude_error(rotation: jnp.ndarray, rotation_desired: jnp.ndarray) -> jnp.ndarray:
    """SO(3) attitude error vee(R_d^T R - R^T R_d) / 2, body frame (rad for small angles)."""
    e = 0.5 * (rotation_desired.T @ rotation - rotation.T @ rotation_desired)
    return jnp.array([e[2, 1], e[0, 2], e[1, 0]])


def rotor_thrusts(params: FlightStackParams, quat, velocity_m_s, angular_velocity_rad_s,
                  velocity_command_m_s) -> jnp.ndarray:
    """The whole cascade: world velocity command (m/s) -> rotor thrust commands (N, (4,))."""
    rotation = quat_to_matrix(quat)
    force = desired_force(params, velocity_m_s, velocity_command_m_s)
    rotation_desired = desired_attitude(force, jnp.zeros(()))
    collective_n = force @ rotation[:, 2]
    error = attitude_error(rotation, rotation_desired)
    gains = jnp.stack([params.attitude_gain, params.attitude_gain, params.yaw_gain])
    rate_command = jnp.clip(-gains * error, -params.max_rate_rad_s, params.max_rate_rad_s)
    inertia = params.inertia_kg_m2
    torque = inertia * params.rate_gain * (rate_command - angular_velocity_rad_s) + jnp.cross(
        angular_velocity_rad_s, inertia * angular_velocity_rad_s
    )
    wrench = jnp.concatenate([collective_n[None], torque])
    return jnp.clip(params.mixer @ wrench, 0.0, params.max_thrust_n)


def velocity_command(params: FlightStackParams, position_m, image_plane_command_m_s, hold_x_m) -> jnp.ndarray:
    """World velocity command: x holds the position hold_x_m, y and z come from the policy."""
    forward = params.forward_position_gain * (hold_x_m - position_m[0])
    return jnp.concatenate([forward[None], image_plane_command_m_s])
