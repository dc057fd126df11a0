"""Transfer across vehicles: agents and the tuned PD and PD+FF behind autopilots and plants they were not trained behind.

    report = transfer(env, config, {"RL": actor}, {"PD": gains3, "PD+FF": gains3}, VARIANTS, scenarios, episodes)
    print(table(report))

Each vehicle variant (uavjax/env/variants.py) is a fixed randomisation on nominal conditions (no
disturbance, no other randomisation), flown in the JAX env: variants and latencies are EnvParams
leaves, so one compiled program flies them all, every controller on the same test episodes
(episode_keys "test"). Per variant, scenario and controller:

    mean_error     the evaluation's mean image error (a failed episode's remaining steps count FAILED_ERROR)
    crashed        episodes that left the flight volume, flipped or diverged (failed: also lost targets
                   where env.lost_terminates)
    gain           the gain near the centre ((m/s)/m, y and z) on the steps flown (command_gain)
    latency_margin the most extra command latency (policy steps, on top of the variant's own) flown with
                   no crash on the same episodes, searched up to max_extra; -1 where the variant
                   itself crashes: the stability margin of policy plus autopilot

and per variant the velocity step response of its vehicle (C engine, deploy/vehicle_response.py).
"""

from __future__ import annotations

import pathlib

import jax.numpy as jnp
import numpy as np

from uavjax.config import MAX_LATENCY_STEPS, Config, override
from uavjax.deploy.vehicle_response import velocity_step
from uavjax.env.variants import VARIANTS, variant_changes
from uavjax.evaluation import conditions as cond
from uavjax.evaluation.baselines import classical_policy, pd_gains3
from uavjax.evaluation.command_gain import SATURATION, command_gain_report
from uavjax.evaluation.compare import fly
from uavjax.evaluation.episode_keys import episode_keys
from uavjax.evaluation.selection import actor_policy_for
from uavjax.evaluation.tracking_metrics import episode_metrics
from uavjax.training import checkpoint as ckpt

MAX_EXTRA_LATENCY_STEPS = 4  # the margin search's last extra latency


def variant_conditions(name: str, extra_latency_steps: int = 0) -> dict:
    """The explicit conditions (conditions.explicit) of a variant, with extra command latency on top of its own."""
    latency = dict(VARIANTS[name][1]).get("latency_steps", 0) + extra_latency_steps
    changes = [c for c in variant_changes(name) if not c.startswith("randomization.latency_steps=")]
    return cond.explicit(cond.NOMINAL, changes + [f"randomization.latency_steps={latency},{latency}"])


def pd_ff_gains(run_dir: pathlib.Path):
    """(kp, kd, kff) of the PD+FF tuned on the average (baselines.json), else the prior's (prior.json), else None."""
    baselines, prior = run_dir / "baselines.json", run_dir / "prior.json"
    if baselines.is_file():
        return [float(g) for g in ckpt.read_json(baselines)["tuned"]["ff"]["average"]["gains"]]
    if prior.is_file():
        return [float(g) for g in ckpt.read_json(prior)["gains"]]
    return None


def classical_rows(pd_gains, ff_gains) -> dict[str, np.ndarray]:
    """{"PD": (3,), "PD+FF": (3,)} of the run's tuned PD and PD+FF gains (PD+FF left out where None)."""
    rows = {"PD": pd_gains3(pd_gains)}
    return rows if ff_gains is None else {**rows, "PD+FF": np.asarray(ff_gains, np.float32)}


def _numpy_policies(env, config: Config, actors: dict, classical: dict) -> dict:
    """{name: policy(obs (M, D) numpy) -> action (M, 2) numpy} of every controller, for its gain."""
    actor_policy = actor_policy_for(config, env)
    policies = {name: (lambda obs, p=params: np.asarray(actor_policy(p, jnp.asarray(obs, jnp.float32))))
                for name, params in actors.items()}
    policies.update({name: (lambda obs, g=gains: np.asarray(classical_policy(np.asarray(g), np.asarray(obs))))
                     for name, gains in classical.items()})
    return policies


def _cell(trace, policy, env, config: Config) -> dict:
    """One controller's numbers on one variant and scenario (its latency margin is filled in later)."""
    metrics = episode_metrics(trace, config.env.tolerance, env.dt)
    gain = command_gain_report(policy, trace.obs, trace.action, trace.alive, np.asarray(env.offset_scale_m),
                               config.env.max_speed_m_s)
    live = np.asarray(trace.alive) > 0
    saturated = np.any(np.abs(np.asarray(trace.action)) > SATURATION, axis=-1)[live]
    return {"mean_error": float(np.mean(metrics["mean_error"])), "failed": int(np.sum(trace.failed)),
            "crashed": int(np.sum(trace.crashed)), "gain_m_s_per_m": gain["gain_m_s_per_m"],
            "saturated_fraction": float(saturated.mean()) if live.any() else float("nan")}


def transfer(env, config: Config, actors: dict, classical: dict, variants, scenarios, episodes: int,
             max_extra: int = MAX_EXTRA_LATENCY_STEPS) -> dict:
    """{variants: {name: {description, velocity_step}}, results: {variant: {scenario: {controller: cell}}}, ...}:
    every controller ({name: actor params} then {name: gains (3,)}) behind every variant on every scenario."""
    policies = _numpy_policies(env, config, actors, classical)
    results, described = {}, {}
    for variant in variants:
        own_latency = dict(VARIANTS[variant][1]).get("latency_steps", 0)
        described[variant] = {"description": VARIANTS[variant][0], "changes": variant_changes(variant),
                              "velocity_step": velocity_step(override(config, variant_conditions(variant)))}
        results[variant] = {}
        for scenario in scenarios:
            keys = episode_keys(config, "test", scenario, episodes)
            base = env.make_params(scenario_weights={scenario: 1.0})

            def flown(extra):
                params = cond.apply(base, variant_conditions(variant, extra))
                return fly(env, config, scenario, actors, classical, keys, params, detail=True)

            traces = flown(0)
            row = {name: _cell(trace, policies[name], env, config) for name, trace in traces.items()}
            searching = {name for name, cell in row.items() if cell["crashed"] == 0}
            for name, cell in row.items():
                cell["latency_margin_steps"] = 0 if name in searching else -1
            for extra in range(1, min(max_extra, MAX_LATENCY_STEPS - own_latency) + 1):
                if not searching:
                    break
                crashed = {name for name, trace in flown(extra).items() if np.sum(trace.crashed) > 0}
                for name in searching - crashed:
                    row[name]["latency_margin_steps"] = extra
                searching -= crashed
            for name, cell in row.items():
                cell["margin_at_search_limit"] = name in searching
            results[variant][scenario] = row
    return {"controllers": list(actors) + list(classical), "episodes": episodes, "max_extra_latency_steps": max_extra,
            "policy_dt_s": env.dt, "variants": described, "results": results}


def _margin(cell: dict) -> str:
    steps = cell["latency_margin_steps"]
    return "crash" if steps < 0 else f">={steps}" if cell["margin_at_search_limit"] else str(steps)


def table(report: dict) -> str:
    """Markdown: a row per variant and scenario; per controller its mean error, crashes, gain and latency margin."""
    names = report["controllers"]
    order = " / ".join(names)
    lines = [f"| variant | scenario | mean error {order} | crashes {order} | gain y, z ((m/s)/m) {order} | "
             f"latency margin (steps of {1000 * report['policy_dt_s']:.0f} ms) {order} |", "|---" * 6 + "|"]
    for variant, per_scenario in report["results"].items():
        for scenario, row in per_scenario.items():
            cells = [" / ".join(f"{row[n]['mean_error']:.4f}" for n in names),
                     " / ".join(str(row[n]["crashed"]) for n in names),
                     " / ".join("{:.1f}, {:.1f}".format(*row[n]["gain_m_s_per_m"]) for n in names),
                     " / ".join(_margin(row[n]) for n in names)]
            lines.append(f"| {variant} | {scenario} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def variant_table(report: dict) -> str:
    """Markdown: each variant, what it is and its vehicle's velocity step response."""
    lines = ["| variant | vehicle | step overshoot % | ringing period s | bandwidth Hz |", "|---|---|---|---|---|"]
    for name, entry in report["variants"].items():
        step = entry["velocity_step"]
        period = "-" if step["period_s"] is None else f"{step['period_s']:.2f}"
        bandwidth = "-" if step["bandwidth_hz"] is None else f"{step['bandwidth_hz']:.2f}"
        lines.append(f"| {name} | {entry['description']} | {100 * step['overshoot']:.0f} | {period} | {bandwidth} |")
    return "\n".join(lines)
