"""Cost of the optimal-control bound (uavjax/evaluation/bound.py): compile seconds and episodes/s against episodes.

    python benchmarks/bound_cost.py --sizes 8,64,256                 # full 8 s episodes (GPU)
    python benchmarks/bound_cost.py --smoke                           # 1 and 2 episodes of 0.4 s (CPU check)

Per episode count N: the bound's one compiled program (a lax.scan of --iterations Adam steps, each
the value_and_grad of the episode rollout with jax.checkpoint per env step) is compiled ahead of
time (compile s), then run twice from a hover warm start; the second run is timed. episodes/s is N
over the time of bound.iterations optimiser steps (compile excluded; it is paid once per shape).
Prints one table; writes it as JSON to --json, or to $OUT/bound_cost.json when OUT is set.
Sizes are skipped, and the table says so, once --budget-s seconds have passed.
"""

from __future__ import annotations

import json
import os
import pathlib
import sys
import time

import jax
import jax.numpy as jnp

from uavjax import cli
from uavjax.config import Config, override
from uavjax.env.tracking import TrackingEnv
from uavjax.evaluation import bound
from uavjax.evaluation.pd_tuning import scenario_keys


def measure(env: TrackingEnv, config: Config, episodes: int) -> dict:
    """Compile seconds and seconds per optimiser step of the bound at one episode count."""
    params = env.make_params(scenario_weights={"fixed": 1.0})
    keys = scenario_keys(config.eval.seed, "fixed", episodes)
    iterations = config.bound.check_every
    schedule = jnp.array([config.bound.learning_rate, config.bound.final_lr_fraction, 2 * iterations, 1.0],
                         jnp.float32)
    carry = bound.init_carry(jnp.zeros((episodes, env.episode_steps, env.action_size), jnp.float32))
    cpu_start = time.process_time()
    compiled, compile_s = bound.compiled_chunk(env, iterations, carry, keys, params, schedule)
    compile_cpu_s = time.process_time() - cpu_start
    carry = jax.block_until_ready(compiled(carry, keys, params, schedule))
    start = time.perf_counter()
    carry = jax.block_until_ready(compiled(carry, keys, params, schedule))
    step_s = (time.perf_counter() - start) / iterations
    return {"episodes": episodes, "steps": env.episode_steps, "compile_s": compile_s, "compile_cpu_s": compile_cpu_s,
            "step_s": step_s,
            "episode_iterations_per_s": episodes / step_s,
            "episodes_per_s": episodes / (step_s * Config().bound.iterations),
            "mean_best_error": float(jnp.mean(carry.best_error))}


def save(path: str | None, table: dict) -> None:
    """Writes the table as JSON where a path is given."""
    if path:
        pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
        pathlib.Path(path).write_text(json.dumps(table, indent=2))


def main(argv=None) -> int:
    """CLI: the cost table of the bound."""
    parser = cli.Parser("python benchmarks/bound_cost.py", __doc__)
    parser.add_argument("--sizes", default="8,64,256", help="comma-separated episode counts")
    parser.add_argument("--episode-seconds", type=float, default=Config().env.episode_seconds)
    parser.add_argument("--iterations", type=int, default=10, help="timed optimiser steps per size (one chunk)")
    parser.add_argument("--budget-s", type=float, default=200.0, help="skip further sizes after this many seconds")
    parser.add_argument("--json", help="write the table here (default $OUT/bound_cost.json when OUT is set)")
    parser.add_argument("--smoke", action="store_true", help="tiny: 1 and 2 episodes of 0.4 s, 2 iterations")
    args = parser.parse_args(argv)
    sizes = [1, 2] if args.smoke else [int(s) for s in args.sizes.split(",") if s.strip()]
    seconds, iterations = (0.4, 2) if args.smoke else (args.episode_seconds, args.iterations)
    config = override(Config(), [f"env.episode_seconds={seconds}", f"bound.check_every={iterations}",
                                 f"bound.iterations={iterations}"])
    env = TrackingEnv(config)
    device = jax.devices()[0].device_kind
    out = args.json or (str(pathlib.Path(os.environ["OUT"]) / "bound_cost.json") if os.environ.get("OUT") else None)
    print(f"bound cost on {device} (jax {jax.__version__}): {env.episode_steps}-step episodes, "
          f"{env.substeps} physics steps each; episodes/s over {Config().bound.iterations} Adam steps, compile excluded")
    print("| episodes | compile s | compile CPU s | s / Adam step | episode-steps/s | episodes/s |")
    print("|---|---|---|---|---|---|", flush=True)
    started = time.perf_counter()
    rows, skipped = [], []
    for size in sizes:  # each row is printed and saved as soon as it is measured (a timeout keeps the rest)
        if time.perf_counter() - started > args.budget_s:
            skipped.append(size)
            continue
        r = measure(env, config, size)
        rows.append(r)
        print(f"| {r['episodes']} | {r['compile_s']:.1f} | {r['compile_cpu_s']:.1f} | {r['step_s']:.3f} "
              f"| {r['episode_iterations_per_s']:.1f} | {r['episodes_per_s']:.3f} |", flush=True)
        save(out, {"device": device, "jax": jax.__version__, "rows": rows, "skipped": skipped})
    if skipped:
        print(f"skipped (over the {args.budget_s:.0f} s budget): {', '.join(map(str, skipped))} episodes")
        save(out, {"device": device, "jax": jax.__version__, "rows": rows, "skipped": skipped})
    return 0


if __name__ == "__main__":
    sys.exit(main())
