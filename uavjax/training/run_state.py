"""Whether a run directory is finished, and if not, what it lacks: the one line its readers print."""

from __future__ import annotations

import sys

from uavjax.training.curriculum import stages
from uavjax.training.loop import epochs_per_stage
from uavjax.training.rundir import RunDir, pool_infos


def missing_parts(run: RunDir) -> list[str]:
    """What an unfinished run lacks, in training order (empty for a finished run: summary.json written)."""
    if run.finished:
        return []
    config = run.config
    total = sum(epochs_per_stage(config, stages(config)))
    epoch = run.latest_checkpoint() or 0
    missing = []
    if epoch < total:
        missing.append(f"TD3 epochs {epoch + 1}..{total} (newest checkpoint: epoch {epoch})")
    snapshots = config.refine.iterations // config.refine.snapshot_every
    refined = sum(info.get("stage_name") == "refine" for info in pool_infos(run.path))
    if snapshots and refined < snapshots:
        missing.append(f"the refinement ({refined} of {snapshots} snapshots in the pool)")
    return missing + ["the final comparison (summary.json)"]


_WARNED: set[str] = set()  # runs already warned about in this process (report's evaluate warns once)


def warn_if_unfinished(run: RunDir) -> bool:
    """Prints one line on stderr where the run is unfinished (what is missing, how to finish it), once per run and
    process; True if unfinished."""
    missing = missing_parts(run)
    if missing and str(run.path.resolve()) not in _WARNED:
        _WARNED.add(str(run.path.resolve()))
        print(f"warning: run {run.path} is unfinished: {'; '.join(missing)} missing; using what it has "
              f"(python -m uavjax.train --resume {run.path} finishes it)", file=sys.stderr)
    return bool(missing)
