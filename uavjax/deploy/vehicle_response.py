"""The vehicle response a policy flies behind: the velocity step response on the C engine, over a training envelope.

    velocity_step(config)        # step_metrics of the config's vehicle (its fixed variant, if any)
    trained_response(config)     # policy.json's vehicle_response: the ranges trained behind and their responses

A small step (STEP_M_S) from hover, flown at physics rate: the loop's linear response, which sets
the stability of a policy closing its loop around it (a full-scale 1 m/s step meets the
acceleration cap and overshoots less). The envelope's spread is taken over the corners of its
velocity gain, attitude time constant and motor lag ranges (the small step meets no cap);
latency delays the response without changing its shape and is stated on its own. numpy only.
"""

from __future__ import annotations

import dataclasses
import itertools

import mujoco
import numpy as np

from uavjax.config import Config, RandomizationConfig, physics_dt, policy_dt
from uavjax.control.step_response import step_metrics
from uavjax.deploy.fly_c_engine import FLOWN_LEAVES, c_vehicle, fly_substeps

STEP_M_S = 0.1
STEP_SECONDS = 5.0  # long enough for the most lightly damped variant to settle
CORNER_LEAVES = ("velocity_gain_scale", "attitude_time_constant_scale", "motor_time_constant_scale")


def velocity_step(config: Config) -> dict:
    """step_metrics of the y velocity after a STEP_M_S velocity command step from hover (latency left out)."""
    quad, flight, _ = c_vehicle(config)
    data = mujoco.MjData(quad.mj_model)
    data.qpos[:] = [0.0, 0.0, config.env.hover_height_m, 1.0, 0.0, 0.0, 0.0]
    data.act[:] = quad.hover_act
    data.ctrl[:] = quad.hover_ctrl
    velocity = []
    for _ in range(int(round(STEP_SECONDS / physics_dt(config.env)))):
        fly_substeps(quad, data, flight, np.array([STEP_M_S, 0.0]), 1)
        velocity.append(data.qvel[1])
    return step_metrics(velocity, physics_dt(config.env), STEP_M_S)


def _spread(responses: list[dict]) -> dict:
    """{metric: [min, max]} over responses (None where no response has the metric, e.g. no ringing)."""
    spread = {}
    for key in responses[0]:
        values = [r[key] for r in responses if r[key] is not None]
        spread[key] = [min(values), max(values)] if values else None
    return spread


def trained_response(config: Config) -> dict:
    """The vehicle response the config trains behind: its randomization ranges and the velocity step response over
    their corners, beside the nominal vehicle's."""
    ranges = config.randomization
    ends = [tuple(dict.fromkeys(getattr(ranges, name))) for name in CORNER_LEAVES]  # (low, high), or one value
    corners = [dataclasses.replace(RandomizationConfig(), **{name: (v, v) for name, v in zip(CORNER_LEAVES, corner)})
               for corner in itertools.product(*ends)]
    nominal = dataclasses.replace(config, randomization=RandomizationConfig())
    dt = policy_dt(config.env)
    return {
        "note": "the autopilot and plant the policy was trained behind: randomization ranges drawn per episode "
                "(uavjax/env/randomization.py; factors on the flight stack's values) and the velocity step "
                f"response ({STEP_M_S} m/s step from hover, C engine) of the nominal vehicle and over the corners "
                f"of {', '.join(CORNER_LEAVES)}; fly it behind one whose response lies inside these",
        "trained_ranges": {name: list(getattr(ranges, name)) for name in FLOWN_LEAVES},
        "latency_s": [ranges.latency_steps[0] * dt, ranges.latency_steps[1] * dt],
        "velocity_step": {"amplitude_m_s": STEP_M_S, "nominal": velocity_step(nominal),
                          "over_trained_ranges": _spread([velocity_step(dataclasses.replace(nominal, randomization=c))
                                                          for c in corners])},
    }
