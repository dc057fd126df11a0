"""A persistent XLA compilation cache, so a second run of the same configuration skips compiling.

Compiling the env step and the training epoch takes tens of seconds on a CPU; JAX can store the
compiled executables on disk keyed by the computation, which is always safe to reuse.
Set UAVJAX_COMPILATION_CACHE to a directory to move it, or to "off" to disable it.
"""

from __future__ import annotations

import os
import pathlib

import jax

DEFAULT_DIR = pathlib.Path.home() / ".cache" / "uavjax" / "xla"


def enable_compilation_cache(directory: str | os.PathLike | None = None) -> pathlib.Path | None:
    """Turns on JAX's persistent compilation cache (returns its directory, or None when off)."""
    setting = os.environ.get("UAVJAX_COMPILATION_CACHE", "")
    if setting.lower() == "off":
        return None
    path = pathlib.Path(directory or setting or DEFAULT_DIR)
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
