"""Environment throughput: the full tracking env against bare mjx.step and MuJoCo's C engine.

For each batch size, in one process:
  1. env:  a jitted lax.scan of `steps` env steps of vmapped TrackingEnv.step_autoreset with a
           fixed action (zeros: hold position); one env step = env.substeps physics steps plus the
           flight stack, target, observation, reward and the autoreset select.
  2. bare: a jitted lax.scan of steps * substeps vmapped mjx.step on the same mjx.Model with
           constant hover controls (no flight stack, no env logic).
  3. C:    mujoco.rollout (thread pool of os.cpu_count() threads) on the same MjModel for the
           same number of physics steps with hover controls; CPU only, batch <= --c-max-batch.

Compile time is measured apart (AOT: jit(...).lower(...).compile()); run time is the median of
--repeats calls after two warm-up calls, each ended by block_until_ready. Rates are physics
steps per second summed over the batch (env steps/s = physics steps/s / substeps).

    python benchmarks/env_throughput.py [--sizes 1,16,256] [--steps N] [--smoke] [--json OUT]

On GPU the default sizes go up by powers of 4 to 1,048,576; an out-of-memory (or any other)
error at one size is reported and ends the sweep. --time-budget stops starting new sizes once
that many seconds have passed, so a device run ends inside its lease.
"""

from __future__ import annotations

import datetime
import json
import os
import pathlib
import platform
import statistics
import sys
import time
import traceback

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import mjx  # noqa: E402
from mujoco import rollout as mj_rollout  # noqa: E402

from uavjax import cli  # noqa: E402
from uavjax.config import Config, override  # noqa: E402
from uavjax.env.tracking import TrackingEnv  # noqa: E402

CPU_SIZES = (1, 16, 64, 256, 1024)
GPU_SIZES = tuple(4**k for k in range(11) if k != 1)  # 1, 16, 64, ..., 1048576
SMOKE_SIZES = (4,)  # one batch: the smoke checks that every column is measured, not how they scale
COLUMNS = ("batch", "env compile s", "env steps/s", "env physics steps/s", "bare mjx physics steps/s",
           "ratio env/bare", "C rollout physics steps/s", "bare compile s")


# ---------------------------------------------------------------------------------------- timing

def _block(tree):
    return jax.tree.map(lambda x: x.block_until_ready() if hasattr(x, "block_until_ready") else x, tree)


def _time_compiled(fn, args, repeats: int):
    """Two warm-up calls, then `repeats` timed calls of a compiled function; (seconds each, last output)."""
    for _ in range(2):
        _block(fn(*args))
    times, out = [], None
    for _ in range(repeats):
        del out  # let the previous output go before the next call allocates its own
        t0 = time.perf_counter()
        out = _block(fn(*args))
        times.append(time.perf_counter() - t0)
    return times, out


def _aot(fn, *args):
    """jit + lower + compile, timed; returns (compiled, seconds)."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - t0


# ---------------------------------------------------------------------------------------- benches

def bench_env(env: TrackingEnv, batch: int, steps: int, repeats: int) -> dict:
    keys = jax.random.split(jax.random.key(0), batch)
    state0 = _block(jax.jit(jax.vmap(env.reset))(keys))
    action = jnp.zeros((batch, env.action_size), jnp.float32)
    step = jax.vmap(env.step_autoreset)

    def run(state, action):
        def body(s, _):
            _, nxt = step(s, action)
            return nxt, None
        state, _ = jax.lax.scan(body, state, None, length=steps)
        return state

    compiled, compile_s = _aot(run, state0, action)
    times, final = _time_compiled(compiled, (state0, action), repeats)
    run_s = statistics.median(times)
    finite = bool(jnp.all(jnp.isfinite(final.pipeline_state.qpos)))
    return {"compile_s": compile_s, "run_s": run_s, "times_s": times, "finite": finite,
            "steps_per_s": batch * steps / run_s, "physics_steps_per_s": batch * steps * env.substeps / run_s}


def bench_bare(env: TrackingEnv, batch: int, physics_steps: int, repeats: int) -> dict:
    model = env.mjx_model
    hover = jnp.full((model.nu,), env.quad.hover_thrust_n, jnp.float32)
    qpos = jnp.array([0.0, 0.0, env.config.env.hover_height_m, 1.0, 0.0, 0.0, 0.0], jnp.float32)
    one = env._template.replace(qpos=qpos, act=hover, ctrl=hover)
    # broadcast_to, not vmap(make_data): STACK.md saw the latter recompile on the second call
    data0 = _block(jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), one))
    step = jax.vmap(mjx.step, in_axes=(None, 0))

    def run(data):
        def body(d, _):
            return step(model, d), None
        data, _ = jax.lax.scan(body, data, None, length=physics_steps)
        return data

    compiled, compile_s = _aot(run, data0)
    times, final = _time_compiled(compiled, (data0,), repeats)
    run_s = statistics.median(times)
    finite = bool(jnp.all(jnp.isfinite(final.qpos)))
    return {"compile_s": compile_s, "run_s": run_s, "times_s": times, "finite": finite,
            "physics_steps_per_s": batch * physics_steps / run_s}


def bench_c(env: TrackingEnv, batch: int, physics_steps: int, repeats: int, nthread: int,
            max_output_bytes: int = 256 << 20) -> dict:
    """mujoco.rollout of `physics_steps` steps; long rollouts are chained in chunks so the state
    output array stays under max_output_bytes."""
    model = env.quad.mj_model  # the env's MjModel, timestep already set to the physics rate
    data = mujoco.MjData(model)
    data.qpos[:] = [0.0, 0.0, env.config.env.hover_height_m, 1.0, 0.0, 0.0, 0.0]
    data.act[:] = env.quad.hover_thrust_n
    mujoco.mj_forward(model, data)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(model, spec)
    x0 = np.empty(nstate)
    mujoco.mj_getState(model, data, x0, spec)
    initial = np.tile(x0, (batch, 1))
    control = np.full((1, 1, model.nu), env.quad.hover_thrust_n)
    chunk = int(max(1, min(physics_steps, max_output_bytes // (8 * nstate * batch))))
    datas = [mujoco.MjData(model) for _ in range(max(1, nthread))]
    chunks = [chunk] * (physics_steps // chunk) + ([physics_steps % chunk] if physics_steps % chunk else [])
    outs = {n: np.empty((batch, n, nstate)) for n in set(chunks)}  # preallocated, reused

    with mj_rollout.Rollout(nthread=nthread if nthread > 1 else 0) as pool:
        def run():
            state = initial
            for n in chunks:
                res, _ = pool.rollout(model, datas, state, control, nstep=n, state=outs[n])
                state = np.ascontiguousarray(res[:, n - 1])
            return state

        times = []
        run()  # warm-up (thread pool start, caches)
        for _ in range(repeats):
            t0 = time.perf_counter()
            final = run()
            times.append(time.perf_counter() - t0)
    run_s = statistics.median(times)
    return {"run_s": run_s, "times_s": times, "finite": bool(np.all(np.isfinite(final))), "nthread": nthread,
            "physics_steps_per_s": batch * physics_steps / run_s}


# ---------------------------------------------------------------------------------------- report

def _fmt(x, kind="rate"):
    if x is None:
        return "-"
    if kind == "s":
        return f"{x:.1f}"
    if kind == "ratio":
        return f"{x:.2f}"
    return f"{x:.3g}"


def table(rows: list[dict]) -> str:
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for r in rows:
        cells = [str(r["batch"]), _fmt(r.get("env_compile_s"), "s"), _fmt(r.get("env_steps_per_s")),
                 _fmt(r.get("env_physics_steps_per_s")), _fmt(r.get("bare_physics_steps_per_s")),
                 _fmt(r.get("ratio_env_bare"), "ratio"), _fmt(r.get("c_physics_steps_per_s")),
                 _fmt(r.get("bare_compile_s"), "s")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def device_name() -> str:
    dev = jax.devices()[0]
    if dev.platform == "cpu":
        model = platform.processor() or platform.machine()
        try:
            for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
        except OSError:
            pass
        return f"CPU: {model} ({os.cpu_count()} cores)"
    return f"{dev.platform.upper()}: {dev.device_kind} (x{jax.device_count()}), host {os.cpu_count()} CPU cores"


def _loadavg():
    try:
        return list(os.getloadavg())
    except OSError:
        return None


def meta() -> dict:
    import importlib.metadata as md

    def version(name):
        try:
            return md.version(name)
        except md.PackageNotFoundError:
            return None

    return {"date": datetime.date.today().isoformat(), "python": platform.python_version(),
            "jax": jax.__version__, "jaxlib": version("jaxlib"), "mujoco": mujoco.__version__,
            "mujoco_mjx": version("mujoco-mjx"), "backend": jax.default_backend(), "device": device_name(),
            "cpu_count": os.cpu_count(), "argv": sys.argv[1:]}


# ---------------------------------------------------------------------------------------- main

def parse_args(argv=None):
    p = cli.Parser("python benchmarks/env_throughput.py", __doc__.split("\n\n")[0])
    p.add_argument("--sizes", default=None, help="comma-separated batch sizes (default: by backend)")
    p.add_argument("--steps", type=int, default=None, help="env steps per scan (default 50 on CPU, 20 on GPU)")
    p.add_argument("--repeats", type=int, default=3, help="timed calls after two warm-ups; the median is reported")
    p.add_argument("--c-max-batch", type=int, default=4096, help="largest batch for the C rollout")
    p.add_argument("--time-budget", type=float, default=None,
                   help="seconds after which no new batch size is started")
    p.add_argument("--override", action="append", default=[], help="config override, e.g. env.policy_rate_hz=50")
    p.add_argument("--smoke", action="store_true", help="tiny sizes and few steps (for the test suite)")
    p.add_argument("--json", default=None, help="write results (rewritten after every size) to this file")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    gpu = jax.default_backend() == "gpu"
    if args.smoke:
        sizes, steps, repeats = SMOKE_SIZES, args.steps or 2, 1
        # the smoke run checks that the benchmark works, not how fast: cut XLA's compile time
        jax.config.update("jax_disable_most_optimizations", True)
        jax.config.update("jax_exec_time_optimization_effort", -1.0)
    else:
        sizes = GPU_SIZES if gpu else CPU_SIZES
        steps, repeats = args.steps or (20 if gpu else 50), args.repeats
    if args.sizes:
        sizes = tuple(int(s) for s in args.sizes.split(",") if s.strip())
    config = override(Config(), args.override) if args.override else Config()
    env = TrackingEnv(config)
    nthread = os.cpu_count() or 1
    physics_steps = steps * env.substeps

    info = meta()
    info.update({"sizes": list(sizes), "env_steps": steps, "substeps": env.substeps,
                 "physics_steps": physics_steps, "physics_dt_s": float(env.quad.mj_model.opt.timestep),
                 "repeats": repeats, "action": "zeros (hold position)", "c_nthread": nthread,
                 "smoke": args.smoke, "load_average_at_start": _loadavg()})
    print(f"# env throughput  {info['date']}")
    print(f"python {info['python']}  jax {info['jax']} (jaxlib {info['jaxlib']})  mujoco {info['mujoco']}  "
          f"mujoco-mjx {info['mujoco_mjx']}")
    print(f"device: {info['device']}  backend: {info['backend']}  load average {info['load_average_at_start']}")
    if args.smoke:
        print("smoke run: XLA optimisations off, numbers are not benchmarks")
    print(f"env steps per scan {steps} x substeps {env.substeps} = {physics_steps} physics steps "
          f"(dt {info['physics_dt_s']} s); median of {repeats} after 2 warm-ups; C rollout nthread {nthread}",
          flush=True)

    rows, errors = [], []
    result = {"meta": info, "rows": rows, "errors": errors}

    def dump():
        if args.json:
            pathlib.Path(args.json).parent.mkdir(parents=True, exist_ok=True)
            pathlib.Path(args.json).write_text(json.dumps(result, indent=2))

    start = time.perf_counter()
    for batch in sizes:
        if args.time_budget is not None and time.perf_counter() - start > args.time_budget:
            errors.append({"batch": batch, "error": f"skipped: time budget {args.time_budget} s spent"})
            print(f"batch {batch}: skipped, time budget {args.time_budget} s spent", flush=True)
            break
        row = {"batch": batch}
        try:
            t0 = time.perf_counter()
            e = bench_env(env, batch, steps, repeats)
            row.update(env_compile_s=e["compile_s"], env_run_s=e["run_s"], env_steps_per_s=e["steps_per_s"],
                       env_physics_steps_per_s=e["physics_steps_per_s"], env_finite=e["finite"],
                       env_times_s=e["times_s"])
            b = bench_bare(env, batch, physics_steps, repeats)
            row.update(bare_compile_s=b["compile_s"], bare_run_s=b["run_s"],
                       bare_physics_steps_per_s=b["physics_steps_per_s"], bare_finite=b["finite"], bare_times_s=b["times_s"],
                       ratio_env_bare=e["physics_steps_per_s"] / b["physics_steps_per_s"])
            if batch <= args.c_max_batch:
                c = bench_c(env, batch, physics_steps, repeats, nthread)
                row.update(c_run_s=c["run_s"], c_physics_steps_per_s=c["physics_steps_per_s"], c_finite=c["finite"],
                           c_times_s=c["times_s"])
            row["wall_s"] = time.perf_counter() - t0
        except Exception as error:  # out of memory (XlaRuntimeError RESOURCE_EXHAUSTED) or anything else
            text = f"{type(error).__name__}: {str(error).strip().splitlines()[0] if str(error).strip() else ''}"
            oom = "RESOURCE_EXHAUSTED" in str(error) or "out of memory" in str(error).lower()
            errors.append({"batch": batch, "error": text[:2000], "oom": oom})
            print(f"batch {batch}: {'OUT OF MEMORY, ' if oom else ''}stopping: {text[:500]}", flush=True)
            if not oom:
                traceback.print_exc()
            if len(row) > 1:
                rows.append(row)
            dump()
            break
        rows.append(row)
        print(f"batch {batch}: env {row['env_physics_steps_per_s']:.3g} phys/s (compile {row['env_compile_s']:.1f} s), "
              f"bare {row['bare_physics_steps_per_s']:.3g} phys/s (compile {row['bare_compile_s']:.1f} s), "
              f"C {_fmt(row.get('c_physics_steps_per_s'))} phys/s, {row['wall_s']:.0f} s", flush=True)
        dump()

    info["load_average_at_end"] = _loadavg()
    info["total_wall_s"] = time.perf_counter() - start
    print()
    print(table(rows))
    for err in errors:
        print(f"\nbatch {err['batch']}: {err['error'][:300]}")
    dump()
    return 0 if rows else 1


if __name__ == "__main__":
    sys.exit(main())
