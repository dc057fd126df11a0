"""Data-parallel scaling of the training epoch: env steps/s and updates/s on 1, 2, 4, 8 devices.

    python benchmarks/multi_gpu_scaling.py                      # every device count present (1, 2, 4, 8)
    python benchmarks/multi_gpu_scaling.py --json scaling.json
    XLA_FLAGS=--xla_force_host_platform_device_count=4 python benchmarks/multi_gpu_scaling.py --smoke

For k devices the epoch runs on a sub-mesh over the first k devices (uavjax.training.sharding, the path of
`--set train.devices=k`). Two series: `per_device` keeps num_envs and the TD3 batch per device fixed
(weak scaling: the global sizes grow with k), `global` keeps the global sizes fixed (strong
scaling). Each row is compiled once (reported apart), warmed up, then timed over several epochs
(median). samples/s = updates/s x global batch. Time-to-solve is not measured here.
"""

from __future__ import annotations

import json
import sys
import time

import jax
import numpy as np

from uavjax import cli
from uavjax.training import sharding
from uavjax.config import override
from uavjax.env.tracking import TrackingEnv
from uavjax.training.learner import make_stage, make_train
from uavjax.presets import preset

COUNTS = (1, 2, 4, 8)


def measure(num_envs: int, batch: int, devices: int, steps_per_epoch: int, updates_per_step: float, epochs: int,
            hidden, buffer_size: int) -> dict:
    """Compile and median epoch time of one (num_envs, batch) on the first `devices` devices."""
    config = override(preset("cpu"), {
        "td3": {"batch_size": batch, "buffer_size": buffer_size, "hidden_sizes": list(hidden)},
        "train": {"num_envs": num_envs, "vector_steps_per_epoch": steps_per_epoch, "updates_per_step": updates_per_step,
                  "warmup_env_steps": 0, "devices": devices},
    })
    mesh = sharding.mesh_for(config)
    env = TrackingEnv(config)
    stage = make_stage(config, env, {"fixed": 1.0}, [4.0, 0.2])
    key = jax.random.PRNGKey(0)
    trainer = make_train(config, env, mesh)
    compiled = sharding.jit_trainer(trainer, mesh, key, stage)
    state = compiled.init(key, stage)
    start = time.perf_counter()
    state, metrics = compiled.epoch(state, stage)
    jax.block_until_ready(metrics)
    compile_s = time.perf_counter() - start
    state, metrics = compiled.epoch(state, stage)
    jax.block_until_ready(metrics)
    times = []
    for _ in range(epochs):
        start = time.perf_counter()
        state, metrics = compiled.epoch(state, stage)
        jax.block_until_ready(metrics)
        times.append(time.perf_counter() - start)
    seconds = float(np.median(times))
    finite = bool(np.isfinite(float(metrics["td3/critic_loss"])))
    updates_per_s = trainer.updates_per_epoch / seconds
    return {"devices": devices, "num_envs": num_envs, "batch_size": batch, "compile_s": compile_s, "epoch_s": seconds,
            "env_steps_per_s": num_envs * steps_per_epoch / seconds, "updates_per_s": updates_per_s,
            "samples_per_s": updates_per_s * batch, "updates_per_epoch": trainer.updates_per_epoch,
            "env_sharded_over": len(state.env_state.obs.sharding.device_set), "finite": finite}


def plan(counts, per_device_envs: int, per_device_batch: int, global_envs: int, global_batch: int) -> list:
    """(series, k, num_envs, batch) rows for both series."""
    rows = [("per_device", k, per_device_envs * k, per_device_batch * k) for k in counts]
    return rows + [("global", k, global_envs, global_batch) for k in counts]


def main(argv=None) -> int:
    """CLI: prints a markdown table per series, optionally writes JSON."""
    parser = cli.Parser("python benchmarks/multi_gpu_scaling.py", __doc__)
    parser.add_argument("--smoke", action="store_true", help="tiny sizes, 1 and all devices, one epoch (tests)")
    parser.add_argument("--per-device-envs", type=int, default=4096)
    parser.add_argument("--per-device-batch", type=int, default=1024)
    parser.add_argument("--global-envs", type=int, default=16384)
    parser.add_argument("--global-batch", type=int, default=4096)
    parser.add_argument("--steps-per-epoch", type=int, default=10)
    parser.add_argument("--updates-per-step", type=float, default=4.0)
    parser.add_argument("--epochs", type=int, default=5)
    parser.add_argument("--hidden", default="256,256")
    parser.add_argument("--buffer-size", type=int, default=1 << 21)
    parser.add_argument("--time-budget", type=float, default=480.0, help="stop starting rows after this many s")
    parser.add_argument("--json", help="write rows to this file")
    args = parser.parse_args(argv)
    present = len(jax.devices())
    counts = [k for k in COUNTS if k <= present]
    if args.smoke:
        counts = sorted({1, present})
        args.per_device_envs, args.per_device_batch, args.global_envs, args.global_batch = 2, 2, 2 * present, 2 * present
        args.steps_per_epoch, args.updates_per_step, args.epochs, args.hidden = 2, 1.0, 1, "16,16"
        args.buffer_size = 1024
    hidden = [int(h) for h in args.hidden.split(",")]
    print(f"# multi-device scaling  jax {jax.__version__}  {present} x {jax.devices()[0].device_kind}  "
          f"hidden {hidden}  steps/epoch {args.steps_per_epoch}  updates/step {args.updates_per_step}")
    print("| series | devices | num_envs | batch | compile s | epoch s | env steps/s | updates/s | samples/s | "
          "env speed-up |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    rows, errors, base, measured, started = [], [], {}, {}, time.time()
    for series, k, num_envs, batch in plan(counts, args.per_device_envs, args.per_device_batch, args.global_envs,
                                           args.global_batch):
        if time.time() - started > args.time_budget:
            errors.append(f"{series} k={k}: skipped (time budget)")
            continue
        try:
            if (num_envs, batch, k) not in measured:  # the two series share their row at some k
                measured[num_envs, batch, k] = measure(num_envs, batch, k, args.steps_per_epoch,
                                                       args.updates_per_step, args.epochs, hidden, args.buffer_size)
            row = dict(measured[num_envs, batch, k])
        except Exception as error:  # out of device memory at the largest sizes
            errors.append(f"{series} k={k}: {type(error).__name__}: {str(error)[:120]}")
            print(f"| {series} | {k} | {num_envs} | {batch} | failed: {errors[-1]} ||||||", flush=True)
            continue
        row["series"] = series
        base.setdefault(series, row["env_steps_per_s"])
        row["env_speedup"] = row["env_steps_per_s"] / base[series]
        rows.append(row)
        print(f"| {series} | {k} | {num_envs} | {batch} | {row['compile_s']:.1f} | {row['epoch_s']:.4f} | "
              f"{row['env_steps_per_s']:.3g} | {row['updates_per_s']:.3g} | {row['samples_per_s']:.3g} | "
              f"{row['env_speedup']:.2f} |", flush=True)
    for error in errors:
        print(f"note: {error}")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump({"jax": jax.__version__, "device_kind": jax.devices()[0].device_kind, "devices_present": present,
                       "rows": rows, "errors": errors}, handle, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
