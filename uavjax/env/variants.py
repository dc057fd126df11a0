"""Vehicle variants a policy may meet: other autopilot responses, plants and latencies, each a fixed randomisation.

A variant is a set of randomization leaves (uavjax/config.py RandomizationConfig) held at one value,
on top of the config's nominal flight stack and plant, so the JAX env (EnvParams leaves, no
recompile) and the C engine (uavjax/deploy/fly_c_engine.py) fly the same vehicle. The responses
named are those of a small velocity step on the default plant (tests/test_autopilot_response.py
measures overshoot_60 on the JAX env; uavjax/deploy/vehicle_response.py measures any).

Imports nothing of uavjax: uavjax/config.py checks eval.selection_variants against these names.
"""

from __future__ import annotations

NOMINAL = "nominal"

# name -> (what it is, {randomization field: value})
VARIANTS: dict[str, tuple[str, dict[str, float]]] = {
    NOMINAL: ("the config's flight stack and plant, no randomisation", {}),
    "overshoot_60": ("velocity loop gain x3 over an attitude loop 3.8x slower: the velocity step overshoots "
                     "about 60% and rings with a period of about 1 s",
                     {"velocity_gain_scale": 3.0, "attitude_time_constant_scale": 3.8}),
    "overshoot_60_no_caps": ("the 60%-overshoot velocity loop with no tilt cap and the acceleration cap x10",
                             {"velocity_gain_scale": 3.0, "attitude_time_constant_scale": 3.8, "tilt_cap_scale": 100.0,
                              "max_accel_scale": 10.0}),
    "overshoot_30": ("velocity loop gain x1.5, attitude loop 2x slower: about 30% overshoot",
                     {"velocity_gain_scale": 1.5, "attitude_time_constant_scale": 2.0}),
    "half_bandwidth": ("velocity loop gain halved and attitude loop 2x slower: the nominal response, twice as slow",
                       {"velocity_gain_scale": 0.5, "attitude_time_constant_scale": 2.0}),
    "double_latency": ("the command one policy step late: the sampled loop's one-step delay doubled",
                       {"latency_steps": 1}),
    "latency_2": ("the command two policy steps late", {"latency_steps": 2}),
    "latency_3": ("the command three policy steps late", {"latency_steps": 3}),
    "slow_attitude": ("attitude loop 2x slower (velocity loop unchanged): about 17% overshoot",
                      {"attitude_time_constant_scale": 2.0}),
    "no_tilt_cap": ("the velocity loop's tilt cap raised to 89 deg", {"tilt_cap_scale": 100.0}),
    "no_caps": ("no tilt cap and the acceleration cap x10", {"tilt_cap_scale": 100.0, "max_accel_scale": 10.0}),
    "double_motor_lag": ("the motors' time constants doubled (the flight stack does not know)",
                         {"motor_time_constant_scale": 2.0}),
}


def variant_changes(name: str) -> list[str]:
    """The variant as config overrides, each changed randomization range held at one value ('section.field=v,v')."""
    return [f"randomization.{field}={value},{value}" for field, value in VARIANTS[name][1].items()]


def variant_names(text: str) -> tuple[str, ...]:
    """Comma-separated variant names ('' = none), in order; ValueError naming an unknown one and the known."""
    names = tuple(name.strip() for name in text.split(",") if name.strip())
    unknown = [name for name in names if name not in VARIANTS]
    if unknown:
        raise ValueError(f"unknown vehicle variant {unknown[0]!r} (known: {', '.join(VARIANTS)})")
    return tuple(dict.fromkeys(names))
