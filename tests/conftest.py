"""Shared test set-up: one persistent XLA cache for the session (the env step compiles once)."""

import os
import pathlib

from uavjax.training.compile_cache import enable_compilation_cache

enable_compilation_cache(os.environ.get("UAVJAX_TEST_CACHE", pathlib.Path(__file__).resolve().parents[1] / ".pytest_cache" / "xla"))
