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

and per variant and controller the stability margin of policy plus autopilot: the most extra command
latency (policy steps, on top of the variant's own, searched up to max_extra) with which every
fixed-target test episode ends settled, no crash and the error inside env.tolerance over the last
env.hold_seconds (a loop that lost its stability crashes or keeps oscillating; -1 / "none": it does
so behind the variant itself), beside the velocity step response of the variant's vehicle (C
engine, deploy/vehicle_response.py).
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
from uavjax.evaluation.tracking_metrics import episode_metrics, step_errors
from uavjax.training import checkpoint as ckpt

MAX_EXTRA_LATENCY_STEPS = 4  # the margin search's last extra latency
MARGIN_NOTE = ("latency margin: the most extra command latency with which every fixed-target episode ends with no "
               "crash and the error inside the tolerance band for the last hold period ('none': not even without)")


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
    """One controller's numbers on one variant and scenario: mean error, failures, crashes, gain, saturation."""
    metrics = episode_metrics(trace, config.env.tolerance, env.dt)
    gain = command_gain_report(policy, trace.obs, trace.action, trace.alive, np.asarray(env.offset_scale_m),
                               config.env.max_speed_m_s)
    live = np.asarray(trace.alive) > 0
    saturated = np.any(np.abs(np.asarray(trace.action)) > SATURATION, axis=-1)[live]
    return {"mean_error": float(np.mean(metrics["mean_error"])), "failed": int(np.sum(trace.failed)),
            "crashed": int(np.sum(trace.crashed)), "gain_m_s_per_m": gain["gain_m_s_per_m"],
            "saturated_fraction": float(saturated.mean()) if live.any() else float("nan")}


def settled(trace, config: Config, dt_s: float) -> np.ndarray:
    """(N,) episodes that end with no crash and the image error inside env.tolerance over the last env.hold_seconds."""
    last = max(1, int(round(config.env.hold_seconds / dt_s)))
    return np.all(np.asarray(step_errors(trace))[-last:] < config.env.tolerance, axis=0) & (np.asarray(trace.crashed) == 0)


def latency_margins(env, config: Config, actors: dict, classical: dict, variant: str, episodes: int,
                    max_extra: int = MAX_EXTRA_LATENCY_STEPS) -> dict:
    """{controller: {"steps": k, "at_search_limit": bool}}: the most extra command latency (policy steps, on top of the
    variant's own) with which every fixed-target episode ends settled (settled); k = -1 where none does so at 0."""
    keys = episode_keys(config, "test", "fixed", episodes)
    base = env.make_params(scenario_weights={"fixed": 1.0})
    own_latency = dict(VARIANTS[variant][1]).get("latency_steps", 0)
    names, margins, searching = list(actors) + list(classical), {}, None
    for extra in range(min(max_extra, MAX_LATENCY_STEPS - own_latency) + 1):
        traces = fly(env, config, "fixed", actors, classical, keys, cond.apply(base, cond.variant(variant, extra)),
                     detail=True)
        steady = {name for name, trace in traces.items() if np.all(settled(trace, config, env.dt))}
        searching = steady if searching is None else searching & steady
        margins.update({name: extra for name in searching})
        if not searching:
            break
    return {name: {"steps": margins.get(name, -1), "at_search_limit": name in searching} for name in names}


def transfer(env, config: Config, actors: dict, classical: dict, variants, scenarios, episodes: int,
             max_extra: int = MAX_EXTRA_LATENCY_STEPS) -> dict:
    """{variants: {name: {description, velocity_step, latency_margin}}, results: {variant: {scenario: {controller:
    cell}}}}: every controller ({name: actor params} then {name: gains (3,)}) behind every variant on every scenario."""
    policies = _numpy_policies(env, config, actors, classical)
    results, described = {}, {}
    for variant in variants:
        described[variant] = {"description": VARIANTS[variant][0], "changes": variant_changes(variant),
                              "velocity_step": velocity_step(override(config, cond.variant(variant))),
                              "latency_margin": latency_margins(env, config, actors, classical, variant, episodes,
                                                                max_extra)}
        results[variant] = {}
        for scenario in scenarios:
            keys = episode_keys(config, "test", scenario, episodes)
            params = cond.apply(env.make_params(scenario_weights={scenario: 1.0}), cond.variant(variant))
            traces = fly(env, config, scenario, actors, classical, keys, params, detail=True)
            results[variant][scenario] = {name: _cell(trace, policies[name], env, config)
                                          for name, trace in traces.items()}
    return {"controllers": list(actors) + list(classical), "episodes": episodes, "max_extra_latency_steps": max_extra,
            "policy_dt_s": env.dt, "variants": described, "results": results}


def _margin(margin: dict) -> str:
    steps = margin["steps"]
    return "none" if steps < 0 else f">={steps}" if margin["at_search_limit"] else str(steps)


def table(report: dict) -> str:
    """Markdown: a row per variant and scenario; per controller its mean error, crashes and gain near the centre."""
    names = report["controllers"]
    order = " / ".join(names)
    lines = [f"| variant | scenario | mean error {order} | crashes {order} | gain y, z ((m/s)/m) {order} |",
             "|---" * 5 + "|"]
    for variant, per_scenario in report["results"].items():
        for scenario, row in per_scenario.items():
            cells = [" / ".join(f"{row[n]['mean_error']:.4f}" for n in names),
                     " / ".join(str(row[n]["crashed"]) for n in names),
                     " / ".join("{:.1f}, {:.1f}".format(*row[n]["gain_m_s_per_m"]) for n in names)]
            lines.append(f"| {variant} | {scenario} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def variant_table(report: dict) -> str:
    """Markdown: each variant, its vehicle's velocity step response and every controller's latency margin."""
    names = report["controllers"]
    lines = [f"| variant | vehicle | step overshoot % | ringing period s | bandwidth Hz | latency margin (steps of "
             f"{1000 * report['policy_dt_s']:.0f} ms) {' / '.join(names)} |", "|---" * 6 + "|"]
    for name, entry in report["variants"].items():
        step = entry["velocity_step"]
        period = "-" if step["period_s"] is None else f"{step['period_s']:.2f}"
        bandwidth = "-" if step["bandwidth_hz"] is None else f"{step['bandwidth_hz']:.2f}"
        margins = " / ".join(_margin(entry["latency_margin"][n]) for n in names)
        lines.append(f"| {name} | {entry['description']} | {100 * step['overshoot']:.0f} | {period} | {bandwidth} | "
                     f"{margins} |")
    return "\n".join(lines)
