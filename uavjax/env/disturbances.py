"""Disturbances and sensing faults: steady wind, gusts, image-offset noise, dropped detections.

All strengths are pytree leaves (DisturbanceParams), zero by default, so turning them on or
sweeping them for robustness curves never recompiles. Wind is a force (N) on the vehicle's
centre of mass in the image (YZ) plane: a steady part drawn per episode (uniform magnitude in a
range, uniform direction) plus a gust, an Ornstein-Uhlenbeck process per axis with the given
standard deviation and time constant. A dropped detection means the camera pipeline reports no
target for that step: the in-view flag drops and the last seen offset is held.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from uavjax.config import DisturbanceConfig
from uavjax.leaves import f32


@flax.struct.dataclass
class DisturbanceParams:
    """Strengths of the disturbances (leaves)."""

    wind_force_n: jnp.ndarray  # (2,) range of the steady wind magnitude
    gust_force_std_n: jnp.ndarray  # stationary standard deviation of each gust axis
    gust_time_constant_s: jnp.ndarray
    offset_noise_std: jnp.ndarray  # Gaussian noise on the seen image offset (normalized units)
    dropout_probability: jnp.ndarray  # chance that a step's detection is dropped


def make_disturbance_params(config: DisturbanceConfig) -> DisturbanceParams:
    """Leaves from the config section."""
    return DisturbanceParams(
        wind_force_n=f32(config.wind_force_n),
        gust_force_std_n=f32(config.gust_force_std_n),
        gust_time_constant_s=f32(config.gust_time_constant_s),
        offset_noise_std=f32(config.offset_noise_std),
        dropout_probability=f32(config.dropout_probability),
    )


def sample_wind(key: jax.Array, params: DisturbanceParams) -> jnp.ndarray:
    """The episode's steady wind force (y, z) in N."""
    key_magnitude, key_direction = jax.random.split(key)
    magnitude = jax.random.uniform(key_magnitude, (), minval=params.wind_force_n[0], maxval=params.wind_force_n[1])
    angle = jax.random.uniform(key_direction, (), minval=0.0, maxval=2.0 * jnp.pi)
    return magnitude * jnp.stack([jnp.cos(angle), jnp.sin(angle)])


def gust_step(key: jax.Array, gust_n: jnp.ndarray, params: DisturbanceParams, dt_s: float) -> jnp.ndarray:
    """One exact Ornstein-Uhlenbeck step of the gust force (y, z) in N."""
    decay = jnp.exp(-dt_s / params.gust_time_constant_s)
    noise = jax.random.normal(key, (2,)) * params.gust_force_std_n * jnp.sqrt(1.0 - decay**2)
    return decay * gust_n + noise


def sense(key: jax.Array, image_offset: jnp.ndarray, in_view, params: DisturbanceParams):
    """What the camera pipeline reports: (noisy offset (2,), detected bool)."""
    key_noise, key_drop = jax.random.split(key)
    noisy = image_offset + params.offset_noise_std * jax.random.normal(key_noise, (2,))
    detected = in_view & (jax.random.uniform(key_drop, ()) >= params.dropout_probability)
    return noisy, detected
