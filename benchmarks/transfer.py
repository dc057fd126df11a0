"""Transfer check: the exported policy, the tuned PD and PD+FF behind flight stacks and plants they were not trained with.

    python benchmarks/transfer.py RUN_DIR                       # every variant x scenario, 16 episodes each
    python benchmarks/transfer.py RUN_DIR --episodes 4 --variant nominal --variant no_tilt_cap

Flies RUN_DIR/export/policy.npz (exported first where missing: selection's agent), the PD with
the run's tuned gains (RUN_DIR/pd.json) and the PD+FF tuned on the scenarios' average (the training
table's "PD+FF avg", RUN_DIR/baselines.json; else the prior's gains, RUN_DIR/prior.json; left out
where neither exists) on the plain MuJoCo C engine (uavjax.fly_c_engine: the
same observation, target paths, episode rules and metrics as the JAX env; no JAX needed to fly),
the same episodes (starts and targets drawn with numpy, --seed) for every controller, behind each
variant of the flight stack / plant:

    nominal              what the policy was trained behind
    no_tilt_cap          flight.max_command_tilt_deg 30 -> 89 (the velocity loop's tilt limit gone)
    no_caps              no tilt cap and flight.max_accel_m_s2 5 -> 50
    slow_attitude        flight.attitude_gain halved (a slower attitude loop)
    double_motor_lag     the MJCF's motor time constants doubled (the flight stack does not know)
    latency_1, latency_2 the flight stack flies the command of 1 or 2 policy steps ago

Prints a markdown table per scenario: mean image error (the evaluation's metric, a failed
episode's remaining steps count 2) and crash counts (left the flight volume, flipped past
env.flip_tilt_deg or diverged) of N episodes; failures also count lost targets where
env.lost_terminates. Per cell also the fraction of live steps at a saturated command (|action| >
0.95), and per controller on the nominal flights its gain near the centre ((m/s)/m, the error at
which it commands full scale), saturated fraction and action rate (uavjax.evaluation.command_gain). --json writes every number.
"""

from __future__ import annotations

import json
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from uavjax import cli  # noqa: E402
from uavjax.config import ConfigError, from_dict, override  # noqa: E402
from uavjax.control.pd import pd_action, pd_ff_action  # noqa: E402
from uavjax.deploy.fly_c_engine import DEFAULT_SCENARIOS, draw_episodes, fly, scenario_ranges  # noqa: E402
from uavjax.deploy.numpy_policy import load_policy  # noqa: E402
from uavjax.env.observation import obs_field, offset_scale_m  # noqa: E402
from uavjax.evaluation.command_gain import SATURATION, command_gain_report  # noqa: E402
from uavjax.sim.model import load_quadrotor  # noqa: E402
from uavjax.training import checkpoint as ckpt  # noqa: E402

# name -> (config overrides, latency steps, motor lag factor)
VARIANTS = {
    "nominal": ([], 0, 1.0),
    "no_tilt_cap": (["flight.max_command_tilt_deg=89"], 0, 1.0),
    "no_caps": (["flight.max_command_tilt_deg=89", "flight.max_accel_m_s2=50"], 0, 1.0),
    "slow_attitude": (["flight.attitude_gain=*0.5"], 0, 1.0),
    "double_motor_lag": ([], 0, 2.0),
    "latency_1": ([], 1, 1.0),
    "latency_2": ([], 2, 1.0),
}


def variant_config(config, changes):
    """The config behind a variant ('*f' multiplies the trained value)."""
    resolved = []
    for change in changes:
        key, value = change.split("=")
        if value.startswith("*"):
            section, name = key.split(".")
            value = str(getattr(getattr(config, section), name) * float(value[1:]))
        resolved.append(f"{key}={value}")
    return override(config, resolved) if resolved else config


def pd_controller(gains):
    """The PD tracker on the observation (numpy), as policy(obs) -> action."""
    gains = np.asarray(gains, np.float64)
    return lambda obs: pd_action(gains, obs_field(obs, "image_offset"), obs_field(obs, "offset_rate"))


def pd_ff_controller(gains):
    """The PD+FF tracker on the observation (numpy), as policy(obs) -> action."""
    gains = np.asarray(gains, np.float64)
    return lambda obs: pd_ff_action(gains, obs_field(obs, "image_offset"), obs_field(obs, "offset_rate"),
                                    obs_field(obs, "target_velocity"))


def pd_ff_gains(run_dir: pathlib.Path):
    """(kp, kd, kff) of the PD+FF tuned on the average (baselines.json), else the prior's (prior.json), else None."""
    baselines, prior = run_dir / "baselines.json", run_dir / "prior.json"
    if baselines.is_file():
        return [float(g) for g in ckpt.read_json(baselines)["tuned"]["ff"]["average"]["gains"]]
    if prior.is_file():
        return [float(g) for g in ckpt.read_json(prior)["gains"]]
    return None


def exported_policy(run_dir: pathlib.Path):
    """RUN_DIR/export/policy.npz, exported first (selection's agent) where missing."""
    path = run_dir / "export" / "policy.npz"
    if not path.is_file():
        from uavjax.deploy.export import export_run  # imports JAX: only needed to export

        export_run(run_dir, onnx=False)
    return load_policy(path)


def transfer(run_dir: pathlib.Path, variants, scenarios, episodes: int, seed: int) -> dict:
    """{agent, gains, results: {variant: {scenario: {controller: {mean_error, failed, crashed, saturated_fraction,
    episodes}}}}, command_gain: {controller: command_gain_report on every nominal flight}}."""
    policy = exported_policy(run_dir)
    config = from_dict(ckpt.read_json(run_dir / "config.json")["config"])
    gains = {"pd_tuned": ckpt.read_json(run_dir / "pd.json")["tuned_gains"], "pd_ff": pd_ff_gains(run_dir)}
    controllers = {"rl": policy, "pd_tuned": pd_controller(gains["pd_tuned"])}
    if gains["pd_ff"] is not None:
        controllers["pd_ff"] = pd_ff_controller(gains["pd_ff"])
    ranges = scenario_ranges(config)
    quad = load_quadrotor(config.env.mjcf_path)
    tan_half_fov = np.tan(np.radians([config.env.camera_hfov_deg, config.env.camera_vfov_deg]) / 2)
    scale_m = offset_scale_m(config.env.standoff_m, np.asarray(quad.camera_offset_m), tan_half_fov)
    nominal = {name: [] for name in controllers}
    results = {}
    for variant in variants:
        changes, latency, lag = VARIANTS[variant]
        flown = variant_config(config, changes)
        results[variant] = {}
        for scenario in scenarios:
            start, targets = draw_episodes(config, scenario, episodes, seed, ranges)
            row = {}
            for name, controller in controllers.items():
                metrics, trace = fly(controller, flown, start, targets, ranges, latency_steps=latency, motor_lag_scale=lag)
                live = trace.alive > 0
                saturated = np.any(np.abs(trace.action) > SATURATION, axis=-1)[live]
                row[name] = {"mean_error": float(np.mean(metrics["mean_error"])), "failed": int(metrics["failed"].sum()),
                             "crashed": int(trace.crashed.sum()), "saturated_fraction": float(saturated.mean()),
                             "episodes": episodes}
                if variant == "nominal":
                    nominal[name].append(trace)
            results[variant][scenario] = row
    command_gain = {name: command_gain_report(controllers[name], np.concatenate([t.obs for t in traces], axis=1),
                                              np.concatenate([t.action for t in traces], axis=1),
                                              np.concatenate([t.alive for t in traces], axis=1), scale_m,
                                              config.env.max_speed_m_s)
                    for name, traces in nominal.items() if traces}
    return {"agent": policy.metadata["source"], "pd_gains": gains["pd_tuned"], "pd_ff_gains": gains["pd_ff"],
            "results": results, "command_gain": command_gain}


LABELS = {"rl": "RL", "pd_tuned": "PD", "pd_ff": "PD+FF"}


def table(report: dict) -> str:
    """Markdown: one row per variant, per scenario each controller's mean error and crashes (RL / PD / PD+FF)."""
    results = report["results"]
    scenarios = list(next(iter(results.values())))
    names = list(next(iter(next(iter(results.values())).values())))
    order = " / ".join(LABELS[n] for n in names)
    head = "| variant | " + " | ".join(f"{s} {order} error (crashes)" for s in scenarios) + " |"
    lines = [head, "|---" * (len(scenarios) + 1) + "|"]
    for variant, per_scenario in results.items():
        cells = [" / ".join(f"{per_scenario[s][n]['mean_error']:.4f} ({per_scenario[s][n]['crashed']})" for n in names)
                 for s in scenarios]
        lines.append(f"| {variant} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def gain_table(report: dict) -> str:
    """Markdown: per controller its gain near the centre, full-scale error and saturated fraction (nominal flights)."""
    lines = ["| controller | gain y, z ((m/s)/m) | full scale at y, z error (cm) | saturated steps | action rate "
             "(mean squared change) | centred steps |", "|---|---|---|---|---|---|"]
    for name, g in report["command_gain"].items():
        gain, full = g["gain_m_s_per_m"], g["full_scale_error_m"]
        lines.append(f"| {LABELS[name]} | {gain[0]:.1f}, {gain[1]:.1f} | {100 * full[0]:.1f}, {100 * full[1]:.1f} | "
                     f"{g['saturated_fraction']:.3f} | {g['action_rate']:.4f} | {g['centred_steps']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    """CLI entry point."""
    parser = cli.Parser("python benchmarks/transfer.py", __doc__)
    parser.add_argument("run_dir")
    parser.add_argument("--episodes", type=int, default=16, help="episodes per scenario and variant (default 16)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variant", action="append", choices=list(VARIANTS), help="repeatable (default: all)")
    parser.add_argument("--scenario", action="append", help=f"repeatable (default: {', '.join(DEFAULT_SCENARIOS)})")
    parser.add_argument("--json", help="write every number here")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    try:
        report = transfer(pathlib.Path(args.run_dir), args.variant or list(VARIANTS),
                          args.scenario or list(DEFAULT_SCENARIOS), args.episodes, args.seed)
    except (ConfigError, ckpt.CheckpointError, OSError, KeyError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    source = report["agent"]
    print(f"transfer of {args.run_dir} agent {source['agent']} vs PD {report['pd_gains']} and PD+FF "
          f"{report['pd_ff_gains']}, {args.episodes} episodes per cell on the MuJoCo C engine "
          f"({time.perf_counter() - start:.0f} s):")
    print(table(report))
    if report["command_gain"]:
        print("\ngain near the centre (|image offset| <= 0.05) and saturation (|action| > 0.95) on the nominal flights:")
        print(gain_table(report))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
