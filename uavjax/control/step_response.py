"""What a sampled velocity step response says about the loop: overshoot, ringing period, rise time, bandwidth.

numpy only; the signal is the velocity (m/s) at equal steps dt_s after a step of the command to
`amplitude` at t = 0 from rest, long enough to settle. The bandwidth is the first frequency where
the gain of the response (the DTFT of its sampled impulse response, the step's differences) falls
below 1 / sqrt(2), so it needs no model of the loop.
"""

from __future__ import annotations

import numpy as np

BANDWIDTH_GRID_HZ = np.linspace(0.005, 10.0, 2000)  # frequencies searched for the -3 dB point
RINGING_BAND = 0.005  # crossings of the final value count once past this fraction of the step (ripple ignored)


def _ringing_period(v: np.ndarray, times: np.ndarray) -> float | None:
    """Time between the first and third crossing of the final value (twice the first two's), None for fewer."""
    crossings, side = [], -1  # the response starts below its final value
    for index in range(len(v)):
        if side < 0 and v[index] > 1.0 + RINGING_BAND or side > 0 and v[index] < 1.0 - RINGING_BAND:
            side = -side
            crossings.append(times[index])
    if len(crossings) >= 3:
        return float(crossings[2] - crossings[0])
    return float(2.0 * (crossings[1] - crossings[0])) if len(crossings) == 2 else None


def step_metrics(velocity_m_s, dt_s: float, amplitude_m_s: float) -> dict:
    """{overshoot (fraction of the step), period_s (ringing, None without), rise_time_s (10-90%), bandwidth_hz}."""
    v = np.asarray(velocity_m_s, np.float64) / amplitude_m_s
    times = dt_s * np.arange(1, len(v) + 1)  # sample k is the velocity after k steps
    period = _ringing_period(v, times)
    impulse = np.diff(np.concatenate([[0.0], v]))
    searched = BANDWIDTH_GRID_HZ[BANDWIDTH_GRID_HZ < 0.5 / dt_s]  # below the Nyquist frequency
    gain = np.abs(np.exp(-2j * np.pi * np.outer(searched, times)) @ impulse)
    below = np.flatnonzero(gain < 1.0 / np.sqrt(2.0))
    return {"overshoot": float(max(v.max() - 1.0, 0.0)), "period_s": period,
            "rise_time_s": float(times[np.argmax(v >= 0.9)] - times[np.argmax(v >= 0.1)]),
            "bandwidth_hz": float(searched[below[0]]) if len(below) else None}
