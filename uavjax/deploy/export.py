"""`python -m uavjax.export RUN_DIR`: the run's chosen actor as standalone files.

Which actor: the one selection.json chose (`python -m uavjax.select RUN_DIR`, run first where it
is missing), or any pool index with --agent. Writes to RUN_DIR/export/ (or --out):

    policy.npz    plain numpy weights + metadata; forward pass in uavjax/deploy/numpy_policy.py (numpy only)
    policy.onnx   the same MLP as an ONNX graph (MatMul + Add, Relu, Tanh; opset 17), inputs
                  obs (N, OBS_SIZE) float32, outputs action (N, 2) in [-1, 1] and velocity_command_m_s
                  (N, 2) = action * env.max_speed_m_s; needs the `onnx` package (extra `export`)
    policy_from_signals.onnx  the observation assembly and the MLP: one input per observation
                  field's raw signal (e.g. seen_offset (N, 2)), outputs obs too; built from the spec
    policy.json   self-describing: each observation field's signal, formula, units, scale, clip, hold
                  rule and initial value (uavjax/env/observation.py OBS_SPEC); the camera pose on the
                  body (from the MJCF) and field of view; policy rate; action -> velocity command;
                  the flight-stack limits and episode rules it was trained behind; the vehicle response
                  it was trained behind (randomization ranges, velocity step overshoot, ringing period,
                  bandwidth, latency; uavjax/deploy/vehicle_response.py) and its gain near the centre;
                  which agent and why (selection.json); the run's config

Fly the export on the plain C engine with `python -m uavjax.fly_c_engine RUN_DIR/export/policy.npz`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import sys

import jax
import numpy as np

from uavjax import cli
from uavjax.config import ConfigError, from_dict, physics_dt, policy_dt
from uavjax.env.observation import (ACCEL_SCALE_M_S2, ACTION_SIZE, MIN_DEPTH_M, OBS_SIZE, OFFSET_RATE_CLIP,
                                     observation_spec, offset_scale_m)
from uavjax.deploy.numpy_policy import SOFT_CLIP_KNEE, NumpyPolicy
from uavjax.deploy.vehicle_response import trained_response
from uavjax.evaluation.command_gain import centre_gain
from uavjax.evaluation.selection import ensure_selection
from uavjax.sim.model import CAMERA_SITE, load_quadrotor
from uavjax.td3.networks import layer_names
from uavjax.training import checkpoint as ckpt
from uavjax.training.rundir import RunDir
from uavjax.training.run_state import warn_if_unfinished

ONNX_OPSET = 17


def actor_prior(actor_params) -> np.ndarray | None:
    """The residual actor's fixed linear prior (obs_dim, act_dim), or None for a plain actor."""
    prior = actor_params["params"].get("prior")
    return None if prior is None else np.asarray(prior, np.float32)


def actor_layers(actor_params) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(kernels, biases) of a flax Actor's MLP, input layer first, as float32 numpy arrays."""
    mlp = actor_params["params"]["MLP_0"]
    names = layer_names(mlp)
    return ([np.asarray(mlp[n]["kernel"], np.float32) for n in names],
            [np.asarray(mlp[n]["bias"], np.float32) for n in names])


def choose_agent(run_dir: pathlib.Path, pool_size: int, agent: int | None) -> tuple[int, str, dict | None]:
    """(pool index, why, selection.json or None): --agent, else selection's choice (selecting first where missing)."""
    selection = None
    if agent is not None:
        how = "given with --agent"
    else:
        selection = ensure_selection(run_dir)
        agent = int(selection["chosen"])
        how = selection_reason(selection)
    if not 0 <= agent < pool_size:
        raise ckpt.CheckpointError(f"{run_dir}: agent {agent} is not in the pool of {pool_size}")
    return agent, how, selection


def selection_reason(selection: dict) -> str:
    """One sentence: which agent selection.json chose and on what."""
    chosen, info = int(selection["chosen"]), selection.get("chosen_info", {})
    rule = selection.get("criterion", "the Pareto front of (arrival time, hold %), then its lowest mean image error")
    scores = selection.get("scores", {})
    numbers = ", ".join(f"{k} {float(scores[k][chosen]):.4g}" for k in ("mean_error", "arrival_time_s", "hold_fraction")
                        if k in scores)
    return (f"chosen by selection.json: agent {chosen} (stage {info.get('stage', '?')}, epoch {info.get('epoch', '?')}) "
            f"of {selection.get('agents', '?')} on {selection.get('episodes', '?')} validation episodes of "
            f"{', '.join(selection.get('scenarios', []))}: {rule}" + (f" ({numbers})" if numbers else ""))


def camera_section(config, quad) -> dict:
    """The camera model: pose on the body (from the MJCF), field of view, projection and in-view rule."""
    env = config.env
    return {
        "position_body_m": [float(v) for v in quad.camera_offset_m],
        "position_source": f"site '{CAMERA_SITE}' of {env.mjcf_path} (body frame)",
        "frame": "x optical axis, y left, z up; aligned with the body axes, or, when stabilized, level "
                 "(roll and pitch removed: a gimbal) and following the body's heading only",
        "stabilized": bool(env.camera_stabilized),
        "hfov_deg": env.camera_hfov_deg, "vfov_deg": env.camera_vfov_deg,
        "tan_half_fov": [math.tan(math.radians(env.camera_hfov_deg) / 2), math.tan(math.radians(env.camera_vfov_deg) / 2)],
        "min_depth_m": MIN_DEPTH_M,
        "formula": "p_cam = uav_position + R_body(quat) @ position_body_m; d = R_cam^T (target - p_cam); "
                   "image_offset = (d_y, d_z) / max(d_x, min_depth_m) / tan_half_fov; R_cam = R_body, or when "
                   "stabilized the yaw-only rotation with heading h = normalize(R_body[0:2, 0]): "
                   "[[h0, -h1, 0], [h1, h0, 0], [0, 0, 1]]",
        "in_view_rule": "d_x > min_depth_m and |image_offset_y| <= 1 and |image_offset_z| <= 1",
    }


SQUASH_FORMULAS = {  # numpy_policy.squash in words, for a re-implementation from policy.json alone
    "tanh": "action = tanh(pre)",
    "soft_clip": f"c = clip(pre, -{SOFT_CLIP_KNEE}, {SOFT_CLIP_KNEE}); "
                 f"action = c + {1 - SOFT_CLIP_KNEE:.1f} * tanh((pre - c) / {1 - SOFT_CLIP_KNEE:.1f})",
}


def command_section(config) -> dict:
    """The action -> velocity command mapping and the flight-stack limits the policy must be flown behind."""
    env, flight = config.env, config.flight
    return {
        "action": {"size": ACTION_SIZE, "range": [-1.0, 1.0], "max_speed_m_s": env.max_speed_m_s,
                   "squash": config.td3.actor_squash, "squash_formula": SQUASH_FORMULAS[config.td3.actor_squash],
                   "meaning": "world velocity command (y, z) = action * max_speed_m_s",
                   "preprocess": "nan -> 0, then clip to [-1, 1]; the clipped action is next step's previous_action",
                   "velocity_command_world_m_s": "(forward_position_gain * (x_start - x), action[0] * max_speed_m_s, "
                                                 "action[1] * max_speed_m_s); yaw held at 0; x_start = 0 (the start "
                                                 "position along the optical axis)",
                   "held_for_s": policy_dt(env)},
        "policy_rate_hz": 1.0 / policy_dt(env), "policy_dt_s": policy_dt(env), "physics_rate_hz": env.physics_rate_hz,
        "flight_stack": {
            "note": "the policy was trained behind this cascade (uavjax/control/flight_stack.py) and must be flown "
                    "behind one whose velocity step response lies inside vehicle_response: a high-gain policy "
                    "relies on a well-damped velocity loop",
            "cascade": "velocity (P, acceleration norm clipped to max_accel_m_s2, tilt clipped to max_command_tilt_deg) -> "
                       "attitude (P, body rate clipped to max_rate_rad_s) -> body rate (P) -> mixer",
            **dataclasses.asdict(flight),
        },
        "episode_rules": {
            "lost_seconds": env.lost_seconds, "lost_terminates": env.lost_terminates,
            "flight_half_extent_m": list(env.flight_half_extent_m), "hover_height_m": env.hover_height_m,
            "standoff_m": env.standoff_m, "flip_tilt_deg": env.flip_tilt_deg,
            "tolerance": env.tolerance, "hold_seconds": env.hold_seconds, "end_on_hold": env.end_on_hold,
            "note": "the policy was trained with these endings: after lost_seconds without a detection the episode "
                    "ended where lost_terminates (so the policy never learned to search: stop it, or hover, then)",
        },
    }


def export_metadata(config_dict: dict, run_dir: pathlib.Path, agent: int, how: str, info: dict, layers,
                    selection: dict | None = None) -> dict:
    """Everything a user of the exported weights needs besides them: policy.json (see the module docstring)."""
    config = from_dict(config_dict)
    quad = load_quadrotor(config.env.mjcf_path, timestep_s=physics_dt(config.env))
    camera = camera_section(config, quad)
    chosen_scores = ({k: float(v[agent]) for k, v in selection.get("scores", {}).items()} if selection else {})
    return {
        "format": "uavjax actor MLP: x -> relu(x @ kernel_i + bias_i) ..., action.squash on the last layer",
        "observation": {
            "size": OBS_SIZE,
            "rule": "field = clip(signal / scale, -clip, clip) (clip null: none); fields concatenated in order; "
                    "non-finite entries -> 0",
            "fields": observation_spec(config),
            "constants": {"offset_scale_m": [float(v) for v in offset_scale_m(
                config.env.standoff_m, np.asarray(quad.camera_offset_m), np.asarray(camera["tan_half_fov"]))],
                "OFFSET_RATE_CLIP": OFFSET_RATE_CLIP, "ACCEL_SCALE_M_S2": ACCEL_SCALE_M_S2},
        },
        "camera": camera,
        **command_section(config),
        "vehicle_response": trained_response(config),
        "layer_sizes": [int(layers[0].shape[0])] + [int(k.shape[1]) for k in layers],
        "agent": {"index": agent, "why": how, "snapshot": info, "selection_scores": chosen_scores},
        "source": {"run_dir": str(run_dir), "agent": agent, "how": how, "snapshot": info},
        "config": config_dict,
    }


def _onnx_observation(fields, helper, numpy_helper):
    """ONNX nodes that assemble obs from one input per field's signal: clip(signal / scale), non-finite -> 0."""
    nodes, initializers, parts = [], [], []
    for field in fields:
        name, x = field["name"], field["signal"]
        if field["scale"] != 1.0:
            initializers.append(numpy_helper.from_array(np.asarray(field["scale"], np.float32), f"{name}_scale"))
            nodes.append(helper.make_node("Div", [x, f"{name}_scale"], [f"{name}_scaled"]))
            x = f"{name}_scaled"
        if field["clip"] is not None:
            for bound, value in (("low", -field["clip"]), ("high", field["clip"])):
                initializers.append(numpy_helper.from_array(np.asarray(value, np.float32), f"{name}_{bound}"))
            nodes.append(helper.make_node("Clip", [x, f"{name}_low", f"{name}_high"], [f"{name}_clipped"]))
            x = f"{name}_clipped"
        parts.append(x)
    initializers.append(numpy_helper.from_array(np.zeros((), np.float32), "zero"))
    nodes += [helper.make_node("Concat", parts, ["obs_raw"], axis=-1),
              helper.make_node("IsNaN", ["obs_raw"], ["obs_nan"]),
              helper.make_node("IsInf", ["obs_raw"], ["obs_inf"]),
              helper.make_node("Or", ["obs_nan", "obs_inf"], ["obs_bad"]),
              helper.make_node("Where", ["obs_bad", "zero", "obs_raw"], ["obs"])]
    return nodes, initializers


def _onnx_squash(kind: str, pre: str, out: str, helper, numpy_helper):
    """ONNX nodes of numpy_policy.squash: Tanh, or soft_clip = c + (1 - knee) tanh((x - c) / (1 - knee)), c = clip(x)."""
    if kind == "tanh":
        return [helper.make_node("Tanh", [pre], [out])], []
    width = 1.0 - SOFT_CLIP_KNEE
    initializers = [numpy_helper.from_array(np.asarray(v, np.float32), name) for name, v in
                    (("knee_low", -SOFT_CLIP_KNEE), ("knee_high", SOFT_CLIP_KNEE), ("knee_width", width))]
    nodes = [helper.make_node("Clip", [pre, "knee_low", "knee_high"], ["squash_inner"]),
             helper.make_node("Sub", [pre, "squash_inner"], ["squash_excess"]),
             helper.make_node("Div", ["squash_excess", "knee_width"], ["squash_scaled"]),
             helper.make_node("Tanh", ["squash_scaled"], ["squash_tanh"]),
             helper.make_node("Mul", ["squash_tanh", "knee_width"], ["squash_knee"]),
             helper.make_node("Add", ["squash_inner", "squash_knee"], [out])]
    return nodes, initializers


def onnx_model(kernels, biases, max_speed_m_s: float, fields=None, metadata: dict | None = None, prior=None,
               squash_kind: str = "tanh"):
    """The actor as an onnx.ModelProto (batch dimension free); with fields (observation_spec) it also builds obs.

    Without fields the input is obs (N, OBS_SIZE); with fields the inputs are the raw signals, one
    (N, size) input per observation field named by its signal, and obs is an output too, so the
    graph follows the observation spec (a new field is a new input).
    """
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    float_tensor = lambda name, size: helper.make_tensor_value_info(name, TensorProto.FLOAT, ["batch", size])  # noqa: E731
    nodes, initializers, x = [], [], "obs"
    if fields is None:
        inputs, outputs = [float_tensor("obs", int(kernels[0].shape[0]))], []
    else:
        nodes, initializers = _onnx_observation(fields, helper, numpy_helper)
        inputs = [float_tensor(f["signal"], f["size"]) for f in fields]
        outputs = [float_tensor("obs", int(kernels[0].shape[0]))]
    for index, (kernel, bias) in enumerate(zip(kernels, biases)):
        initializers += [numpy_helper.from_array(kernel, f"kernel_{index}"), numpy_helper.from_array(bias, f"bias_{index}")]
        nodes += [helper.make_node("MatMul", [x, f"kernel_{index}"], [f"matmul_{index}"]),
                  helper.make_node("Add", [f"matmul_{index}", f"bias_{index}"], [f"pre_{index}"])]
        last = index == len(kernels) - 1
        pre = f"pre_{index}"
        if last and prior is not None:  # residual actor: + obs @ prior before the tanh
            initializers.append(numpy_helper.from_array(prior, "prior"))
            nodes += [helper.make_node("MatMul", ["obs", "prior"], ["prior_out"]),
                      helper.make_node("Add", [pre, "prior_out"], ["pre_with_prior"])]
            pre = "pre_with_prior"
        x = "action" if last else f"hidden_{index}"
        if last:
            squash_nodes, squash_initializers = _onnx_squash(squash_kind, pre, x, helper, numpy_helper)
            nodes += squash_nodes
            initializers += squash_initializers
        else:
            nodes.append(helper.make_node("Relu", [pre], [x]))
    initializers.append(numpy_helper.from_array(np.asarray(max_speed_m_s, np.float32), "max_speed_m_s"))
    nodes.append(helper.make_node("Mul", ["action", "max_speed_m_s"], ["velocity_command_m_s"]))
    action_size = int(kernels[-1].shape[1])
    graph = helper.make_graph(nodes, "uavjax_actor", inputs,
                              [float_tensor("action", action_size), float_tensor("velocity_command_m_s", action_size),
                               *outputs], initializers)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", ONNX_OPSET)], producer_name="uavjax")
    for key, value in (metadata or {}).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, json.dumps(value)
    onnx.checker.check_model(model)
    return model


def export_run(run_dir, out_dir=None, agent: int | None = None, onnx: bool = True) -> dict:
    """Writes policy.npz (+ policy.onnx) and policy.json for one actor of a run; returns {kind: path}."""
    run_dir = pathlib.Path(run_dir)
    out_dir = run_dir / "export" if out_dir is None else pathlib.Path(out_dir)
    run = RunDir(run_dir)
    saved = run.header
    pool, pool_info = run.pool()
    agent, how, selection = choose_agent(run_dir, len(pool_info), agent)
    actor = jax.tree.map(lambda leaf: np.asarray(leaf)[agent], pool)
    (kernels, biases), prior = actor_layers(actor), actor_prior(actor)
    metadata = export_metadata(saved["config"], run_dir, agent, how, pool_info[agent], kernels, selection)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"npz": out_dir / "policy.npz", "json": out_dir / "policy.json"}
    arrays = {f"kernel_{i}": k for i, k in enumerate(kernels)} | {f"bias_{i}": b for i, b in enumerate(biases)}
    arrays |= {} if prior is None else {"prior": prior}
    metadata["format"] += "" if prior is None else "; residual actor: + obs @ prior before the squash (npz 'prior')"
    gain = centre_gain(NumpyPolicy(kernels, biases, metadata, prior),
                       metadata["observation"]["constants"]["offset_scale_m"], metadata["action"]["max_speed_m_s"])
    metadata["vehicle_response"]["policy_gain_near_centre"] = {
        "m_s_per_m": gain, "full_scale_error_m": [metadata["action"]["max_speed_m_s"] / abs(g) for g in gain],
        "note": "d command / d target offset (y, z) at the centred observation at rest, in m/s of command per m of "
                "target motion at the nominal depth; full scale: the error that commands max_speed_m_s at this gain. "
                "Gain times the velocity loop's ringing sets how much latency and overshoot the loop tolerates"}
    np.savez(paths["npz"], metadata=np.asarray(json.dumps(metadata)), **arrays)
    ckpt.write_json(paths["json"], metadata)
    if onnx:
        import onnx as onnx_package

        speed, fields = metadata["action"]["max_speed_m_s"], metadata["observation"]["fields"]
        props = {"observation": metadata["observation"], "action": metadata["action"]}
        kind = metadata["action"]["squash"]
        paths["onnx"] = out_dir / "policy.onnx"
        onnx_package.save(onnx_model(kernels, biases, speed, metadata=props, prior=prior, squash_kind=kind),
                          str(paths["onnx"]))
        paths["onnx_signals"] = out_dir / "policy_from_signals.onnx"
        onnx_package.save(onnx_model(kernels, biases, speed, fields, props, prior, kind), str(paths["onnx_signals"]))
    return {"agent": agent, "how": how, **{k: str(v) for k, v in paths.items()}}


def main(argv=None) -> int:
    """CLI entry point."""
    parser = cli.Parser("python -m uavjax.export", __doc__)
    parser.add_argument("run_dir", metavar="RUN_DIR")
    parser.add_argument("--out", help="output folder (default RUN_DIR/export)")
    parser.add_argument("--agent", type=int, help="pool index to export (default: selection.json's choice, selecting first)")
    parser.add_argument("--no-onnx", action="store_true", help="skip policy.onnx (no onnx package needed)")
    return cli.run(parser, _export_cli, argv)


def _export_cli(args) -> int:
    """The CLI's work on parsed arguments."""
    run = RunDir(args.run_dir)
    cli.writable_folder(args.out or run.file("export"), "--out")
    warn_if_unfinished(run)
    try:
        written = export_run(pathlib.Path(args.run_dir), args.out, args.agent, onnx=not args.no_onnx)
    except ImportError as error:
        raise ConfigError(f"{cli.one_line(error)}; install the extra: pip install 'uavjax[export]' "
                          "(or pass --no-onnx)") from None
    print(f"exported agent {written['agent']} ({written['how']}) of {args.run_dir}:")
    for kind in ("npz", "onnx", "onnx_signals", "json"):
        if kind in written:
            print(f"  {written[kind]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
