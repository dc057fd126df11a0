"""Scaling: time and memory against learner batch size, replay buffer size and agent-pool size.

    python benchmarks/scaling.py [--parts batch,buffer,pool] [--smoke] [--json OUT]

- batch:  a compiled scan of --updates TD3 updates (256x256 unless --hidden) sampled from a full
          replay buffer, per learner batch size: updates/s, transitions/s through the learner.
- buffer: the learner's side of an epoch per replay capacity: 10 inserts of num_envs transitions
          (1024 on GPU) and --updates updates at batch 1024 sampled from the full buffer; time and
          the buffer's bytes (collection does not depend on the capacity).
- pool:   the selection evaluator (uavjax.evaluation.selection.actor_evaluator: agents x 64 episodes of one
          scenario) per pool size: seconds per call and per agent.

Memory per point: XLA's compiled memory analysis (arguments + outputs + temporaries, bytes; on
every backend) and, where the device reports it (GPU), device.memory_stats()["peak_bytes_in_use"]
after the point (the peak so far in this process: points run in ascending size, so it is that
point's peak unless an earlier one was bigger). Compile time apart; run time the median of
--repeats calls after a warm-up.
"""

from __future__ import annotations

import json
import pathlib
import statistics
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from uavjax import cli  # noqa: E402
from uavjax.config import override  # noqa: E402
from uavjax.env.tracking import TrackingEnv  # noqa: E402
from uavjax.presets import preset  # noqa: E402
from uavjax.training.replay import replay_init, replay_insert, replay_sample  # noqa: E402
from uavjax.evaluation.selection import actor_evaluator  # noqa: E402
from uavjax.td3 import example_transition, make_td3  # noqa: E402

GPU = {"batch": [256, 1024, 4096, 16384, 65536], "buffer": [100_000, 1_000_000, 4_000_000, 16_000_000],
       "pool": [16, 64, 256, 1024], "num_envs": 1024, "hidden": [256, 256], "updates": 64}
CPU = {"batch": [64, 256, 1024, 4096], "buffer": [100_000, 1_000_000, 4_000_000], "pool": [4, 16, 64],
       "num_envs": 32, "hidden": [64, 64], "updates": 16}
SMOKE = {"batch": [8, 16], "buffer": [1024, 4096], "pool": [1, 2], "num_envs": 2, "hidden": [8, 8], "updates": 2}


def memory(compiled) -> dict:
    """Bytes from XLA's memory analysis of a compiled function, and the device's peak where known."""
    out = {}
    try:
        analysis = compiled.memory_analysis()
        for name in ("argument_size_in_bytes", "output_size_in_bytes", "temp_size_in_bytes", "alias_size_in_bytes"):
            out[name] = int(getattr(analysis, name, 0) or 0)
        out["xla_total_bytes"] = (out["argument_size_in_bytes"] + out["output_size_in_bytes"]
                                  + out["temp_size_in_bytes"] - out["alias_size_in_bytes"])
    except Exception as error:  # not every backend / version has it
        out["memory_analysis_error"] = f"{type(error).__name__}: {error}"[:200]
    stats = device_memory()
    if stats is not None:
        out["device_peak_bytes"] = stats.get("peak_bytes_in_use")
        out["device_bytes_in_use"] = stats.get("bytes_in_use")
    return out


def device_memory() -> dict | None:
    """device.memory_stats() of the first device (None where the backend has none, e.g. CPU)."""
    try:
        return jax.devices()[0].memory_stats()
    except Exception:
        return None


def timed(compiled, args, repeats: int) -> float:
    """Median seconds of `repeats` calls after one warm-up."""
    jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(repeats):
        tick = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - tick)
    return statistics.median(times)


def bench_batch(batch: int, sizes: dict, env: TrackingEnv, repeats: int) -> dict:
    """TD3 updates/s at one learner batch size on a full synthetic buffer."""
    config = override(preset("cpu"), {"td3": {"hidden_sizes": sizes["hidden"], "batch_size": batch}})
    td3 = make_td3(config.td3, env.observation_size, env.action_size)
    capacity = max(4 * batch, 100_000)
    buffer = replay_init(example_transition(env.observation_size, env.action_size), capacity)
    data = jax.tree.map(lambda x: jax.random.normal(jax.random.PRNGKey(1), x.shape).astype(x.dtype), buffer.data)
    buffer = buffer.replace(data=data, size=jnp.int32(capacity))
    state = td3.init(jax.random.PRNGKey(0))
    updates = sizes["updates"]

    def run(state, buffer, key):
        return td3.update_many(state, lambda b, k: replay_sample(b, k, batch), buffer, key, updates)

    tick = time.perf_counter()
    compiled = jax.jit(run).lower(state, buffer, jax.random.PRNGKey(2)).compile()
    compile_s = time.perf_counter() - tick
    seconds = timed(compiled, (state, buffer, jax.random.PRNGKey(2)), repeats)
    return {"batch_size": batch, "compile_s": compile_s, "call_s": seconds, "updates_per_s": updates / seconds,
            "samples_per_s": updates * batch / seconds, **memory(compiled)}


def bench_buffer(capacity: int, sizes: dict, env: TrackingEnv, repeats: int) -> dict:
    """The learner's side of an epoch at one replay capacity: 10 inserts of num_envs transitions, then
    the epoch's updates (batch 1024) sampled from the full buffer; time and the buffer's bytes."""
    batch = min(1024, capacity)
    config = override(preset("cpu"), {"td3": {"hidden_sizes": sizes["hidden"], "batch_size": batch}})
    td3 = make_td3(config.td3, env.observation_size, env.action_size)
    buffer = replay_init(example_transition(env.observation_size, env.action_size), capacity)
    buffer = buffer.replace(size=jnp.int32(capacity))
    items = jax.tree.map(lambda x: jnp.ones((sizes["num_envs"],) + x.shape[1:], x.dtype), buffer.data)
    state = td3.init(jax.random.PRNGKey(0))
    updates = sizes["updates"]

    def run(state, buffer, key):
        buffer = jax.lax.fori_loop(0, 10, lambda _, b: replay_insert(b, items), buffer)
        state, metrics = td3.update_many(state, lambda b, k: replay_sample(b, k, batch), buffer, key, updates)
        return state, buffer, metrics

    tick = time.perf_counter()
    compiled = jax.jit(run, donate_argnums=1).lower(state, buffer, jax.random.PRNGKey(2)).compile()
    compile_s = time.perf_counter() - tick
    buffer_bytes = sum(x.nbytes for x in jax.tree.leaves(buffer.data))
    times = []
    for index in range(repeats + 1):
        tick = time.perf_counter()
        state, buffer, metrics = compiled(state, buffer, jax.random.PRNGKey(index))
        jax.block_until_ready(metrics)
        times.append(time.perf_counter() - tick)
    seconds = statistics.median(times[1:])
    return {"buffer_size": capacity, "compile_s": compile_s, "call_s": seconds, "buffer_bytes": buffer_bytes,
            "inserted_per_s": 10 * sizes["num_envs"] / seconds, "updates": updates, **memory(compiled)}


def bench_pool(agents: int, sizes: dict, env: TrackingEnv, repeats: int) -> dict:
    """Seconds per selection-evaluator call at one pool size (64 episodes of the fixed scenario)."""
    config = override(preset("cpu"), {"td3": {"hidden_sizes": sizes["hidden"]}})
    td3 = make_td3(config.td3, env.observation_size, env.action_size)
    pool = jax.vmap(lambda k: td3.init(k).actor_params)(jax.random.split(jax.random.PRNGKey(0), agents))
    episodes = 64 if sizes is not SMOKE else 2
    keys = jax.random.split(jax.random.PRNGKey(3), episodes)
    params = env.make_params(scenario_weights={"fixed": 1.0})
    evaluate = actor_evaluator(env, config)
    tick = time.perf_counter()
    compiled = evaluate.lower(pool, keys, params).compile()
    compile_s = time.perf_counter() - tick
    seconds = timed(compiled, (pool, keys, params), repeats)
    return {"pool_size": agents, "episodes": episodes, "compile_s": compile_s, "call_s": seconds,
            "agent_s": seconds / agents, "env_steps_per_s": agents * episodes * env.episode_steps / seconds,
            **memory(compiled)}


def _mb(x) -> str:
    return "-" if x is None else f"{x / 2**20:.1f}"


TABLES = {
    "batch": (("batch", "compile s", "call s", "updates/s", "samples/s", "XLA MiB", "device peak MiB"),
              lambda r: (r["batch_size"], f"{r['compile_s']:.1f}", f"{r['call_s']:.4f}", f"{r['updates_per_s']:.3g}",
                         f"{r['samples_per_s']:.3g}", _mb(r.get("xla_total_bytes")), _mb(r.get("device_peak_bytes")))),
    "buffer": (("buffer", "compile s", "10 inserts + updates s", "buffer MiB", "XLA MiB", "device peak MiB"),
               lambda r: (f"{r['buffer_size']:,}", f"{r['compile_s']:.1f}", f"{r['call_s']:.4f}",
                          _mb(r["buffer_bytes"]), _mb(r.get("xla_total_bytes")),
                          _mb(r.get("device_peak_bytes")))),
    "pool": (("agents", "episodes", "compile s", "call s", "s per agent", "env steps/s", "XLA MiB", "device peak MiB"),
             lambda r: (r["pool_size"], r["episodes"], f"{r['compile_s']:.1f}", f"{r['call_s']:.3f}",
                        f"{r['agent_s']:.4f}", f"{r['env_steps_per_s']:.3g}", _mb(r.get("xla_total_bytes")),
                        _mb(r.get("device_peak_bytes")))),
}


def table(part: str, rows: list[dict]) -> str:
    """Markdown table of one part."""
    header, cells = TABLES[part]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in cells(r)) + " |" for r in rows]
    return "\n".join(lines)


def main(argv=None) -> int:
    """CLI: runs the parts, prints one markdown table each, writes --json after every point."""
    parser = cli.Parser("python benchmarks/scaling.py", __doc__.split("\n\n")[0])
    parser.add_argument("--parts", default="batch,buffer,pool")
    parser.add_argument("--smoke", action="store_true")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--time-budget", type=float, default=None, help="seconds per part after which it stops")
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    sizes = SMOKE if args.smoke else (GPU if jax.default_backend() == "gpu" else CPU)
    repeats = 1 if args.smoke else args.repeats
    if args.smoke:
        jax.config.update("jax_disable_most_optimizations", True)
    env = TrackingEnv(override(preset("cpu"), {"env": {"episode_seconds": 2.0}}) if args.smoke else preset("cpu"))
    print(f"# scaling  jax {jax.__version__}  {jax.devices()[0].device_kind}  hidden {sizes['hidden']}  "
          f"updates per call {sizes['updates']}  num_envs {sizes['num_envs']}", flush=True)
    results: dict = {"meta": {"jax": jax.__version__, "device": jax.devices()[0].device_kind, "sizes": sizes},
                     "rows": {}, "errors": {}}
    for part in [p.strip() for p in args.parts.split(",") if p.strip()]:
        rows = results["rows"].setdefault(part, [])
        start = time.perf_counter()
        for value in sizes[part]:
            if args.time_budget is not None and time.perf_counter() - start > args.time_budget:
                results["errors"][part] = f"stopped before {value}: time budget"
                break
            try:
                if part == "batch":
                    row = bench_batch(value, sizes, env, repeats)
                elif part == "buffer":
                    row = bench_buffer(value, sizes, env, repeats)
                else:
                    row = bench_pool(value, sizes, env, repeats)
            except Exception as error:  # out of memory at the largest sizes ends the part
                results["errors"][part] = f"{value}: {type(error).__name__}: {str(error)[:300]}"
                print(f"{part} {value}: {type(error).__name__}: {str(error)[:200]}", flush=True)
                break
            rows.append(row)
            print(f"{part} {value}: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                                  for k, v in row.items()), flush=True)
            if args.json:
                pathlib.Path(args.json).write_text(json.dumps(results, indent=2))
        print()
        print(table(part, rows))
        print()
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
