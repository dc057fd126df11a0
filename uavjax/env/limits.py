"""The episode's failure rules (target lost, out of the flight volume, flipped), on either backend.

Shared by the env (jax.numpy) and the C-engine reference loop (numpy); imports no JAX.
"""

from __future__ import annotations

import math

from uavjax.arrays import array_module
from uavjax.config import EnvConfig
from uavjax.control.flight_stack import quat_to_matrix


def failures(position_m, quat, lost_s, env: EnvConfig):
    """(lost, out_of_bounds, flipped) booleans of a UAV state; lost_s is the time out of view (s)."""
    xp = array_module(position_m, quat, lost_s)
    lost = lost_s >= env.lost_seconds
    out_of_bounds = (
        (xp.abs(position_m[1]) > env.flight_half_extent_m[0])
        | (xp.abs(position_m[2] - env.hover_height_m) > env.flight_half_extent_m[1])
        | (position_m[0] < -1.0) | (position_m[0] > env.standoff_m - 0.3)
    )
    flipped = quat_to_matrix(quat)[2, 2] < math.cos(math.radians(env.flip_tilt_deg))
    return lost, out_of_bounds, flipped
