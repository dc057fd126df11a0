"""The PD tracker centres fixed targets in every parallel episode; tune_pd picks the best gains (widening grid).

The 256-episode check reuses the shared rollout of test_env_common; the 4096-episode version
(slow) goes through the project's own evaluation path, uavjax.evaluation.rollout.run_episodes.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import test_env_common as h
from uavjax.config import override
from uavjax.env.tracking import TrackingEnv
from uavjax.evaluation.rollout import run_episodes
from uavjax.evaluation.pd_tuning import pd_policy, scenario_keys, tune_pd

pytestmark = h.ONE_WORKER  # the shared rollout compiles and runs once, on one worker

SETTLED_S = 1.0  # the last second of the episode
TOLERANCE_M = 0.02


def test_pd_centres_fixed_targets_in_all_256_episodes():
    first, r = h.run("pd")
    assert h.CONFIG.env.scenario_weights == {"fixed": 1.0}
    settled = int(round(SETTLED_S * h.CONFIG.env.policy_rate_hz))
    error = r["metrics"]["position_error_m"]
    assert error.shape == (h.EPISODES, h.env().episode_steps)
    assert np.all(np.isfinite(r["obs"])) and np.all(np.isfinite(r["qpos"]))
    # the task was not trivial: most targets start well away from the UAV
    start_error = np.linalg.norm(first["target_position_m"][:, 1:] - first["qpos"][:, 1:3], axis=1)
    assert np.median(start_error) > 0.3
    worst = error[:, -settled:].max(axis=1)
    assert worst.max() < TOLERANCE_M, f"{np.sum(worst >= TOLERANCE_M)} episodes off by up to {worst.max():.3f} m"
    # recomputed from the state, not only the env's metric
    geometric = np.linalg.norm(r["target_position_m"][..., 1:] - r["qpos"][..., 1:3], axis=-1)
    np.testing.assert_allclose(error, geometric, atol=1e-5)
    np.testing.assert_array_equal(r["terminated"], 0.0)
    assert np.abs(r["metrics"]["image_error"][:, -settled:]).max() < h.CONFIG.env.tolerance


@pytest.mark.slow
def test_pd_centres_fixed_targets_in_all_4096_episodes():
    env = h.env()
    keys = jax.random.split(jax.random.PRNGKey(2024), 4096)
    run = jax.jit(lambda gains, keys: run_episodes(env, pd_policy, gains, keys))
    trace = jax.device_get(run(jnp.asarray(h.PD_GAINS, jnp.float32), keys))
    settled = int(round(SETTLED_S * h.CONFIG.env.policy_rate_hz))
    error = np.linalg.norm(trace.target_yz_m - trace.uav_yz_m, axis=-1)  # (T, N)
    assert error.shape == (env.episode_steps, 4096)
    assert np.all(np.isfinite(error)) and np.all(np.isfinite(trace.image_offset))
    assert np.all(trace.failed == 0)
    worst = error[-settled:].max(axis=0)
    assert worst.max() < TOLERANCE_M, f"{np.sum(worst >= TOLERANCE_M)} episodes off by up to {worst.max():.3f} m"


@pytest.fixture(scope="module")
def tuned():
    config = override(h.CONFIG, ["env.episode_seconds=2", "pd.tune_episodes=4", "pd.tune_kp=0,6", "pd.tune_kd=0,0.3"])
    env = TrackingEnv(config)
    best, search = tune_pd(env, config, scenarios=("fixed", "square"))
    return env, config, best, search


def test_tune_pd_returns_the_argmin_of_its_objective(tuned):
    _, config, best, search = tuned
    grid, objective = np.asarray(search["grid"]), np.asarray(search["objective"])
    assert grid.shape[1] == 2 and objective.shape == (len(grid),)
    for point in ([0.0, 0.0], [0.0, 0.3], [6.0, 0.0], [6.0, 0.3]):  # the configured grid, widened where needed
        assert np.any(np.all(np.isclose(grid, point), axis=1)), point
    np.testing.assert_allclose(best, grid[np.argmin(objective)], rtol=1e-6)
    per_scenario = np.array([search["per_scenario"][s] for s in ("fixed", "square")])
    np.testing.assert_allclose(objective, per_scenario.mean(axis=0), rtol=1e-6)
    assert np.all(np.isfinite(objective))
    # with kp = 0 the UAV never moves towards the target, so any kp > 0 entry must beat every kp = 0 one
    assert best[0] >= 6.0
    assert objective[grid[:, 0] > 0].max() < objective[grid[:, 0] == 0.0].min()
    # kp = 6 was the grid's edge and beats kp = 0: the grid widened beyond it (or says the choice is at the edge)
    assert "kp+" in search["extensions"][0] and grid[:, 0].max() > 6.0
    assert search["at_edge"] == [] or len(search["extensions"]) == config.pd.tune_max_extensions


def test_tune_pd_objective_is_the_mean_image_error(tuned):
    """kp = kd = 0 hovers in place: on fixed targets its objective is the starting image error."""
    env, config, _, search = tuned
    grid = np.asarray(search["grid"])
    idle = int(np.nonzero((grid[:, 0] == 0) & (grid[:, 1] == 0))[0][0])
    keys = scenario_keys(config.eval.seed + 1, "fixed", config.pd.tune_episodes)
    params = env.make_params(scenario_weights={"fixed": 1.0})
    start = jax.jit(jax.vmap(lambda k: env.reset(k, params).metrics["image_error"]))(keys)
    assert search["per_scenario"]["fixed"][idle] == pytest.approx(float(np.mean(start)), rel=1e-3)
