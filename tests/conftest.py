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

TEST_CACHE = os.environ.get("UAVJAX_TEST_CACHE", str(pathlib.Path(__file__).resolve().parents[1] / ".pytest_cache" / "xla"))
enable_compilation_cache(TEST_CACHE)
# Subprocesses (the CLI tests, the 4-device check) read and fill the same cache, not the user's ~/.cache/uavjax.
os.environ.setdefault("UAVJAX_COMPILATION_CACHE", TEST_CACHE)


# Seconds each group took (cold caches, this project's 2-core dev machine, 2026-12-17; test_train with the
# refinement test; the tiny_run group is
# test_evaluate, test_select, test_report and test_robustness, env_harness the users of tests/test_env_common.py).
# Longest first is the classic schedule for two workers (LPT): the short groups fill in at the end, so both
# finish together. A group not listed counts 0 and runs last; a stale number only costs balance, never a test.
GROUP_SECONDS = {
    "tiny_run": 95, "test_train": 125, "test_multi_device": 147, "test_window": 55, "test_export": 88, "env_harness": 80,
    "test_reliability": 68, "test_td3": 47, "test_validation": 33, "test_benchmarks_smoke": 27, "test_gym_env": 25,
    "test_packaging": 18, "test_randomization": 17, "test_brax_interop": 13, "test_disturbances": 12,
    "test_micro_quadrotor": 11, "test_mpc": 25, "test_physics": 7,
}


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist's --dist loadgroup, a test module without an xdist_group mark runs whole on one worker:
    its module fixtures and the programs its tests compile (and cache in-process) are built once, not per worker.
    The longest groups go first (GROUP_SECONDS)."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__.rsplit(".", 1)[-1]))

    def seconds(item):
        group = item.get_closest_marker("xdist_group")
        return GROUP_SECONDS.get(group.args[0] if group.args else group.kwargs.get("name"), 0)

    items.sort(key=seconds, reverse=True)  # stable: collection order within equal times
