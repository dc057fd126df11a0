"""The episode's rules (target lost, out of the flight volume, flipped; lost/held timers), on either backend.

Shared by the env (jax.numpy) and the C-engine reference loop (numpy); imports no JAX.
"""

from __future__ import annotations

import math
from typing import NamedTuple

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
    flipped = quat_to_matrix(quat)[2, 2] < math.cos(math.radians(env.max_tilt_deg))
    return lost, out_of_bounds, flipped


class EpisodeStatus(NamedTuple):
    """One policy step's bookkeeping: timers (s) and the episode's flags (booleans)."""

    lost_s: object  # time since the target was last detected
    held_s: object  # time continuously inside the tolerance band
    lost: object
    out_of_bounds: object
    flipped: object
    diverged: object
    failed: object  # crashed (out of bounds, flipped, diverged), or lost where env.lost_terminates
    held: object
    terminated: object  # failed, or held where env.end_on_hold


def episode_status(lost_s, held_s, detected, image_error, position_m, quat, diverged, dt_s, env: EnvConfig):
    """Advances the lost/held timers by one policy step and evaluates the episode's rules (numpy or jax.numpy)."""
    xp = array_module(lost_s, held_s, detected, image_error, position_m, quat, diverged)
    lost_s = xp.where(detected, 0.0, lost_s + dt_s)
    held_s = xp.where(image_error < env.tolerance, held_s + dt_s, 0.0)
    position_m = xp.where(diverged, 0.0, position_m)
    quat = xp.where(diverged, xp.asarray([1.0, 0.0, 0.0, 0.0]), quat)
    lost, out_of_bounds, flipped = failures(position_m, quat, lost_s, env)
    failed = out_of_bounds | flipped | diverged | (lost & env.lost_terminates)
    held = held_s >= env.hold_seconds
    terminated = failed | (held & env.end_on_hold)
    return EpisodeStatus(lost_s, held_s, lost, out_of_bounds, flipped, diverged, failed, held, terminated)
