"""benchmarks/<name>.py imported as a module, for tests of its pieces (its imports run, nothing else)."""

from __future__ import annotations

import importlib
import pathlib
import sys

BENCHMARKS = pathlib.Path(__file__).resolve().parents[1] / "benchmarks"


def benchmark_module(name: str):
    """benchmarks/<name>.py as a module (its folder on sys.path only while it imports, for its sibling imports)."""
    sys.path.insert(0, str(BENCHMARKS))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(BENCHMARKS))
