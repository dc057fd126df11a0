"""XLA flags a config asks for: deterministic GPU ops (train.deterministic).

On GPU, two fresh processes of the same config and seed diverge (XLA's autotuner may pick other
kernels at each compile; measured in benchmarks/RESULTS.md, "GPU determinism"); one process, or
processes sharing one compilation cache, repeat bit for bit. --xla_gpu_deterministic_ops=true makes
fresh processes identical too, at an epoch cost measured at 1.8x on one H100. XLA reads XLA_FLAGS
once, when JAX starts its backend, so the flag must be in place before the first computation.
"""

from __future__ import annotations

import os

from uavjax.config import Config, ConfigError

DETERMINISTIC_OPS = "--xla_gpu_deterministic_ops=true"


def apply_xla_flags(config: Config) -> None:
    """Adds the flags config asks for to XLA_FLAGS; ConfigError if JAX already started without them."""
    if not config.train.deterministic or DETERMINISTIC_OPS in os.environ.get("XLA_FLAGS", "").split():
        return
    if _backend_started():
        raise ConfigError(f"train.deterministic needs XLA_FLAGS={DETERMINISTIC_OPS} before JAX starts, and JAX is "
                          "already running in this process; set it in the environment")
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {DETERMINISTIC_OPS}".strip()


def _backend_started() -> bool:
    """Whether JAX has created its backends (no public API for this: a private one, read defensively)."""
    try:
        from jax._src import xla_bridge
    except ImportError:
        return True  # unknown: assume too late, ask for the env var
    started = getattr(xla_bridge, "backends_are_initialized", None)
    return True if started is None else bool(started())
