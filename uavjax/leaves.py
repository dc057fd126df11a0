"""Pytree leaves from configuration values, and placeholder leaves of given shapes."""

import jax
import jax.numpy as jnp
import numpy as np


def f32(value) -> jnp.ndarray:
    """A configuration value (number or sequence) as a float32 array leaf."""
    return jnp.asarray(value, jnp.float32)


def zeros_of(shapes, batch: tuple = ()):
    """numpy zeros of each leaf's shape and dtype (arrays or jax.ShapeDtypeStruct), with leading `batch` axes: the
    placeholder arguments a program is compiled ahead of time for."""
    return jax.tree.map(lambda leaf: np.zeros((*batch, *leaf.shape), leaf.dtype), shapes)
