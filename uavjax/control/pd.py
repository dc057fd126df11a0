"""PD tracker on the policy's interface: image-plane offset and its rate -> velocity command."""

from __future__ import annotations

import jax.numpy as jnp


def pd_action(gains: jnp.ndarray, image_offset: jnp.ndarray, offset_rate: jnp.ndarray) -> jnp.ndarray:
    """Normalized velocity command in [-1, 1]^2; gains = (kp, kd), same gains on y and z."""
    kp, kd = gains[0], gains[1]
    return jnp.clip(kp * image_offset + kd * offset_rate, -1.0, 1.0)
