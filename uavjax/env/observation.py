"""Camera model and the observation vector, defined in one place.

Pinhole camera on the UAV looking along +x (stabilized: level, following yaw only; or fixed to
the body). The image-plane offset of the target is normalized so that +-1 is the image edge:

    image_offset = (d_y / (d_x tan(hfov/2)),  d_z / (d_x tan(vfov/2)))

with d the target's position in the camera frame (x optical axis, y left, z up). Positive
offset means the target is left of / above the image centre, so a positive velocity command
in y / z moves the UAV towards centring it.

Observation (OBS_SIZE = 13), in this order:
    image_offset (2)      as seen; held at the last seen value while out of view
    offset_rate (2)       d(image_offset)/dt over one policy step, 1/s, clipped to +-OFFSET_RATE_CLIP
    velocity (2)          UAV world velocity in y, z, divided by max_speed_m_s
    target_velocity (2)   the target's y, z velocity as the camera sees it, divided by max_speed_m_s:
                          clipped offset_rate * offset_scale_m + UAV velocity, where offset_scale_m =
                          nominal camera depth (standoff - camera x offset) * tan(fov/2) is the metres of
                          target-plane motion per unit of normalized offset (the PD+FF's estimate)
    acceleration (2)      UAV world acceleration in y, z over one policy step, / ACCEL_SCALE_M_S2
    previous_action (2)   the last action in [-1, 1]
    in_view (1)           1 when the target is inside the field of view, else 0

Backend-agnostic like the flight stack (jax.numpy in the env, numpy on the C engine); no JAX import.
"""

from __future__ import annotations

import numpy as np

from uavjax.arrays import array_module
from uavjax.control.flight_stack import quat_to_matrix

OBS_FIELDS = (
    ("image_offset", 2),
    ("offset_rate", 2),
    ("velocity", 2),
    ("target_velocity", 2),
    ("acceleration", 2),
    ("previous_action", 2),
    ("in_view", 1),
)


def _slices() -> dict[str, slice]:
    start, out = 0, {}
    for name, size in OBS_FIELDS:
        out[name] = slice(start, start + size)
        start += size
    return out


OBS_SLICES = _slices()
OBS_SIZE = sum(size for _, size in OBS_FIELDS)
ACTION_SIZE = 2
OFFSET_RATE_CLIP = 5.0
ACCEL_SCALE_M_S2 = 5.0


def camera_rotation(quat, stabilized: bool):
    """Camera-to-world rotation: yaw only when stabilized (a gimbal), else the body's."""
    xp = array_module(quat)
    rotation = quat_to_matrix(quat)
    if not stabilized:  # static configuration choice, not a traced value
        return rotation
    heading = rotation[:2, 0] / xp.maximum(xp.linalg.norm(rotation[:2, 0]), 1e-9)
    return xp.array([[heading[0], -heading[1], 0.0], [heading[1], heading[0], 0.0], [0.0, 0.0, 1.0]])


def image_offset(uav_position_m, quat, camera_offset_m, target_position_m, tan_half_fov, stabilized: bool,
                 mount_rotation=None):
    """(offset (2,), in_view bool) of the target seen from the UAV's camera (mount_rotation: a mounting error)."""
    xp = array_module(uav_position_m, quat, camera_offset_m, target_position_m, tan_half_fov)
    camera_position = uav_position_m + quat_to_matrix(quat) @ camera_offset_m
    relative = camera_rotation(quat, stabilized).T @ (target_position_m - camera_position)
    if mount_rotation is not None:  # static: a faulty camera mount, rotation relative to the nominal camera
        relative = mount_rotation.T @ relative
    depth = xp.maximum(relative[0], 1e-3)
    offset = relative[1:] / depth / tan_half_fov
    in_view = (relative[0] > 1e-3) & xp.all(xp.abs(offset) <= 1.0)
    return offset, in_view


def target_velocity_estimate(offset_rate, velocity_yz_m_s, offset_scale_m):
    """The target's (y, z) velocity in m/s from what the camera sees: clipped offset rate x metres per offset + own velocity."""
    xp = array_module(offset_rate, velocity_yz_m_s, offset_scale_m)
    return xp.clip(offset_rate, -OFFSET_RATE_CLIP, OFFSET_RATE_CLIP) * offset_scale_m + velocity_yz_m_s


def build_observation(seen_offset, offset_rate, velocity_yz_m_s, accel_yz_m_s2, previous_action, in_view,
                      max_speed_m_s, offset_scale_m):
    """Concatenates the observation fields in OBS_FIELDS order, scaled as documented above."""
    xp = array_module(seen_offset, offset_rate, velocity_yz_m_s, accel_yz_m_s2, previous_action, in_view)
    return xp.concatenate([
        seen_offset,
        xp.clip(offset_rate, -OFFSET_RATE_CLIP, OFFSET_RATE_CLIP),
        velocity_yz_m_s / max_speed_m_s,
        target_velocity_estimate(offset_rate, velocity_yz_m_s, offset_scale_m) / max_speed_m_s,
        accel_yz_m_s2 / ACCEL_SCALE_M_S2,
        previous_action,
        xp.asarray(in_view, np.float32)[None],
    ])


def observe(seen_offset_before, velocity_yz_before_m_s, sensed_offset, detected, velocity_yz_m_s, action, dt_s,
            max_speed_m_s, offset_scale_m):
    """One policy step's observation: (obs, seen_offset, accel_yz_m_s2); the offset is held while undetected."""
    xp = array_module(seen_offset_before, velocity_yz_before_m_s, sensed_offset, detected, velocity_yz_m_s, action)
    seen_offset = xp.where(detected, sensed_offset, seen_offset_before)
    offset_rate = (seen_offset - seen_offset_before) / dt_s
    accel_yz = (velocity_yz_m_s - velocity_yz_before_m_s) / dt_s
    obs = build_observation(seen_offset, offset_rate, velocity_yz_m_s, accel_yz, action, detected, max_speed_m_s,
                            offset_scale_m)
    return xp.where(xp.isfinite(obs), obs, 0.0), seen_offset, accel_yz


def offset_scale_m(standoff_m: float, camera_offset_m, tan_half_fov):
    """(2,) metres of target-plane motion per unit of normalized image offset at the nominal camera depth."""
    xp = array_module(camera_offset_m, tan_half_fov)
    return (standoff_m - camera_offset_m[0]) * xp.asarray(tan_half_fov)


def obs_field(obs, name: str):
    """One named field of an observation (works on batched observations too)."""
    return obs[..., OBS_SLICES[name]]
