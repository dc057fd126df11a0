"""PrefixScores: each (agent, episode) pair flown once, means over prefixes equal a direct evaluation."""

import jax
import jax.numpy as jnp
import numpy as np

from uavjax.evaluation.prefix_scores import PrefixScores


def _fake_evaluate(calls):
    """error(agent, key) = agent's scalar parameter + key's first word / 1e10; records each call's batch size."""

    def evaluate(params, keys, env_params):
        calls.append(int(params["w"].shape[0]))
        return params["w"] + jax.random.key_data(keys)[:, 0].astype(jnp.float32) / 1e10 + env_params

    return evaluate


def test_prefix_means_match_direct_means_and_no_pair_is_flown_twice():
    calls = []
    agents = {"w": np.array([0.1, 0.2, 0.3], np.float32)}
    keys = {"a": jax.random.split(jax.random.PRNGKey(0), 8), "b": jax.random.split(jax.random.PRNGKey(1), 8)}
    scores = PrefixScores(_fake_evaluate(calls), agents, keys, {"a": 0.0, "b": 1.0}, chunk=4)
    first = scores.mean_errors([0, 1, 2], 2)
    again = scores.mean_errors([0, 2], 8)  # agent 1 dropped, 0 and 2 go on to all 8 episodes
    assert scores.pairs_flown == 3 * 2 + 2 * 6
    assert set(calls) == {4}  # one batch shape throughout (padded chunks)
    for scenario_row, (name, offset) in enumerate((("a", 0.0), ("b", 1.0))):
        words = jax.random.key_data(keys[name])[:, 0].astype(np.float32) / 1e10
        np.testing.assert_allclose(first[scenario_row], agents["w"] + offset + words[:2].mean(), rtol=1e-6)
        np.testing.assert_allclose(again[scenario_row], agents["w"][[0, 2]] + offset + words.mean(), rtol=1e-6)


def test_asking_for_more_episodes_than_the_lists_hold_is_refused():
    scores = PrefixScores(_fake_evaluate([]), {"w": np.zeros(1, np.float32)},
                          {"a": jax.random.split(jax.random.PRNGKey(0), 4)}, {"a": 0.0}, chunk=2)
    try:
        scores.mean_errors([0], 5)
    except ValueError as error:
        assert "5 episodes" in str(error)
    else:
        raise AssertionError("expected a ValueError")
