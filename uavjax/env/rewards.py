"""The reward family: named terms, each a few lines, combined by per-kind weights.

Every term is always computed and logged as reward/<name>; the reward kind (linear,
exponential, achievement, exponential+achievement) only sets the weights, which are pytree
leaves. Switching the kind, or staging the dynamic terms, therefore recompiles nothing.
Formulas and constants: docs/method.md.
"""

from __future__ import annotations

import flax.struct
import jax.numpy as jnp

from uavjax.config import REWARDS, ConfigError, RewardConfig
from uavjax.leaves import f32

TERMS = ("error", "velocity", "acceleration", "achievement", "precision", "action_rate", "termination")

# weight of each term per reward kind: (error, velocity, acceleration, achievement)
KIND_WEIGHTS = {
    "linear": (1.0, 0.0, 0.0, 0.0),
    "exponential": (1.0, 1.0, 1.0, 0.0),
    "achievement": (0.0, 0.0, 0.0, 1.0),
    "exponential+achievement": (0.0, 1.0, 1.0, 1.0),
}


@flax.struct.dataclass
class RewardParams:
    """Weights and constants of the reward (all leaves)."""

    weights: jnp.ndarray  # (4,) error, velocity, acceleration, achievement
    error_scale: jnp.ndarray
    velocity_weight: jnp.ndarray
    velocity_scale_m_s: jnp.ndarray
    accel_weight: jnp.ndarray
    accel_scale_m_s2: jnp.ndarray
    achievement_bands: jnp.ndarray  # (K,) decreasing tolerance bands on the image error
    achievement_levels: jnp.ndarray  # (K,) reward added on entering each band
    termination_penalty: jnp.ndarray
    action_rate_weight: jnp.ndarray  # smoothness: -w |a_t - a_(t-1)|^2, for every kind (0 = off)
    precision_weight: jnp.ndarray  # -w log(1 + e / precision_scale), for every kind (0 = off)
    precision_scale: jnp.ndarray


def make_reward_params(config: RewardConfig, kind: str | None = None, dynamic_terms: bool = True) -> RewardParams:
    """Reward leaves for a kind; dynamic_terms=False zeroes velocity and acceleration (staged reward)."""
    kind = config.kind if kind is None else kind
    if kind not in KIND_WEIGHTS:
        raise ConfigError(f"unknown reward '{kind}' (known: {', '.join(REWARDS)})")
    weights = list(KIND_WEIGHTS[kind])
    if not dynamic_terms:
        weights[1] = weights[2] = 0.0
    return RewardParams(
        weights=f32(weights),
        error_scale=f32(config.error_scale),
        velocity_weight=f32(config.velocity_weight),
        velocity_scale_m_s=f32(config.velocity_scale_m_s),
        accel_weight=f32(config.accel_weight),
        accel_scale_m_s2=f32(config.accel_scale_m_s2),
        achievement_bands=f32(config.achievement_bands),
        achievement_levels=f32(config.achievement_levels),
        termination_penalty=f32(config.termination_penalty),
        action_rate_weight=f32(config.action_rate_weight),
        precision_weight=f32(config.precision_weight),
        precision_scale=f32(config.precision_scale),
    )


def error_term(params: RewardParams, image_error) -> jnp.ndarray:
    """Linear in the error: -e / scale."""
    return -image_error / params.error_scale


def velocity_term(params: RewardParams, speed_m_s) -> jnp.ndarray:
    """Bounded in [-velocity_weight, 0]: w (exp(-(|v|/s)^2) - 1)."""
    return params.velocity_weight * (jnp.exp(-jnp.square(speed_m_s / params.velocity_scale_m_s)) - 1.0)


def acceleration_term(params: RewardParams, accel_m_s2) -> jnp.ndarray:
    """Bounded in [-accel_weight, 0]: w (exp(-(|a|/s)^2) - 1)."""
    return params.accel_weight * (jnp.exp(-jnp.square(accel_m_s2 / params.accel_scale_m_s2)) - 1.0)


def achievement_term(params: RewardParams, image_error) -> jnp.ndarray:
    """Piecewise constant: the sum of the levels of every band the error is inside."""
    return jnp.sum(jnp.where(image_error < params.achievement_bands, params.achievement_levels, 0.0))


def precision_term(params: RewardParams, image_error) -> jnp.ndarray:
    """Logarithmic in the error: -w log(1 + e / scale), steep near zero error, flat far from it."""
    return -params.precision_weight * jnp.log1p(image_error / params.precision_scale)


def action_rate_term(params: RewardParams, action_change) -> jnp.ndarray:
    """Smoothness penalty on the change of the normalized action since the last step: -w |da|^2."""
    return -params.action_rate_weight * jnp.sum(jnp.square(action_change))


def reward_terms(params: RewardParams, image_error, speed_m_s, accel_m_s2, failed,
                 action_change=None) -> dict[str, jnp.ndarray]:
    """Every named term, already weighted; the reward is their sum (action_change (2,): a_t - a_(t-1))."""
    w = params.weights
    action_change = jnp.zeros(2) if action_change is None else action_change
    return {
        "error": w[0] * error_term(params, image_error),
        "velocity": w[1] * velocity_term(params, speed_m_s),
        "acceleration": w[2] * acceleration_term(params, accel_m_s2),
        "achievement": w[3] * achievement_term(params, image_error),
        "precision": precision_term(params, image_error),
        "action_rate": action_rate_term(params, action_change),
        "termination": -params.termination_penalty * failed.astype(jnp.float32),
    }
