"""The micro quadrotor trains (tiny preset) and evaluates; its actor exports to numpy and ONNX and
flies on the plain C engine with the same tracking error as the JAX evaluation.

One tiny run on mjcf/micro_quadrotor.xml per session (tests/_tiny_run.py); its final agent is
exported once; the JAX evaluation uses select's cached actor evaluator.
"""

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _tiny_run import POOL_SIZE, tiny_run_dir
from uavjax.training import checkpoint as ckpt
from uavjax.deploy import export
from uavjax.config import from_dict
from uavjax.env.tracking import TrackingEnv
from uavjax.deploy.numpy_policy import load_policy
from uavjax.deploy.fly_c_engine import fly
from uavjax.evaluation.selection import actor_evaluator, actor_policy_for

MICRO = "mjcf/micro_quadrotor.xml"
EPISODES = 6
# Per-episode mean image error (normalized image units, tolerance band 0.05): C engine (float64) vs
# MJX (float32) with the same policy and initial states.
ERROR_TOLERANCE = 1e-4  # measured: at most 2e-6 over 16 episodes (2026-12-13, CPU)


@pytest.fixture(scope="module")
def micro_run(tmp_path_factory):
    run_dir = tiny_run_dir(tmp_path_factory, MICRO)
    config = from_dict(ckpt.read_json(run_dir / "config.json")["config"])
    pool, info = ckpt.load_pool(run_dir)
    written = export.export_run(run_dir, tmp_path_factory.mktemp("export"), onnx=False)
    return run_dir, config, pool, info, written


def test_micro_run_trained_on_the_micro_plant(micro_run):
    run_dir, config, pool, info, written = micro_run
    assert config.env.mjcf_path == MICRO
    assert len(info) == POOL_SIZE
    records = ckpt.read_metrics(run_dir)
    assert records and all(np.isfinite(r["image_error"]) and np.isfinite(r["td3/critic_loss"]) for r in records)
    assert TrackingEnv(config).quad.layout == "wrench"
    assert written["agent"] == POOL_SIZE - 1 and written["how"].startswith("final agent")  # no selection.json yet


def test_numpy_export_is_the_actor(micro_run):
    _, config, pool, _, written = micro_run
    policy = load_policy(written["npz"])
    actor = jax.tree.map(lambda x: x[written["agent"]], pool)
    obs = np.random.default_rng(0).normal(size=(64, 13)).astype(np.float32)
    env = TrackingEnv(config)
    expected = np.asarray(actor_policy_for(config, env)(actor, jnp.asarray(obs)))
    np.testing.assert_allclose(policy(obs), expected, atol=1e-5)
    assert np.abs(expected).max() > 0.05  # a real (non-zero) policy
    assert policy.metadata["layer_sizes"] == [11, *config.td3.hidden_sizes, 2]
    assert policy.max_speed_m_s == config.env.max_speed_m_s


def test_onnx_export_runs_in_onnxruntime(micro_run, tmp_path):
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    run_dir, config, _, _, written = micro_run
    paths = export.export_run(run_dir, tmp_path, agent=written["agent"])
    session = ort.InferenceSession(paths["onnx"], providers=["CPUExecutionProvider"])
    obs = np.random.default_rng(1).normal(size=(17, 13)).astype(np.float32)
    action, velocity = session.run(["action", "velocity_command_m_s"], {"obs": obs})
    np.testing.assert_allclose(action, load_policy(written["npz"])(obs), atol=1e-5)
    np.testing.assert_allclose(velocity, action * config.env.max_speed_m_s, atol=1e-6)


def test_agent_choice_selection_then_final(tmp_path):
    assert export.choose_agent(tmp_path, 5, None) == (4, "final agent (no selection.json)")
    ckpt.write_json(tmp_path / "selection.json", {"chosen": 2})
    assert export.choose_agent(tmp_path, 5, None) == (2, "chosen by selection.json")
    assert export.choose_agent(tmp_path, 5, 0)[0] == 0
    with pytest.raises(ckpt.CheckpointError, match="agent 7 is not in the pool of 5"):
        export.choose_agent(tmp_path, 5, 7)


def test_c_engine_flight_matches_the_jax_evaluation(micro_run):
    """Same policy, same initial states: per-episode tracking metrics agree within ERROR_TOLERANCE."""
    _, config, pool, _, written = micro_run
    env = TrackingEnv(config)
    params = env.make_params(scenario_weights={"fixed": 1.0})
    keys = jax.random.split(jax.random.PRNGKey(11), EPISODES)
    actor = jax.tree.map(lambda x: x[written["agent"]:written["agent"] + 1], pool)
    jax_metrics = jax.device_get(actor_evaluator(env, config)(actor, keys, params))
    starts = jax.device_get(jax.vmap(lambda k: env.reset(k, params))(keys))
    start_yz = np.asarray(starts.pipeline_state.qpos[:, 1:3], np.float64)
    target_yz = np.asarray(starts.info["target_position_m"][:, 1:], np.float64)

    c_metrics, trace = fly(load_policy(written["npz"]), config, start_yz, target_yz)
    assert trace.image_offset.shape == (env.episode_steps, EPISODES, 2)
    # the episodes were not trivial: the targets start off-centre and the UAV moved
    assert np.mean(np.linalg.norm(trace.image_offset[0], axis=-1)) > 0.1
    assert np.abs(trace.uav_yz_m[-1] - start_yz).max() > 0.05
    for name in ("mean_error", "rms_error_y", "rms_error_z", "final_error", "mean_position_error_m"):
        np.testing.assert_allclose(c_metrics[name], jax_metrics[name][0], atol=ERROR_TOLERANCE, err_msg=name)
    np.testing.assert_array_equal(c_metrics["failed"], jax_metrics["failed"][0])
    np.testing.assert_allclose(c_metrics["arrival_time_s"], jax_metrics["arrival_time_s"][0], atol=env.dt + 1e-6)


def test_c_engine_cli_imports_no_jax(micro_run, tmp_path):
    _, _, _, _, written = micro_run
    out = tmp_path / "c_engine.json"
    code = ("import sys; from uavjax import fly_c_engine as f; "
            f"rc = f.main([{written['npz']!r}, '--targets', '0.4,0.2;-0.3,-0.2', '--json', {str(out)!r}]); "
            "assert 'jax' not in sys.modules, 'jax was imported'; sys.exit(rc)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "fixed-target episodes on the MuJoCo C engine" in result.stdout
    saved = json.loads(out.read_text())
    assert len(saved["mean_error"]) == 2 and all(np.isfinite(saved["mean_error"]))
