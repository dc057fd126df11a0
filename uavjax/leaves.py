"""Pytree leaves from configuration values."""

import jax.numpy as jnp


def f32(value) -> jnp.ndarray:
    """A configuration value (number or sequence) as a float32 array leaf."""
    return jnp.asarray(value, jnp.float32)
