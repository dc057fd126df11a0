"""`python -m uavjax.select RUN_DIR`: choose the best agent of a run's pool on two objectives.

Every snapshot in the pool is evaluated in one vmapped computation over agents x validation
episodes (the same episode keys for every agent), per validation scenario. Objectives per agent:
arrival time (s until the image error first enters the tolerance band; lower is better) and
hold-time percentage (share of the time in the band after arrival; higher is better), averaged
over scenarios and episodes. Selection: the Pareto front of (arrival time, hold %), then the
front member with the lowest mean image error (documented tie-break: it rewards both fast
arrival and tight holding, so it picks neither an early under-trained agent that never arrives
nor a late one that arrives quickly but holds poorly). Writes selection.json and selection.png.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time
import weakref

import jax
import numpy as np

from uavjax.training.compile_cache import enable_compilation_cache
from uavjax.training import checkpoint as ckpt
from uavjax.training import sharding
from uavjax.config import Config, ConfigError
from uavjax.env.tracking import TrackingEnv
from uavjax.evaluation.rollout import make_evaluator
from uavjax.td3 import make_td3

VALIDATION_SEED_OFFSET = 7919  # validation episodes differ from the test episodes of evaluate


def validation_scenarios(config: Config) -> tuple[str, ...]:
    """Scenarios the agents are judged on: fixed only for F runs, else fixed, square, blinking."""
    return ("fixed",) if config.curriculum.training_type == "F" else ("fixed", "square", "blinking")


def load_run(run_dir: pathlib.Path) -> tuple[Config, TrackingEnv]:
    """The config and env a run was trained with."""
    config = ckpt.load_run_config(run_dir)
    return config, TrackingEnv(config)


def actor_policy_for(config: Config, env: TrackingEnv):
    """policy(actor_params, obs) for the run's network shape."""
    td3 = make_td3(config.td3, env.observation_size, env.action_size)
    return lambda params, obs: td3.act(params, obs)


_EVALUATORS: "weakref.WeakKeyDictionary[TrackingEnv, dict]" = weakref.WeakKeyDictionary()


def actor_evaluator(env: TrackingEnv, config: Config):
    """One compiled actor evaluator per env and network shape, reused across calls."""
    per_env = _EVALUATORS.setdefault(env, {})
    key = tuple(config.td3.hidden_sizes)
    if key not in per_env:
        per_env[key] = make_evaluator(env, actor_policy_for(config, env))
    return per_env[key]


def score_agents(env: TrackingEnv, config: Config, actors, scenarios, episodes: int, seed: int,
                 chunk: int = 256, devices: int = 1) -> dict[str, np.ndarray]:
    """Per-agent metrics (P,) averaged over episodes and scenarios; also per scenario (S, P).

    Each chunk of agents is split over `devices` devices (0 = all; the chunk is padded to a multiple
    of the device count by repeating its last agent, and the padding's scores are dropped).
    """
    evaluate = actor_evaluator(env, config)
    count = jax.tree.leaves(actors)[0].shape[0]
    split = sharding.batch_sharding(sharding.make_mesh(sharding.device_count(devices)))
    size = split.mesh.size
    per_scenario = []
    for index, scenario in enumerate(scenarios):
        keys = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(seed), index), episodes)
        params = env.make_params(scenario_weights={scenario: 1.0})
        parts = []
        for start in range(0, count, chunk):
            block = jax.tree.map(lambda x: np.asarray(x[start:start + chunk]), actors)
            taken = jax.tree.leaves(block)[0].shape[0]
            padded = jax.tree.map(lambda x: np.concatenate([x, np.repeat(x[-1:], -taken % size, axis=0)]), block)
            metrics = jax.device_get(evaluate(jax.device_put(padded, split), keys, params))
            parts.append({k: v[:taken] for k, v in metrics.items()})
        per_scenario.append({k: np.concatenate([p[k] for p in parts]).mean(axis=1) for k in parts[0]})
    scores = {k: np.mean([s[k] for s in per_scenario], axis=0) for k in per_scenario[0]}
    scores.update({f"{scenario}/{k}": s[k] for scenario, s in zip(scenarios, per_scenario) for k in s})
    return scores


def pareto_front(arrival_time: np.ndarray, hold_fraction: np.ndarray) -> np.ndarray:
    """Indices of agents not dominated in (arrival time down, hold fraction up)."""
    front = []
    for i in range(len(arrival_time)):
        dominated = np.any((arrival_time <= arrival_time[i]) & (hold_fraction >= hold_fraction[i])
                           & ((arrival_time < arrival_time[i]) | (hold_fraction > hold_fraction[i])))
        if not dominated:
            front.append(i)
    return np.asarray(front, np.int64)


def choose(scores: dict[str, np.ndarray]) -> tuple[int, np.ndarray]:
    """(chosen agent, Pareto front): the front member with the lowest mean image error."""
    front = pareto_front(scores["arrival_time_s"], scores["hold_fraction"])
    return int(front[np.argmin(scores["mean_error"][front])]), front


def plot_selection(path: pathlib.Path, scores: dict, front: np.ndarray, chosen: int, title: str) -> None:
    """All agents in the (arrival time, hold %) plane, coloured by snapshot order; front and choice marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(5.5, 4.2), dpi=110)
    order = np.arange(len(scores["arrival_time_s"]))
    points = axis.scatter(scores["arrival_time_s"], 100 * scores["hold_fraction"], c=order, cmap="viridis", s=14)
    ranked = front[np.argsort(scores["arrival_time_s"][front])]
    axis.plot(scores["arrival_time_s"][ranked], 100 * scores["hold_fraction"][ranked], "r-", lw=1, label="Pareto front")
    axis.scatter([scores["arrival_time_s"][chosen]], [100 * scores["hold_fraction"][chosen]], marker="*", s=220,
                 c="red", edgecolors="k", label=f"chosen: agent {chosen}", zorder=5)
    axis.set_xlabel("arrival time (s)")
    axis.set_ylabel("hold time (%)")
    axis.set_title(title, fontsize=9)
    figure.colorbar(points, label="agent (snapshot order)")
    axis.legend(fontsize=8, loc="lower left")
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)


def select(run_dir: pathlib.Path, episodes: int | None = None, devices: int | None = None) -> dict:
    """Scores every agent of the run's pool, picks one, writes selection.json and selection.png."""
    run_dir = pathlib.Path(run_dir)
    config, env = load_run(run_dir)
    actors, info = ckpt.load_pool(run_dir)
    scenarios = validation_scenarios(config)
    episodes = config.eval.episodes if episodes is None else episodes
    start = time.time()
    devices = config.train.devices if devices is None else devices
    scores = score_agents(env, config, actors, scenarios, episodes, config.eval.seed + VALIDATION_SEED_OFFSET,
                          devices=devices)
    seconds = time.time() - start
    chosen, front = choose(scores)
    result = {
        "chosen": chosen,
        "chosen_info": info[chosen],
        "pareto_front": front.tolist(),
        "scenarios": list(scenarios),
        "episodes": episodes,
        "agents": len(info),
        "seconds": seconds,
        "scores": {k: v.tolist() for k, v in scores.items()},
        "info": info,
    }
    ckpt.write_json(run_dir / "selection.json", result)
    plot_saved_selection(run_dir)
    return result


def ensure_selection(run_dir: pathlib.Path, episodes: int | None = None) -> dict:
    """The run's selection.json, running the selection first where it is missing."""
    run_dir = pathlib.Path(run_dir)
    if not (run_dir / "selection.json").is_file():
        print(f"{run_dir}: no selection.json, running uavjax.select first")
        select(run_dir, episodes)
    return ckpt.read_json(run_dir / "selection.json")


def plot_saved_selection(run_dir: pathlib.Path) -> pathlib.Path:
    """Draws RUN_DIR/selection.png from RUN_DIR/selection.json."""
    run_dir = pathlib.Path(run_dir)
    result = ckpt.read_json(run_dir / "selection.json")
    label = ckpt.read_json(run_dir / "config.json").get("label", "")
    scores = {k: np.asarray(v) for k, v in result["scores"].items()}
    path = run_dir / "selection.png"
    plot_selection(path, scores, np.asarray(result["pareto_front"], np.int64), result["chosen"],
                   f"{label}: {result['agents']} agents x {len(result['scenarios'])} scenarios x "
                   f"{result['episodes']} episodes")
    return path


def main(argv=None) -> int:
    """CLI entry point."""
    if not jax.config.jax_compilation_cache_dir:  # keep a cache the caller (e.g. the tests) already chose
        enable_compilation_cache()
    parser = argparse.ArgumentParser(prog="python -m uavjax.select", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", metavar="RUN_DIR")
    parser.add_argument("--episodes", type=int, help="validation episodes per scenario (default eval.episodes)")
    parser.add_argument("--devices", type=int, help="devices to split the pool over (0 = all; default train.devices)")
    args = parser.parse_args(argv)
    try:
        result = select(pathlib.Path(args.run_dir), args.episodes, args.devices)
    except (ConfigError, ckpt.CheckpointError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    s = result["scores"]
    c = result["chosen"]
    print(f"{result['agents']} agents x {len(result['scenarios'])} scenarios x {result['episodes']} episodes "
          f"scored in {result['seconds']:.1f} s; Pareto front: {len(result['pareto_front'])} agents")
    print(f"chosen agent {c} (stage {result['chosen_info']['stage']}, epoch {result['chosen_info']['epoch']}): "
          f"arrival {s['arrival_time_s'][c]:.2f} s, hold {100 * s['hold_fraction'][c]:.1f} %, "
          f"mean error {s['mean_error'][c]:.4f}")
    print(f"wrote {args.run_dir}/selection.json and selection.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
