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


# The machine-readable description of every field (exported to policy.json by uavjax/deploy/export.py, so a
# user can rebuild the observation without uavjax; tests/test_export.py rebuilds it from policy.json alone).
# Each field is clip(signal / scale, -clip, clip) (clip None: no clip); scale is a number or a config key;
# non-finite values are replaced by 0. Every name in OBS_FIELDS needs an entry (tests/test_export.py checks).
OBS_SPEC = {
    "image_offset": {
        "signal": "seen_offset",
        "formula": "seen_offset = detected ? image_offset : seen_offset[k-1]; image_offset = camera.formula",
        "units": "normalized image units (+-1 = image edge; + = target left of / above the centre)",
        "scale": 1.0, "clip": None,
        "hold": "held at the last detected value while the target is not detected (in_view = 0)",
        "initial": "image_offset at the first frame, as seen (even when out of view)",
    },
    "offset_rate": {
        "signal": "seen_offset_rate",
        "formula": "(seen_offset[k] - seen_offset[k-1]) / policy_dt_s",
        "units": "1/s (normalized image units per second)",
        "scale": 1.0, "clip": "OFFSET_RATE_CLIP",
        "hold": "computed from the held seen_offset: 0 while undetected, a jump on reacquisition",
        "initial": "0",
    },
    "velocity": {
        "signal": "velocity_yz_m_s",
        "formula": "UAV world-frame velocity (y, z) of the body origin (MuJoCo free joint qvel[1:3]) / scale",
        "units": "m/s divided by scale (env.max_speed_m_s)",
        "scale": "env.max_speed_m_s", "clip": None,
        "hold": "none (measured every step)",
        "initial": "0 (the UAV starts at rest)",
    },
    "target_velocity": {
        "signal": "target_velocity_estimate_m_s",
        "formula": "clip(seen_offset_rate, -OFFSET_RATE_CLIP, OFFSET_RATE_CLIP) * offset_scale_m + velocity_yz_m_s; "
                   "offset_scale_m = (standoff_m - camera.position_body_m[0]) * camera.tan_half_fov (observation.constants)",
        "units": "m/s divided by scale (env.max_speed_m_s)",
        "scale": "env.max_speed_m_s", "clip": None,
        "hold": "from the held offset: equals the UAV velocity while the target is not detected",
        "initial": "0",
    },
    "acceleration": {
        "signal": "acceleration_yz_m_s2",
        "formula": "(velocity_yz_m_s[k] - velocity_yz_m_s[k-1]) / policy_dt_s / scale",
        "units": "m/s^2 divided by scale (ACCEL_SCALE_M_S2; not reward.accel_scale_m_s2)",
        "scale": "ACCEL_SCALE_M_S2", "clip": None,
        "hold": "none",
        "initial": "0",
    },
    "previous_action": {
        "signal": "previous_action",
        "formula": "the action the policy output at the previous step, after nan -> 0 and clip to [-1, 1]",
        "units": "normalized action in [-1, 1]",
        "scale": 1.0, "clip": None,
        "hold": "none",
        "initial": "0",
    },
    "in_view": {
        "signal": "detected",
        "formula": "1 if the target is detected this step (camera.in_view_rule), else 0",
        "units": "flag (0 or 1)",
        "scale": 1.0, "clip": None,
        "hold": "none",
        "initial": "camera.in_view_rule at the first frame",
    },
}
MIN_DEPTH_M = 1e-3  # depth of the target along the optical axis below which it counts as behind the camera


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
    depth = xp.maximum(relative[0], MIN_DEPTH_M)
    offset = relative[1:] / depth / tan_half_fov
    in_view = (relative[0] > MIN_DEPTH_M) & xp.all(xp.abs(offset) <= 1.0)
    return offset, in_view


def target_on_plane(uav_position_m, quat, camera_offset_m, offset, tan_half_fov, stabilized: bool, plane_x_m):
    """The world point (3,) seen at image offset `offset` on the plane x = plane_x_m, m (image_offset's inverse)."""
    xp = array_module(uav_position_m, quat, camera_offset_m, offset, tan_half_fov)
    camera_position = uav_position_m + quat_to_matrix(quat) @ camera_offset_m
    ray = camera_rotation(quat, stabilized) @ xp.concatenate([xp.ones(1), offset * tan_half_fov])
    return camera_position + ray * (plane_x_m - camera_position[0]) / ray[0]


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


def spec_number(value, config):
    """A spec scale/clip as a float: a number, a config key ('env.max_speed_m_s'), a constant of this module, or None."""
    if value is None or isinstance(value, (int, float)):
        return None if value is None else float(value)
    if "." in value:
        section, name = value.split(".")
        return float(getattr(getattr(config, section), name))
    return float(globals()[value])


def observation_spec(config) -> list[dict]:
    """OBS_FIELDS in order with their OBS_SPEC entries, index range and numbers resolved for a config."""
    missing = [name for name, _ in OBS_FIELDS if name not in OBS_SPEC]
    if missing:
        raise KeyError(f"observation field(s) without an OBS_SPEC entry: {', '.join(missing)}")
    fields = []
    for name, size in OBS_FIELDS:
        entry = dict(OBS_SPEC[name])
        entry.update(name=name, size=size, index=[OBS_SLICES[name].start, OBS_SLICES[name].stop],
                     scale=spec_number(entry["scale"], config), clip=spec_number(entry["clip"], config))
        fields.append(entry)
    return fields
