"""Refinement through the simulator on a trained run, measured: validation and test error of every chunk.

    python benchmarks/refine_sweep.py RUN_DIR --set refine.iterations=120 refine.episodes=48 --start selected
    python benchmarks/refine_sweep.py RUN_DIR --start prior          # the prior alone: what TD3 added
    python benchmarks/refine_sweep.py RUN_DIR --json out.json

Loads the run's config and pool, starts from its selected agent (selection.json), its last pool
snapshot (--start last: a refined one where the run refined), TD3's last snapshot (--start td3: what
`uavjax.train` hands the refinement, refine.start then choosing between it and its bare prior) or the bare
PD+FF prior of the pool's first snapshot (--start prior: the residual's output layer zeroed, which is what a
fresh residual actor is; its hidden layers untrained), runs
uavjax.training.refine.refine with the run's refine section and the --set overrides, and flies the
start and every chunk's actor on the validation and the test episodes (64 per scenario unless
--episodes) of fixed, square, blinking, circle and random in one vmapped call per scenario. Prints
one row per snapshot; the run directory is not changed.
"""

from __future__ import annotations

import json
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from uavjax import cli  # noqa: E402
from uavjax.config import ConfigError, override  # noqa: E402
from uavjax.evaluation.episode_keys import episode_keys  # noqa: E402
from uavjax.evaluation.selection import RELATIVE_SCENARIOS, load_run, prior_actor, score_on_keys  # noqa: E402
from uavjax.training.compile_cache import enable_compilation_cache  # noqa: E402
from uavjax.training.refine import refine  # noqa: E402
from uavjax.training.rundir import RunDir  # noqa: E402
from uavjax.training.xla_flags import apply_xla_flags  # noqa: E402

SCENARIOS = RELATIVE_SCENARIOS  # the scenarios of train's closing table
STARTS = ("selected", "last", "td3", "prior")


def start_actor(run: RunDir, start: str):
    """The actor refinement starts from: the selected agent, the last snapshot, TD3's last, or the bare prior."""
    if start not in STARTS:
        raise ConfigError(f"unknown --start {start!r} (known: {', '.join(STARTS)})")
    pool, infos = run.pool()
    if start == "prior":
        if "prior" not in pool["params"]:
            raise ConfigError(f"run {run.path} has no residual prior: --start prior needs train.actor_prior=pd_ff")
        return jax.tree.map(lambda x: np.asarray(x[0]), prior_actor(pool))  # a fresh residual actor: the prior
    if start == "td3":
        trained = [i for i, info in enumerate(infos) if info.get("stage_name") != "refine"]
        if not trained:
            raise ConfigError(f"run {run.path} has no TD3 snapshot in its pool")
        index = trained[-1]
    else:
        index = run.selection()["chosen"] if start == "selected" else len(infos) - 1
    return jax.tree.map(lambda x: np.asarray(x[index]), pool)


def main(argv=None) -> int:
    """CLI entry point."""
    enable_compilation_cache()
    parser = cli.Parser("python benchmarks/refine_sweep.py", __doc__)
    parser.add_argument("run_dir")
    parser.add_argument("--start", default="selected", help="selected, last, td3 or prior")
    parser.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE", help="overrides of the run's config")
    parser.add_argument("--episodes", type=int, default=64, help="validation and test episodes per scenario")
    parser.add_argument("--json", help="write the table here")
    return cli.run(parser, _sweep, argv)


def _sweep(args) -> int:
    run = RunDir(pathlib.Path(args.run_dir))
    apply_xla_flags(override(run.config, args.set))  # train.host_devices, before JAX starts
    config, env = load_run(run.path)
    config = override(config, args.set)
    if not config.refine.iterations:
        raise ConfigError("refine.iterations is 0: give --set refine.iterations=N")
    actor = start_actor(run, args.start)
    tick = time.perf_counter()

    def progress(done, losses, seconds, actor_params):
        print(f"refine step {done}: relative loss {losses.mean():.4f} ({seconds:.1f} s)", flush=True)

    snapshots = refine(env, config, actor, jax.random.PRNGKey(config.train.seed), progress)
    refine_s = time.perf_counter() - tick
    actors = [actor] + [params for params, _ in snapshots]
    steps = [0] + [info["refine_steps"] for _, info in snapshots]
    stacked = jax.tree.map(lambda *xs: np.stack(xs), *actors)
    table = {"run": str(run.path), "start": args.start, "overrides": args.set, "refine_s": refine_s,
             "steps": steps, "episodes": args.episodes}
    for purpose in ("validation", "test"):
        keys = {s: episode_keys(config, purpose, s, args.episodes) for s in SCENARIOS}
        scores = score_on_keys(env, config, stacked, keys)
        table[purpose] = {s: np.asarray(scores[f"{s}/mean_error"]).round(5).tolist() for s in SCENARIOS}
    print(f"refinement: {refine_s:.0f} s (compile included); mean image error, {args.episodes} episodes per scenario")
    print("| purpose | refine steps | " + " | ".join(SCENARIOS) + " |")
    print("|---|---|" + "---|" * len(SCENARIOS))
    for purpose in ("validation", "test"):
        for row, step in enumerate(steps):
            print(f"| {purpose} | {step} | " + " | ".join(f"{table[purpose][s][row]:.4f}" for s in SCENARIOS) + " |")
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
