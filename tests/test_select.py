"""Agent selection: vmapped scores equal one-agent-at-a-time scores, Pareto choice, the CLI on a tiny run."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from _tiny_run import POOL_SIZE, elsewhere, tiny_run_dir

from uavjax.training import checkpoint as ckpt
from uavjax.evaluation import selection as select
from uavjax.evaluation.rollout import run_episodes
from uavjax.evaluation.tracking_metrics import episode_metrics

pytestmark = pytest.mark.xdist_group("tiny_run")  # one worker trains the shared tiny run (pytest -n 2)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return tiny_run_dir(tmp_path_factory)


def test_vmapped_scores_match_a_loop_over_agents(run_dir):
    config, env = select.load_run(run_dir)
    actors, info = ckpt.load_pool(run_dir)
    assert len(info) == POOL_SIZE
    scenarios, episodes, seed = ("fixed", "square"), config.eval.episodes, 99
    scores = select.score_agents(env, config, actors, scenarios, episodes, seed)

    policy = select.actor_policy_for(config, env)
    one_agent = jax.jit(lambda params, keys, env_params: episode_metrics(
        run_episodes(env, policy, params, keys, env_params), config.env.tolerance, env.dt))
    per_scenario = []
    for index, scenario in enumerate(scenarios):
        keys = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(seed), index), episodes)  # as score_agents
        params = env.make_params(scenario_weights={scenario: 1.0})
        rows = [jax.device_get(one_agent(jax.tree.map(lambda x, i=i: x[i], actors), keys, params))
                for i in range(len(info))]
        per_scenario.append({k: np.array([r[k].mean() for r in rows]) for k in rows[0]})
        for name, values in per_scenario[-1].items():
            np.testing.assert_allclose(scores[f"{scenario}/{name}"], values, rtol=1e-4, atol=1e-5, err_msg=name)
    for name in per_scenario[0]:
        np.testing.assert_allclose(scores[name], np.mean([s[name] for s in per_scenario], axis=0), rtol=1e-4,
                                   atol=1e-5, err_msg=name)
    assert scores["mean_error"].shape == (POOL_SIZE,)


def test_score_on_keys_is_the_one_scorer_given_its_episodes(run_dir):
    config, env = select.load_run(run_dir)
    actors, _ = ckpt.load_pool(run_dir)
    episodes, seed = config.eval.episodes, 99
    validation = select.score_agents(env, config, actors, ("fixed", "square"), episodes, seed)
    given = select.score_on_keys(env, config, actors, {"fixed": select.validation_keys(seed, 0, episodes),
                                                       "square": select.validation_keys(seed, 1, episodes)})
    assert set(given) == set(validation)
    for name in validation:
        np.testing.assert_array_equal(given[name], validation[name], err_msg=name)
    other = select.score_on_keys(env, config, actors, {"fixed": select.validation_keys(seed + 1, 0, episodes)})
    assert not np.array_equal(other["fixed/mean_error"], validation["fixed/mean_error"])  # the keys are used


def test_pareto_front_on_a_hand_made_example():
    arrival = np.array([1.0, 2.0, 1.5, 1.0, 3.0, 2.0, 0.5])
    hold = np.array([0.5, 0.9, 0.5, 0.5, 0.95, 0.8, 0.1])
    # 0 and 3 tie (neither dominates the other); 2 is dominated by 0 (later, same hold); 5 by 1 (same arrival,
    # less hold); 6 arrives first, so it stays although it holds least
    assert select.pareto_front(arrival, hold).tolist() == [0, 1, 3, 4, 6]
    assert select.pareto_front(np.array([1.0]), np.array([0.0])).tolist() == [0]


def _dominated(i, arrival, hold):
    return any(arrival[j] <= arrival[i] and hold[j] >= hold[i] and (arrival[j] < arrival[i] or hold[j] > hold[i])
               for j in range(len(arrival)) if j != i)


def test_choose_picks_a_pareto_optimal_agent():
    rng = np.random.default_rng(0)
    for _ in range(50):
        count = int(rng.integers(2, 30))
        scores = {"arrival_time_s": rng.choice([0.5, 1.0, 1.5, 2.0, 8.0], count), "hold_fraction": rng.random(count),
                  "mean_error": rng.random(count)}
        chosen, front = select.choose(scores)
        assert not _dominated(chosen, scores["arrival_time_s"], scores["hold_fraction"])
        assert set(front.tolist()) == {i for i in range(count)
                                       if not _dominated(i, scores["arrival_time_s"], scores["hold_fraction"])}
        assert scores["mean_error"][chosen] == scores["mean_error"][front].min()
    # the agent with the lowest mean error is dominated: choose must not take it
    scores = {"arrival_time_s": np.array([1.0, 2.0]), "hold_fraction": np.array([0.9, 0.5]),
              "mean_error": np.array([0.2, 0.1])}
    assert select.choose(scores)[0] == 0


def test_select_cli_writes_selection_json_and_png(run_dir, tmp_path, capsys):
    for name in ("selection.json", "selection.png"):
        (run_dir / name).unlink(missing_ok=True)
    with elsewhere(tmp_path, run_dir) as relative_run_dir:  # another cwd, the source MJCF changed
        assert select.main([str(relative_run_dir)]) == 0
    assert "chosen agent" in capsys.readouterr().out
    selection = ckpt.read_json(run_dir / "selection.json")
    assert 0 <= selection["chosen"] < POOL_SIZE and selection["agents"] == POOL_SIZE
    assert selection["chosen"] in selection["pareto_front"]
    assert selection["scenarios"] == ["fixed"]
    assert (run_dir / "selection.png").stat().st_size > 0
