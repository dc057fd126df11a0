"""Cost of one refinement step (uavjax/training/refine.py): the reference pass, the chunk's compile, seconds per step.

    python benchmarks/refine_cost.py RUN_DIR --set refine.snapshot_every=10 refine.iterations=10
    XLA_FLAGS=--xla_cpu_use_fusion_emitters=false python benchmarks/refine_cost.py RUN_DIR ...   # an XLA flag's cost
    python benchmarks/refine_cost.py RUN_DIR --set train.host_devices=2 refine.devices=0   # episodes on 2 CPU devices

Starts from the run's last pool snapshot with the run's refine section and the --set overrides:
compiles the reference pass and the chunk ahead of time (compile s, both: refine.compile_refinement),
times the reference pass, runs the chunk twice and reports the second run's seconds per step, with its losses (so two settings that
must agree, such as XLA flags, can be compared bit for bit). Prints one JSON line; no persistent
compile cache is used, so compile seconds are cold.
"""

from __future__ import annotations

import json
import os
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from uavjax import cli  # noqa: E402
from uavjax.config import override  # noqa: E402
from uavjax.env.tracking import make_env  # noqa: E402
from uavjax.training import refine  # noqa: E402
from uavjax.training.rundir import RunDir  # noqa: E402
from uavjax.training.xla_flags import apply_xla_flags  # noqa: E402


def main(argv=None) -> int:
    """CLI entry point."""
    parser = cli.Parser("python benchmarks/refine_cost.py", __doc__)
    parser.add_argument("run_dir")
    parser.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE", help="overrides of the run's config")
    return cli.run(parser, _measure, argv)


def _measure(args) -> int:
    run = RunDir(pathlib.Path(args.run_dir))
    config = override(run.config, args.set)
    apply_xla_flags(config)  # train.host_devices, before JAX starts
    env, settings = make_env(config), config.refine
    pool, _ = run.pool()
    actor = jax.tree.map(lambda x: np.asarray(x[-1]), pool)
    tick = time.perf_counter()
    programs = refine.compile_refinement(env, config, actor)  # the reference pass and the chunk
    compile_s = time.perf_counter() - tick
    tick = time.perf_counter()
    scale = jnp.asarray(refine.reference_scale(programs.reference, actor, jax.random.PRNGKey(1),
                                               settings.reference_episodes))
    reference_s = time.perf_counter() - tick
    num_steps = refine.flown_steps(config, env)
    inputs = (actor, programs.optimizer.init(actor), jax.random.PRNGKey(2), scale, programs.env_params)
    compiled = programs.chunk
    seconds = []
    for key in (2, 3):
        tick = time.perf_counter()
        outputs = jax.block_until_ready(compiled(*inputs[:2], jax.random.PRNGKey(key), *inputs[3:]))
        seconds.append(time.perf_counter() - tick)
        inputs = (outputs[0], outputs[1], *inputs[2:])
    print(json.dumps({"xla_flags": os.environ.get("XLA_FLAGS", ""), "sets": args.set, "episode_steps": num_steps,
                      "devices": programs.mesh.size,
                      "episodes": settings.episodes, "reference_s": round(reference_s, 2), "compile_s": round(compile_s, 2),
                      "chunk_s": [round(s, 2) for s in seconds], "per_step_s": round(seconds[1] / settings.snapshot_every, 3),
                      "losses": np.asarray(outputs[2]).round(4).tolist()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
