"""Fresh virtual environments for the slow install tests, layered over this interpreter's packages.

`overlay_venv` makes a venv without pip whose site-packages has a .pth line naming this
interpreter's site-packages: what is installed into it (pip --python VENV install --no-deps ...)
comes first, the heavy dependencies (jax, mujoco, ...) come from the running environment, and an
editable uavjax there is not seen (a .pth line adds a folder but runs none of its .pth files).
"""

from __future__ import annotations

import os
import pathlib
import site
import subprocess
import sys


def overlay_venv(path: pathlib.Path) -> pathlib.Path:
    """Creates the venv at path; returns its python."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(path)], check=True, timeout=300)
    python = pathlib.Path(path) / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             check=True, capture_output=True, text=True).stdout.strip()
    (pathlib.Path(purelib) / "_overlay.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    return python


def pip_install(python: pathlib.Path, *requirements: str) -> subprocess.CompletedProcess:
    """pip install --no-deps into the venv of python (build isolation on: pip fetches the build backend)."""
    return subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
                           *requirements], capture_output=True, text=True, timeout=900)


def outside_env(**extra: str) -> dict:
    """os.environ without PYTHONPATH (nothing of the checkout importable), JAX on CPU, plus extra."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return {**env, "JAX_PLATFORMS": "cpu", **extra}
