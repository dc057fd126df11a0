"""XLA flags a config asks for: deterministic GPU ops (train.deterministic), CPU devices (train.host_devices).

On GPU, two fresh processes of the same config and seed diverge (XLA's autotuner may pick other
kernels at each compile; measured in benchmarks/RESULTS.md, "GPU determinism"); one process, or
processes sharing one compilation cache, repeat bit for bit. --xla_gpu_deterministic_ops=true makes
fresh processes identical too, at an epoch cost measured at 1.8x on one H100.

On CPU, XLA runs the small batched ops of a closed-loop rollout on about one core; split into
train.host_devices devices (--xla_force_host_platform_device_count), a program whose batch is split
over them (refine.devices) runs on that many cores at once: the refinement's step takes half the time
on 2 cores (benchmarks/RESULTS.md, "host devices"). XLA reads XLA_FLAGS once, when JAX starts its
backend, so both flags must be in place before the first computation.
"""

from __future__ import annotations

import os
import sys

from uavjax.config import Config, ConfigError

DETERMINISTIC_OPS = "--xla_gpu_deterministic_ops=true"
HOST_DEVICES = "--xla_force_host_platform_device_count"


def apply_xla_flags(config: Config) -> None:
    """Adds the flags config asks for to XLA_FLAGS; ConfigError if JAX already started without the deterministic
    one. A host device count the environment already sets is kept; one asked for after JAX started is only
    reported (the run is the same on fewer devices, up to float summation order)."""
    _apply_deterministic(config)
    _apply_host_devices(config.train.host_devices)


def _apply_deterministic(config: Config) -> None:
    if not config.train.deterministic or DETERMINISTIC_OPS in _flags():
        return
    if _backend_started():
        raise ConfigError(f"train.deterministic needs XLA_FLAGS={DETERMINISTIC_OPS} before JAX starts, and JAX is "
                          "already running in this process; set it in the environment")
    _add_flag(DETERMINISTIC_OPS)


def _apply_host_devices(count: int) -> None:
    if count <= 1 or any(flag.startswith(HOST_DEVICES + "=") for flag in _flags()):
        return
    if _backend_started():
        import jax

        present = len(jax.devices("cpu"))
        if present < count:
            print(f"note: train.host_devices={count} not applied: JAX started with {present} CPU device(s) "
                  f"already; set XLA_FLAGS={HOST_DEVICES}={count} before JAX starts", file=sys.stderr)
        return
    _add_flag(f"{HOST_DEVICES}={count}")


def _flags() -> list[str]:
    return os.environ.get("XLA_FLAGS", "").split()


def _add_flag(flag: str) -> None:
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {flag}".strip()


def _backend_started() -> bool:
    """Whether JAX has created its backends (no public API for this: a private one, read defensively)."""
    try:
        from jax._src import xla_bridge
    except ImportError:
        return True  # unknown: assume too late, ask for the env var
    started = getattr(xla_bridge, "backends_are_initialized", None)
    return True if started is None else bool(started())
