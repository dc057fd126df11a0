"""The window learner's cost: differentiated env steps/s of one window update against the forward env, per H and envs.

    python benchmarks/window_throughput.py [--steps 8,32,64,128] [--envs 256,1024,4096] [--json OUT]

For each (H, envs), in one process: one window update (training/window.py: H steps of the actor through the MJX
env, rematerialised, back-propagated, one Adam step; learner.actor_gradient=both) and a forward scan of H
vmapped env steps with the same actor, each AOT-compiled apart, then the median of --repeats calls after a
warm-up. Rates are env steps (policy steps) summed over the envs; "cost ratio" is the update's time over the
forward scan's. --time-budget stops starting new sizes once that many seconds have passed.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import jax  # noqa: E402

from uavjax import cli  # noqa: E402
from uavjax.config import override  # noqa: E402
from uavjax.env.tracking import TrackingEnv  # noqa: E402
from uavjax.presets import preset  # noqa: E402
from uavjax.td3 import make_td3  # noqa: E402
from uavjax.training.window import make_window  # noqa: E402

COLUMNS = ("H", "envs", "update compile s", "update s", "differentiated env steps/s", "forward env steps/s",
           "cost ratio")


def _median_seconds(function, args, repeats: int) -> float:
    jax.block_until_ready(function(*args))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(function(*args))
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def measure(preset_name: str, steps: int, envs: int, repeats: int) -> dict:
    """One row: the window update's and the forward scan's time for H = steps over `envs` episodes."""
    config = override(preset(preset_name), {"learner": {"actor_gradient": "both", "window_steps": steps,
                                                        "window_envs": envs}})
    env = TrackingEnv(config)
    td3 = make_td3(config.td3, env.observation_size, env.action_size, learn_actor=False)
    window = make_window(config, env, td3)
    key = jax.random.PRNGKey(0)
    td3_state = td3.init(key)
    state = window.init(key, env.params, td3_state.actor_params)
    args = (td3_state.actor_params, td3_state.target_critic_params, state, key, env.params)
    start = time.perf_counter()
    update = jax.jit(window.update).lower(*args).compile()
    compile_s = time.perf_counter() - start

    step_batch = jax.vmap(env.step_autoreset, in_axes=(0, 0, None))

    def forward(actor_params, env_state):
        def body(s, _):
            return step_batch(s, td3.act(actor_params, s.obs), env.params)[1], None
        return jax.lax.scan(body, env_state, None, length=steps)[0].obs

    forward = jax.jit(forward).lower(td3_state.actor_params, state.env_state).compile()
    update_s = _median_seconds(update, args, repeats)
    forward_s = _median_seconds(forward, (td3_state.actor_params, state.env_state), repeats)
    return {"H": steps, "envs": envs, "update compile s": round(compile_s, 1), "update s": update_s,
            "differentiated env steps/s": steps * envs / update_s, "forward env steps/s": steps * envs / forward_s,
            "cost ratio": update_s / forward_s}


def _sizes(text: str) -> list[int]:
    return [int(part) for part in text.split(",") if part.strip()]


def main(argv=None) -> int:
    parser = cli.Parser("python benchmarks/window_throughput.py", __doc__)
    parser.add_argument("--preset", default="gpu")
    parser.add_argument("--steps", type=_sizes, default=[8, 32, 64, 128])
    parser.add_argument("--envs", type=_sizes, default=[256, 1024, 4096])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--time-budget", type=float, default=0.0)
    parser.add_argument("--json", default="")
    return cli.run(parser, _measure, argv)


def _measure(args) -> int:
    began, rows = time.perf_counter(), []
    print(f"device: {jax.devices()[0].device_kind}  preset {args.preset}")
    print("| " + " | ".join(COLUMNS) + " |\n|" + " --- |" * len(COLUMNS))
    for envs in args.envs:
        for steps in args.steps:
            if args.time_budget and time.perf_counter() - began > args.time_budget:
                print(f"time budget of {args.time_budget:.0f} s spent: stopping before H={steps}, envs={envs}")
                break
            row = measure(args.preset, steps, envs, args.repeats)
            rows.append(row)
            print("| " + " | ".join(f"{row[c]:.3g}" if isinstance(row[c], float) else str(row[c]) for c in COLUMNS)
                  + " |", flush=True)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({"device": jax.devices()[0].device_kind, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
