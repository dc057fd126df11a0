"""The classical baselines on the PD's interface, and their gain search on a grid that widens at its edges.

Every baseline is one policy, `classical_policy(gains, obs)` with gains = (kp, kd, kff):

    action = clip(kp e + kd de/dt + kff v_target, -1, 1)     per axis, e = image offset
    v_target = (de/dt d tan(fov/2) + v_uav) / max_speed      the observation's target_velocity field

kff = 0 is the PD; kff > 0 adds the target velocity estimated from the observation only (the
offset rate, the own velocity and the nominal camera depth d; uavjax.env.observation), the PD+FF.
The residual actor's prior (uavjax.training.prior) is the same tracker behind a tanh. All baselines are rows of the
same vmapped batch, like the PD gains.

Tuning (`tune_baselines`): one grid kp x kd x kff (config pd.tune_kp, tune_kd, tune_kff; kff = 0
always included) flown on the tuning episodes (episode_keys "tuning", never the test keys) of each
scenario. From it: the PD (kff = 0) and the PD+FF, each tuned on the average over the scenarios and
per scenario. Where a chosen gain sits on the edge of its axis (the largest value, or the smallest
where it is above 0; an axis of one value is held fixed), the axis is extended geometrically (by
the ratio of its two outer values) and the new points are flown, up to pd.tune_max_extensions
times; a choice still on the edge after that is reported (`at_edge`), never hidden.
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

from uavjax.config import Config, to_dict
from uavjax.control.pd import pd_ff_action
from uavjax.env.observation import obs_field
from uavjax.evaluation.episode_keys import episode_keys
from uavjax.evaluation.rollout import make_evaluator
from uavjax.sim.model import resolve_mjcf
from uavjax.training.checkpoint import read_json, write_json

BASELINE_SCENARIOS = ("fixed", "square", "blinking", "circle", "random")
AXES = ("kp", "kd", "kff")
GRID_CHUNK = 40  # gain points per compiled call (padded): every extension round reuses one compile
PD_DEFAULT, PD_TUNED = "PD default", "PD tuned"  # config pd.kp/kd; the run's pd.json gains (what it trained with)
PD_AVG, PD_PER_SCENARIO = "PD avg", "PD per-scenario"
FF_AVG, FF_PER_SCENARIO = "PD+FF avg", "PD+FF per-scenario"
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


def classical_evaluator(env):
    """The env's compiled evaluator of classical gains (P, 3) -> metrics (P, N), built once and reused."""
    if env not in _EVALUATORS:
        _EVALUATORS[env] = make_evaluator(env, classical_policy)
    return _EVALUATORS[env]


def classical_metrics(env, gains: np.ndarray, keys: jax.Array, env_params, chunk: int | None = None) -> dict:
    """Per-gain, per-episode metrics (P, N) of classical gains (P, 3), in padded chunks of `chunk` rows."""
    gains = np.asarray(gains, np.float32).reshape(-1, 3)
    chunk = len(gains) if chunk is None else chunk
    evaluate, parts = classical_evaluator(env), []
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


def choose_gains(errors: dict[tuple, np.ndarray], axes: dict[str, tuple], scenarios) -> dict:
    """{(family, target): (gains (3,), objective, [(axis, side) on the edge])} from per-point errors (S,).

    Targets: each scenario, and "average" over those of BASELINE_SCENARIOS (a CSV path is tuned on, not averaged).
    """
    points = [p for p in itertools.product(*(axes[a] for a in AXES)) if p in errors]
    table = np.stack([errors[p] for p in points])  # (P, S)
    is_pd = np.array([p[2] == 0.0 for p in points])
    averaged = [i for i, s in enumerate(scenarios) if s in BASELINE_SCENARIOS] or list(range(len(scenarios)))
    targets = {"average": table[:, averaged].mean(axis=1), **{s: table[:, i] for i, s in enumerate(scenarios)}}
    chosen = {}
    for family, allowed, free_axes in (("pd", is_pd, ("kp", "kd")), ("ff", np.ones(len(points), bool), AXES)):
        for target, objective in targets.items():
            masked = np.where(allowed, objective, np.inf)
            best = points[int(np.argmin(masked))]
            edges = [(a, side) for a in free_axes for side in edge_sides(axes[a], best[AXES.index(a)])]
            chosen[(family, target)] = (np.asarray(best, np.float32), float(masked.min()), edges)
    return chosen


def tune_baselines(env, config: Config, scenarios=BASELINE_SCENARIOS, log=None) -> dict:
    """Tunes the PD and PD+FF on the widening grid; a JSON-ready dict (see the module docstring)."""
    scenarios = tuple(scenarios)
    episodes = config.pd.tune_episodes
    axes = {"kp": tuple(config.pd.tune_kp), "kd": tuple(config.pd.tune_kd),
            "kff": tuple(sorted({0.0, *config.pd.tune_kff}))}
    keys = {s: episode_keys(config, "tuning", s, episodes) for s in scenarios}
    params = {s: env.make_params(scenario_weights={s: 1.0}) for s in scenarios}
    errors: dict[tuple, np.ndarray] = {}
    extensions = []
    for round_index in range(config.pd.tune_max_extensions + 1):
        missing = [p for p in itertools.product(*(axes[a] for a in AXES)) if p not in errors]
        if missing:
            per_scenario = [classical_metrics(env, np.asarray(missing), keys[s], params[s], GRID_CHUNK)["mean_error"]
                            .mean(axis=1) for s in scenarios]
            errors.update({p: np.array([e[i] for e in per_scenario]) for i, p in enumerate(missing)})
        chosen = choose_gains(errors, axes, scenarios)
        edges = sorted({edge for _, _, found in chosen.values() for edge in found})
        if not edges or round_index == config.pd.tune_max_extensions:
            break
        for axis, side in edges:
            axes[axis] = extend_axis(axes[axis], side)
        extensions.append([f"{axis}{'+' if side > 0 else '-'}" for axis, side in edges])
        if log:
            log(f"baseline grid: best gains on the edge, extended {', '.join(extensions[-1])}")
    result = {"scenarios": list(scenarios), "episodes": episodes, "axes": {a: list(v) for a, v in axes.items()},
              "extensions": extensions, "points": len(errors), "pd": {}, "ff": {}}
    for (family, target), (gains, objective, edges) in chosen.items():
        result[family][target] = {"gains": gains.tolist(), "tuning_error": objective,
                                  "at_edge": [f"{a}{'+' if s > 0 else '-'}" for a, s in edges]}
    return result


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


def _file_sha256(path) -> str:
    """sha256 of a file's bytes ("" where it cannot be read)."""
    try:
        return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()
    except OSError:
        return ""


def fingerprint(config: Config, scenarios=BASELINE_SCENARIOS) -> dict:
    """What tuned baselines depend on: the plant (MJCF bytes), its rules, the tuning grid and episodes (CSV where tuned on)."""
    values = to_dict(config)
    if "csv" in scenarios:
        values["env"]["trajectory_sha256"] = _file_sha256(config.env.trajectory_csv)
    else:
        values["env"].pop("trajectory_csv")
    values["env"].pop("scenario_weights")  # training's mix: every baseline is tuned per scenario
    values["env"]["mjcf_sha256"] = _file_sha256(resolve_mjcf(config.env.mjcf_path))
    values["pd"].pop("baseline_store")
    return {section: values[section] for section in ("env", "flight", "pd", "eval", "disturbance", "randomization")}


def store_path(config: Config, wanted: dict) -> pathlib.Path | None:
    """The shared store's file for a fingerprint (pd.baseline_store/<hash>.json), None where the store is off."""
    if not config.pd.baseline_store:
        return None
    digest = hashlib.sha256(json.dumps(wanted, sort_keys=True).encode()).hexdigest()[:20]
    return pathlib.Path(config.pd.baseline_store).expanduser() / f"{digest}.json"


def load_or_tune_baselines(env, config: Config, path: pathlib.Path | None, scenarios=BASELINE_SCENARIOS,
                           log=None) -> dict:
    """Tuned baselines from path (JSON) or the shared store where either holds them for this config and scenarios,
    else tuned; saved to both (the store keyed by a hash of the fingerprint, so every run on the plant reuses them)."""
    scenarios = tuple(dict.fromkeys(tuple(BASELINE_SCENARIOS) + tuple(scenarios)))
    wanted = fingerprint(config, scenarios)
    shared = store_path(config, wanted)
    for candidate in (path, shared):
        if candidate is not None and pathlib.Path(candidate).is_file():
            saved = read_json(candidate)
            if saved.get("fingerprint") == wanted and set(scenarios) <= set(saved["tuned"]["scenarios"]):
                if path is not None and candidate != path:
                    write_json(pathlib.Path(path), saved)
                return saved["tuned"]
    tuned = tune_baselines(env, config, scenarios, log)
    for target in (path, shared):
        if target is not None:
            try:
                write_json(pathlib.Path(target), {"fingerprint": wanted, "tuned": tuned})
            except OSError as error:  # a read-only store costs only the reuse
                if log:
                    log(f"baselines not stored in {target}: {error}")
    return tuned
