"""One definition of the plant-side math for two backends: jax.numpy inside the env, numpy on the C engine.

`array_module(*values)` is numpy unless a value is a JAX array or tracer, so the flight stack and
the observation code run unchanged under jit and in a plain-numpy loop (uavjax.fly_c_engine)
that never imports JAX. This module itself imports no JAX.
"""

from __future__ import annotations

import sys

import numpy as np


def _is_jax(value) -> bool:
    return type(value).__module__.split(".")[0] in ("jax", "jaxlib")


def array_module(*values):
    """jax.numpy if any value (or field of a NamedTuple value) is a JAX array or tracer, else numpy."""
    for value in values:
        leaves = value if isinstance(value, tuple) else (value,)
        if any(_is_jax(leaf) for leaf in leaves):
            return sys.modules["jax.numpy"]
    return np
