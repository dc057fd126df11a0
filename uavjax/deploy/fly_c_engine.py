"""`python -m uavjax.fly_c_engine POLICY.npz`: fly an exported actor on the plain MuJoCo C engine, no JAX.

The reference loop for an exported policy (uavjax.export): mujoco.MjModel / MjData and mj_step,
with the same flight stack (uavjax/control/flight_stack.py), camera + observation
(uavjax/env/observation.py), target paths (uavjax/env/target_paths.py), episode rules
(uavjax/env/limits.py) and metrics (uavjax/evaluation/tracking_metrics.py) as the JAX env, run on
numpy. Every scenario (fixed, square, circle, blinking, csv with --trajectory): the UAV starts
hovering near the centre, the target's parameters are drawn per episode with numpy from the
env's ranges; disturbances are off. It prints the same tracking metrics as the JAX evaluation
(uavjax/evaluation/rollout.py); tests/test_export.py checks that both agree per scenario on the
same policy and initial states. Options for transfer checks: another MJCF, flight-stack gains
with --set flight.x=v, a vehicle variant (--variant NAME, uavjax/env/variants.py: another
autopilot response, latency or motor lag) or the same randomization leaves held at one value
(--set randomization.velocity_gain_scale=3,3), a motor lag factor and a control latency.

    python -m uavjax.fly_c_engine RUN_DIR/export/policy.npz --episodes 8 --seed 0
    python -m uavjax.fly_c_engine RUN_DIR/export/policy.npz --scenario square --scenario blinking
    python -m uavjax.fly_c_engine RUN_DIR/export/policy.npz --targets "0.5,0.2;-0.4,-0.3" --json out.json
    python -m uavjax.fly_c_engine RUN_DIR/export/policy.npz --variant overshoot_60
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from types import SimpleNamespace

import mujoco
import numpy as np

from uavjax import cli
from uavjax.config import (MAX_SEED, SCENARIOS, Config, ConfigError, RandomizationConfig, episode_steps, from_dict,
                           override, physics_dt, physics_substeps, policy_dt, visible_half_extent_m)
from uavjax.control.flight_stack import (RESPONSE_FACTORS, actuator_controls, make_flight_stack_params,
                                         velocity_command, with_response)
from uavjax.deploy.numpy_policy import load_policy
from uavjax.env.limits import episode_status
from uavjax.env.observation import ACTION_SIZE, build_observation, image_offset, observe, offset_scale_m
from uavjax.env.target_paths import (RANDOM_COMPONENTS, RANGE_FIELDS, TARGET_FIELDS, load_trajectory_csv,
                                     random_path_amplitudes, target_position)
from uavjax.env.variants import VARIANTS, variant_changes
from uavjax.evaluation.tracking_metrics import episode_metrics
from uavjax.sim.model import load_quadrotor

DEFAULT_SCENARIOS = ("fixed", "square", "circle", "blinking", "random")


MAX_EPISODES = 10_000  # C-engine episodes fly one after another in a host loop


def scenario_ranges(config: Config, trajectory=None) -> SimpleNamespace:
    """The env's ScenarioRanges as numpy float32 (trajectory: (t (N,), yz (N, 2)) or None)."""
    times, yz = trajectory if trajectory is not None else (np.array([0.0, 1.0]), np.zeros((2, 2)))
    fields = {name: np.asarray(getattr(config.env, name), np.float32) for name in RANGE_FIELDS}
    return SimpleNamespace(**fields, trajectory_t_s=np.asarray(times, np.float32), trajectory_yz_m=np.asarray(yz, np.float32))


def draw_episodes(config: Config, scenario: str, episodes: int, seed: int, ranges) -> tuple[np.ndarray, SimpleNamespace]:
    """(start_yz (N, 2) world metres, targets with (N, ...) TargetParams fields), drawn with numpy like the env."""
    if scenario not in SCENARIOS:
        raise ConfigError(f"unknown scenario '{scenario}' (known: {', '.join(SCENARIOS)})")
    env = config.env
    rng = np.random.default_rng(seed)
    centre = np.array([0.0, env.hover_height_m])
    start = centre + rng.uniform(-1.0, 1.0, (episodes, 2)) * env.start_jitter_m
    between = lambda r: rng.uniform(r[0], r[1], episodes).astype(np.float32)  # noqa: E731
    targets = SimpleNamespace(
        scenario_id=np.full(episodes, SCENARIOS.index(scenario), np.int32),
        fixed_yz_m=(rng.uniform(-1.0, 1.0, (episodes, 2)) * ranges.fixed_half_range_m).astype(np.float32),
        size_fraction=rng.uniform(0.0, 1.0, episodes).astype(np.float32),
        speed_m_s=between(ranges.target_speed_m_s),
        phase=rng.uniform(0.0, 1.0, episodes).astype(np.float32),
        direction=np.where(rng.uniform(size=episodes) < 0.5, 1.0, -1.0).astype(np.float32),
        blink_period_s=between(ranges.blink_period_s),
        blink_key=rng.integers(0, 2**32, (episodes, 2), dtype=np.uint32),
    )
    shape = (episodes, RANDOM_COMPONENTS, 2)
    frequency = rng.uniform(ranges.random_frequency_hz[0], ranges.random_frequency_hz[1], shape).astype(np.float32)
    weights = rng.uniform(0.1, 1.0, shape).astype(np.float32)
    targets.random_amplitude_m = np.stack([
        random_path_amplitudes(w, f, ranges.random_half_range_m, ranges.random_max_speed_m_s,
                               ranges.random_max_accel_m_s2) for w, f in zip(weights, frequency)]).astype(np.float32)
    targets.random_frequency_hz = frequency
    targets.random_phase = rng.uniform(0.0, 2.0 * np.pi, shape).astype(np.float32)
    return start, targets


def fixed_targets(target_yz_m) -> SimpleNamespace:
    """Targets (N,) of the fixed scenario at given (y, z) offsets from the centre."""
    target_yz_m = np.asarray(target_yz_m, np.float32).reshape(-1, 2)
    count = len(target_yz_m)
    zeros = np.zeros(count, np.float32)
    return SimpleNamespace(scenario_id=np.zeros(count, np.int32), fixed_yz_m=target_yz_m, size_fraction=zeros,
                           speed_m_s=zeros, phase=zeros, direction=zeros + 1, blink_period_s=zeros + 1,
                           blink_key=np.zeros((count, 2), np.uint32),
                           random_amplitude_m=np.zeros((count, RANDOM_COMPONENTS, 2), np.float32),
                           random_frequency_hz=np.ones((count, RANDOM_COMPONENTS, 2), np.float32),
                           random_phase=np.zeros((count, RANDOM_COMPONENTS, 2), np.float32))


def episode_target(targets, index: int) -> SimpleNamespace:
    """One episode's target parameters out of a batch (N, ...)."""
    return SimpleNamespace(**{name: np.asarray(getattr(targets, name))[index] for name in TARGET_FIELDS})


FLOWN_LEAVES = RESPONSE_FACTORS + ("motor_time_constant_scale", "latency_steps")  # randomization the C engine flies


def fixed_vehicle(randomization: RandomizationConfig) -> dict:
    """{leaf: value} of the FLOWN_LEAVES, each range held at one value; ConfigError for a range or another leaf."""
    for name, value in dataclasses.asdict(randomization).items():
        default = getattr(RandomizationConfig(), name)
        if name in FLOWN_LEAVES and value[0] != value[1]:
            raise ConfigError(f"the C engine flies one vehicle: randomization.{name} must be one value (low = high), "
                              f"got {list(value)}")
        if name not in FLOWN_LEAVES and tuple(value) != default:
            raise ConfigError(f"the C engine flies randomization.{', '.join(FLOWN_LEAVES)} only; "
                              f"randomization.{name} must stay {list(default)}")
    return {name: getattr(randomization, name)[0] for name in FLOWN_LEAVES}


def c_vehicle(config: Config, motor_lag_scale: float = 1.0):
    """(quad, flight stack params, latency steps) the C engine flies: the config's plant and flight stack, with its
    fixed vehicle variant (fixed_vehicle) and the motors' time constants times motor_lag_scale too."""
    vehicle = fixed_vehicle(config.randomization)
    quad = load_quadrotor(config.env.mjcf_path, timestep_s=physics_dt(config.env))
    quad.mj_model.actuator_dynprm[:, 0] *= motor_lag_scale * vehicle["motor_time_constant_scale"]
    flight = with_response(make_flight_stack_params(quad, config.flight),
                           **{name: np.float32(vehicle[name]) for name in RESPONSE_FACTORS})
    return quad, flight, int(vehicle["latency_steps"])


def fly_substeps(quad, data, flight, command_yz, substeps: int) -> None:
    """Advances data by `substeps` physics steps under the flight stack, flying the velocity command (y, z) m/s."""
    for _ in range(substeps):
        velocity_cmd = velocity_command(flight, data.qpos[:3], command_yz, np.zeros(()))
        data.ctrl[:] = actuator_controls(flight, data.qpos[3:7], data.qvel[:3], data.qvel[3:6], velocity_cmd)
        mujoco.mj_step(quad.mj_model, data)


def fly_episode(policy, config: Config, quad, flight, start_yz, target, ranges, num_steps: int,
                latency_steps: int = 0) -> dict:
    """One closed-loop episode on the C engine; per-step records (T, ...) as run_episodes makes them.

    The flight stack flies the action of `latency_steps` policy steps ago (zeros before the first).
    """
    env = config.env
    model = quad.mj_model
    data = mujoco.MjData(model)
    data.qpos[:] = [0.0, start_yz[0], start_yz[1], 1.0, 0.0, 0.0, 0.0]
    data.act[:] = quad.hover_act
    data.ctrl[:] = quad.hover_ctrl
    centre = np.array([0.0, env.hover_height_m], np.float32)
    target_at = lambda t: np.concatenate([[env.standoff_m], centre + target_position(t, target, ranges)])  # noqa: E731
    time_s = np.float32(0.0)
    target_world = target_at(time_s)
    data.mocap_pos[quad.target_mocap_id] = target_world
    tan_half_fov = np.tan(np.radians([env.camera_hfov_deg, env.camera_vfov_deg]) / 2)
    look = lambda: image_offset(data.qpos[:3], data.qpos[3:7], quad.camera_offset_m, target_world,  # noqa: E731
                                tan_half_fov, env.camera_stabilized)
    offset, in_view = look()
    zeros2 = np.zeros(2)
    scale_m = offset_scale_m(env.standoff_m, quad.camera_offset_m, tan_half_fov)
    obs = build_observation(offset, zeros2, zeros2, zeros2, zeros2, in_view, env.max_speed_m_s, scale_m)
    seen, velocity_before, lost_s, held_s, alive = offset, zeros2, 0.0, 0.0, 1.0
    queue = [np.zeros(ACTION_SIZE)] * (latency_steps + 1)
    dt, substeps = policy_dt(env), physics_substeps(env)
    records = {k: [] for k in ("obs", "image_offset", "uav_yz_m", "target_yz_m", "action", "alive", "failed",
                               "crashed")}
    for _ in range(num_steps):
        action = np.clip(np.nan_to_num(policy(obs)), -1.0, 1.0)
        records["obs"].append(obs)
        queue = [action] + queue[:-1]
        command = queue[-1] * env.max_speed_m_s
        if alive > 0:  # after termination nothing recorded is used: stop simulating
            fly_substeps(quad, data, flight, command, substeps)
        time_s = np.float32(time_s + dt)  # float32 like the env's clock (the blink jumps fall on the same step)
        target_world = target_at(time_s)
        data.mocap_pos[quad.target_mocap_id] = target_world
        diverged = not (np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel)))
        offset, in_view = look()
        offset, in_view = (zeros2, False) if diverged else (offset, bool(in_view))
        velocity = zeros2 if diverged else data.qvel[1:3].copy()
        obs, seen, _ = observe(seen, velocity_before, offset, in_view, velocity, action, dt, env.max_speed_m_s,
                               scale_m)
        velocity_before = velocity
        status = episode_status(lost_s, held_s, in_view, np.linalg.norm(offset), data.qpos[:3], data.qpos[3:7],
                                diverged, dt, env)
        lost_s, held_s = status.lost_s, status.held_s
        position = np.zeros(3) if diverged else data.qpos[:3]
        for name, value in (("image_offset", offset), ("uav_yz_m", position[1:].copy()),
                            ("target_yz_m", target_world[1:].copy()), ("action", action), ("alive", alive),
                            ("failed", float(status.failed and alive > 0)),
                            ("crashed", float((status.out_of_bounds or status.flipped or diverged) and alive > 0))):
            records[name].append(value)
        alive = alive * (1.0 - float(status.terminated))
    return {k: np.asarray(v) for k, v in records.items()}


def fly(policy, config: Config, start_yz, targets, ranges=None, num_steps: int | None = None, latency_steps: int = 0,
        motor_lag_scale: float = 1.0) -> tuple[dict, SimpleNamespace]:
    """Episodes (N,) on the C engine: (episode_metrics (N,), trace with (T, N, ...) fields, obs the one each
    action was taken on; crashed (N,): left the volume, flipped or diverged).

    targets: TargetParams fields with a leading (N,) axis (draw_episodes, fixed_targets, or the
    JAX env's info["target"]); ranges: the scenario ranges (default: the config's, no trajectory);
    motor_lag_scale multiplies the MJCF's motor time constants (a plant the flight stack does not know);
    the vehicle is the config's with its fixed variant (c_vehicle), latency_steps added to the variant's.
    """
    env = config.env
    quad, flight, variant_latency = c_vehicle(config, motor_lag_scale)
    ranges = scenario_ranges(config) if ranges is None else ranges
    num_steps = episode_steps(env) if num_steps is None else num_steps
    episodes = [fly_episode(policy, config, quad, flight, s, episode_target(targets, i), ranges, num_steps,
                            latency_steps + variant_latency) for i, s in enumerate(start_yz)]
    stacked = {k: np.stack([e[k] for e in episodes], axis=1) for k in episodes[0]}
    trace = SimpleNamespace(**{k: stacked[k] for k in ("obs", "image_offset", "uav_yz_m", "target_yz_m", "action",
                                                       "alive")},
                            failed=np.any(stacked["failed"] > 0, axis=0).astype(np.float32),
                            crashed=np.any(stacked["crashed"] > 0, axis=0).astype(np.float32))
    return episode_metrics(trace, env.tolerance, policy_dt(env)), trace


def policy_config(path, metadata: dict) -> Config:
    """The run config saved in a policy's metadata (ConfigError naming the file where it is missing or refused)."""
    if not isinstance(metadata.get("config"), dict):
        raise ConfigError(f"{path}: metadata has no run config (not written by uavjax.export?)")
    try:
        return from_dict(metadata["config"])
    except ConfigError as error:
        raise ConfigError(f"{path}: metadata's config is refused: {error}") from None


def _parse_targets(text: str) -> np.ndarray:
    try:
        return np.array([[float(v) for v in pair.split(",")] for pair in text.split(";") if pair.strip()]).reshape(-1, 2)
    except ValueError:
        raise ConfigError(f"--targets must be 'y,z;y,z;...' (metres from the centre), got {text!r}") from None


METRIC_NAMES = ("mean_error", "rms_error_y", "rms_error_z", "arrival_time_s", "hold_fraction", "failed")


def main(argv=None) -> int:
    """CLI entry point."""
    parser = cli.Parser("python -m uavjax.fly_c_engine", __doc__)
    parser.add_argument("policy", help="policy.npz written by python -m uavjax.export")
    parser.add_argument("--episodes", type=int, default=8, help="random episodes per scenario (default 8)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenario", action="append", choices=SCENARIOS,
                        help=f"scenario to fly, repeatable (default: {', '.join(DEFAULT_SCENARIOS)}, + csv with --trajectory)")
    parser.add_argument("--trajectory", help="CSV of (t, y, z) waypoints for the csv scenario")
    parser.add_argument("--targets", help="explicit fixed targets 'y,z;y,z' in metres from the centre (UAV starts at the centre)")
    parser.add_argument("--mjcf", help="fly another MJCF than the one the policy was trained on")
    parser.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE",
                        help="config overrides of the flight (e.g. flight.max_command_tilt_deg=60, "
                             "randomization.velocity_gain_scale=3,3)")
    parser.add_argument("--variant", choices=list(VARIANTS),
                        help="fly behind this vehicle variant (uavjax/env/variants.py; before --set)")
    parser.add_argument("--latency-steps", type=int, default=0, help="control latency in policy steps")
    parser.add_argument("--motor-lag-scale", type=float, default=1.0, help="factor on the MJCF motor time constants")
    parser.add_argument("--json", help="write the per-episode metrics to this file")
    return cli.run(parser, _fly_cli, argv)


def _fly_cli(args) -> int:
    """The CLI's work on parsed arguments."""
    if not 1 <= args.episodes <= MAX_EPISODES:
        raise ConfigError(f"--episodes must be in [1, {MAX_EPISODES}] (episodes fly one after another on the host), "
                          f"got {args.episodes}")
    if not 0 <= args.seed <= MAX_SEED:
        raise ConfigError(f"--seed must be in [0, {MAX_SEED}], got {args.seed}")
    if not 0 <= args.latency_steps <= 1000:
        raise ConfigError(f"--latency-steps must be whole policy steps in [0, 1000], got {args.latency_steps}")
    if not (math.isfinite(args.motor_lag_scale) and 0 < args.motor_lag_scale <= 100):
        raise ConfigError(f"--motor-lag-scale must be a factor in (0, 100] on the motor time constants, "
                          f"got {args.motor_lag_scale}")
    if args.json:
        cli.writable_file(args.json, "--json")
    policy = load_policy(args.policy)
    config = dataclasses.replace(policy_config(args.policy, policy.metadata), randomization=RandomizationConfig())
    changes = (([f"env.mjcf_path={args.mjcf}"] if args.mjcf else []) + variant_changes(args.variant or "nominal")
               + list(args.set))
    config = override(config, changes) if changes else config
    trajectory = None
    if args.trajectory:
        trajectory = load_trajectory_csv(args.trajectory, config.env)
    ranges = scenario_ranges(config, trajectory)
    if args.targets:
        offsets = _parse_targets(args.targets)
        limit = visible_half_extent_m(config.env)
        if not (np.all(np.isfinite(offsets)) and np.all(np.abs(offsets) <= limit)) or len(offsets) > MAX_EPISODES:
            raise ConfigError(f"--targets must be at most {MAX_EPISODES} finite offsets with |y| <= {limit[0]:.3g}, "
                              f"|z| <= {limit[1]:.3g} m (visible from inside the flight volume), got {args.targets!r}"[:300])
        runs = {"fixed": (np.broadcast_to(np.array([0.0, config.env.hover_height_m]), (len(offsets), 2)),
                          fixed_targets(offsets))}
    else:
        scenarios = args.scenario or (DEFAULT_SCENARIOS + (("csv",) if trajectory is not None else ()))
        if "csv" in scenarios and trajectory is None:
            raise ConfigError("scenario 'csv' needs --trajectory CSV")
        runs = {s: draw_episodes(config, s, args.episodes, args.seed, ranges) for s in scenarios}
    results = {}
    for scenario, (start, targets) in runs.items():
        metrics, trace = fly(policy, config, start, targets, ranges, latency_steps=args.latency_steps,
                             motor_lag_scale=args.motor_lag_scale)
        results[scenario] = {"start_yz_m": np.asarray(start).tolist(), "target_yz_m": trace.target_yz_m[0].tolist(),
                             **{k: np.asarray(v).tolist() for k, v in metrics.items()}}
    count = len(next(iter(results.values()))["mean_error"])
    print(f"{count} episodes per scenario on the MuJoCo C engine ({config.env.mjcf_path}, "
          f"agent {policy.metadata.get('source', {}).get('agent', '?')}, vehicle {args.variant or 'nominal'}), "
          f"mean over episodes:")
    print(f"{'scenario':>10s} " + " ".join(f"{n:>14s}" for n in METRIC_NAMES))
    for scenario, metrics in results.items():
        print(f"{scenario:>10s} " + " ".join(f"{float(np.mean(metrics[n])):14.4f}" for n in METRIC_NAMES))
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(results["fixed"] if args.targets else results, handle, indent=2)
    finite = all(math.isfinite(float(np.mean(m[n]))) for m in results.values() for n in METRIC_NAMES)
    if not finite:
        print("error: non-finite metrics: the policy or the MJCF does not fly", file=sys.stderr)
    return 0 if finite else 2


if __name__ == "__main__":
    sys.exit(main())
