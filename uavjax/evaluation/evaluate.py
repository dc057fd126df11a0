"""`python -m uavjax.evaluate RUN_DIR [RUN_DIR ...]`: chosen agents vs every classical baseline on test scenarios.

    python -m uavjax.evaluate runs/F-exp+ach-20261213-031500
    python -m uavjax.evaluate runs/A runs/B --episodes 128 --out results/ --trajectory path.csv
    python -m uavjax.evaluate runs/A runs/B --conditions nominal --set disturbance.wind_force_n=0.2,0.4
    python -m uavjax.evaluate runs/A --transfer                  # also behind every vehicle variant
    python -m uavjax.evaluate runs/A --transfer nominal,overshoot_60,half_bandwidth,double_latency

Test conditions (disturbance, randomisation; uavjax/evaluation/conditions.py): by default each run
flies under its own training conditions, with its PDs under the same (runs that differ form groups
C1, C2, ... and their PDs are named "PD tuned [C1]" etc.); --conditions nominal|FILE (and --set)
tests every run under the same explicit conditions. The report and evaluation.json say which.

For each run: its chosen agent (selection.json; `uavjax.select` runs first where it is missing),
then the classical baselines (uavjax.evaluation.baselines): the PD with the run's tuned gains (pd.json)
and with the default gains (config pd.kp, pd.kd), the PD and the PD+FF tuned on the widening grid on
the average and per scenario (cached in RUN_DIR/baselines.json, tuned where missing). Every controller
flies the same N test episodes per scenario (episode_keys "test"; uavjax.evaluation.compare): one
compiled function, vmapped over controllers, records one Trace (C, T, N, ...) per scenario. Per
controller and scenario: |image error| statistics per axis over all steps of all episodes (steps
after a failure count as tracking_metrics.FAILED_ERROR, as in episode_metrics), arrival time, hold %,
failure rate, steady-phase error, the error reduction 100 (pd - rl) / pd of the mean error against the
run's tuned and the default PD, the stored bound and the headroom closed (compare.summarise).

With --transfer, each run's agent, its tuned PD and the PD+FF tuned on the average also fly behind
vehicle variants (uavjax/env/variants.py: autopilot responses, latencies, plants) on nominal
conditions: per variant and scenario mean error, crashes and gain near the centre, per variant the
velocity step response and each controller's latency margin (uavjax/evaluation/transfer.py); in
evaluation.json ("transfer") and evaluation.md.

Writes OUT/evaluation.json, OUT/evaluation.md, OUT/traces/<scenario>.npz (the per-step data),
OUT/surfaces/<label>.npz (policy surfaces), the figures of uavjax.reporting.plots and one episode of the
square scenario as OUT/episode_square.gif (uavjax.reporting.video; --no-video skips it).
"""

from __future__ import annotations

import dataclasses
import pathlib
import re
import sys
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from uavjax import cli
from uavjax.training import checkpoint as ckpt
from uavjax.reporting import plots
from uavjax.reporting import video as video_module
from uavjax.training.compile_cache import enable_compilation_cache
from uavjax.config import Config, ConfigError, check_episode_batch, override, to_dict
from uavjax.env.observation import OBS_SIZE, OBS_SLICES
from uavjax.env.tracking import TrackingEnv, make_env
from uavjax.evaluation import conditions as cond
from uavjax.evaluation.baselines import (BASELINE_SCENARIOS, PD_DEFAULT, PD_TUNED, at_edge_notes, baseline_rows,
                                         fingerprint, load_or_tune_baselines)
from uavjax.evaluation.compare import fly, summarise
from uavjax.evaluation.episode_keys import episode_keys
from uavjax.evaluation.mpc import fly_mpc
from uavjax.evaluation.rollout import Trace
from uavjax.evaluation.tracking_metrics import FAILED_ERROR, axis_errors, episode_metrics, step_errors
from uavjax.evaluation.selection import actor_network, actor_policy_for, ensure_selection
from uavjax.evaluation import transfer as transfer_module
from uavjax.env.variants import VARIANTS, variant_names
from uavjax.reporting import markdown
from uavjax.sim.model import resolve_mjcf
from uavjax.training.rundir import RunDir
from uavjax.training.run_state import warn_if_unfinished
from uavjax.memory import check_memory, evaluation_parts

TEST_SCENARIOS = ("fixed", "square", "blinking", "circle", "random")
STATISTICS = ("mean", "median", "rms", "max", "p90", "p95")
SURFACE_POINTS = 41  # grid of image offsets per axis for the policy surfaces
EVOLUTION_AGENTS = 6  # pool agents shown in the policy-evolution figure
VIDEO_SCENARIO = "square"


@dataclasses.dataclass(frozen=True)
class RunAgent:
    """A run's chosen agent and what evaluation needs of the run."""

    run_dir: pathlib.Path
    label: str
    config: Config
    chosen: int
    chosen_info: dict
    actor: Any
    pool: Any
    pool_info: list
    tuned_gains: np.ndarray


# ----------------------------------------------------------------------------- pure functions


def error_statistics(values) -> dict[str, jnp.ndarray]:
    """Mean, median, RMS, max, 90th and 95th percentiles of all entries."""
    values = jnp.ravel(jnp.asarray(values))
    return {"mean": values.mean(), "median": jnp.median(values), "rms": jnp.sqrt(jnp.mean(values ** 2)),
            "max": values.max(), "p90": jnp.percentile(values, 90), "p95": jnp.percentile(values, 95)}


def offset_grid_observations(offsets_y, offsets_z, in_view: float = 1.0) -> jnp.ndarray:
    """(Gz, Gy, OBS_SIZE) observations with the image offset on a grid, the other inputs zero (in_view set)."""
    z, y = jnp.meshgrid(jnp.asarray(offsets_z), jnp.asarray(offsets_y), indexing="ij")
    obs = jnp.zeros(z.shape + (OBS_SIZE,), jnp.float32)
    obs = obs.at[..., OBS_SLICES["image_offset"]].set(jnp.stack([y, z], axis=-1))
    return obs.at[..., OBS_SLICES["in_view"]].set(in_view)


def policy_surfaces(actor_policy, actors, offsets_y, offsets_z) -> jnp.ndarray:
    """(P, Gz, Gy, 2) actions of stacked actors (P, ...) over the image-offset grid."""
    obs = offset_grid_observations(offsets_y, offsets_z)
    return jax.jit(jax.vmap(lambda params: actor_policy(params, obs)))(actors)


def percent_reduction(pd_value: float, rl_value: float) -> float:
    """100 (pd - rl) / pd: how much lower the RL value is, in percent of the PD's."""
    return float(100.0 * (pd_value - rl_value) / pd_value) if pd_value > 0 else float("nan")


# ----------------------------------------------------------------------------- host side


def controller_summary(trace: Trace, tolerance: float, dt_s: float) -> dict:
    """Per-axis |error| statistics and episode outcomes of one controller's Trace (T, N, ...)."""
    errors = axis_errors(trace)
    metrics = jax.device_get(episode_metrics(trace, tolerance, dt_s))
    summary = {
        "error_y": error_statistics(errors[..., 0]),
        "error_z": error_statistics(errors[..., 1]),
        "image_error": error_statistics(step_errors(trace)),
    }
    summary = {name: {k: float(v) for k, v in stats.items()} for name, stats in jax.device_get(summary).items()}
    summary.update({
        "steady_error": float(np.mean(metrics["steady_error"])),
        "arrival_time_s": float(np.mean(metrics["arrival_time_s"])),
        "arrived_fraction": float(np.mean(metrics["arrived"])),
        "hold_percent": float(100 * np.mean(metrics["hold_fraction"])),
        "failure_rate": float(np.mean(metrics["failed"])),
        "mean_position_error_m": float(np.mean(metrics["mean_position_error_m"])),
    })
    return summary


CLASSICAL_CONTROLLERS = 6  # beside the agents: default and tuned PD, the PD and PD+FF of the widening grid


def error_reductions(rl: dict, pd: dict) -> dict[str, float]:
    """Error reduction (%) of the mean |error| (Euclidean, y, z) of an RL summary against a PD summary."""
    return {name: percent_reduction(pd[name]["mean"], rl[name]["mean"]) for name in ("image_error", "error_y", "error_z")}


def load_run_agent(run_dir: pathlib.Path, select_episodes: int | None = None) -> RunAgent:
    """A run's config, label, pool, chosen agent (running the selection if missing) and tuned PD gains."""
    run = RunDir(run_dir)
    run_dir, config = run.path, run.config
    selection = ensure_selection(run_dir, select_episodes)
    pool, pool_info = run.pool()
    chosen = selection["chosen"]  # checked against the pool by RunDir.selection
    tuned = run.pd_gains()
    return RunAgent(run_dir, run.label, config, chosen, pool_info[chosen],
                    jax.tree.map(lambda x: np.asarray(x[chosen]), pool), pool, pool_info, tuned)


def unique_labels(runs: list[RunAgent]) -> list[str]:
    """Run labels, with the run directory's name added where two runs share a label."""
    labels = [r.label for r in runs]
    named = [f"{r.label} ({r.run_dir.name})" if labels.count(r.label) > 1 else r.label for r in runs]
    return [f"{n} #{i + 1}" if named.count(n) > 1 else n for i, n in enumerate(named)]


def file_name(label: str) -> str:
    """A label as a safe file-name stem."""
    return re.sub(r"[^A-Za-z0-9.+=-]+", "_", label).strip("_")


def _plant_section(config: Config, section: str) -> dict:
    """A config section to compare across runs, the MJCF by its content (each run loads its own copy)."""
    values = to_dict(config)[section]
    if "mjcf_path" in values:
        path = resolve_mjcf(values["mjcf_path"])
        values["mjcf_path"] = path.read_bytes() if path.is_file() else str(path)
    return values


def evaluation_config(runs: list[RunAgent], trajectory_csv: str | None) -> Config:
    """The first run's config (with the trajectory CSV); every run must share its plant and episodes."""
    config = runs[0].config
    for run in runs[1:]:
        for section in ("env", "flight"):
            if _plant_section(run.config, section) != _plant_section(config, section):
                raise ConfigError(f"runs {runs[0].run_dir} and {run.run_dir} differ in config section '{section}'; "
                                  "evaluate them separately")
    if trajectory_csv:
        config = override(config, {"env": {"trajectory_csv": str(pathlib.Path(trajectory_csv).resolve())}})
    return config


def pd_controllers(runs: list[RunAgent], labels: list[str], config: Config, tag: str = "") -> tuple[dict, dict]:
    """({PD name: gains}, {RL label: its tuned PD's name}): one tuned PD per distinct gains, and the default PD.

    tag (e.g. " [C2]") names the PDs of one condition group where runs are tested under different conditions.
    """
    shared = len({tuple(r.tuned_gains.tolist()) for r in runs}) == 1
    tuned_of = {label: PD_TUNED + tag if shared else f"{PD_TUNED} ({label}){tag}" for label in labels}
    gains = {tuned_of[label]: run.tuned_gains for run, label in zip(runs, labels)}
    gains[PD_DEFAULT + tag] = np.array([config.pd.kp, config.pd.kd], np.float32)
    return gains, tuned_of


def classical_rows(pd_gains: dict, tuned: dict, scenario: str, config: Config) -> dict[str, np.ndarray]:
    """{name: gains (3,)} of a scenario: the runs' tuned PDs, the default PD and the widened-grid baselines."""
    rows = {name: np.array([g[0], g[1], 0.0], np.float32) for name, g in pd_gains.items()}
    rows.update({k: v for k, v in baseline_rows(tuned, scenario, (config.pd.kp, config.pd.kd)).items() if k not in rows})
    return rows


def network_groups(runs: list[RunAgent]) -> list[list[int]]:
    """Run indices grouped by actor network (selection.actor_network: one compiled tracer each)."""
    groups: dict[tuple, list[int]] = {}
    for index, run in enumerate(runs):
        groups.setdefault(actor_network(run.config), []).append(index)
    return list(groups.values())


def run_baselines(runs: list[RunAgent], env: TrackingEnv, config: Config, scenarios, out_dir: pathlib.Path) -> dict:
    """The tuned baselines: the first run's baselines.json where it fits this config and scenarios, else tuned into out_dir."""
    cached = runs[0].run_dir / "baselines.json"
    wanted = fingerprint(config, tuple(BASELINE_SCENARIOS) + tuple(scenarios))
    fits = cached.is_file() and ckpt.read_json(cached).get("fingerprint") == wanted
    path = cached if fits else out_dir / "baselines.json"
    return load_or_tune_baselines(env, config, path, scenarios, log=print)


def save_traces(path: pathlib.Path, names: list[str], traces: list[Trace], dt_s: float) -> None:
    """Saves one scenario's Traces, stacked over controllers (C, T, N, ...), with their names."""
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {field.name: np.stack([np.asarray(getattr(t, field.name)) for t in traces])
              for field in dataclasses.fields(Trace) if getattr(traces[0], field.name) is not None}
    np.savez_compressed(path, controllers=np.asarray(names), dt_s=np.float32(dt_s), **arrays)


def check_evaluation_fits(run_dirs, out_dir: pathlib.Path, episodes: int | None, scenarios: int) -> None:
    """Refuses, before any agent is selected or episode flown, an output folder that cannot be written and an
    evaluation whose traces would not fit in memory (uavjax/memory.py)."""
    cli.writable_folder(out_dir, "--out")
    config = RunDir(run_dirs[0]).config
    episodes = config.eval.episodes if episodes is None else int(episodes)
    check_memory(evaluation_parts(config, episodes, len(run_dirs) + CLASSICAL_CONTROLLERS, scenarios), "the evaluation")


def evaluate(run_dirs, out_dir: pathlib.Path, episodes: int | None = None, scenarios=TEST_SCENARIOS,
             trajectory_csv: str | None = None, video: bool = True, video_renderer: str = "auto",
             given_conditions: dict | None = None, conditions_source: str = cond.OWN, transfer_variants=()) -> dict:
    """Evaluates the runs' chosen agents and the PDs; writes the results, figures and video to out_dir.

    Each run is tested under its own training conditions (disturbance, randomisation), with its PDs
    under the same, unless given_conditions (conditions.explicit) applies one set to every run.
    transfer_variants: vehicle variants each run's agent, tuned PD and PD+FF also fly behind (transfer.transfer).
    """
    out_dir = pathlib.Path(out_dir)
    scenarios = tuple(scenarios)
    if trajectory_csv and "csv" not in scenarios:
        scenarios += ("csv",)
    if "csv" in scenarios and not trajectory_csv:
        raise ConfigError("scenario 'csv' needs --trajectory CSV")
    check_evaluation_fits(run_dirs, out_dir, episodes, len(scenarios))
    for run_dir in run_dirs:
        warn_if_unfinished(RunDir(run_dir))
    runs = [load_run_agent(pathlib.Path(d)) for d in run_dirs]
    labels = unique_labels(runs)
    config = evaluation_config(runs, trajectory_csv)
    env = make_env(config)
    episodes = config.eval.episodes if episodes is None else int(episodes)
    check_episode_batch("--episodes", episodes, config.env)
    out_dir.mkdir(parents=True, exist_ok=True)
    tuned = run_baselines(runs, env, config, scenarios, out_dir)
    condition_groups = cond.groups([r.config for r in runs], given_conditions)
    plan = []  # per condition group: (group, tag, its PDs {name: gains}, its members, their network groups)
    pd_names, default_of = {}, {}
    for group in condition_groups:
        members = list(group.members)
        tag = f" [{group.name}]" if group.name else ""
        pd_gains, tuned_of = pd_controllers([runs[i] for i in members], [labels[i] for i in members], config, tag)
        pd_names.update(tuned_of)
        default_of.update({labels[i]: PD_DEFAULT + tag for i in members})
        plan.append((group, tag, pd_gains, members, network_groups([runs[i] for i in members])))

    start = time.time()
    results, comparison, gains_used = {}, {}, {}
    for scenario in scenarios:
        keys = episode_keys(config, "test", scenario, episodes)
        base = env.make_params(scenario_weights={scenario: 1.0})
        traces, classical, model_based = {}, {}, []
        for group, tag, pd_gains, members, by_network in plan:
            # the classical rows of this condition group (baselines tuned on the nominal plant, flown under it)
            group_rows = {name if name.endswith(tag) else name + tag: gains
                          for name, gains in classical_rows(pd_gains, tuned, scenario, config).items()}
            classical.update(group_rows)
            params = cond.apply(base, group.conditions)
            for index, local in enumerate(by_network):
                flown = [members[i] for i in local]
                traces.update(fly(env, runs[flown[0]].config, scenario, {labels[i]: runs[i].actor for i in flown},
                                  group_rows if index == 0 else {}, keys, params))
            if config.mpc.enabled:  # MPC and oracle MPC beside the classical rows (evaluation/mpc.py)
                flown_mpc = {name + tag: trace for name, trace in fly_mpc(env, config, keys, params).items()}
                traces.update(flown_mpc)
                model_based += list(flown_mpc)
        names = list(traces)
        save_traces(out_dir / "traces" / f"{scenario}.npz", names, list(traces.values()), env.dt)
        rows = {name: controller_summary(trace, config.env.tolerance, env.dt) for name, trace in traces.items()}
        for label in labels:
            rows[label]["error_reduction_percent"] = {
                pd: error_reductions(rows[label], rows[pd]) for pd in (pd_names[label], default_of[label])}
        results[scenario] = rows
        comparison[scenario] = {"traces": traces, "keys": keys, "rl": labels,
                                "classical": list(classical) + model_based}
        gains_used[scenario] = {name: g.tolist() for name, g in classical.items()}
    summary = summarise(comparison, config, env.dt)
    for scenario in scenarios:
        summary[scenario]["at_edge"] = at_edge_notes(tuned, scenario)
    seconds = time.time() - start
    group_of = {labels[i]: g.name for g in condition_groups for i in g.members}
    conditions_record = {
        "source": conditions_source,
        "description": ("each run under its own training conditions" if given_conditions is None else
                        f"given explicitly ({conditions_source}) for every run"),
        "groups": [{"name": g.name, "runs": [labels[i] for i in g.members], "summary": cond.summary(g.conditions),
                    "conditions": g.conditions} for g in condition_groups],
    }

    transfers = {label: transfer_module.transfer(
        env, run.config, {label: run.actor},
        transfer_module.classical_rows(run.tuned_gains, tuned["ff"]["average"]["gains"]), transfer_variants,
        scenarios, episodes) for run, label in zip(runs, labels)} if transfer_variants else {}

    grid = np.linspace(-1.0, 1.0, SURFACE_POINTS, dtype=np.float32)
    surfaces = []
    for run, label in zip(runs, labels):
        count = len(run.pool_info)
        shown = np.unique(np.linspace(0, count - 1, min(EVOLUTION_AGENTS, count)).round().astype(int))
        selected = jax.tree.map(lambda x: np.asarray(x)[np.append(shown, run.chosen)], run.pool)
        actions = np.asarray(policy_surfaces(actor_policy_for(run.config, env), selected, grid, grid))
        path = out_dir / "surfaces" / f"{file_name(label)}.npz"
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, offsets_y=grid, offsets_z=grid, chosen_actions=actions[-1],
                            pool_actions=actions[:-1], pool_agents=shown, chosen=np.int64(run.chosen),
                            pool_epochs=np.asarray([run.pool_info[i]["epoch"] for i in shown]))
        surfaces.append({"label": label, "stem": file_name(label), "file": str(path.relative_to(out_dir))})

    evaluation = {
        "runs": [{"run_dir": str(r.run_dir), "label": label, "chosen": r.chosen, "chosen_info": r.chosen_info,
                  "tuned_gains": r.tuned_gains.tolist(), "pd_tuned": pd_names[label], "pd_default": default_of[label],
                  "conditions": group_of[label]} for r, label in zip(runs, labels)],
        "conditions": conditions_record,
        "controllers": names,
        "rl_controllers": labels,
        "pd_controllers": [n for n in names if n not in labels],
        "classical_gains": gains_used,
        "baseline_tuning": {k: tuned[k] for k in ("scenarios", "episodes", "axes", "extensions", "points")},
        "comparison": summary,
        "default_gains": [config.pd.kp, config.pd.kd],
        "scenarios": list(scenarios),
        "episodes": episodes,
        "seed": config.eval.seed,
        "dt_s": env.dt,
        "episode_steps": env.episode_steps,
        "tolerance": config.env.tolerance,
        "standoff_m": config.env.standoff_m,
        "trajectory_csv": config.env.trajectory_csv,
        "failed_error": FAILED_ERROR,
        "seconds": seconds,
        "results": results,
        "traces": {s: f"traces/{s}.npz" for s in scenarios},
        "surfaces": surfaces,
        **({"transfer": transfers} if transfers else {}),
    }
    ckpt.write_json(out_dir / "evaluation.json", evaluation)
    return write_figures_and_report(out_dir, evaluation, env.quad.mj_model if video else None, video_renderer)


def write_figures_and_report(out_dir: pathlib.Path, evaluation: dict, model=None, video_renderer: str = "auto") -> dict:
    """Figures, the episode video (where a MuJoCo model is given) and evaluation.md from the saved results."""
    out_dir = pathlib.Path(out_dir)
    evaluation["figures"] = [str(p.relative_to(out_dir)) for p in plots.make_figures(out_dir)]
    evaluation.pop("video", None)
    if model is not None:
        scenarios, first = evaluation["scenarios"], evaluation["runs"][0]
        scenario = VIDEO_SCENARIO if VIDEO_SCENARIO in scenarios else scenarios[0]
        with np.load(out_dir / evaluation["traces"][scenario]) as data:
            episode = {k: data[k] for k in data.files}
        path, renderer = video_module.render_episode(
            out_dir / f"episode_{scenario}.gif", episode, (first["label"], first["pd_tuned"]),
            evaluation["standoff_m"], model=model, renderer=video_renderer)
        evaluation["video"] = {"file": str(path.relative_to(out_dir)), "renderer": renderer, "scenario": scenario}
    ckpt.write_json(out_dir / "evaluation.json", evaluation)
    (out_dir / "evaluation.md").write_text(markdown_report(evaluation))
    return evaluation


# ----------------------------------------------------------------------------- report


def conditions_line(evaluation: dict) -> str:
    """How the runs were tested, one line: own training conditions (per group) or explicit ones."""
    record = evaluation.get("conditions")
    if record is None:  # evaluations written before conditions were recorded
        return "not recorded"
    groups = "; ".join((f"{g['name']} ({', '.join(g['runs'])}): " if g["name"] else "") + g["summary"]
                       for g in record["groups"])
    return f"{record['description']}: {groups}"


def markdown_report(evaluation: dict) -> str:
    """evaluation.md: per scenario, a per-axis error table and an outcome table."""
    runs = ", ".join(f"{r['label']} = agent {r['chosen']} (epoch {r['chosen_info'].get('epoch')}) of {r['run_dir']}"
                     for r in evaluation["runs"])
    gains = "; ".join(f"{r['pd_tuned']}: kp={r['tuned_gains'][0]:g}, kd={r['tuned_gains'][1]:g}"
                      for r in evaluation["runs"])
    lines = [
        "# Evaluation: chosen agents vs PD", "",
        f"Agents: {runs}.  ", f"{gains}; {PD_DEFAULT}: kp={evaluation['default_gains'][0]:g}, "
                              f"kd={evaluation['default_gains'][1]:g}.  ",
        f"{evaluation['episodes']} episodes per scenario (seed {evaluation['seed']}, the same for every controller), "
        f"{evaluation['episode_steps']} steps of {evaluation['dt_s']:.3f} s. |error| in normalized image units "
        f"(1 = image edge); steps after a failure count as {evaluation['failed_error']:g}. "
        f"Reduction = 100 (PD - RL) / PD of the mean |error|.  ",
        f"Conditions: {conditions_line(evaluation)}.", "",
    ]
    pd_names = list(dict.fromkeys(pd for rows in evaluation["results"].values() for m in rows.values()
                                  for pd in m.get("error_reduction_percent", {})))  # the reductions' references
    if evaluation.get("comparison"):
        comparison = evaluation["comparison"]
        lines += ["## All controllers: mean image error", ""] + markdown.comparison_table(comparison) + [
            "", "## All controllers: steady-phase error (mean error after arrival)", ""]
        lines += markdown.comparison_table(comparison, "steady_error") + ["", markdown.COMPARISON_NOTE]
        notes = [f"{scenario}: {name} still on the grid's edge ({', '.join(edges)})"
                 for scenario, entry in comparison.items() for name, edges in entry.get("at_edge", {}).items()]
        tuning = evaluation["baseline_tuning"]
        lines += [f"Baselines tuned on {tuning['episodes']} tuning episodes per scenario (never the test episodes), "
                  f"grid {tuning['axes']} after extensions {tuning['extensions'] or 'none'}."] + [
                  f"Note: {n}." for n in notes] + [""]
    for scenario in evaluation["scenarios"]:
        rows = evaluation["results"][scenario]
        lines += [f"## {scenario}", "", markdown.row(["controller", "axis"] + list(STATISTICS)),
                  markdown.row(["---"] * (2 + len(STATISTICS)))]
        for name in evaluation["controllers"]:
            for axis in ("y", "z"):
                stats = rows[name][f"error_{axis}"]
                lines.append(markdown.row([name, axis] + [f"{stats[s]:.4f}" for s in STATISTICS]))
        lines += ["", markdown.row(["controller", "mean error", "arrival s", "arrived %", "hold %", "failure %"]
                           + [f"reduction vs {pd} %" for pd in pd_names]),
                  markdown.row(["---"] * (6 + len(pd_names)))]
        for name in evaluation["controllers"]:
            m = rows[name]
            reductions = m.get("error_reduction_percent", {})
            lines.append(markdown.row([name, f"{m['image_error']['mean']:.4f}", f"{m['arrival_time_s']:.2f}",
                               f"{100 * m['arrived_fraction']:.0f}", f"{m['hold_percent']:.1f}",
                               f"{100 * m['failure_rate']:.0f}"]
                              + [f"{reductions[pd]['image_error']:+.1f}" if pd in reductions else "" for pd in pd_names]))
        lines.append("")
    for label, report in evaluation.get("transfer", {}).items():
        lines += [f"## Transfer across vehicles: {label}", "",
                  f"{report['episodes']} test episodes per variant and scenario, nominal conditions; "
                  f"{transfer_module.MARGIN_NOTE}", "", transfer_module.variant_table(report), "",
                  transfer_module.table(report), ""]
    if evaluation.get("figures"):
        lines += ["## Figures", ""] + [f"![{f}]({f})" for f in evaluation["figures"]] + [""]
    if evaluation.get("video"):
        v = evaluation["video"]
        lines += [f"Episode of the {v['scenario']} scenario ({v['renderer']}): ![episode]({v['file']})", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    """CLI entry point."""
    if not jax.config.jax_compilation_cache_dir:  # keep a cache the caller (e.g. the tests) already chose
        enable_compilation_cache()
    parser = cli.Parser("python -m uavjax.evaluate", __doc__)
    parser.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    parser.add_argument("--episodes", type=int, help="test episodes per scenario (default eval.episodes)")
    parser.add_argument("--out", help="output folder (default RUN_DIR/evaluation for one run, else ./evaluation)")
    parser.add_argument("--scenarios", default=",".join(TEST_SCENARIOS), help="comma-separated test scenarios")
    parser.add_argument("--trajectory", metavar="CSV", help="(t, y, z) waypoints: adds the 'csv' scenario")
    parser.add_argument("--no-video", action="store_true", help="skip the episode video")
    parser.add_argument("--conditions", default=cond.OWN, metavar="own|nominal|FILE",
                        help="test conditions: each run's own training disturbance and randomisation (default), "
                             "none (nominal), or a TOML/JSON file of those sections for every run")
    parser.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE",
                        help="disturbance./randomization. overrides of explicit conditions (base: nominal or FILE)")
    parser.add_argument("--transfer", nargs="?", const=",".join(VARIANTS), default="", metavar="VARIANTS",
                        help="also fly behind vehicle variants (comma-separated; default: all of "
                             "uavjax/env/variants.py)")
    return cli.run(parser, _evaluate_cli, argv)


def _evaluate_cli(args) -> int:
    """The CLI's work on parsed arguments."""
    out = pathlib.Path(args.out) if args.out else (
        pathlib.Path(args.run_dirs[0]) / "evaluation" if len(args.run_dirs) == 1 else pathlib.Path("evaluation"))
    scenarios = tuple(s.strip() for s in args.scenarios.split(",") if s.strip())
    if args.episodes is not None and args.episodes < 1:
        raise ConfigError(f"--episodes must be positive, got {args.episodes}")
    from uavjax.config import SCENARIOS

    unknown = [s for s in scenarios if s not in SCENARIOS]
    if unknown:
        raise ConfigError(f"unknown scenario(s) {', '.join(unknown)} (known: {', '.join(SCENARIOS)})")
    if args.conditions == cond.OWN and args.set:
        raise ConfigError("--set gives explicit conditions: add --conditions nominal (or a FILE) as their base")
    given = None if args.conditions == cond.OWN else cond.explicit(args.conditions, args.set)
    try:
        variants = variant_names(args.transfer)
    except ValueError as error:
        raise ConfigError(f"--transfer: {error}") from None
    evaluation = evaluate(args.run_dirs, out, args.episodes, scenarios, args.trajectory, not args.no_video,
                          given_conditions=given, conditions_source=args.conditions, transfer_variants=variants)
    print(f"conditions: {conditions_line(evaluation)}")
    print(f"{len(evaluation['controllers'])} controllers x {len(evaluation['scenarios'])} scenarios x "
          f"{evaluation['episodes']} episodes in {evaluation['seconds']:.1f} s")
    print(f"{'scenario':9s} {'controller':22s} {'mean err':>9s} {'rms y':>7s} {'rms z':>7s} {'arrival s':>9s} "
          f"{'hold %':>7s} {'failed':>6s}")
    for scenario, rows in evaluation["results"].items():
        for name, m in rows.items():
            print(f"{scenario:9s} {name[:22]:22s} {m['image_error']['mean']:9.4f} {m['error_y']['rms']:7.4f} "
                  f"{m['error_z']['rms']:7.4f} {m['arrival_time_s']:9.2f} {m['hold_percent']:7.1f} "
                  f"{m['failure_rate']:6.2f}")
    for metric in ("mean_error", "steady_error"):
        print(f"{metric.replace('_', ' ')} per scenario:")
        print("\n".join(markdown.comparison_table(evaluation["comparison"], metric)))
    print(markdown.COMPARISON_NOTE)
    for label, report in evaluation.get("transfer", {}).items():
        print(f"transfer across vehicles, {label} ({report['episodes']} episodes per cell; "
              f"{transfer_module.MARGIN_NOTE}):")
        print(transfer_module.variant_table(report))
        print(transfer_module.table(report))
    print(f"wrote {out}/evaluation.json, evaluation.md and {len(evaluation.get('figures', []))} figures"
          + (f", video {evaluation['video']['file']} ({evaluation['video']['renderer']})" if "video" in evaluation else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
