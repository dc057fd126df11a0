"""A policy's gain and saturation on the observations it flew: how hard it commands near the centre, how often at full scale.

    gains = offset_gain(policy, obs)                   # (N, 2) d action_i / d image_offset_i, central differences
    report = command_gain_report(policy, obs, action, alive, offset_scale_m, max_speed_m_s)

The gain is the diagonal of the Jacobian of the normalized action with respect to the image offset
(the other observation fields held: it is kp for a PD or PD+FF), taken at the visited observations
whose image offset is within `near_centre` of the centre, in velocity command per metre of target
motion at the nominal camera depth ((m/s)/m). `full_scale_error_m` is the error at which that gain
reaches a full-scale command (1 / gain in normalized units, in metres). The saturated fraction is
the fraction of live steps with any |action| above `saturation` (0.95); the action rate the mean
|a_t - a_(t-1)|^2 over consecutive live steps (what reward.action_rate_weight penalises). numpy only: policy is any
callable obs (..., D) -> action (..., 2), e.g. uavjax.deploy.numpy_policy.NumpyPolicy.
"""

from __future__ import annotations

import numpy as np

from uavjax.env.observation import OBS_SIZE, OBS_SLICES

SATURATION = 0.95  # |action| above this counts as a full-scale command
NEAR_CENTRE = 0.05  # |image offset| (normalized, per axis) within which the gain is taken


def offset_gain(policy, obs, delta: float = 1e-3) -> np.ndarray:
    """(N, 2) d action_i / d image_offset_i at each observation (N, D), by central differences of size delta."""
    obs = np.asarray(obs, np.float64).reshape(-1, np.shape(obs)[-1])
    columns = range(OBS_SLICES["image_offset"].start, OBS_SLICES["image_offset"].stop)
    gains = []
    for axis, column in enumerate(columns):
        up, down = obs.copy(), obs.copy()
        up[:, column] += delta
        down[:, column] -= delta
        gains.append((np.asarray(policy(up), np.float64)[:, axis] - np.asarray(policy(down), np.float64)[:, axis])
                     / (2.0 * delta))
    return np.stack(gains, axis=-1)


def centre_gain(policy, offset_scale_m, max_speed_m_s: float) -> list[float]:
    """Gain ((m/s)/m, y and z) at the centred observation at rest: target centred and in view, every other field 0."""
    obs = np.zeros((1, OBS_SIZE))
    obs[:, OBS_SLICES["in_view"]] = 1.0
    return (offset_gain(policy, obs)[0] * max_speed_m_s / np.asarray(offset_scale_m, np.float64)).tolist()


def action_rate(action, alive) -> float:
    """Mean |a_t - a_(t-1)|^2 (normalized action) over consecutive live steps; action (T, ..., 2), alive (T, ...)."""
    action, live = np.asarray(action, np.float64), np.asarray(alive, np.float64) > 0
    both = live[1:] & live[:-1]
    change = np.sum(np.square(action[1:] - action[:-1]), axis=-1)
    return float(change[both].mean()) if both.any() else float("nan")


def command_gain_report(policy, obs, action, alive, offset_scale_m, max_speed_m_s: float,
                        near_centre: float = NEAR_CENTRE, saturation: float = SATURATION) -> dict:
    """Gain near the centre ((m/s)/m, median per axis), full-scale error (m) and saturated fraction of live steps.

    obs (T, ..., D), action (T, ..., 2) and alive (T, ...) are the flown steps, time first (fly_c_engine's trace).
    """
    if not np.shape(obs)[:-1] == np.shape(action)[:-1] == np.shape(alive):
        raise ValueError(f"obs, action and alive cover different steps: {np.shape(obs)[:-1]}, "
                         f"{np.shape(action)[:-1]}, {np.shape(alive)}")
    rate = action_rate(action, alive)
    obs = np.asarray(obs, np.float64).reshape(-1, np.shape(obs)[-1])
    action = np.asarray(action, np.float64).reshape(-1, np.shape(action)[-1])
    live = np.asarray(alive, np.float64).reshape(-1) > 0
    offset = obs[:, OBS_SLICES["image_offset"]]
    centred = live & np.all(np.abs(offset) <= near_centre, axis=-1)
    scale_m = np.asarray(offset_scale_m, np.float64)
    gain = np.median(offset_gain(policy, obs[centred]), axis=0) if centred.any() else np.full(2, np.nan)
    saturated = np.any(np.abs(action[live]) > saturation, axis=-1)
    with np.errstate(divide="ignore"):  # a saturated controller's gain is 0: full scale at no error (inf)
        full_scale = scale_m / np.abs(gain)
    return {
        "gain_m_s_per_m": (gain * max_speed_m_s / scale_m).tolist(),
        "full_scale_error_m": full_scale.tolist(),
        "saturated_fraction": float(saturated.mean()) if live.any() else float("nan"),
        "action_rate": rate,
        "centred_steps": int(centred.sum()),
        "live_steps": int(live.sum()),
    }
