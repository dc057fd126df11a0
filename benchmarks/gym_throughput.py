"""Gymnasium/SB3 wrappers: env steps/s of sb3_vec_env(TrackingVectorEnv(n)) against DummyVecEnv of n TrackingGymEnv.

    python benchmarks/gym_throughput.py --num-envs 16 --steps 100      # needs gymnasium, stable-baselines3
"""

from __future__ import annotations

import time

import numpy as np

from uavjax import cli
from uavjax.training.compile_cache import enable_compilation_cache


def steps_per_s(vec, num_envs: int, steps: int) -> float:
    """Env steps/s of an SB3 VecEnv under zero actions, after three warm-up steps (compile excluded)."""
    vec.reset()
    actions = np.zeros((num_envs, 2), np.float32)
    for _ in range(3):
        vec.step(actions)
    start = time.perf_counter()
    for _ in range(steps):
        vec.step(actions)
    return num_envs * steps / (time.perf_counter() - start)


def main(argv=None) -> int:
    """CLI entry point."""
    parser = cli.Parser("python benchmarks/gym_throughput.py", __doc__)
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--steps", type=int, default=100)
    args = parser.parse_args(argv)
    enable_compilation_cache()
    from stable_baselines3.common.vec_env import DummyVecEnv

    from uavjax.env.tracking import TrackingEnv
    from uavjax.interop.gym_env import TrackingGymEnv, TrackingVectorEnv, sb3_vec_env

    env, n = TrackingEnv(), args.num_envs
    for label, vec in ((f"sb3_vec_env(TrackingVectorEnv({n}))", sb3_vec_env(TrackingVectorEnv(n, env=env))),
                       (f"DummyVecEnv([TrackingGymEnv] x {n})", DummyVecEnv([lambda: TrackingGymEnv(env=env)] * n))):
        rate = steps_per_s(vec, n, args.steps)
        print(f"{label}: {rate:.0f} env steps/s ({1e3 * n / rate:.1f} ms per vector step)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
