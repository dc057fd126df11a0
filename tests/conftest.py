"""Shared test set-up: one persistent XLA cache for the session (the env step compiles once), and XLA
flags for a fast CPU compile (tests check behaviour, not speed: compiling is most of the suite's time;
subprocesses inherit the flags through XLA_FLAGS)."""

import os
import pathlib

import pytest

# LLVM optimisation off, and XLA's older elemental emitters instead of the fusion emitters (MLIR): together
# they halve the CPU compile time of the env step (11.4 s -> 5.3 s for 4 envs; a tiny train 38 s -> 27 s).
TEST_XLA_FLAGS = "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"
os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {TEST_XLA_FLAGS}".strip()

from uavjax.training.compile_cache import enable_compilation_cache  # noqa: E402 (after XLA_FLAGS)

enable_compilation_cache(os.environ.get("UAVJAX_TEST_CACHE", pathlib.Path(__file__).resolve().parents[1] / ".pytest_cache" / "xla"))


# The groups that take longest (each trains or compiles several training programs), scheduled first so that
# the two workers finish together (longest first); the rest follow in collection order.
LONGEST_GROUPS = ("tiny_run", "test_export", "test_multi_device", "test_train", "test_reliability", "test_td3")


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist's --dist loadgroup, a test module without an xdist_group mark runs whole on one worker:
    its module fixtures and the programs its tests compile (and cache in-process) are built once, not per worker.
    The longest groups go first."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__.rsplit(".", 1)[-1]))

    def rank(item):
        group = item.get_closest_marker("xdist_group")
        name = group.args[0] if group.args else group.kwargs.get("name")
        return LONGEST_GROUPS.index(name) if name in LONGEST_GROUPS else len(LONGEST_GROUPS)

    items.sort(key=rank)  # stable: collection order within a rank
