"""One tiny trained run per test session and MJCF, shared by test_select.py, test_evaluate.py, test_export.py.

Preset tiny, fixed-target training (F), 480 env steps = 12 epochs -> 6 pool snapshots, PD gains
prewritten to pd.json (skips the PD search), no final evaluation. Built on first use and reused.
"""

from __future__ import annotations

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
    changes = {"curriculum": {"training_type": "F"}, "train": {"total_env_steps": 480}}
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
