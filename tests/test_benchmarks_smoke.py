"""The environment throughput benchmark runs end to end (--smoke: batch 1 and 4, two env steps).

Checks only that it exits 0 and prints the results table with its columns: no timing assertions
(the CI machine's speed is not what this test is about).
"""

import json
import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "env_throughput.py"
COLUMNS = ("batch", "env compile s", "env steps/s", "env physics steps/s", "bare mjx physics steps/s",
           "ratio env/bare", "C rollout physics steps/s")


def test_env_throughput_smoke(tmp_path):
    out = tmp_path / "env.json"
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = subprocess.run([sys.executable, str(SCRIPT), "--smoke", "--json", str(out)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    header = next(line for line in lines if line.startswith("| batch"))
    cells = [c.strip() for c in header.strip("|").split("|")]
    for column in COLUMNS:
        assert column in cells, (column, header)
    rows = [line for line in lines if line.startswith("| ") and not line.startswith("| batch")]
    assert [row.split("|")[1].strip() for row in rows] == ["1", "4"]
    for row in rows:  # every column filled for these small batches (C rollout included)
        assert "-" not in [c.strip() for c in row.strip("|").split("|")], row
    result = json.loads(out.read_text())
    assert [r["batch"] for r in result["rows"]] == [1, 4] and not result["errors"]
    assert all(r["env_finite"] and r["bare_finite"] and r["c_finite"] for r in result["rows"])
