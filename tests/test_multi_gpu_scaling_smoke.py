"""The multi-device scaling benchmark runs end to end on 4 fake CPU devices (--smoke; no timing checks)."""

import json
import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "multi_gpu_scaling.py"


@pytest.mark.slow
def test_multi_gpu_scaling_smoke(tmp_path):
    out = tmp_path / "scaling.json"
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": "--xla_force_host_platform_device_count=4",
           "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = subprocess.run([sys.executable, str(SCRIPT), "--smoke", "--json", str(out)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "| series | devices |" in proc.stdout
    result = json.loads(out.read_text())
    assert result["devices_present"] == 4 and not result["errors"]
    rows = [(r["series"], r["devices"], r["num_envs"], r["batch_size"]) for r in result["rows"]]
    assert rows == [("per_device", 1, 2, 2), ("per_device", 4, 8, 8), ("global", 1, 8, 8), ("global", 4, 8, 8)]
    assert all(r["finite"] and r["env_steps_per_s"] > 0 and r["updates_per_s"] > 0 for r in result["rows"])
    assert [r["env_sharded_over"] for r in result["rows"]] == [1, 4, 1, 4]
