"""Training-loop throughput: env steps/s and gradient updates/s of the compiled epoch vs size.

    python benchmarks/train_throughput.py                 # sizes for this backend
    python benchmarks/train_throughput.py --smoke         # tiny sizes, for the test suite

For each (num_envs, batch_size) the epoch (collect vector_steps_per_epoch vector steps with the PD mix,
insert, updates_per_epoch TD3 updates) is compiled once (time reported apart), warmed up, then
timed over several epochs; a learner-only and a collect-only variant show where the time goes.
"""

from __future__ import annotations

import json
import sys
import time

import jax
import numpy as np

from uavjax import cli
from uavjax.config import override
from uavjax.env.tracking import TrackingEnv
from uavjax.training.learner import make_stage, make_train
from uavjax.presets import preset

GPU_SIZES = [(1024, 256), (4096, 1024), (4096, 4096), (16384, 4096), (65536, 4096)]
CPU_SIZES = [(16, 256), (64, 256)]
SMOKE_SIZES = [(2, 16)]


def measure(num_envs: int, batch: int, steps_per_epoch: int, updates_per_step: float, epochs: int, hidden) -> dict:
    """Compile and run time of the epoch for one size, plus collect-only and learn-only splits."""
    rows = {}
    for variant, ups in (("full", updates_per_step), ("collect_only", 0.0)):
        config = override(preset("cpu"), {
            "td3": {"batch_size": batch, "buffer_size": max(1 << 20, 4 * num_envs * steps_per_epoch),
                    "hidden_sizes": list(hidden)},
            "train": {"num_envs": num_envs, "vector_steps_per_epoch": steps_per_epoch, "updates_per_step": ups,
                      "warmup_env_steps": 0},
        })
        env = TrackingEnv(config)
        trainer = make_train(config, env)
        stage = make_stage(config, env, {"fixed": 1.0}, [4.0, 0.2])
        state = jax.jit(trainer.init)(jax.random.PRNGKey(0), stage)
        epoch = jax.jit(trainer.epoch, donate_argnums=0)
        start = time.perf_counter()
        state, metrics = epoch(state, stage)
        jax.block_until_ready(metrics)
        compile_s = time.perf_counter() - start
        state, metrics = epoch(state, stage)
        jax.block_until_ready(metrics)
        times = []
        for _ in range(epochs):
            start = time.perf_counter()
            state, metrics = epoch(state, stage)
            jax.block_until_ready(metrics)
            times.append(time.perf_counter() - start)
        seconds = float(np.median(times))
        rows[variant] = {"compile_s": compile_s, "epoch_s": seconds,
                         "env_steps_per_s": num_envs * steps_per_epoch / seconds,
                         "updates_per_s": trainer.updates_per_epoch / seconds if ups > 0 else 0.0,
                         "updates_per_epoch": trainer.updates_per_epoch if ups > 0 else 0}
    full, collect = rows["full"], rows["collect_only"]
    return {"num_envs": num_envs, "batch_size": batch, "compile_s": full["compile_s"], "epoch_s": full["epoch_s"],
            "env_steps_per_s": full["env_steps_per_s"], "updates_per_s": full["updates_per_s"],
            "updates_per_epoch": full["updates_per_epoch"], "collect_epoch_s": collect["epoch_s"],
            "learn_share": max(0.0, 1.0 - collect["epoch_s"] / full["epoch_s"])}


def main(argv=None) -> int:
    """CLI: prints a markdown table of the training loop's throughput."""
    parser = cli.Parser("python benchmarks/train_throughput.py", __doc__)
    parser.add_argument("--smoke", action="store_true", help="tiny sizes, few epochs (test suite)")
    parser.add_argument("--steps-per-epoch", type=int, default=10)
    parser.add_argument("--updates-per-step", type=float, default=4.0)
    parser.add_argument("--epochs", type=int, default=5)
    parser.add_argument("--hidden", default="256,256")
    parser.add_argument("--json", help="write rows to this file")
    args = parser.parse_args(argv)
    sizes = SMOKE_SIZES if args.smoke else (GPU_SIZES if jax.default_backend() == "gpu" else CPU_SIZES)
    epochs = 1 if args.smoke else args.epochs
    hidden = [16, 16] if args.smoke else [int(h) for h in args.hidden.split(",")]
    print(f"# train throughput  jax {jax.__version__}  device {jax.devices()[0].device_kind}  hidden {hidden}  "
          f"steps/epoch {args.steps_per_epoch}  updates/step {args.updates_per_step}")
    print("| num_envs | batch | compile s | epoch s | env steps/s | updates/s | learner share |")
    print("|---|---|---|---|---|---|---|")
    rows = []
    for num_envs, batch in sizes:
        try:
            row = measure(num_envs, batch, args.steps_per_epoch, args.updates_per_step, epochs, hidden)
        except Exception as error:  # out of device memory at the largest sizes
            print(f"| {num_envs} | {batch} | failed: {type(error).__name__}: {str(error)[:80]} |||||")
            break
        rows.append(row)
        print(f"| {num_envs} | {batch} | {row['compile_s']:.1f} | {row['epoch_s']:.4f} | {row['env_steps_per_s']:.3g} "
              f"| {row['updates_per_s']:.3g} | {100 * row['learn_share']:.0f}% |", flush=True)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(rows, handle, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
