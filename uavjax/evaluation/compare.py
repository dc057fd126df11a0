"""One comparison of controllers: RL agents against every classical baseline on the same test episodes.

    comparison = compare(env, config, scenarios, {"RL": actor_params}, rows_of)   # rows_of(scenario) -> {name: gains}
    summary = summarise(comparison, config, env.dt)   # per scenario: controllers' means, bound, headroom closed

Every controller of a scenario flies the same episode keys (episode_keys "test" unless told) in one
compiled, vmapped call: RL rows run the actor, classical rows the PD/PD+FF policy of
uavjax.evaluation.baselines (a controller batch of ControllerParams). Used by train's closing table,
evaluate, the experiment and time_to_solve. "Headroom closed" = (PD_best - RL) / (PD_best - bound),
PD_best the best classical row on the scenario (MPC included where mpc.enabled; the oracle MPC, which knows the
future, is shown but never PD_best) and bound the stored optimal-control bound
(uavjax.evaluation.bound, an upper bound on the optimum: a feasible trajectory), None where none is stored.
"""

from __future__ import annotations

import weakref
from typing import Any, Callable

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from uavjax.config import Config
from uavjax.evaluation.baselines import classical_policy
from uavjax.evaluation.episode_keys import episode_keys
from uavjax.evaluation.mpc import FORESIGHT, mpc_traces
from uavjax.evaluation.rollout import Trace, per_policy_episodes
from uavjax.evaluation.selection import actor_network, actor_policy_for
from uavjax.evaluation.tracking_metrics import episode_metrics
from uavjax.leaves import zeros_of

SUMMARY_METRICS = ("mean_error", "steady_error", "mean_position_error_m", "arrival_time_s", "hold_fraction", "failed")
# summarise's keys of each stored bound: (its mean, its [converged, episodes], the headroom closed against it per agent)
BOUND_KEYS = (("bound", "bound_converged", "headroom_closed"),
              ("causal_bound", "causal_converged", "headroom_closed_causal"))
BEATEN_KEY = "bound_beaten_by"  # controllers below the (non-causal) bound: where any is, the bound is stale

try:  # the optimal-control bound (helper module); without it no bound is stored
    from uavjax.evaluation.bound import load_stored_bound_table, load_stored_causal_bound_table
except ImportError:  # pragma: no cover - depends on the checkout
    def load_stored_bound_table(config, scenario, keys):
        """No bound module: no bound stored."""
        return None

    load_stored_causal_bound_table = load_stored_bound_table


@flax.struct.dataclass
class ControllerParams:
    """One controller of the vmapped batch: the actor, or the classical policy where classical is 1."""

    actor: Any
    gains: jnp.ndarray  # (3,) kp, kd, kff of a classical row
    classical: jnp.ndarray  # () 1.0 on a classical row (its actor is a placeholder)


def controller_policy(actor_policy: Callable, classical: Callable) -> Callable:
    """policy(ControllerParams, obs): the classical policy on classical rows, else the actor."""

    def policy(params: ControllerParams, obs):
        return jnp.where(params.classical > 0, classical(params.gains, obs), actor_policy(params.actor, obs))

    return policy


def make_tracer(env, policy: Callable, detail: bool = False):
    """jit(fn(policy_params (C, ...), keys (N,), env_params) -> Trace (C, T, N, ...)); one compile per shape.

    detail=True records crashes and observations too (rollout.run_episodes)."""
    return jax.jit(lambda params, keys, env_params: per_policy_episodes(env, policy, params, keys, env_params, detail))


_TRACERS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def tracer_for(env, actor_policy: Callable | None, network: tuple = (), detail: bool = False):
    """The env's compiled tracer of mixed (actor + classical) or classical-only batches, built once per actor network
    (selection.actor_network) and detail."""
    per_env = _TRACERS.setdefault(env, {})
    if (network, detail) not in per_env:
        policy = classical_policy if actor_policy is None else controller_policy(actor_policy, classical_policy)
        per_env[network, detail] = make_tracer(env, policy, detail)
    return per_env[network, detail]


def controller_batch(actors: list, gains: list) -> ControllerParams:
    """ControllerParams (C, ...) of RL actors (first) then classical gains (3,); the first actor fills classical rows."""
    stacked = jax.tree.map(lambda *xs: np.stack(xs), *(list(actors) + [actors[0]] * len(gains)))
    all_gains = [np.zeros(3, np.float32)] * len(actors) + [np.asarray(g, np.float32) for g in gains]
    return ControllerParams(stacked, np.stack(all_gains), np.asarray([0.0] * len(actors) + [1.0] * len(gains),
                                                                     np.float32))


def compile_comparison(env, config: Config, scenario: str, actor_shape, rl_rows: int, classical_rows: int,
                       episodes: int | None = None, purpose: str = "test") -> None:
    """Compiles fly's program for rl_rows actors (of actor_shape) and classical_rows gains on a scenario's episodes,
    into the persistent compilation cache (train calls it in the background; the closing table then loads it)."""
    tracer = tracer_for(env, actor_policy_for(config, env), actor_network(config))
    actor = zeros_of(actor_shape)
    batch = controller_batch([actor] * rl_rows, [np.zeros(3, np.float32)] * classical_rows)
    keys = episode_keys(config, purpose, scenario, episodes)
    tracer.lower(batch, keys, env.make_params(scenario_weights={scenario: 1.0})).compile()


def fly(env, config: Config, scenario: str, actors: dict, classical: dict, keys, params=None,
        detail: bool = False) -> dict[str, Trace]:
    """{controller name: Trace (T, N, ...)} of RL actors {name: params} and classical rows {name: gains} on keys.

    params: the EnvParams to fly under (default: the env's own for the scenario); detail: rollout.run_episodes'.
    """
    params = env.make_params(scenario_weights={scenario: 1.0}) if params is None else params
    if actors:
        tracer = tracer_for(env, actor_policy_for(config, env), actor_network(config), detail)
        batch = controller_batch(list(actors.values()), list(classical.values()))
    else:
        tracer = tracer_for(env, None, detail=detail)
        batch = jnp.asarray(np.stack([np.asarray(g, np.float32) for g in classical.values()]))
    stacked = jax.device_get(tracer(batch, keys, params))
    names = list(actors) + list(classical)
    return {name: jax.tree.map(lambda x, i=i: np.asarray(x[i]), stacked) for i, name in enumerate(names)}


def compare(env, config: Config, scenarios, actors: dict, rows_of: Callable, episodes: int | None = None,
            purpose: str = "test") -> dict:
    """{scenario: {"traces": {name: Trace}, "keys": keys, "rl": [names], "classical": [names]}} on shared keys;
    MPC and oracle MPC are classical rows too where stored, or flown with mpc.enabled (evaluation/mpc.mpc_traces)."""
    out = {}
    for scenario in scenarios:
        keys = episode_keys(config, purpose, scenario, episodes)
        classical = rows_of(scenario)
        traces = fly(env, config, scenario, actors, classical, keys)
        traces.update(mpc_traces(env, config, scenario, keys, env.make_params(scenario_weights={scenario: 1.0})))
        out[scenario] = {"traces": traces, "keys": keys, "rl": list(actors),
                         "classical": [name for name in traces if name not in actors]}
    return out


def causal_rows(names) -> list[str]:
    """The classical rows a learner is judged against: all but those that know the target's future (oracle MPC)."""
    return [name for name in names if not any(name == f or name.startswith(f + " ") for f in FORESIGHT)]


def headroom_closed(pd_best: float, rl: float, bound: float | None) -> float | None:
    """(PD_best - RL) / (PD_best - bound): 0 = no better than the best classical, 1 = at the bound; None without one."""
    if bound is None or not np.isfinite(bound) or pd_best - bound <= 0:
        return None
    return float((pd_best - rl) / (pd_best - bound))


def per_episode_metrics(comparison: dict, tolerance: float, dt_s: float) -> dict:
    """{scenario: {name: {metric: (N,) array}}} of a comparison."""
    return {scenario: {name: {k: np.asarray(v) for k, v in episode_metrics(trace, tolerance, dt_s).items()}
                       for name, trace in entry["traces"].items()}
            for scenario, entry in comparison.items()}


def summarise(comparison: dict, config: Config, dt_s: float, bound_loader: Callable = load_stored_bound_table,
              causal_loader: Callable | None = load_stored_causal_bound_table) -> dict:
    """{scenario: {"controllers": {name: {metric: mean}}, "pd_best", "bound", "bound_converged": [k, N] or None,
    "headroom_closed": {rl: value}, "bound_beaten_by": [controllers below the bound: it is stale], and the same three
    of the causal bound: "causal_bound", "causal_converged", "headroom_closed_causal"}}; bound_loader / causal_loader
    (config, scenario, keys) -> {"bound": (N,), "converged": (N,)} or None (causal_loader None: no causal bound)."""
    metrics = per_episode_metrics(comparison, config.env.tolerance, dt_s)
    summary = {}
    for scenario, entry in comparison.items():
        rows = {name: {k: float(np.mean(v)) for k, v in m.items() if k in SUMMARY_METRICS}
                for name, m in metrics[scenario].items()}
        errors = {name: rows[name]["mean_error"] for name in causal_rows(entry["classical"])}
        pd_best_name = min(errors, key=errors.get) if errors else None
        summary[scenario] = {"controllers": rows, "rl": entry["rl"], "classical": entry["classical"],
                             "pd_best": pd_best_name}
        for (mean_key, converged_key, closed_key), loader in zip(BOUND_KEYS, (bound_loader, causal_loader)):
            stored = None if loader is None else loader(config, scenario, entry["keys"])
            mean = None if stored is None else float(np.mean(stored["bound"]))
            summary[scenario].update({
                mean_key: mean,
                converged_key: None if stored is None else [int(np.sum(stored["converged"])), len(stored["converged"])],
                closed_key: {name: headroom_closed(errors[pd_best_name], rows[name]["mean_error"], mean)
                             for name in entry["rl"]} if pd_best_name else {}})
        bound = summary[scenario]["bound"]
        summary[scenario][BEATEN_KEY] = [] if bound is None else [n for n, r in rows.items() if r["mean_error"] < bound]
    return summary
