"""One tiny trained run per test session and MJCF, shared by test_select.py, test_evaluate.py, test_export.py.

`elsewhere` runs a consumer from another working directory, where the MJCF the run was trained on has
changed: select and evaluate are tested that way (a run directory is self-contained).

Preset tiny, fixed-target training (F), 480 env steps = 12 epochs -> 6 pool snapshots, PD gains
prewritten to pd.json (skips the PD search), no final evaluation, baseline grids not widened. Built on first use and reused.
"""

from __future__ import annotations

import contextlib
import os
import pathlib

from uavjax.training import checkpoint as ckpt
from uavjax.config import override
from uavjax.presets import preset
from uavjax.train import train

TUNED_GAINS = [4.0, 0.2]
POOL_SIZE = 6
_BUILT: dict[str | None, pathlib.Path] = {}


def tiny_config(mjcf: str | None = None):
    """The tiny run's config (on another MJCF when given)."""
    changes = {"curriculum": {"training_type": "F"}, "train": {"total_env_steps": 480},
               "pd": {"tune_max_extensions": 0}}  # evaluate tunes the baselines on the grid as given (widening: test_baselines)
    if mjcf is not None:
        changes["env"] = {"mjcf_path": mjcf}
    return override(preset("tiny"), changes)


def tiny_run_dir(tmp_path_factory, mjcf: str | None = None) -> pathlib.Path:
    """The session's tiny run directory for an MJCF (default: the config's), trained on the first call."""
    if mjcf not in _BUILT:
        run_dir = tmp_path_factory.mktemp("tiny_run")
        ckpt.write_json(run_dir / "pd.json", {"tuned_gains": TUNED_GAINS})
        train(tiny_config(mjcf), run_dir, progress=False, evaluate=False)
        _BUILT[mjcf] = run_dir
    return _BUILT[mjcf]


@contextlib.contextmanager
def elsewhere(folder: pathlib.Path, run_dir: pathlib.Path):
    """Works in another folder whose mjcf/quadrotor.xml is broken (as if the source had changed); yields the
    run directory relative to it. A consumer that loads anything but the run's MJCF copy fails there."""
    decoy = pathlib.Path(folder) / "mjcf" / "quadrotor.xml"
    decoy.parent.mkdir(parents=True, exist_ok=True)
    decoy.write_text("<mujoco><worldbody/></mujoco>\n")  # no quadrotor body: load_quadrotor would refuse it
    previous = os.getcwd()
    os.chdir(folder)
    try:
        yield pathlib.Path(os.path.relpath(run_dir, folder))
    finally:
        os.chdir(previous)
