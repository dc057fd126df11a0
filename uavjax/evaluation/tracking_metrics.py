"""Tracking metrics of a batch of episodes, on either backend (the JAX evaluation, the C-engine loop).

`trace` is anything with the fields of uavjax.evaluation.rollout.Trace as (T, N, ...) arrays: image_offset,
uav_yz_m, target_yz_m, alive, failed. Imports no JAX.
"""

from __future__ import annotations

from uavjax.arrays import array_module

FAILED_ERROR = 2.0  # image error counted for every step after an episode failed (out of view is >= 1)


def count_failed(values, alive):
    """values (T, N, ...) where the episode is alive, FAILED_ERROR after it failed (the one place of this rule)."""
    xp = array_module(values, alive)
    alive = alive.reshape(alive.shape + (1,) * (values.ndim - alive.ndim))
    return xp.where(alive > 0, values, FAILED_ERROR)


def step_errors(trace):
    """(T, N) image error per step, FAILED_ERROR once an episode has failed."""
    xp = array_module(trace.image_offset, trace.alive)
    return count_failed(xp.linalg.norm(trace.image_offset, axis=-1), trace.alive)


SMOOTH_ERROR = 1e-4  # smooth_step_errors: sqrt(|offset|^2 + SMOOTH_ERROR^2), a finite gradient at offset 0


def smooth_step_errors(trace):
    """(T, N) step_errors with the norm smoothed at 0, for losses differentiated through episodes (bound, refine)."""
    xp = array_module(trace.image_offset, trace.alive)
    return count_failed(xp.sqrt(xp.sum(xp.square(trace.image_offset), axis=-1) + SMOOTH_ERROR ** 2), trace.alive)


def axis_errors(trace):
    """(T, N, 2) |image offset| in y and z per step, FAILED_ERROR once an episode has failed."""
    xp = array_module(trace.image_offset, trace.alive)
    return count_failed(xp.abs(trace.image_offset), trace.alive)


def episode_metrics(trace, tolerance: float, dt_s: float) -> dict:
    """Per-episode (N,) metrics: mean/RMS errors, arrival time (s), hold fraction, steady-phase error.

    steady_error is the mean image error from the arrival step (first step inside the tolerance) to the
    end: the approach phase, capped by the speed limit, left out. An episode that never arrives has no
    steady phase; its steady_error is its whole-episode mean error.
    """
    xp = array_module(trace.image_offset, trace.alive)
    error = step_errors(trace)
    axis_error = axis_errors(trace)
    num_steps = error.shape[0]
    inside = error < tolerance
    arrived = xp.any(inside, axis=0)
    arrival_step = xp.where(arrived, xp.argmax(inside, axis=0), num_steps)
    after_arrival = xp.arange(num_steps)[:, None] >= arrival_step[None, :]
    hold_fraction = xp.sum(inside & after_arrival, axis=0) / xp.maximum(xp.sum(after_arrival, axis=0), 1)
    steady_error = xp.sum(error * after_arrival, axis=0) / xp.maximum(xp.sum(after_arrival, axis=0), 1)
    position_error = xp.linalg.norm(trace.target_yz_m - trace.uav_yz_m, axis=-1)
    return {
        "mean_error": error.mean(axis=0),
        "steady_error": xp.where(arrived, steady_error, error.mean(axis=0)),
        "mean_error_y": axis_error[..., 0].mean(axis=0),
        "mean_error_z": axis_error[..., 1].mean(axis=0),
        "rms_error_y": xp.sqrt(xp.mean(xp.square(axis_error[..., 0]), axis=0)),
        "rms_error_z": xp.sqrt(xp.mean(xp.square(axis_error[..., 1]), axis=0)),
        "mean_position_error_m": xp.sum(position_error * trace.alive, axis=0) / xp.maximum(trace.alive.sum(axis=0), 1),
        "final_error": error[-1],
        "arrival_time_s": arrival_step * dt_s,
        "arrived": arrived.astype(xp.float32),
        "hold_fraction": xp.where(arrived, hold_fraction, 0.0),
        "failed": trace.failed,
    }
