"""`python -m uavjax.fly_c_engine POLICY.npz`: fly an exported actor on the plain MuJoCo C engine, no JAX.

The reference loop for an exported policy (uavjax.export): mujoco.MjModel / MjData and mj_step,
with the same flight stack (uavjax/control/flight_stack.py), camera + observation
(uavjax/env/observation.py), failure rules (uavjax/env/limits.py) and metrics
(uavjax/evaluation/tracking_metrics.py) as the JAX env, run on numpy. Fixed-target episodes: the UAV starts
hovering near the centre, the target is still (the `fixed` scenario); disturbances are off. It
prints the same tracking metrics as the JAX evaluation (uavjax/evaluation/rollout.py); tests/test_export.py
checks that both agree on the same policy and initial states.

    python -m uavjax.fly_c_engine RUN_DIR/export/policy.npz --episodes 8 --seed 0
    python -m uavjax.fly_c_engine RUN_DIR/export/policy.npz --targets "0.5,0.2;-0.4,-0.3" --json out.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from types import SimpleNamespace

import mujoco
import numpy as np

from uavjax.config import (Config, ConfigError, episode_steps, from_dict, override, physics_dt, physics_substeps,
                           policy_dt)
from uavjax.control.flight_stack import actuator_controls, make_flight_stack_params, velocity_command
from uavjax.env.limits import failures
from uavjax.env.observation import build_observation, image_offset, observe, offset_scale_m
from uavjax.deploy.numpy_policy import load_policy
from uavjax.sim.model import ModelError, load_quadrotor
from uavjax.evaluation.tracking_metrics import episode_metrics


def fixed_episode_starts(config: Config, episodes: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(start_yz (N, 2), target_yz (N, 2)) world metres, drawn as the env's fixed scenario draws them."""
    env = config.env
    rng = np.random.default_rng(seed)
    centre = np.array([0.0, env.hover_height_m])
    start = centre + rng.uniform(-1.0, 1.0, (episodes, 2)) * env.start_jitter_m
    target = centre + rng.uniform(-1.0, 1.0, (episodes, 2)) * np.asarray(env.fixed_half_range_m)
    return start, target


def fly_episode(policy, config: Config, quad, flight, start_yz, target_yz, num_steps: int) -> dict:
    """One closed-loop episode on the C engine; per-step records (T, ...) as run_episodes makes them."""
    env = config.env
    model = quad.mj_model
    data = mujoco.MjData(model)
    data.qpos[:] = [0.0, start_yz[0], start_yz[1], 1.0, 0.0, 0.0, 0.0]
    data.act[:] = quad.hover_act
    data.ctrl[:] = quad.hover_ctrl
    target = np.array([env.standoff_m, target_yz[0], target_yz[1]])
    data.mocap_pos[quad.target_mocap_id] = target
    tan_half_fov = np.tan(np.radians([env.camera_hfov_deg, env.camera_vfov_deg]) / 2)
    look = lambda: image_offset(data.qpos[:3], data.qpos[3:7], quad.camera_offset_m, target, tan_half_fov,  # noqa: E731
                                env.camera_stabilized)
    offset, in_view = look()
    zeros2 = np.zeros(2)
    scale_m = offset_scale_m(env.standoff_m, quad.camera_offset_m, tan_half_fov)
    obs = build_observation(offset, zeros2, zeros2, zeros2, zeros2, in_view, env.max_speed_m_s, scale_m)
    seen, velocity_before, lost_s, held_s, alive = offset, zeros2, 0.0, 0.0, 1.0
    dt, substeps = policy_dt(env), physics_substeps(env)
    records = {k: [] for k in ("image_offset", "uav_yz_m", "action", "alive", "failed")}
    for _ in range(num_steps):
        action = np.clip(np.nan_to_num(policy(obs)), -1.0, 1.0)
        command = action * env.max_speed_m_s
        if alive > 0:  # after termination nothing recorded is used: stop simulating
            for _ in range(substeps):
                velocity_cmd = velocity_command(flight, data.qpos[:3], command, np.zeros(()))
                data.ctrl[:] = actuator_controls(flight, data.qpos[3:7], data.qvel[:3], data.qvel[3:6], velocity_cmd)
                mujoco.mj_step(model, data)
        diverged = not (np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel)))
        offset, in_view = look()
        offset, in_view = (zeros2, False) if diverged else (offset, bool(in_view))
        velocity = zeros2 if diverged else data.qvel[1:3].copy()
        obs, seen, _ = observe(seen, velocity_before, offset, in_view, velocity, action, dt, env.max_speed_m_s,
                               scale_m)
        velocity_before = velocity
        lost_s = 0.0 if in_view else lost_s + dt
        held_s = held_s + dt if np.linalg.norm(offset) < env.tolerance else 0.0
        position = np.zeros(3) if diverged else data.qpos[:3]
        lost, out_of_bounds, flipped = failures(position, data.qpos[3:7] if not diverged else np.array([1.0, 0, 0, 0]),
                                                lost_s, env)
        failed = bool(lost or out_of_bounds or flipped or diverged)
        terminated = failed or (held_s >= env.hold_seconds and env.end_on_hold)
        for name, value in (("image_offset", offset), ("uav_yz_m", position[1:].copy()), ("action", action),
                            ("alive", alive), ("failed", float(failed and alive > 0))):
            records[name].append(value)
        alive = alive * (1.0 - float(terminated))
    return {k: np.asarray(v) for k, v in records.items()}


def fly(policy, config: Config, start_yz, target_yz, num_steps: int | None = None) -> tuple[dict, SimpleNamespace]:
    """Fixed-target episodes (N,) on the C engine: (episode_metrics (N,), trace with (T, N, ...) fields)."""
    env = config.env
    quad = load_quadrotor(env.mjcf_path, timestep_s=physics_dt(env))
    flight = make_flight_stack_params(quad, config.flight)
    num_steps = episode_steps(env) if num_steps is None else num_steps
    episodes = [fly_episode(policy, config, quad, flight, s, t, num_steps) for s, t in zip(start_yz, target_yz)]
    stacked = {k: np.stack([e[k] for e in episodes], axis=1) for k in episodes[0]}
    trace = SimpleNamespace(
        image_offset=stacked["image_offset"], uav_yz_m=stacked["uav_yz_m"], action=stacked["action"],
        target_yz_m=np.broadcast_to(np.asarray(target_yz)[None], stacked["uav_yz_m"].shape),
        alive=stacked["alive"], failed=np.any(stacked["failed"] > 0, axis=0).astype(np.float32))
    return episode_metrics(trace, env.tolerance, policy_dt(env)), trace


def _parse_targets(text: str) -> np.ndarray:
    try:
        return np.array([[float(v) for v in pair.split(",")] for pair in text.split(";") if pair.strip()]).reshape(-1, 2)
    except ValueError:
        raise ConfigError(f"--targets must be 'y,z;y,z;...' (metres from the centre), got {text!r}") from None


def main(argv=None) -> int:
    """CLI entry point."""
    parser = argparse.ArgumentParser(prog="python -m uavjax.fly_c_engine", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("policy", help="policy.npz written by python -m uavjax.export")
    parser.add_argument("--episodes", type=int, default=8, help="random fixed-target episodes (default 8)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--targets", help="explicit targets 'y,z;y,z' in metres from the centre (UAV starts at the centre)")
    parser.add_argument("--mjcf", help="fly another MJCF than the one the policy was trained on")
    parser.add_argument("--json", help="write the per-episode metrics to this file")
    args = parser.parse_args(argv)
    try:
        policy = load_policy(args.policy)
        config = from_dict(policy.metadata["config"])
        if args.mjcf:
            config = override(config, [f"env.mjcf_path={args.mjcf}"])
        if args.targets:
            target = np.array([0.0, config.env.hover_height_m]) + _parse_targets(args.targets)
            start = np.broadcast_to(np.array([0.0, config.env.hover_height_m]), target.shape)
        else:
            start, target = fixed_episode_starts(config, args.episodes, args.seed)
        metrics, _ = fly(policy, config, start, target)
    except (ConfigError, ModelError, OSError, KeyError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    names = ("mean_error", "rms_error_y", "rms_error_z", "arrival_time_s", "hold_fraction", "failed")
    print(f"{len(start)} fixed-target episodes on the MuJoCo C engine ({config.env.mjcf_path}, "
          f"agent {policy.metadata['source']['agent']}, {policy.metadata['source']['how']}):")
    print(" ".join(f"{n:>14s}" for n in names))
    print(" ".join(f"{float(np.mean(metrics[n])):14.4f}" for n in names) + "   (mean over episodes)")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump({"start_yz_m": np.asarray(start).tolist(), "target_yz_m": np.asarray(target).tolist(),
                       **{k: np.asarray(v).tolist() for k, v in metrics.items()}}, handle, indent=2)
    return 0 if all(math.isfinite(float(np.mean(metrics[n]))) for n in names) else 1


if __name__ == "__main__":
    sys.exit(main())
