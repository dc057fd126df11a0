"""The PD and PD+FF prior gains a preset's training tunes (tune_pd, tune_prior on the widening grid), with the search.

    python benchmarks/tuned_gains.py                    # preset cpu, this CPU: about a minute
    python benchmarks/tuned_gains.py --preset gpu       # the gpu preset (64 tuning episodes, the default grids)

Prints per search: the gains, the least mean image error on the tuning episodes, the points flown, the axis
extensions made (an axis whose best gain sat on its edge) and any gain still on the edge, and the seconds
(compile included).
"""

from __future__ import annotations

import json
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from uavjax import cli  # noqa: E402
from uavjax.env.tracking import TrackingEnv  # noqa: E402
from uavjax.evaluation.pd_tuning import tune_pd  # noqa: E402
from uavjax.presets import PRESETS, preset  # noqa: E402
from uavjax.training.prior import tune_prior  # noqa: E402


def main(argv=None) -> int:
    """CLI entry point."""
    parser = cli.Parser("python benchmarks/tuned_gains.py", __doc__)
    parser.add_argument("--preset", default="cpu", choices=sorted(PRESETS))
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args(argv)
    config = preset(args.preset)
    env = TrackingEnv(config)
    results = {}
    for name, tune in (("pd", tune_pd), ("prior", tune_prior)):
        start = time.time()
        gains, search = tune(env, config)
        results[name] = {"gains": gains.tolist(), "tuning_error": float(np.min(search["objective"])),
                         "points": len(search["grid"]), "extensions": search["extensions"],
                         "at_edge": search["at_edge"], "seconds": time.time() - start}
        r = results[name]
        print(f"{args.preset} {name}: gains {[round(g, 4) for g in r['gains']]}  tuning error {r['tuning_error']:.5f}  "
              f"{r['points']} points  extensions {r['extensions']}  at edge {r['at_edge']}  {r['seconds']:.1f} s",
              flush=True)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
