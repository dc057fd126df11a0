"""The classical baselines on the PD's interface, and their gain search on a grid that widens at its edges.

Every baseline is one policy, `classical_policy(gains, obs)` with gains = (kp, kd, kff):

    action = clip(kp e + kd de/dt + kff v_target, -1, 1)     per axis, e = image offset
    v_target = (de/dt d tan(fov/2) + v_uav) / max_speed      the observation's target_velocity field

kff = 0 is the PD; kff > 0 adds the target velocity estimated from the observation only (the
offset rate, the own velocity and the nominal camera depth d; uavjax.env.observation), the PD+FF.
The residual actor's prior (uavjax.training.prior) is the same tracker behind td3.actor_squash. All baselines are rows of the
same vmapped batch, like the PD gains.

Tuning (`tune_baselines`): one grid kp x kd x kff (config pd.tune_kp, tune_kd, tune_kff; kff = 0
always included) flown on the tuning episodes (episode_keys "tuning", never the test keys) of each
scenario. From it: the PD (kff = 0) and the PD+FF, each tuned on the average over the scenarios and
per scenario. Where a chosen gain sits on the edge of its axis (the largest value, or the smallest
where it is above 0; an axis of one value is held fixed), the axis is extended geometrically (by
the ratio of its two outer values) and the new points are flown, up to pd.tune_max_extensions
times; a choice still on the edge after that is reported (`at_edge`), never hidden.

`widen_grid` is the one gain search of uavjax: the run's PD (evaluation/pd_tuning.tune_pd, kff held
at 0) and the residual actor's squashed prior (training/prior.tune_prior) are tuned on it as well
(`tune_on_average`: least mean image error averaged over the tuning scenarios). Every point flown is
remembered for the process (`known_scores`), and the stored baselines keep their per-point errors
(`scores`), so train, which tunes or loads the baselines first for a residual run, searches the run's PD
and the clipped prior on points already flown.

Stores (`load_or_tune_baselines`): the run's baselines.json, the shared pd.baseline_store (default
~/.cache/uavjax/baselines), then the package's read-only uavjax/stores/baselines (the default plant's,
written by `python -m uavjax.pd_baseline --ship`), each keyed by a hash of `fingerprint`: a fresh
install on the default plant loads instead of spending minutes on the grid. pd.baseline_store "" reads
no store and always tunes.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import pathlib
import weakref

import jax
import jax.numpy as jnp
import numpy as np

from uavjax.config import Config, keyed_randomization, to_dict
from uavjax.control.pd import pd_ff_action
from uavjax.env.observation import obs_field
from uavjax.evaluation.episode_keys import episode_keys
from uavjax.evaluation.rollout import make_evaluator
from uavjax.sim.model import file_sha256, resolve_mjcf
from uavjax.training.checkpoint import read_json, write_json

BASELINE_SCENARIOS = ("fixed", "square", "blinking", "circle", "random")
AXES = ("kp", "kd", "kff")
GRID_CHUNK = 40  # gain points per compiled call (padded): every extension round reuses one compile
PD_DEFAULT, PD_TUNED = "PD default", "PD tuned"  # config pd.kp/kd; the run's pd.json gains (what it trained with)
PD_AVG, PD_PER_SCENARIO = "PD avg", "PD per-scenario"
FF_AVG, FF_PER_SCENARIO = "PD+FF avg", "PD+FF per-scenario"
SHIPPED_STORE = pathlib.Path(__file__).resolve().parent.parent / "stores" / "baselines"  # package data, read-only
TUNED_BASELINES = {PD_AVG: ("pd", "average"), PD_PER_SCENARIO: ("pd", "scenario"),
                   FF_AVG: ("ff", "average"), FF_PER_SCENARIO: ("ff", "scenario")}


def classical_policy(gains, obs):
    """The classical baselines as one policy: gains (3,) = kp, kd, kff; the PD (kff = 0) or PD+FF, observation only."""
    return pd_ff_action(gains, obs_field(obs, "image_offset"), obs_field(obs, "offset_rate"),
                        obs_field(obs, "target_velocity"))


def pd_gains3(gains) -> np.ndarray:
    """(3,) classical gains of a PD's (kp, kd)."""
    return np.array([gains[0], gains[1], 0.0], np.float32)


_EVALUATORS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def gain_evaluator(env, policy=classical_policy):
    """The env's compiled evaluator of gains (P, 3) -> metrics (P, N) for a gain policy, built once and reused."""
    per_env = _EVALUATORS.setdefault(env, {})
    if policy not in per_env:
        per_env[policy] = make_evaluator(env, policy)
    return per_env[policy]


def classical_evaluator(env):
    """The env's compiled evaluator of classical gains (P, 3) -> metrics (P, N), built once and reused."""
    return gain_evaluator(env, classical_policy)


def classical_metrics(env, gains: np.ndarray, keys: jax.Array, env_params, chunk: int | None = None,
                      policy=classical_policy) -> dict:
    """Per-gain, per-episode metrics (P, N) of gains (P, 3) of a gain policy, in padded chunks of `chunk` rows."""
    gains = np.asarray(gains, np.float32).reshape(-1, 3)
    chunk = len(gains) if chunk is None else chunk
    evaluate, parts = gain_evaluator(env, policy), []
    for start in range(0, len(gains), chunk):
        block = gains[start:start + chunk]
        padded = np.concatenate([block, np.repeat(block[-1:], chunk - len(block), axis=0)])
        metrics = jax.device_get(evaluate(jnp.asarray(padded), keys, env_params))
        parts.append({k: np.asarray(v)[:len(block)] for k, v in metrics.items()})
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def extend_axis(values, side: int) -> tuple[float, ...]:
    """The axis with one more value beyond its high (side +1) or low (side -1) edge, geometric spacing."""
    values = sorted(float(v) for v in values)
    if side > 0:
        ratio = values[-1] / values[-2] if values[-2] > 0 else 2.0
        return tuple(values) + (float(f"{values[-1] * max(ratio, 1.25):.4g}"),)
    ratio = values[1] / values[0]
    return (float(f"{values[0] / max(ratio, 1.25):.4g}"),) + tuple(values)


def edge_sides(axis_values, value: float) -> list[int]:
    """[+1] / [-1] where value is the axis's extendable high / low edge, else []."""
    values = sorted(axis_values)
    if len(values) < 2:
        return []  # an axis of one value is held fixed
    if math.isclose(value, values[-1]):
        return [1]
    if math.isclose(value, values[0]) and values[0] > 0:
        return [-1]
    return []


def best_on_targets(errors: dict[tuple, np.ndarray], axes: dict[str, tuple], scenarios, targets: dict,
                    allowed=None, free_axes=AXES) -> dict:
    """{target: (gains (3,), objective, [(axis, side) on the edge])}: per target (its scenarios averaged) the
    allowed grid point (allowed(point), default all) of least mean error; errors: per point (S,) over scenarios."""
    scenarios = list(scenarios)
    points = [p for p in itertools.product(*(axes[a] for a in AXES)) if p in errors]
    table = np.stack([errors[p] for p in points])  # (P, S)
    mask = np.array([True if allowed is None else allowed(p) for p in points])
    chosen = {}
    for target, names in targets.items():
        objective = np.where(mask, table[:, [scenarios.index(n) for n in names]].mean(axis=1), np.inf)
        best = points[int(np.argmin(objective))]
        edges = [(a, side) for a in free_axes for side in edge_sides(axes[a], best[AXES.index(a)])]
        chosen[target] = (np.asarray(best, np.float32), float(objective.min()), edges)
    return chosen


def choose_gains(errors: dict[tuple, np.ndarray], axes: dict[str, tuple], scenarios) -> dict:
    """{(family, target): (gains (3,), objective, [(axis, side) on the edge])} from per-point errors (S,).

    Targets: each scenario, and "average" over those of BASELINE_SCENARIOS (a CSV path is tuned on, not averaged).
    """
    averaged = [s for s in scenarios if s in BASELINE_SCENARIOS] or list(scenarios)
    targets = {"average": averaged, **{s: [s] for s in scenarios}}
    chosen = {}
    for family, allowed, free_axes in (("pd", lambda p: p[2] == 0.0, ("kp", "kd")), ("ff", None, AXES)):
        found = best_on_targets(errors, axes, scenarios, targets, allowed, free_axes)
        chosen.update({(family, target): value for target, value in found.items()})
    return chosen


def _edge_names(edges) -> list[str]:
    """[(axis, side)] -> ["kp+", "kff-", ...]."""
    return [f"{a}{'+' if s > 0 else '-'}" for a, s in edges]


def widen_grid(score, axes: dict[str, tuple], choose, max_extensions: int, log=None):
    """The one gain search: fly the grid kp x kd x kff, choose, extend every axis whose choice sits on its edge, repeat.

    score(points (P, 3)) -> errors (P, S); choose(errors by point, axes) -> {target: (gains, objective, edges)}.
    Every point is flown once; at most max_extensions extensions. Returns (chosen, errors, final axes, extensions).
    """
    axes, errors, extensions = dict(axes), {}, []
    for round_index in range(max_extensions + 1):
        missing = [p for p in itertools.product(*(axes[a] for a in AXES)) if p not in errors]
        if missing:
            errors.update(zip(missing, score(np.asarray(missing, np.float32))))
        chosen = choose(errors, axes)
        edges = sorted({edge for _, _, found in chosen.values() for edge in found})
        if not edges or round_index == max_extensions:
            break
        for axis, side in edges:
            axes[axis] = extend_axis(axes[axis], side)
        extensions.append(_edge_names(edges))
        if log:
            log(f"best gains on the edge, extended {', '.join(extensions[-1])}")
    return chosen, errors, axes, extensions


_SCORES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()  # env -> {(policy, scenario, keys): {point: error}}


def known_scores(env, policy, scenario: str, keys) -> dict:
    """The mean tuning errors {point (kp, kd, kff): error} already flown for (env, policy, scenario, episode keys).

    Every gain search of a process shares them: the run's PD and prior are searched on points of the
    baselines' grid, so after the baselines (tuned, or loaded with their scores) they fly nothing again."""
    per_env = _SCORES.setdefault(env, {})
    return per_env.setdefault((policy, scenario, np.asarray(jax.device_get(keys)).tobytes()), {})


def grid_point(values) -> tuple:
    """A gain point (kp, kd, kff) as the key of known_scores and stored_scores: float32 values as Python floats."""
    return tuple(float(np.float32(v)) for v in values)


def tuning_scorer(env, config: Config, scenarios, chunk: int, policy=classical_policy):
    """score(points (P, 3)) -> (P, S): mean image error of a gain policy on each scenario's tuning episodes
    (points flown before in this process, see known_scores, are not flown again)."""
    keys = {s: episode_keys(config, "tuning", s, config.pd.tune_episodes) for s in scenarios}
    params = {s: env.make_params(scenario_weights={s: 1.0}) for s in scenarios}

    def score(points):
        points = [grid_point(p) for p in np.asarray(points, np.float32).reshape(-1, 3)]
        columns = []
        for s in scenarios:
            known = known_scores(env, policy, s, keys[s])
            missing = list(dict.fromkeys(p for p in points if p not in known))
            if missing:
                errors = classical_metrics(env, np.asarray(missing, np.float32), keys[s], params[s], chunk,
                                           policy=policy)["mean_error"].mean(axis=1)
                known.update(zip(missing, map(float, errors)))
            columns.append([known[p] for p in points])
        return np.asarray(columns, np.float64).T

    return score


def stored_scores(tuned: dict | None, scenario: str) -> dict:
    """{grid_point: mean tuning error} of tuned baselines on a scenario (tune_baselines' "scores"; {} if none)."""
    rows = {} if tuned is None else tuned.get("scores", {})
    return {grid_point(row[:3]): float(row[3]) for row in rows.get(scenario, [])}


def remember_scores(env, config: Config, tuned: dict) -> None:
    """Adds tuned baselines' per-point tuning errors (tune_baselines' "scores") to known_scores."""
    for scenario in tuned.get("scores", {}):
        keys = episode_keys(config, "tuning", scenario, tuned["episodes"])
        known_scores(env, classical_policy, scenario, keys).update(stored_scores(tuned, scenario))


def classical_factors(tuned: dict | None, prior_gains, scenarios) -> dict[str, float]:
    """{scenario: strongest classical tuning error / the prior's} from tuned baselines' per-point scores.

    The prior is flown on the validation episodes beside the candidates (evaluation/selection.py); times
    this factor it estimates the strongest classical tracker's error on the same episodes (the PD+FF
    tuned per scenario is the least error of the grid; the prior's gains are a point of it, flown as the
    clipped PD+FF). 1.0 where the scores or the prior's point are missing (then the ratio is to the
    prior itself)."""
    point = None if prior_gains is None else grid_point(prior_gains)
    factors = {}
    for scenario in scenarios:
        rows = stored_scores(tuned, scenario)
        factors[scenario] = min(rows.values()) / rows[point] if point in rows and rows[point] > 0 else 1.0
    return factors


def tune_baselines(env, config: Config, scenarios=BASELINE_SCENARIOS, log=None) -> dict:
    """Tunes the PD and PD+FF on the widening grid; a JSON-ready dict (see the module docstring)."""
    scenarios = tuple(scenarios)
    axes = {"kp": tuple(config.pd.tune_kp), "kd": tuple(config.pd.tune_kd),
            "kff": tuple(sorted({0.0, *config.pd.tune_kff}))}
    chosen, errors, axes, extensions = widen_grid(
        tuning_scorer(env, config, scenarios, GRID_CHUNK), axes, lambda e, a: choose_gains(e, a, scenarios),
        config.pd.tune_max_extensions, log and (lambda line: log(f"baseline grid: {line}")))
    result = {"scenarios": list(scenarios), "episodes": config.pd.tune_episodes,
              "axes": {a: list(v) for a, v in axes.items()}, "extensions": extensions, "points": len(errors),
              "pd": {}, "ff": {},
              "scores": {s: [[*p, float(e[i])] for p, e in errors.items()] for i, s in enumerate(scenarios)}}
    for (family, target), (gains, objective, edges) in chosen.items():
        result[family][target] = {"gains": gains.tolist(), "tuning_error": objective, "at_edge": _edge_names(edges)}
    return result


def tune_gains(env, config: Config, policy, axes: dict[str, tuple], scenarios, targets: dict | None = None,
               log=None) -> dict:
    """A gain policy's (kp, kd, kff) tuned on the widening grid for each target ({name: scenarios averaged};
    default {"average": scenarios}); an axis of one value is held. JSON-ready: {"targets": {name: {gains,
    tuning_error, at_edge}}, "grid" (P, 3), "per_scenario" {scenario: (P,)}, "axes", "extensions"}."""
    scenarios = tuple(scenarios)
    targets = {"average": scenarios} if targets is None else targets
    chunk = math.prod(len(v) for v in axes.values())  # the configured grid at once (a batch config validation checks)
    chosen, errors, axes, extensions = widen_grid(
        tuning_scorer(env, config, scenarios, chunk, policy), axes,
        lambda e, a: best_on_targets(e, a, scenarios, targets), config.pd.tune_max_extensions, log)
    points = list(itertools.product(*(axes[a] for a in AXES)))
    table = np.stack([errors[p] for p in points])  # (P, S)
    return {"targets": {t: {"gains": g.tolist(), "tuning_error": o, "at_edge": _edge_names(e)}
                        for t, (g, o, e) in chosen.items()},
            "grid": [list(p) for p in points], "per_scenario": {s: table[:, i].tolist() for i, s in enumerate(scenarios)},
            "axes": {a: list(v) for a, v in axes.items()}, "extensions": extensions}


def search_record(tuned: dict, averaged, target: str = "average") -> dict:
    """The search as pd.json / prior.json store it, from tune_gains: grid (P, 3), objective (P,) = the mean error
    averaged over `averaged`, per_scenario, and the target's extensions and at_edge."""
    objective = np.mean(np.asarray([tuned["per_scenario"][s] for s in averaged], np.float32), axis=0)
    return {"grid": tuned["grid"], "objective": objective.tolist(), "per_scenario": tuned["per_scenario"],
            "extensions": tuned["extensions"], "at_edge": tuned["targets"][target]["at_edge"]}


def tune_on_average(env, config: Config, policy, axes: dict[str, tuple], scenarios) -> tuple[np.ndarray, dict]:
    """(gains (3,), search_record): the widening-grid gains of least mean image error averaged over scenarios."""
    tuned = tune_gains(env, config, policy, axes, scenarios)
    return np.asarray(tuned["targets"]["average"]["gains"], np.float32), search_record(tuned, scenarios)


def baseline_rows(tuned: dict, scenario: str, default_gains, run_gains=None) -> dict[str, np.ndarray]:
    """{name: gains (3,)} of every classical baseline on a scenario (per-scenario rows only where tuned on it)."""
    rows = {PD_DEFAULT: pd_gains3(default_gains)}
    if run_gains is not None:
        rows[PD_TUNED] = pd_gains3(run_gains)
    for name, (family, target) in TUNED_BASELINES.items():
        entry = tuned[family].get("average" if target == "average" else scenario)
        if entry is not None:
            rows[name] = np.asarray(entry["gains"], np.float32)
    return rows


def at_edge_notes(tuned: dict, scenario: str) -> dict[str, list[str]]:
    """{baseline name: axes still on the grid's edge} for the tuned baselines of a scenario (empty when none)."""
    notes = {}
    for name, (family, target) in TUNED_BASELINES.items():
        entry = tuned[family].get("average" if target == "average" else scenario)
        if entry and entry["at_edge"]:
            notes[name] = entry["at_edge"]
    return notes


def fingerprint(config: Config, scenarios=BASELINE_SCENARIOS) -> dict:
    """What tuned baselines depend on: the plant (MJCF bytes), its rules, the tuning grid, episodes and their seed
    (eval.seed; CSV where tuned on)."""
    values = to_dict(config)
    if "csv" in scenarios:
        values["env"]["trajectory_sha256"] = file_sha256(config.env.trajectory_csv)
    else:
        values["env"].pop("trajectory_csv")
    values["env"].pop("scenario_weights")  # training's mix: every baseline is tuned per scenario
    values["env"]["mjcf_sha256"] = file_sha256(resolve_mjcf(config.env.mjcf_path))
    values["pd"].pop("baseline_store")
    values["eval"] = {"seed": values["eval"]["seed"]}  # the tuning keys' seed; the selection's settings do not matter
    values["randomization"] = keyed_randomization(config)
    return {section: values[section] for section in ("env", "flight", "pd", "eval", "disturbance", "randomization")}


def store_path(config: Config, wanted: dict) -> pathlib.Path | None:
    """The shared store's file for a fingerprint (pd.baseline_store/<hash>.json), None where the store is off."""
    if not config.pd.baseline_store:
        return None
    return pathlib.Path(config.pd.baseline_store).expanduser() / f"{fingerprint_hash(wanted)}.json"


def shipped_path(wanted: dict) -> pathlib.Path:
    """The file of a fingerprint in the package's read-only store (uavjax/stores/baselines), present or not."""
    return SHIPPED_STORE / f"{fingerprint_hash(wanted)}.json"


def fingerprint_hash(wanted: dict) -> str:
    """The store key of a fingerprint: sha256 of its sorted JSON (first 20 hex digits)."""
    return hashlib.sha256(json.dumps(wanted, sort_keys=True).encode()).hexdigest()[:20]


def load_or_tune_baselines(env, config: Config, path: pathlib.Path | None, scenarios=BASELINE_SCENARIOS,
                           log=None) -> dict:
    """Tuned baselines from path (JSON), the shared store or the package's store where one holds them for this config
    and scenarios, else tuned; saved to path and the shared store (keyed by a hash of the fingerprint, so every run
    on the plant reuses them)."""
    scenarios = tuple(dict.fromkeys(tuple(BASELINE_SCENARIOS) + tuple(scenarios)))
    wanted = fingerprint(config, scenarios)
    shared = store_path(config, wanted)
    shipped = shipped_path(wanted) if shared is not None else None  # pd.baseline_store "" = no store: tune
    for candidate in (path, shared, shipped):
        saved = _saved_for(candidate, wanted, scenarios)
        if saved is not None:
            for target in (path, shared):  # copied where it is missing (the run's file, the user's store)
                if target is not None and target != candidate and _saved_for(target, wanted, scenarios) is None:
                    _write_quietly(pathlib.Path(target), saved, log)
            if log and candidate == shipped:
                log(f"classical baselines: the package's, tuned for this plant and config ({candidate.name})")
            remember_scores(env, config, saved["tuned"])
            return saved["tuned"]
    tuned = tune_baselines(env, config, scenarios, log)
    for target in (path, shared):
        if target is not None:
            _write_quietly(pathlib.Path(target), {"fingerprint": wanted, "tuned": tuned}, log)
    return tuned


def _saved_for(path: pathlib.Path | None, wanted: dict, scenarios) -> dict | None:
    """The saved baselines at path if they are for this fingerprint and cover the scenarios, else None."""
    if path is None or not pathlib.Path(path).is_file():
        return None
    saved = read_json(path)
    return saved if saved.get("fingerprint") == wanted and set(scenarios) <= set(saved["tuned"]["scenarios"]) else None


def _write_quietly(target: pathlib.Path, saved: dict, log=None) -> None:
    """write_json, where a read-only store costs only the reuse (logged)."""
    try:
        write_json(target, saved)
    except OSError as error:
        if log:
            log(f"baselines not stored in {target}: {error}")
