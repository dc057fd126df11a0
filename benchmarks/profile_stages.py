"""Where the time-to-solve goes: the training epoch split into collect and learn, the periodic
evaluation, and the host sync, at a time_to_solve size.

    python benchmarks/profile_stages.py --size gpu [--trace DIR] [--set section.field=value ...]
    python benchmarks/profile_stages.py --smoke

Stages, each compiled apart (AOT) and timed as the median of --repeats calls after a warm-up:
  full epoch    learner.make_train's epoch (vector_steps_per_epoch vector env steps + the epoch's updates)
  collect only  the same epoch with updates_per_step = 0 (physics, flight stack, PD mix, replay insert)
  learn only    td3.update_many of the epoch's update count on a full buffer (sample + TD3 update)
  evaluation    time_to_solve's one evaluator call (1 agent x 5 episode sets x eval.episodes episodes)
  host sync     device_get of the epoch's metrics dict after the epoch finished (the loop's one sync)
--variants runs the epoch rows again under other --set overrides (the candidate speed-ups).
--trace writes a jax.profiler trace of one full epoch into DIR (TensorBoard / Perfetto).
"""

from __future__ import annotations

import json
import pathlib
import statistics
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
for path in (ROOT, ROOT / "benchmarks"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import time_to_solve as tts  # noqa: E402
from uavjax import cli  # noqa: E402
from uavjax.config import override  # noqa: E402
from uavjax.env.tracking import TrackingEnv  # noqa: E402
from uavjax.training.learner import make_stage, make_train  # noqa: E402
from uavjax.training.replay import replay_sample  # noqa: E402
from uavjax.evaluation.selection import actor_policy_for  # noqa: E402


def _median_call(fn, args, repeats: int, donate: bool = False) -> tuple[float, object]:
    """Median seconds per call after a warm-up; with donate, each call's first output feeds the next."""
    out = jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        if donate:
            args = (out[0],) + tuple(args[1:])
        tick = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - tick)
    return statistics.median(times), out


def epoch_stages(config, repeats: int, trace: str | None = None) -> dict:
    """Compile and run seconds of the full epoch, collect only and learn only, and the host sync."""
    env = TrackingEnv(config)
    out = {}
    for name, ups in (("full_epoch", config.train.updates_per_step), ("collect_only", 0.0)):
        cfg = override(config, {"train": {"updates_per_step": ups, "warmup_env_steps": 0}})
        trainer = make_train(cfg, env)
        stage = make_stage(cfg, env, {"fixed": 1.0}, list(tts.TUNED_PD_GAINS))
        state = jax.jit(trainer.init)(jax.random.PRNGKey(0), stage)
        tick = time.perf_counter()
        epoch = jax.jit(trainer.epoch, donate_argnums=0).lower(state, stage).compile()
        compile_s = time.perf_counter() - tick
        state, _ = epoch(state, stage)  # fills the buffer a little before timing
        seconds, (state, metrics) = _median_call(epoch, (state, stage), repeats, donate=True)
        out[name] = {"compile_s": compile_s, "s": seconds}
        if name == "full_epoch":
            syncs = []
            for _ in range(repeats):
                state, metrics = epoch(state, stage)
                jax.block_until_ready(metrics)
                tick = time.perf_counter()
                jax.device_get(metrics)
                syncs.append(time.perf_counter() - tick)
            out["host_sync"] = {"compile_s": 0.0, "s": statistics.median(syncs)}
            if trace:
                with jax.profiler.trace(trace):
                    for _ in range(1):
                        state, metrics = epoch(state, stage)
                    jax.block_until_ready(metrics)
            updates = trainer.updates_per_epoch
            td3, batch = trainer.td3, cfg.td3.batch_size
            buffer = state.buffer.replace(size=jnp.int32(state.buffer.capacity))

            def learn(td3_state, buffer, key):
                return td3.update_many(td3_state, lambda b, k: replay_sample(b, k, batch), buffer, key, updates)

            tick = time.perf_counter()
            learn_c = jax.jit(learn).lower(state.td3, buffer, jax.random.PRNGKey(1)).compile()
            compile_s = time.perf_counter() - tick
            seconds, _ = _median_call(learn_c, (state.td3, buffer, jax.random.PRNGKey(1)), repeats)
            out["learn_only"] = {"compile_s": compile_s, "s": seconds, "updates": updates}
            names, key_sets, param_sets = tts.episode_sets(env, cfg)
            actor = jax.tree.map(lambda x: x[None], state.td3.actor_params)
            tick = time.perf_counter()
            evaluate = jax.jit(tts.make_set_evaluator(env, actor_policy_for(cfg, env))).lower(
                actor, key_sets, param_sets).compile()
            compile_s = time.perf_counter() - tick
            seconds, _ = _median_call(evaluate, (actor, key_sets, param_sets), repeats)
            out["evaluation"] = {"compile_s": compile_s, "s": seconds, "sets": len(names)}
    per_epoch = config.train.num_envs * config.train.vector_steps_per_epoch
    out["env_steps_per_epoch"] = per_epoch
    out["env_steps_per_s"] = per_epoch / out["full_epoch"]["s"]
    return out


def table(rows: dict) -> str:
    """Markdown: one row per variant, seconds per stage and the shares of the epoch."""
    lines = ["| variant | full epoch s | collect only s | learn only s | collect + learn s | host sync s | "
             "evaluation s | env steps/s | learn share | epoch compile s |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        full, collect, learn = r["full_epoch"]["s"], r["collect_only"]["s"], r["learn_only"]["s"]
        lines.append(f"| {name} | {full:.4f} | {collect:.4f} | {learn:.4f} | {collect + learn:.4f} | "
                     f"{r['host_sync']['s']:.5f} | {r['evaluation']['s']:.3f} | {r['env_steps_per_s']:.3g} | "
                     f"{100 * learn / max(collect + learn, 1e-12):.0f}% | {r['full_epoch']['compile_s']:.1f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    """CLI: profile the base config and any --variants; prints the markdown table."""
    parser = cli.Parser("python benchmarks/profile_stages.py", __doc__.split("\n\n")[0])
    parser.add_argument("--size", choices=sorted(tts.SIZES), default=None)
    parser.add_argument("--smoke", action="store_true")
    parser.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE")
    parser.add_argument("--variants", nargs="*", default=[],
                        help="NAME:section.field=value[;section.field=value] epoch variants to compare")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--trace", help="jax.profiler trace directory (base config only)")
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    size = "smoke" if args.smoke else (args.size or ("gpu" if jax.default_backend() == "gpu" else "cpu"))
    repeats = 1 if args.smoke else args.repeats
    if args.smoke:
        jax.config.update("jax_disable_most_optimizations", True)
    base = tts.method_config(size, args.set)
    print(f"# profile stages  size {size}  jax {jax.__version__}  {jax.devices()[0].device_kind}  "
          f"{base.train.num_envs} envs x {base.train.vector_steps_per_epoch} steps, {base.train.updates_per_step} updates/step, "
          f"batch {base.td3.batch_size}, hidden {list(base.td3.hidden_sizes)}", flush=True)
    rows = {}
    variants = [("base", [])] + [(v.split(":", 1)[0], v.split(":", 1)[1].split(";")) for v in args.variants]
    for name, sets in variants:
        tick = time.perf_counter()
        try:
            rows[name] = epoch_stages(override(base, sets) if sets else base, repeats, args.trace if name == "base" else None)
        except Exception as error:
            print(f"{name}: {type(error).__name__}: {str(error)[:300]}", flush=True)
            continue
        print(f"{name}: {json.dumps(rows[name])} ({time.perf_counter() - tick:.0f} s)", flush=True)
        if args.json:
            pathlib.Path(args.json).write_text(json.dumps({"size": size, "rows": rows}, indent=2))
    print()
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
