"""crazyflow (PyPI, a JAX first-principles Crazyflie simulator) throughput, as a peer of env_throughput.

    python benchmarks/crazyflow_throughput.py [--sizes 1,16,256] [--steps N] [--freq-hz 200] [--smoke] [--json OUT]

For each batch size: a jitted scan (crazyflow's own `Sim._step`, a lax.scan of its step pipeline)
of `steps * substeps` physics steps of `n_worlds = batch` drones at --freq-hz (default 200 Hz, the
physics rate of uavjax's env; its state controller runs at the policy rate, 25 Hz), hovering at a
fixed state set-point. Compile time (AOT lower + compile) apart, run time the median of
--repeats calls after two warm-ups. Same batch sizes and step counts as env_throughput.py.

crazyflow 0.4.0 imports casadi (a 91 MB wheel) at import time for its symbolic models, which its
simulation does not use. With --casadi stub (the default when casadi is not installed) a
permissive stand-in module is registered in sys.modules before crazyflow is imported, only inside
this process; --casadi real requires the real package. SCIPY_ARRAY_API=1 is set before scipy is
first imported, as crazyflow requires.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import pathlib
import statistics
import sys
import time
import types

os.environ.setdefault("SCIPY_ARRAY_API", "1")  # before anything imports scipy

CPU_SIZES = (1, 16, 64, 256, 1024)
GPU_SIZES = tuple(4**k for k in range(11) if k != 1)  # as env_throughput.py
SMOKE_SIZES = (1, 4)
COLUMNS = ("batch", "crazyflow compile s", "crazyflow physics steps/s", "physics rate Hz")


class _Anything:
    """Stands in for any casadi object: every attribute, call, operator and index gives another one."""

    def __getattr__(self, name):
        if name.startswith("__") and name.endswith("__"):
            raise AttributeError(name)
        return _Anything()

    def __call__(self, *args, **kwargs):
        return _Anything()

    def __getitem__(self, key):
        return _Anything()

    def __setitem__(self, key, value):
        pass

    def __bool__(self):
        return True

    def __index__(self):
        return 0

    def __iter__(self):
        return iter(())

    def __len__(self):
        return 0

    def _op(self, *args):
        return _Anything()

    __add__ = __radd__ = __sub__ = __rsub__ = __mul__ = __rmul__ = __truediv__ = __rtruediv__ = _op
    __matmul__ = __rmatmul__ = __pow__ = __rpow__ = __neg__ = __pos__ = __abs__ = _op
    __lt__ = __le__ = __gt__ = __ge__ = _op
    __iadd__ = __isub__ = __imul__ = __itruediv__ = _op


class _StubModule(types.ModuleType):
    def __getattr__(self, name):
        if name.startswith("__") and name.endswith("__"):
            raise AttributeError(name)
        return _Anything()


def install_casadi_stub() -> None:
    """Registers a stand-in 'casadi' module (crazyflow's symbolic models then build inert objects)."""
    stub = _StubModule("casadi")
    stub.__file__ = "<casadi stub: uavjax benchmarks/crazyflow_throughput.py>"
    sys.modules["casadi"] = stub


def _block(tree):
    import jax

    return jax.tree.map(lambda x: x.block_until_ready() if hasattr(x, "block_until_ready") else x, tree)


def bench(batch: int, physics_steps: int, freq_hz: int, policy_hz: int, repeats: int, device: str) -> dict:
    """Compile and run time of physics_steps crazyflow steps of `batch` worlds."""
    import jax.numpy as jnp
    from crazyflow import Control, Sim

    kwargs = dict(n_worlds=batch, n_drones=1, control=Control.state, freq=freq_hz, state_freq=policy_hz,
                  attitude_freq=freq_hz, body_rate_freq=freq_hz, force_torque_freq=freq_hz, device=device)
    try:
        sim = Sim(**kwargs)
    except Exception as error:  # a rate combination this crazyflow rejects: its defaults (500 Hz)
        print(f"crazyflow rejected freq {freq_hz} Hz ({type(error).__name__}: {error}); using its defaults", flush=True)
        sim = Sim(n_worlds=batch, n_drones=1, control=Control.state, device=device)
    sim.reset()
    controls = jnp.zeros((batch, 1, 16)).at[..., 2].set(0.5)  # state set-point: hover 0.5 m above the origin
    controls = controls.at[..., 12].set(1.0)  # set-point quaternion (x, y, z, w) = identity
    sim.state_control(controls)
    data0 = _block(sim.data)
    t0 = time.perf_counter()
    compiled = sim._step.lower(data0, n_steps=physics_steps).compile()
    compile_s = time.perf_counter() - t0
    for _ in range(2):
        _block(compiled(data0))
    times, out = [], None
    for _ in range(repeats):
        del out
        t0 = time.perf_counter()
        out = _block(compiled(data0))
        times.append(time.perf_counter() - t0)
    run_s = statistics.median(times)
    pos = out.states.pos
    return {"batch": batch, "compile_s": compile_s, "run_s": run_s, "times_s": times, "freq_hz": int(sim.freq),
            "physics_steps_per_s": batch * physics_steps / run_s, "finite": bool(jnp.all(jnp.isfinite(pos)))}


def table(rows: list[dict]) -> str:
    """Markdown table of the rows."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for r in rows:
        lines.append(f"| {r['batch']} | {r['compile_s']:.1f} | {r['physics_steps_per_s']:.3g} | {r['freq_hz']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    """CLI: prints the crazyflow throughput table (and writes --json)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default=None)
    p.add_argument("--steps", type=int, default=None, help="env steps per scan (x substeps physics steps)")
    p.add_argument("--substeps", type=int, default=8, help="physics steps per env step (uavjax: 200 Hz / 25 Hz)")
    p.add_argument("--freq-hz", type=int, default=200)
    p.add_argument("--policy-hz", type=int, default=25)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--time-budget", type=float, default=None)
    p.add_argument("--casadi", choices=("auto", "stub", "real"), default="auto")
    p.add_argument("--smoke", action="store_true")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    have_casadi = importlib.util.find_spec("casadi") is not None
    use_stub = args.casadi == "stub" or (args.casadi == "auto" and not have_casadi)
    if use_stub:
        install_casadi_stub()
    import jax

    try:
        import crazyflow
    except ImportError as error:
        print(f"crazyflow not importable: {type(error).__name__}: {error}")
        if args.json:
            pathlib.Path(args.json).write_text(json.dumps({"error": f"{type(error).__name__}: {error}"}))
        return 3
    gpu = jax.default_backend() == "gpu"
    sizes = SMOKE_SIZES if args.smoke else (GPU_SIZES if gpu else CPU_SIZES)
    if args.sizes:
        sizes = tuple(int(s) for s in args.sizes.split(","))
    steps = args.steps or (2 if args.smoke else (20 if gpu else 50))
    physics_steps = steps * args.substeps
    repeats = 1 if args.smoke else args.repeats
    import importlib.metadata as md

    meta = {"crazyflow": crazyflow.__version__, "jax": jax.__version__, "backend": jax.default_backend(),
            "device": jax.devices()[0].device_kind, "casadi": "stub" if use_stub else md.version("casadi"),
            "physics_steps": physics_steps, "sizes": list(sizes), "freq_hz": args.freq_hz}
    print(f"# crazyflow throughput  crazyflow {meta['crazyflow']}  jax {meta['jax']}  device {meta['device']}  "
          f"casadi {meta['casadi']}  {physics_steps} physics steps per scan", flush=True)
    rows, errors = [], []
    start = time.perf_counter()

    def dump():
        if args.json:
            pathlib.Path(args.json).write_text(json.dumps({"meta": meta, "rows": rows, "errors": errors}, indent=2))

    for batch in sizes:
        if args.time_budget is not None and time.perf_counter() - start > args.time_budget:
            errors.append({"batch": batch, "error": "skipped: time budget spent"})
            break
        try:
            row = bench(batch, physics_steps, args.freq_hz, args.policy_hz, repeats, "gpu" if gpu else "cpu")
        except Exception as error:
            errors.append({"batch": batch, "error": f"{type(error).__name__}: {str(error)[:500]}"})
            print(f"batch {batch}: {type(error).__name__}: {str(error)[:300]}", flush=True)
            break
        rows.append(row)
        print(f"batch {batch}: {row['physics_steps_per_s']:.3g} physics steps/s at {row['freq_hz']} Hz "
              f"(compile {row['compile_s']:.1f} s, finite {row['finite']})", flush=True)
        dump()
    print()
    print(table(rows))
    dump()
    return 0 if rows else 1


if __name__ == "__main__":
    sys.exit(main())
