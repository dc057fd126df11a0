"""uavjax: TD3 target tracking for a quadrotor, end to end in JAX on MuJoCo MJX."""

import contextlib
import importlib.abc
import importlib.machinery
import io
import os
import sys

__version__ = "0.1.0"

_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))
if sys.path and os.path.abspath(sys.path[0] or os.curdir) == _PACKAGE_DIR:
    # `python uavjax/evaluate.py` (or a child started in uavjax/) puts this folder first on the path,
    # where uavjax/select.py shadows the standard library's select: put the project folder there instead.
    sys.path[0] = os.path.dirname(_PACKAGE_DIR)


class _QuietMjxWarp(importlib.abc.MetaPathFinder):
    """Imports mujoco.mjx.warp with stdout captured: without warp-lang it print()s 'Failed to import warp'."""

    def find_spec(self, name, path=None, target=None):
        """The module's usual spec, its loader's exec_module wrapped; None for every other module."""
        if name != "mujoco.mjx.warp":
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def quiet_exec(module):
            with contextlib.redirect_stdout(io.StringIO()) as captured:
                exec_module(module)
            noise = [line for line in captured.getvalue().splitlines(True) if not line.startswith("Failed to import")]
            sys.stdout.write("".join(noise))

        spec.loader.exec_module = quiet_exec
        return spec


if not any(isinstance(finder, _QuietMjxWarp) for finder in sys.meta_path):
    sys.meta_path.insert(0, _QuietMjxWarp())
