"""The MPC tracker (uavjax/evaluation/mpc.py): it centres a target, its one-step plan is the one-step optimum, and it
predicts from the camera alone (the oracle from the true path). The closed-loop tests compile the MPC program
(gradients through the env step inside two scans, over a minute on 2 cores): they are slow-marked."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavjax.config import Config, override
from uavjax.env import observation as ob
from uavjax.env.targets import SCENARIO_IDS
from uavjax.env.tracking import make_env
from uavjax.evaluation import mpc
from uavjax.evaluation.episode_keys import scenario_keys
from uavjax.evaluation.rollout import Trace

TARGET_YZ_M = np.array([0.5, 0.3], np.float32)  # the known offset of the fixed target from the centre
MOVE_AFTER_STEPS = 3  # the diverging path leaves TARGET_YZ_M after this many policy steps
SETTINGS = mpc.MPCSettings(horizon_steps=8, iterations=6)
STEPS = 40


def path_params(env, moves: bool):
    """EnvParams of a waypoint ("csv") target at TARGET_YZ_M that stays, or leaves it after MOVE_AFTER_STEPS."""
    params = env.make_params(scenario_weights={"fixed": 1.0})
    leave_s = MOVE_AFTER_STEPS * env.dt
    later = TARGET_YZ_M + (np.array([0.8, -0.4], np.float32) if moves else 0.0)
    weights = np.zeros_like(np.asarray(params.scenarios.scenario_weights))
    weights[SCENARIO_IDS["csv"]] = 1.0
    return params.replace(scenarios=params.scenarios.replace(
        scenario_weights=jnp.asarray(weights), trajectory_t_s=jnp.array([0.0, leave_s, 8.0]),
        trajectory_yz_m=jnp.asarray(np.stack([TARGET_YZ_M, TARGET_YZ_M, later]))))


@pytest.fixture(scope="module")
def env():
    return make_env(Config())


def test_target_on_plane_inverts_image_offset():
    """The camera's inverse: the point on the target plane seen at an image offset is the target itself."""
    rng = np.random.default_rng(0)
    camera = np.array([0.05, 0.0, 0.02], np.float32)
    tan_half_fov = np.array([0.7, 0.52], np.float32)
    for stabilized in (True, False):
        for _ in range(5):
            axis = rng.normal(size=3)
            angle = rng.uniform(-0.4, 0.4)
            quat = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis / np.linalg.norm(axis)])
            uav = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-1, 1), 1.5 + rng.uniform(-0.5, 0.5)])
            target = np.array([2.0, rng.uniform(-0.8, 0.8), 1.5 + rng.uniform(-0.5, 0.5)])
            offset, _ = ob.image_offset(uav, quat, camera, target, tan_half_fov, stabilized)
            found = ob.target_on_plane(uav, quat, camera, offset, tan_half_fov, stabilized, 2.0)
            np.testing.assert_allclose(found, target, atol=1e-9)


def test_prediction_model_uses_only_the_camera(env):
    """MPC's model (state and params) is the same for two target paths that agree so far; the oracle's is not."""
    key = scenario_keys(0, "fixed", 1)[0]
    models = {}
    for moves in (False, True):
        params = path_params(env, moves)
        state = jax.jit(env.reset)(key, params)
        for oracle in (False, True):
            row = mpc.mpc_params(Config().mpc, oracle=oracle)
            models[moves, oracle] = mpc.prediction_model(env, state, params, row, SETTINGS.horizon_steps)
    same = lambda a, b: all(jax.tree.leaves(jax.tree.map(lambda x, y: bool(jnp.all(x == y)), a, b)))  # noqa: E731
    assert same(models[False, False], models[True, False])
    assert not same(models[False, True], models[True, True])
    model_state, model_params = models[False, False]
    np.testing.assert_allclose(model_state.info["target_position_m"][1:], env.centre + TARGET_YZ_M, atol=1e-5)
    np.testing.assert_allclose(model_params.scenarios.trajectory_yz_m, np.broadcast_to(TARGET_YZ_M, (3, 2)), atol=1e-5)


def test_stored_results_are_replayed_and_keyed_by_the_settings(env, tmp_path):
    """Stored MPC actions come back as the comparison's Traces (replayed, not flown); other settings find none."""
    config = override(Config(), [f"mpc.store_dir={tmp_path}"])
    keys = scenario_keys(0, "fixed", 2)
    params = env.make_params(scenario_weights={"fixed": 1.0})
    assert mpc.mpc_traces(env, config, "fixed", keys, params) == {}  # not enabled, nothing stored: nothing flown
    rng = np.random.default_rng(1)
    actions = {name: rng.uniform(-0.3, 0.3, (env.episode_steps, 2, 2)).astype(np.float32)
               for name in (mpc.MPC, mpc.ORACLE_MPC)}
    zeros = np.zeros((env.episode_steps, 2, 2), np.float32)
    fake = {name: Trace(zeros, zeros, zeros, a, zeros[..., 0], np.zeros(2), np.zeros(2)) for name, a in actions.items()}
    mpc.store_mpc(config, "fixed", keys, fake)
    replayed = mpc.mpc_traces(env, config, "fixed", keys, params)
    assert list(replayed) == [mpc.MPC, mpc.ORACLE_MPC]
    for name, trace in replayed.items():
        np.testing.assert_array_equal(trace.action, actions[name])
        assert np.all(np.isfinite(trace.image_offset)) and np.all(trace.alive[0] == 1)
    assert mpc.load_stored_mpc(override(config, ["mpc.horizon_steps=11"]), "fixed", keys) is None
    assert mpc.load_stored_mpc(config, "fixed", scenario_keys(1, "fixed", 2)) is None


@pytest.fixture(scope="module")
def closed_loop(env):
    """{moves: Trace (2, T, 1, ...)} of MPC (row 0) and the oracle (row 1) on the staying and the leaving path."""
    tracer = mpc.make_mpc_tracer(env, SETTINGS, STEPS)
    rows = mpc.stack_params([mpc.mpc_params(Config().mpc), mpc.mpc_params(Config().mpc, oracle=True)])
    keys = scenario_keys(0, "fixed", 1)
    return {moves: jax.device_get(tracer(rows, keys, path_params(env, moves))) for moves in (False, True)}


@pytest.mark.slow
def test_mpc_centres_a_fixed_target_and_its_actions_replay_to_its_trace(env, closed_loop):
    """From the known offset to a fixed target, MPC and the oracle end inside the tolerance band; their actions flown
    open loop (what the store's replay does) give the same trace."""
    error = np.linalg.norm(closed_loop[False].image_offset, axis=-1)  # (2, T, 1)
    assert np.all(error[:, 0] > 0.2)  # it starts well off centre
    assert np.all(error[:, -5:] < Config().env.tolerance)
    actions = {"MPC": np.swapaxes(closed_loop[False].action[0], 0, 1)}  # (N, T, 2)
    replayed = mpc.replay_traces(env, actions, scenario_keys(0, "fixed", 1), path_params(env, False))["MPC"]
    np.testing.assert_allclose(replayed.image_offset, closed_loop[False].image_offset[0], atol=1e-4)


@pytest.mark.slow
def test_mpc_predicts_from_the_camera_only(closed_loop):
    """A target path that changes only in the future leaves MPC's actions unchanged until the camera sees it; the
    oracle, which knows the path, acts differently from the first step."""
    staying, leaving = closed_loop[False].action, closed_loop[True].action  # (2, T, 1, 2)
    np.testing.assert_array_equal(staying[0, :MOVE_AFTER_STEPS + 1], leaving[0, :MOVE_AFTER_STEPS + 1])
    assert np.abs(staying[0, MOVE_AFTER_STEPS + 2:] - leaving[0, MOVE_AFTER_STEPS + 2:]).max() > 1e-3
    assert np.abs(staying[1, 0] - leaving[1, 0]).max() > 1e-4


@pytest.mark.slow
def test_horizon_one_is_the_one_step_optimum(env):
    """With horizon 1, MPC's action is the best action of a dense grid on the same one-step cost (its image error)."""
    key = scenario_keys(0, "fixed", 1)[0]
    params = path_params(env, False)
    state = jax.jit(env.reset)(key, params)
    row = mpc.MPCParams(jnp.float32(0.1), jnp.float32(0.0), jnp.float32(0.0))
    start = jnp.broadcast_to(ob.obs_field(state.obs, "image_offset"), (1, 2))
    plan = jax.jit(lambda s, p: mpc.optimise_plan(env, s, params, p, row, 60))(state, start)
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-1, 1, 41)), -1).reshape(-1, 2)

    def one_step_error(action):
        return jnp.linalg.norm(env.step(state, action, params).info["image_offset"])

    errors = np.asarray(jax.jit(jax.vmap(one_step_error))(jnp.asarray(np.concatenate([grid, jnp.tanh(plan)]),
                                                                      jnp.float32)))
    spread = errors[:-1].max() - errors[:-1].min()  # one step moves the image little: compare within the grid's range
    assert errors[-1] <= errors[:-1].min() + 0.01 * spread
    # the cost is flat along y (a tilt moves the image little in one step): two grid spacings there
    np.testing.assert_allclose(np.tanh(np.asarray(plan[0])), grid[np.argmin(errors[:-1])], atol=0.1 + 1e-6)
