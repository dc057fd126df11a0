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

import pathlib
import sys
import time
import weakref

import jax
import numpy as np

from uavjax.leaves import zeros_of
from uavjax import cli
from uavjax.training.compile_cache import enable_compilation_cache
from uavjax.training import checkpoint as ckpt
from uavjax.training import sharding
from uavjax.config import Config, ConfigError, check_episode_batch
from uavjax.env.tracking import TrackingEnv, make_env
from uavjax.evaluation.prefix_scores import PrefixScores, pair_evaluator
from uavjax.evaluation.rollout import make_evaluator
from uavjax.td3 import make_td3
from uavjax.td3.networks import bare_prior
from uavjax.training.rundir import RunDir, pool_fingerprint
from uavjax.training.run_state import warn_if_unfinished
from uavjax.evaluation.baselines import classical_factors
from uavjax.evaluation.relative_choice import last_snapshots, successive_halving
from uavjax.evaluation import conditions as cond
from uavjax.env.variants import variant_names

AGENT_CHUNK = 256  # pool agents scored at once (each with all episodes of a scenario)
VALIDATION_SEED_OFFSET = 7919  # validation episodes differ from the test episodes of evaluate


RELATIVE_SCENARIOS = ("fixed", "square", "blinking", "circle", "random")  # every scenario of train's closing table


def validation_scenarios(config: Config, rule: str = "pareto") -> tuple[str, ...]:
    """Scenarios the agents are judged on: fixed only for F runs; else fixed, square, blinking under the Pareto rule,
    and also circle and random paths under the relative rule (it judges on the scenarios of the test)."""
    if config.curriculum.training_type == "F":
        return ("fixed",)
    return RELATIVE_SCENARIOS if rule == "relative" else ("fixed", "square", "blinking")


def validation_cells(env: TrackingEnv, config: Config, scenarios) -> dict:
    """{cell: (scenario, EnvParams)}: each scenario under the run's own conditions (named by the scenario), then behind
    each of eval.selection_variants (named 'scenario@variant', nominal conditions plus the variant)."""
    cells = {s: (s, env.make_params(scenario_weights={s: 1.0})) for s in scenarios}
    for variant in variant_names(config.eval.selection_variants):
        cells.update({f"{s}@{variant}": (s, cond.apply(cells[s][1], cond.variant(variant))) for s in scenarios})
    return cells


def validation_seed(config: Config) -> int:
    """Seed of the validation episodes (apart from evaluate's test episodes)."""
    return config.eval.seed + VALIDATION_SEED_OFFSET


def validation_keys(seed: int, index: int, episodes: int) -> jax.Array:
    """Episode keys (episodes,) of validation set `index`: the same for every agent and every scorer."""
    return jax.random.split(jax.random.fold_in(jax.random.PRNGKey(seed), index), episodes)


def load_run(run_dir: pathlib.Path) -> tuple[Config, TrackingEnv]:
    """The config and env a run was trained with (its format version checked)."""
    config = RunDir(run_dir).config
    return config, make_env(config)


def actor_network(config: Config) -> tuple:
    """What an actor's forward pass depends on beyond its parameters (hidden sizes, output squash): the key of
    every compiled actor program, so agents of different squashes never share one."""
    return tuple(config.td3.hidden_sizes), config.td3.actor_squash


def actor_policy_for(config: Config, env: TrackingEnv):
    """policy(actor_params, obs) for the run's network shape."""
    td3 = make_td3(config.td3, env.observation_size, env.action_size)
    return lambda params, obs: td3.act(params, obs)


_EVALUATORS: "weakref.WeakKeyDictionary[TrackingEnv, dict]" = weakref.WeakKeyDictionary()


def actor_evaluator(env: TrackingEnv, config: Config):
    """One compiled actor evaluator per env and network shape, reused across calls."""
    per_env = _EVALUATORS.setdefault(env, {})
    key = actor_network(config)
    if key not in per_env:
        per_env[key] = make_evaluator(env, actor_policy_for(config, env))
    return per_env[key]


def score_agents(env: TrackingEnv, config: Config, actors, scenarios, episodes: int, seed: int,
                 chunk: int = AGENT_CHUNK, devices: int = 1) -> dict[str, np.ndarray]:
    """Per-agent metrics (P,) averaged over episodes and scenarios; also per scenario (S, P), on validation keys."""
    keys = {scenario: validation_keys(seed, index, episodes) for index, scenario in enumerate(scenarios)}
    return score_on_keys(env, config, actors, keys, chunk, devices)


def score_on_keys(env: TrackingEnv, config: Config, actors, keys_by_scenario: dict, chunk: int = AGENT_CHUNK,
                  devices: int = 1) -> dict[str, np.ndarray]:
    """The one scorer of a pool: per-agent metrics (P,) on the given episode keys of each scenario, averaged over
    episodes and scenarios, plus 'scenario/metric' entries.

    Each chunk of agents is split over `devices` devices (0 = all; the chunk is padded to a multiple
    of the device count by repeating its last agent, and the padding's scores are dropped).
    """
    evaluate = actor_evaluator(env, config)
    count = jax.tree.leaves(actors)[0].shape[0]
    split = sharding.batch_sharding(sharding.make_mesh(sharding.device_count(devices)))
    size = split.mesh.size
    per_scenario = []
    for scenario, keys in keys_by_scenario.items():
        params = env.make_params(scenario_weights={scenario: 1.0})
        parts = []
        for start in range(0, count, chunk):
            block = jax.tree.map(lambda x: np.asarray(x[start:start + chunk]), actors)
            taken = jax.tree.leaves(block)[0].shape[0]
            padded = jax.tree.map(lambda x: np.concatenate([x, np.repeat(x[-1:], -taken % size, axis=0)]), block)
            metrics = jax.device_get(evaluate(jax.device_put(padded, split), keys, params))
            cli.check_interrupted()  # a Ctrl-C swallowed inside the computation stops it here
            parts.append({k: v[:taken] for k, v in metrics.items()})
        per_scenario.append({k: np.concatenate([p[k] for p in parts]).mean(axis=1) for k in parts[0]})
    return combine_scenarios(per_scenario, tuple(keys_by_scenario))


def combine_scenarios(per_scenario: list[dict], scenarios) -> dict[str, np.ndarray]:
    """Scores averaged over scenarios (each already averaged over its episodes), plus 'scenario/metric' entries."""
    scores = {k: np.mean([s[k] for s in per_scenario], axis=0) for k in per_scenario[0]}
    scores.update({f"{scenario}/{k}": s[k] for scenario, s in zip(scenarios, per_scenario) for k in s})
    return scores


def score_pool(env: TrackingEnv, config: Config, actors, episodes: int | None = None,
               devices: int = 1) -> dict[str, np.ndarray]:
    """The pool scorer: every agent of a pool (P, ...) on the run's validation scenarios, keys and episodes."""
    episodes = config.eval.episodes if episodes is None else episodes
    return score_agents(env, config, actors, validation_scenarios(config), episodes, validation_seed(config),
                        devices=devices)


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


def prior_actor(actors):
    """The residual pool's prior alone, as one actor (1, ...): agent 0 with its MLP's output layer zeroed."""
    return bare_prior(jax.tree.map(lambda x: np.asarray(x[:1]), actors))


def selection_rule(config: Config, actors) -> str:
    """'relative' or 'pareto': eval.selection, with 'auto' = relative where the pool's actors carry a prior."""
    if config.eval.selection != "auto":
        return config.eval.selection
    return "relative" if "prior" in actors["params"] else "pareto"


def plot_relative_selection(path: pathlib.Path, worst_ratio: np.ndarray, chosen: int, title: str) -> None:
    """Worst-scenario ratio to the (prior-scaled) strongest classical tracker of every candidate snapshot, the choice
    and the level 1 marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(5.5, 4.0), dpi=110)
    scored = np.flatnonzero(np.isfinite(worst_ratio))
    axis.plot(scored, worst_ratio[scored], "o-", ms=4, lw=1, label="candidate snapshots")
    axis.axhline(1.0, color="k", lw=1, ls="--", label="strongest classical (prior-scaled)")
    axis.scatter([chosen], [worst_ratio[chosen]] if np.isfinite(worst_ratio[chosen]) else [1.0], marker="*", s=220,
                 c="red", edgecolors="k", label=f"chosen: agent {chosen}", zorder=5)
    axis.set_xlabel("agent (snapshot order)")
    axis.set_ylabel("max over scenarios of error / reference")
    axis.set_title(title, fontsize=8)
    axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)


def pair_evaluator_for(env: TrackingEnv, config: Config):
    """One compiled (agent, episode)-pair evaluator per env and network shape (prefix_scores.pair_evaluator)."""
    per_env = _EVALUATORS.setdefault(env, {})
    key = ("pairs",) + actor_network(config)
    if key not in per_env:
        per_env[key] = pair_evaluator(env, actor_policy_for(config, env))
    return per_env[key]


def relative_chunk(config: Config, candidates: int, device_count: int) -> int:
    """(agent, episode) pairs per call of the relative selection: half the candidates on the first round's episodes,
    rounded up to a multiple of the device count."""
    chunk = max(1, candidates // 2) * config.eval.selection_first_episodes
    return -(-chunk // device_count) * device_count


def compile_relative_selection(env: TrackingEnv, config: Config, actor_shape, stages: list[int],
                               devices: int | None = None) -> None:
    """Compiles select_relative's program for a pool whose snapshots have these stages, into the persistent
    compilation cache (train calls it in the background; select then loads instead of compiling)."""
    devices = config.train.devices if devices is None else devices
    split = sharding.batch_sharding(sharding.make_mesh(sharding.device_count(devices)))
    candidates = len(last_snapshots(stages, config.eval.selection_last_per_stage))
    chunk = relative_chunk(config, candidates, split.mesh.size)
    agents = zeros_of(actor_shape, (chunk,))
    keys = validation_keys(validation_seed(config), 0, chunk)
    params = env.make_params(scenario_weights={validation_scenarios(config, "relative")[0]: 1.0})
    pair_evaluator_for(env, config).lower(jax.device_put(agents, split), jax.device_put(keys, split), params).compile()


def select_relative(env: TrackingEnv, config: Config, actors, info: list, devices: int, tuned: dict | None = None,
                    prior_gains=None) -> dict:
    """Successive halving over the last snapshots of each stage by worst validation ratio to the prior, scaled per
    scenario to the strongest classical tracker (baselines.classical_factors of the run's tuned baselines).

    Round k scores the survivors on the first n_k episodes of one validation list per scenario; the
    episodes of earlier rounds are not flown again (prefix_scores.PrefixScores), and every round
    reuses one compiled program of `chunk` (agent, episode) pairs. With eval.selection_variants the
    worst ratio is also taken behind each variant, on the scenario's episodes, against the scenario's
    own reference: the candidate whose worst vehicle is least bad wins.
    """
    if "prior" not in actors["params"]:
        raise ConfigError("eval.selection=relative needs a residual run (train.actor_prior); use pareto")
    candidates = last_snapshots([row["stage"] for row in info], config.eval.selection_last_per_stage)
    scenarios = validation_scenarios(config, "relative")
    total = config.eval.selection_episodes
    batch = jax.tree.map(lambda pool, ref: np.concatenate([np.asarray(pool)[candidates], ref]), actors,
                         prior_actor(actors))  # the candidates, then the prior (row len(candidates))
    cells = validation_cells(env, config, scenarios)
    keys = {name: validation_keys(validation_seed(config), scenarios.index(s), total) for name, (s, _) in cells.items()}
    params = {name: cell_params for name, (_, cell_params) in cells.items()}
    own = np.asarray([scenarios.index(s) for s, _ in cells.values()])  # each cell's scenario (the first cells)
    split = sharding.batch_sharding(sharding.make_mesh(sharding.device_count(devices)))
    chunk = relative_chunk(config, len(candidates), split.mesh.size)
    scores = PrefixScores(pair_evaluator_for(env, config), batch, keys, params, chunk,
                          lambda tree: jax.device_put(tree, split))
    reference_row = len(candidates)
    factors = classical_factors(tuned, prior_gains, scenarios)
    factor = np.asarray([factors[s] for s in scenarios])

    def score(indices, episodes):
        errors = scores.mean_errors(np.append(indices, reference_row), episodes)  # (cells, len + 1)
        cli.check_interrupted()
        return errors[:, :-1], (errors[:len(scenarios), -1] * factor)[own]  # the prior, scaled to the strongest classical

    result = successive_halving(score, len(candidates), config.eval.selection_first_episodes, total)
    return {"chosen": int(candidates[result["chosen"]]), "worst_ratio_to_prior": result["worst_ratio"],
            "beats_prior_on_validation": result["worst_ratio"] < 1.0,
            "candidates": candidates.tolist(), "rounds": result["rounds"], "episodes": total,
            "episodes_flown": int(scores.pairs_flown) * len(cells), "classical_factors": factors,
            "cells": list(cells),
            "criterion": "the best worst-scenario ratio of validation mean image error to the run's PD+FF prior "
                         "times classical_factors (the strongest classical tracker's tuning error over the "
                         "prior's; 1 where the run has no tuned baselines) (successive halving over the last "
                         "snapshots of each stage, on prefixes of one validation episode list per scenario)"
                         + (f"; also behind vehicle variants {config.eval.selection_variants}, against each "
                            "scenario's own reference" if config.eval.selection_variants else "")}


def select(run_dir: pathlib.Path, episodes: int | None = None, devices: int | None = None) -> dict:
    """Scores the run's pool, picks one agent (eval.selection's rule), writes selection.json and selection.png."""
    run = RunDir(run_dir)
    config, env = run.config, make_env(run.config)
    actors, info = run.pool()
    episodes = config.eval.episodes if episodes is None else episodes
    check_episode_batch("--episodes", episodes, config.env, min(len(info), AGENT_CHUNK), "pool agents (one chunk)")
    devices = config.train.devices if devices is None else devices
    start = time.time()
    rule = selection_rule(config, actors)
    scenarios = validation_scenarios(config, rule)
    if rule == "relative":
        tuned = ckpt.read_json(run.file("baselines.json"))["tuned"] if run.has("baselines.json") else None
        prior = ckpt.read_json(run.file("prior.json"))["gains"] if run.has("prior.json") else None
        relative = select_relative(env, config, actors, info, devices, tuned, prior)
        chosen, front, scores = relative["chosen"], np.asarray([relative["chosen"]]), _first_round_scores(relative, info)
    else:
        if config.eval.selection_variants:
            raise ConfigError("eval.selection_variants judges by the relative selection only (a residual run, "
                              "eval.selection=relative or auto)")
        relative = {}
        scores = score_pool(env, config, actors, episodes, devices)
        chosen, front = choose(scores)
    seconds = time.time() - start
    result = {
        "rule": rule,
        "chosen": chosen,
        "chosen_info": info[chosen],
        "pareto_front": front.tolist(),
        "scenarios": list(scenarios),
        "episodes": relative.get("episodes", episodes),
        "agents": len(info),
        "seconds": seconds,
        "scores": {k: np.asarray(v).tolist() for k, v in scores.items()},
        "info": info,
        "pool": pool_fingerprint(run.path),  # the pool this selection was made for (RunDir.selection_is_current)
        **relative,
    }
    cli.check_interrupted()  # a Ctrl-C swallowed during the computation: nothing is written
    ckpt.write_json(run.file("selection.json"), result)
    plot_saved_selection(run.path)
    return result


def _first_round_scores(relative: dict, info: list) -> dict:
    """Pool-indexed arrays (NaN where not scored) of the first halving round, for the selection plot and tables."""
    first = relative["rounds"][0]
    count = len(info)
    out = {"worst_ratio_to_prior": np.full(count, np.nan)}
    candidates = np.asarray(relative["candidates"])[np.asarray(first["candidates"])]
    out["worst_ratio_to_prior"][candidates] = first["worst_ratio"]
    errors = np.asarray(first["errors"])  # (S, len)
    out["mean_error"] = np.full(count, np.nan)
    out["mean_error"][candidates] = errors.mean(axis=0)
    return out


def ensure_selection(run_dir: pathlib.Path, episodes: int | None = None) -> dict:
    """The run's selection.json, running the selection first where it is missing or was made for another pool."""
    run = RunDir(run_dir)
    if not run.has("selection.json"):
        print(f"{run.path}: no selection.json, running uavjax.select first")
        select(run.path, episodes)
    elif not run.selection_is_current():
        made_for = ckpt.read_json(run.file("selection.json")).get("pool", {})
        print(f"{run.path}: selection.json was made for a pool of {made_for.get('agents', '?')} agents, the pool now "
              f"has {pool_fingerprint(run.path)['agents']} (it changed since): selecting again")
        select(run.path, episodes)
    return run.selection()


def plot_saved_selection(run_dir: pathlib.Path) -> pathlib.Path:
    """Draws RUN_DIR/selection.png from RUN_DIR/selection.json."""
    run = RunDir(run_dir)
    result = run.selection()
    label = run.label
    scores = {k: np.asarray(v, np.float64) for k, v in result["scores"].items()}
    path = run.file("selection.png")
    if result.get("rule") == "relative":
        plot_relative_selection(path, scores["worst_ratio_to_prior"], result["chosen"],
                                f"{label}: worst-scenario error ratio to the strongest classical (prior-scaled), "
                                f"{result['rounds'][0]['episodes']} episodes (first round)")
        return path
    plot_selection(path, scores, np.asarray(result["pareto_front"], np.int64), result["chosen"],
                   f"{label}: {result['agents']} agents x {len(result['scenarios'])} scenarios x "
                   f"{result['episodes']} episodes")
    return path


def main(argv=None) -> int:
    """CLI entry point."""
    if not jax.config.jax_compilation_cache_dir:  # keep a cache the caller (e.g. the tests) already chose
        enable_compilation_cache()
    parser = cli.Parser("python -m uavjax.select", __doc__)
    parser.add_argument("run_dir", metavar="RUN_DIR")
    parser.add_argument("--episodes", type=int, help="validation episodes per scenario (default eval.episodes)")
    parser.add_argument("--devices", type=int, help="devices to split the pool over (0 = all; default train.devices)")
    return cli.run(parser, _select_cli, argv)


def _select_cli(args) -> int:
    """The CLI's work on parsed arguments."""
    run = RunDir(args.run_dir)
    cli.writable_file(run.file("selection.json"), "the run's selection.json")
    warn_if_unfinished(run)
    result = select(pathlib.Path(args.run_dir), args.episodes, args.devices)
    s = result["scores"]
    c = result["chosen"]
    if result.get("rule") == "relative":
        rounds = ", ".join(f"{len(r['candidates'])} x {r['episodes']}" for r in result["rounds"])
        print(f"{len(result['candidates'])} of {result['agents']} agents halved over {len(result['scenarios'])} "
              f"scenarios (agents x episodes: {rounds}) in {result['seconds']:.1f} s")
    else:
        print(f"{result['agents']} agents x {len(result['scenarios'])} scenarios x {result['episodes']} episodes "
              f"scored in {result['seconds']:.1f} s; Pareto front: {len(result['pareto_front'])} agents")
    where = f"chosen agent {c} (stage {result['chosen_info']['stage']}, epoch {result['chosen_info']['epoch']})"
    if result.get("rule") == "relative":
        verdict = "beats" if result["beats_prior_on_validation"] else "does not beat"
        print(f"{where}: worst-scenario error ratio to the strongest classical tracker (the PD+FF prior scaled "
              f"per scenario by classical_factors) {result['worst_ratio_to_prior']:.3f} on {result['episodes']} "
              f"validation episodes ({verdict} it on every validation scenario)")
    else:
        print(f"{where}: arrival {s['arrival_time_s'][c]:.2f} s, hold {100 * s['hold_fraction'][c]:.1f} %, "
              f"mean error {s['mean_error'][c]:.4f}")
    print(f"wrote {args.run_dir}/selection.json and selection.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
