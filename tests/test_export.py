"""The micro quadrotor trains (tiny preset); its selected actor exports to numpy, ONNX and a self-describing
policy.json; the observation is rebuilt from policy.json alone; the export flies every scenario on the plain
C engine with the same tracking error as the JAX evaluation.

One tiny run on mjcf/micro_quadrotor.xml per session (tests/_tiny_run.py); its selected agent is
exported once (selection runs first); the JAX evaluation uses select's cached actor evaluator.
The observation re-implementation below uses only numpy and policy.json: it does not import
uavjax.env.observation (nor the flight stack), so the export has to say everything.
"""

import json
import pathlib
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _tiny_run import POOL_SIZE, tiny_run_dir
from uavjax.config import SCENARIOS, override
from uavjax.deploy import export
from uavjax.training.rundir import RunDir, pool_fingerprint, read_metrics
from uavjax.deploy.fly_c_engine import fly
from uavjax.deploy.numpy_policy import load_policy
from uavjax.env.observation import OBS_SIZE
from uavjax.env.tracking import TrackingEnv
from uavjax.env.variants import variant_changes
from uavjax.evaluation import conditions as cond
from uavjax.evaluation.selection import actor_evaluator, actor_policy_for
from uavjax.training import checkpoint as ckpt

MICRO = "mjcf/micro_quadrotor.xml"
EPISODES = 6
# Per-episode mean image error (normalized image units, tolerance band 0.05): C engine (float64) vs
# MJX (float32) with the same policy and initial states.
ERROR_TOLERANCE = 1e-4  # measured: at most 2e-6 over 16 fixed-target episodes (2026-12-13, CPU)
OBS_TOLERANCE = 1e-6
# Signals that are differences over one policy step: the env's float32 offsets carry ~1e-7 of rounding
# (measured: up to 9e-8 against this float64 rebuild), which (x[k] - x[k-1]) / dt at 25 Hz makes 2.2e-6;
# these fields are compared per step, |rebuilt - env| * policy_dt_s <= OBS_TOLERANCE.
PER_STEP_DIFFERENCES = ("seen_offset_rate", "acceleration_yz_m_s2", "target_velocity_estimate_m_s")
CSV_TEXT = "t,y,z\n0,0.0,0.0\n1,0.3,0.1\n2,-0.2,0.25\n3,-0.3,-0.2\n"


@pytest.fixture(scope="module")
def micro_run(tmp_path_factory):
    run_dir = tiny_run_dir(tmp_path_factory, MICRO)
    config = RunDir(run_dir).config
    pool, info = ckpt.load_pool(run_dir)
    written = export.export_run(run_dir, tmp_path_factory.mktemp("export"), onnx=False)
    return run_dir, config, pool, info, written


def test_micro_run_trained_on_the_micro_plant(micro_run):
    run_dir, config, pool, info, written = micro_run
    assert pathlib.Path(config.env.mjcf_path).read_bytes() == pathlib.Path(MICRO).read_bytes()  # the run's copy
    assert len(info) == POOL_SIZE
    records = read_metrics(run_dir)
    assert records and all(np.isfinite(r["image_error"]) and np.isfinite(r["td3/critic_loss"]) for r in records)
    assert TrackingEnv(config).quad.layout == "wrench"


def test_export_selects_and_says_why(micro_run):
    run_dir, _, _, _, written = micro_run
    selection = ckpt.read_json(run_dir / "selection.json")  # written by the export: the run had none
    metadata = json.loads(open(written["json"]).read())
    assert written["agent"] == selection["chosen"] == metadata["agent"]["index"]
    assert metadata["agent"]["why"].startswith("chosen by selection.json: agent")
    assert "Pareto" in metadata["agent"]["why"] and "validation episodes" in metadata["agent"]["why"]
    assert metadata["agent"]["selection_scores"]["mean_error"] == pytest.approx(
        selection["scores"]["mean_error"][selection["chosen"]])


def test_numpy_export_is_the_actor(micro_run):
    _, config, pool, _, written = micro_run
    policy = load_policy(written["npz"])
    actor = jax.tree.map(lambda x: x[written["agent"]], pool)
    obs = np.random.default_rng(0).normal(size=(64, 13)).astype(np.float32)
    env = TrackingEnv(config)
    expected = np.asarray(actor_policy_for(config, env)(actor, jnp.asarray(obs)))
    np.testing.assert_allclose(policy(obs), expected, atol=1e-5)
    assert np.abs(expected).max() > 0.05  # a real (non-zero) policy
    assert policy.metadata["layer_sizes"][0] == OBS_SIZE and policy.metadata["layer_sizes"][-1] == 2
    assert policy.max_speed_m_s == config.env.max_speed_m_s


def test_agent_choice_selection_or_given(tmp_path, micro_run):
    shutil.copy(micro_run[0] / "config.json", tmp_path / "config.json")  # a run directory: RunDir reads it
    ckpt.write_json(tmp_path / "pool" / "stage1" / "pool.json", {"stage": 1, "agents": [{"stage": 1}] * 5})
    ckpt.write_json(tmp_path / "selection.json", {"chosen": 2, "chosen_info": {"stage": 1, "epoch": 4}, "agents": 5,
                                                  "episodes": 8, "scenarios": ["fixed"],
                                                  "pool": pool_fingerprint(tmp_path)})
    agent, how, selection = export.choose_agent(tmp_path, 5, None)
    assert (agent, selection["chosen"]) == (2, 2) and how.startswith("chosen by selection.json: agent 2 (stage 1")
    assert export.choose_agent(tmp_path, 5, 0)[:2] == (0, "given with --agent")
    with pytest.raises(ckpt.CheckpointError, match="agent 7 is not in the pool of 5"):
        export.choose_agent(tmp_path, 5, 7)


@pytest.mark.parametrize("squash", ["tanh", "soft_clip"])
def test_residual_actor_exports_its_prior(squash):
    """A residual actor (squash(MLP(obs) + obs @ prior)): numpy and ONNX exports carry the prior and the squash."""
    from uavjax.deploy.numpy_policy import forward
    from uavjax.td3.networks import actor_apply, actor_init

    rng = np.random.default_rng(3)
    prior = (0.3 * rng.normal(size=(OBS_SIZE, 2))).astype(np.float32)
    params = actor_init((8, 8), OBS_SIZE, 2, jax.random.PRNGKey(0), prior)
    params = {"params": {**jax.tree.map(lambda x: x + 0.05, {k: v for k, v in params["params"].items() if k != "prior"}),
                         "prior": params["params"]["prior"]}}  # a non-zero residual
    obs = (3 * rng.normal(size=(32, OBS_SIZE))).astype(np.float32)  # large: both sides of the soft_clip knee
    expected = np.asarray(actor_apply((8, 8), 2, params, jnp.asarray(obs), squash))
    kernels, biases = export.actor_layers(params)
    np.testing.assert_allclose(export.actor_prior(params), prior)
    np.testing.assert_allclose(forward(kernels, biases, obs, export.actor_prior(params), squash), expected, atol=1e-5)
    assert np.abs(forward(kernels, biases, obs, None, squash) - expected).max() > 1e-2  # the prior matters
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    model = export.onnx_model(kernels, biases, 1.0, prior=export.actor_prior(params), squash_kind=squash)
    session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    np.testing.assert_allclose(session.run(["action"], {"obs": obs})[0], expected, atol=1e-5)


# ----------------------------------------------------------------------------- policy.json alone


def test_policy_json_is_self_describing(micro_run):
    _, config, _, _, written = micro_run
    meta = json.loads(open(written["json"]).read())
    fields = meta["observation"]["fields"]
    assert sum(f["size"] for f in fields) == meta["observation"]["size"] == meta["layer_sizes"][0]
    for field in fields:
        for key in ("name", "signal", "formula", "units", "scale", "clip", "hold", "initial", "index"):
            assert key in field, (field["name"], key)
    by_name = {f["name"]: f for f in fields}
    assert by_name["offset_rate"]["clip"] == 5.0 and by_name["acceleration"]["scale"] == 5.0
    assert by_name["velocity"]["scale"] == config.env.max_speed_m_s
    assert meta["camera"]["position_body_m"] == pytest.approx([0.02, 0.0, 0.0])  # the micro MJCF's camera site
    assert meta["policy_rate_hz"] == pytest.approx(config.env.policy_rate_hz)
    assert meta["flight_stack"]["max_command_tilt_deg"] == config.flight.max_command_tilt_deg
    assert meta["flight_stack"]["max_accel_m_s2"] == config.flight.max_accel_m_s2
    assert meta["episode_rules"]["lost_seconds"] == config.env.lost_seconds
    response = meta["vehicle_response"]  # trained behind the nominal vehicle only: every range one value
    assert response["trained_ranges"]["velocity_gain_scale"] == [1.0, 1.0] and response["latency_s"] == [0.0, 0.0]
    step = response["velocity_step"]
    assert step["over_trained_ranges"]["overshoot"] == [step["nominal"]["overshoot"]] * 2
    assert step["nominal"]["bandwidth_hz"] > 0
    gain = response["policy_gain_near_centre"]
    policy = load_policy(written["npz"])
    obs = np.zeros((1, OBS_SIZE), np.float32)
    obs[0, -1] = 1.0  # centred and in view, at rest
    up = obs.copy()
    up[0, 0] += 1e-3
    scale = meta["observation"]["constants"]["offset_scale_m"][0]
    expected = (policy(up)[0, 0] - policy(obs)[0, 0]) / 1e-3 * config.env.max_speed_m_s / scale
    assert gain["m_s_per_m"][0] == pytest.approx(expected, rel=0.05, abs=1e-3)


@pytest.fixture(scope="module")
def moving_episodes(micro_run, tmp_path_factory):
    """The JAX env flown by the exported policy over square, circle and blinking episodes: per-step records."""
    _, config, _, _, written = micro_run
    policy = load_policy(written["npz"])
    env = _moving_env(config, tmp_path_factory)
    params = env.make_params(scenario_weights={"square": 1.0, "circle": 1.0, "blinking": 1.0})
    keys = jax.random.split(jax.random.PRNGKey(5), 12)
    state = jax.jit(jax.vmap(lambda k: env.reset(k, params)))(keys)
    step = jax.jit(jax.vmap(lambda s, a: env.step(s, a, params)))
    records = []
    alive = np.ones(len(keys), bool)
    away = np.where(np.arange(len(keys))[:, None] % 2 == 0, 1.0, -1.0) * np.array([1.0, 0.6])  # (N, 2)
    for step_index in range(env.episode_steps):
        obs = np.asarray(state.obs)
        action = policy(obs)
        if 8 <= step_index < 30:  # fly away so the target leaves the view (the hold rule), then the policy again
            action = away.astype(np.float32)
        records.append({"obs": obs, "qpos": np.asarray(state.pipeline_state.qpos),
                        "target": np.asarray(state.info["target_position_m"]), "alive": alive.copy(),
                        "qvel": np.asarray(state.pipeline_state.qvel), "action": action})
        state = step(state, jnp.asarray(action))
        alive &= ~(np.asarray(state.done) > 0)
    scenario = np.asarray(state.info["target"].scenario_id)
    return {k: np.stack([r[k] for r in records]) for k in records[0]}, scenario


def rebuild_observations(meta, qpos, qvel, target, actions):
    """Observations (T, N, size) from policy.json and raw states only (numpy; no uavjax observation code)."""
    camera = meta["camera"]
    offset_body = np.asarray(camera["position_body_m"])
    tan_half_fov = np.asarray(camera["tan_half_fov"])
    dt, max_action = meta["policy_dt_s"], meta["action"]["range"][1]
    constants = meta["observation"]["constants"]

    def rotation(q):
        w, x, y, z = q / np.linalg.norm(q)
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])

    def look(position, quat, target_m):
        body = rotation(quat)
        if camera["stabilized"]:
            h = body[:2, 0] / max(np.linalg.norm(body[:2, 0]), 1e-9)
            cam = np.array([[h[0], -h[1], 0.0], [h[1], h[0], 0.0], [0.0, 0.0, 1.0]])
        else:
            cam = body
        d = cam.T @ (target_m - (position + body @ offset_body))
        offset = d[1:] / max(d[0], camera["min_depth_m"]) / tan_half_fov
        return offset, float(d[0] > camera["min_depth_m"] and np.all(np.abs(offset) <= 1.0))

    steps, count = qpos.shape[:2]
    out = np.zeros((steps, count, meta["observation"]["size"]))
    for n in range(count):
        seen = velocity_before = previous = None
        for t in range(steps):
            offset, detected = look(qpos[t, n, :3], qpos[t, n, 3:7], target[t, n])
            velocity = qvel[t, n, 1:3]
            if t == 0:  # the fields' "initial" rules
                signals = {"seen_offset": offset, "seen_offset_rate": np.zeros(2), "velocity_yz_m_s": np.zeros(2),
                           "acceleration_yz_m_s2": np.zeros(2), "previous_action": np.zeros(2), "detected": detected}
                seen = offset
            else:  # the "hold" rule: the seen offset is held while not detected
                new_seen = offset if detected else seen
                signals = {"seen_offset": new_seen, "seen_offset_rate": (new_seen - seen) / dt,
                           "velocity_yz_m_s": velocity, "acceleration_yz_m_s2": (velocity - velocity_before) / dt,
                           "previous_action": np.clip(np.nan_to_num(previous), -max_action, max_action),
                           "detected": detected}
                seen = new_seen
            rate_clip, scale_m = constants["OFFSET_RATE_CLIP"], np.asarray(constants["offset_scale_m"])
            signals["target_velocity_estimate_m_s"] = (np.clip(signals["seen_offset_rate"], -rate_clip, rate_clip) * scale_m
                                                      + signals["velocity_yz_m_s"])
            velocity_before, previous = velocity, actions[t, n]
            for field in meta["observation"]["fields"]:
                assert field["signal"] in signals, f"policy.json field {field['name']}: no re-implementation here"
                value = np.asarray(signals[field["signal"]], np.float64) / field["scale"]
                if field["clip"] is not None:
                    value = np.clip(value, -field["clip"], field["clip"])
                out[t, n, slice(*field["index"])] = np.where(np.isfinite(value), value, 0.0)
    return out, signals


def test_observation_rebuilt_from_policy_json_alone(micro_run, moving_episodes):
    _, _, _, _, written = micro_run
    meta = json.loads(open(written["json"]).read())
    records, scenario = moving_episodes
    assert {SCENARIOS[i] for i in scenario} == {"square", "circle", "blinking"}
    rebuilt, _ = rebuild_observations(meta, records["qpos"], records["qvel"], records["target"], records["action"])
    # every step, also after an episode ended (the env keeps stepping): the UAV drifts off and the hold rule acts
    compared = np.all(np.isfinite(records["qpos"]), axis=-1)
    in_view = rebuilt[..., -1][compared]
    assert compared.sum() > 300 and 0.2 < in_view.mean() < 0.99  # seen and unseen steps both checked
    error = np.abs(rebuilt - records["obs"])[compared]
    for field in meta["observation"]["fields"]:
        worst = error[:, slice(*field["index"])].max()
        if field["signal"] in PER_STEP_DIFFERENCES:
            worst = worst * field["scale"] * meta["policy_dt_s"]
        assert worst <= OBS_TOLERANCE, f"{field['name']}: |rebuilt - env| up to {worst:.2e}"


def test_observation_spec_agrees_with_build_observation():
    from uavjax.config import Config
    from uavjax.env import observation as ob

    config = Config()
    rng = np.random.default_rng(0)
    signals = {"seen_offset": rng.normal(size=2), "seen_offset_rate": 10 * rng.normal(size=2),
               "velocity_yz_m_s": rng.normal(size=2), "acceleration_yz_m_s2": 8 * rng.normal(size=2),
               "previous_action": rng.uniform(-1, 1, 2), "detected": True}
    scale_m = np.array([1.3, 0.9])
    obs = ob.build_observation(signals["seen_offset"], signals["seen_offset_rate"], signals["velocity_yz_m_s"],
                               signals["acceleration_yz_m_s2"], signals["previous_action"], signals["detected"],
                               config.env.max_speed_m_s, scale_m)
    signals["target_velocity_estimate_m_s"] = ob.target_velocity_estimate(signals["seen_offset_rate"],
                                                                          signals["velocity_yz_m_s"], scale_m)
    for field in ob.observation_spec(config):
        value = np.asarray(signals[field["signal"]], np.float64) / field["scale"]
        value = value if field["clip"] is None else np.clip(value, -field["clip"], field["clip"])
        np.testing.assert_allclose(obs[slice(*field["index"])], np.atleast_1d(value), atol=1e-6, err_msg=field["name"])


# ----------------------------------------------------------------------------- ONNX


def test_onnx_export_runs_in_onnxruntime(micro_run, moving_episodes, tmp_path):
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    run_dir, config, _, _, written = micro_run
    paths = export.export_run(run_dir, tmp_path, agent=written["agent"])
    policy = load_policy(written["npz"])
    session = ort.InferenceSession(paths["onnx"], providers=["CPUExecutionProvider"])
    obs = np.random.default_rng(1).normal(size=(17, OBS_SIZE)).astype(np.float32)
    action, velocity = session.run(["action", "velocity_command_m_s"], {"obs": obs})
    np.testing.assert_allclose(action, policy(obs), atol=1e-5)
    np.testing.assert_allclose(velocity, action * config.env.max_speed_m_s, atol=1e-6)
    meta = json.loads(open(paths["json"]).read())
    props = {p.key: json.loads(p.value) for p in __import__("onnx").load(paths["onnx"]).metadata_props}
    assert props["observation"] == meta["observation"]
    # the observation assembly in ONNX follows the spec: raw signals in, the env's obs and action out
    records, _ = moving_episodes
    signals_session = ort.InferenceSession(paths["onnx_signals"], providers=["CPUExecutionProvider"])
    assert [i.name for i in signals_session.get_inputs()] == [f["signal"] for f in meta["observation"]["fields"]]
    steps = min(20, len(records["obs"]))
    batch = {}
    for t in range(1, steps):
        _, signals = rebuild_observations(meta, records["qpos"][t - 1:t + 1, :1], records["qvel"][t - 1:t + 1, :1],
                                          records["target"][t - 1:t + 1, :1], records["action"][t - 1:t + 1, :1])
        for name, value in signals.items():
            batch.setdefault(name, []).append(np.atleast_1d(np.asarray(value, np.float32)))
    feed = {k: np.stack(v) for k, v in batch.items()}
    action, _, obs = signals_session.run(["action", "velocity_command_m_s", "obs"], feed)
    alive = records["alive"][1:steps, 0]
    np.testing.assert_allclose(obs[alive], records["obs"][1:steps, 0][alive], atol=1e-5)
    np.testing.assert_allclose(action, policy(obs), atol=1e-5)


# ----------------------------------------------------------------------------- C engine vs JAX


@pytest.mark.parametrize("scenario,variant", [(s, "nominal") for s in ("fixed", "square", "circle", "blinking", "csv")]
                         + [("square", "overshoot_60"), ("fixed", "latency_2")])
def test_c_engine_flight_matches_the_jax_evaluation(micro_run, scenario, variant, tmp_path_factory):
    """Same policy, same initial states and targets, same vehicle: per-episode tracking metrics agree within
    ERROR_TOLERANCE (behind a vehicle variant too: the C engine flies the env's randomization leaves)."""
    _, config, pool, _, written = micro_run
    env = _moving_env(config, tmp_path_factory)
    config = override(env.config, variant_changes(variant))
    params = cond.apply(env.make_params(scenario_weights={scenario: 1.0}), cond.variant(variant))
    keys = jax.random.split(jax.random.PRNGKey(11), EPISODES)
    actor = jax.tree.map(lambda x: x[written["agent"]:written["agent"] + 1], pool)
    jax_metrics = jax.device_get(actor_evaluator(env, config)(actor, keys, params))
    starts = jax.device_get(jax.vmap(lambda k: env.reset(k, params))(keys))
    start_yz = np.asarray(starts.pipeline_state.qpos[:, 1:3], np.float64)
    ranges = jax.device_get(params.scenarios)

    c_metrics, trace = fly(load_policy(written["npz"]), config, start_yz, starts.info["target"], ranges)
    assert trace.image_offset.shape == (env.episode_steps, EPISODES, 2)
    # the episodes were not trivial: the UAV moved; moving targets moved
    assert np.abs(trace.uav_yz_m[-1] - start_yz).max() > 0.05
    if scenario != "fixed":
        assert np.abs(np.diff(trace.target_yz_m, axis=0)).sum(axis=(0, 2)).min() > 0.05  # path length per episode
    for name in ("mean_error", "rms_error_y", "rms_error_z", "final_error", "mean_position_error_m"):
        np.testing.assert_allclose(c_metrics[name], jax_metrics[name][0], atol=ERROR_TOLERANCE, err_msg=name)
    np.testing.assert_array_equal(c_metrics["failed"], jax_metrics["failed"][0])
    np.testing.assert_allclose(c_metrics["arrival_time_s"], jax_metrics["arrival_time_s"][0], atol=env.dt + 1e-6)


_ENVS = {}


def _moving_env(config, tmp_path_factory):
    """One env for every scenario (one compiled evaluator): a CSV path, and blinks short enough for 2 s episodes."""
    if "env" not in _ENVS:
        csv_path = tmp_path_factory.getbasetemp() / "export_path.csv"
        csv_path.write_text(CSV_TEXT)
        _ENVS["env"] = TrackingEnv(override(config, {"env": {"trajectory_csv": str(csv_path),
                                                             "blink_period_s": [0.5, 0.8]}}))
    return _ENVS["env"]


def test_c_engine_cli_imports_no_jax(micro_run, tmp_path):
    _, _, _, _, written = micro_run
    out = tmp_path / "c_engine.json"
    code = ("import sys; from uavjax import fly_c_engine as f; "
            f"rc = f.main([{written['npz']!r}, '--targets', '0.4,0.2;-0.3,-0.2', '--json', {str(out)!r}]); "
            "assert 'jax' not in sys.modules, 'jax was imported'; "
            f"rc = rc or f.main([{written['npz']!r}, '--episodes', '2', '--scenario', 'square', '--scenario', "
            "'blinking', '--latency-steps', '1', '--variant', 'overshoot_60']); "
            "assert 'jax' not in sys.modules, 'jax was imported'; sys.exit(rc)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "episodes per scenario on the MuJoCo C engine" in result.stdout
    assert "    square" in result.stdout and "  blinking" in result.stdout and "vehicle overshoot_60" in result.stdout
    saved = json.loads(out.read_text())
    assert len(saved["mean_error"]) == 2 and all(np.isfinite(saved["mean_error"]))
