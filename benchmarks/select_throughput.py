"""Agent-selection throughput: a pool of P actors x 3 scenarios x N episodes, vmapped.

    python benchmarks/select_throughput.py --agents 1000 --episodes 64
    python benchmarks/select_throughput.py --smoke

The pool is P independently initialised actors (256x256, as in the gpu preset), stacked; the
timing is of uavjax.evaluation.selection.score_agents (compile included, then a second, warm call).
"""

from __future__ import annotations

import sys
import time

import jax

from uavjax import cli
from uavjax.config import override
from uavjax.env.tracking import TrackingEnv
from uavjax.presets import preset
from uavjax.evaluation.selection import score_agents
from uavjax.td3 import make_td3

SCENARIOS = ("fixed", "square", "blinking")


def main(argv=None) -> int:
    """CLI: prints the time to score a pool."""
    parser = cli.Parser("python benchmarks/select_throughput.py", __doc__)
    parser.add_argument("--agents", type=int, default=1000)
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--chunk", type=int, default=256, help="agents per vmapped call")
    parser.add_argument("--smoke", action="store_true")
    args = parser.parse_args(argv)
    agents, episodes, chunk = (4, 2, 4) if args.smoke else (args.agents, args.episodes, args.chunk)
    config = override(preset("gpu"), {"td3": {"hidden_sizes": [16, 16] if args.smoke else [256, 256]}})
    env = TrackingEnv(config)
    td3 = make_td3(config.td3, env.observation_size, env.action_size)
    pool = jax.vmap(lambda k: td3.init(k).actor_params)(jax.random.split(jax.random.PRNGKey(0), agents))
    for label in ("first call (compile included)", "second call"):
        start = time.perf_counter()
        scores = score_agents(env, config, pool, SCENARIOS, episodes, seed=1, chunk=chunk)
        seconds = time.perf_counter() - start
        print(f"{jax.devices()[0].device_kind}: {agents} agents x {len(SCENARIOS)} scenarios x {episodes} episodes "
              f"({env.episode_steps} steps each, chunk {chunk}): {seconds:.1f} s, {label}")
    assert scores["mean_error"].shape == (agents,)
    return 0


if __name__ == "__main__":
    sys.exit(main())
