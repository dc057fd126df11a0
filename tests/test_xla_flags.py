"""train.deterministic and train.host_devices: the XLA flags are set before JAX starts, or a clear error (a note for
the host devices) when it is too late."""

import os
import subprocess
import sys

import jax
import pytest

from uavjax.config import ConfigError, override
from uavjax.presets import preset
from uavjax.training.xla_flags import DETERMINISTIC_OPS, HOST_DEVICES, _backend_started, apply_xla_flags


def deterministic_config():
    return override(preset("tiny"), {"train": {"deterministic": True}})


def test_backend_check_reads_jax_and_falls_back_to_too_late(monkeypatch):
    from jax._src import xla_bridge

    # the check must come from JAX, not from the fallback (which says "too late" whatever the state)
    assert callable(getattr(xla_bridge, "backends_are_initialized", None)), "JAX dropped its private backend check"
    jax.devices()
    assert xla_bridge.backends_are_initialized() and _backend_started()
    monkeypatch.delattr(xla_bridge, "backends_are_initialized")
    assert _backend_started()  # unknown: too late


def test_too_late_is_a_clear_error(monkeypatch):
    jax.devices()  # JAX's backend is running in this process
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_enable_fast_math=false")
    with pytest.raises(ConfigError, match="train.deterministic needs XLA_FLAGS"):
        apply_xla_flags(deterministic_config())


def test_flag_already_in_the_environment_is_accepted(monkeypatch):
    jax.devices()
    monkeypatch.setenv("XLA_FLAGS", DETERMINISTIC_OPS)
    apply_xla_flags(deterministic_config())
    apply_xla_flags(preset("tiny"))  # off by default: nothing to do


def test_fresh_process_gets_the_flag_and_still_computes():
    program = ("import os, jax.numpy as jnp\n"
               "from uavjax.config import override\nfrom uavjax.presets import preset\n"
               "from uavjax.training.xla_flags import apply_xla_flags\n"
               "from uavjax.training.xla_flags import _backend_started\n"
               "before = _backend_started()\n"
               "apply_xla_flags(override(preset('tiny'), {'train': {'deterministic': True}}))\n"
               "print(os.environ['XLA_FLAGS'], float(jnp.ones(3).sum()), before, _backend_started())\n")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.split() == [DETERMINISTIC_OPS, "3.0", "False", "True"]  # JAX's check, both ways


def test_host_devices_in_a_fresh_process_split_the_cpu():
    program = ("import os, jax\n"
               "from uavjax.config import override\nfrom uavjax.presets import preset\n"
               "from uavjax.training.xla_flags import apply_xla_flags\n"
               "apply_xla_flags(override(preset('tiny'), {'train': {'host_devices': 3}}))\n"
               "print(os.environ['XLA_FLAGS'], len(jax.devices('cpu')))\n")
    env = {**{k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}, "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.split() == [f"{HOST_DEVICES}=3", "3"]
    env["XLA_FLAGS"] = f"{HOST_DEVICES}=2"  # the environment's own count is kept
    out = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.split() == [f"{HOST_DEVICES}=2", "2"]


def test_host_devices_too_late_is_a_note_not_an_error(monkeypatch, capsys):
    jax.devices()
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_enable_fast_math=false")
    apply_xla_flags(override(preset("tiny"), {"train": {"host_devices": 64}}))
    note = capsys.readouterr().err.strip()
    assert "train.host_devices=64 not applied" in note and "\n" not in note
    assert HOST_DEVICES not in os.environ["XLA_FLAGS"]
