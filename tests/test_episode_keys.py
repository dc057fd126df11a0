"""Separate episode streams: test paths of the random scenario are never flown in training, tuning or validation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavjax.config import override
from uavjax.env.targets import target_position
from uavjax.env.tracking import TrackingEnv
from uavjax.evaluation.episode_keys import episode_keys, purpose_seed, scenario_keys
from uavjax.presets import preset
from uavjax.training.learner import make_stage, make_train

EPISODES_PER_ENV = 4  # training episodes followed per env (the autoreset chain)


def test_streams_differ_per_purpose_and_scenario():
    config = preset("tiny")
    keys = {(p, s): np.asarray(episode_keys(config, p, s, 8))  # raw uint32 key data (8, 2)
            for p in ("test", "tuning", "validation") for s in ("random", "fixed")}
    flat = {k: {tuple(row.ravel()) for row in v} for k, v in keys.items()}
    names = list(flat)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert not flat[a] & flat[b], (a, b)
    np.testing.assert_array_equal(episode_keys(config, "test", "random", 8), scenario_keys(config.eval.seed, "random", 8))
    with pytest.raises(ValueError, match="unknown episode purpose 'train'"):
        purpose_seed(0, "train")


@pytest.mark.slow  # compiles the learner's init and the env reset (~30 s on the 2-core CPU)
def test_random_test_paths_differ_from_training_paths():
    # the worst case for stream separation: the training seed equals the evaluation seed
    config = override(preset("tiny"), {"train": {"num_envs": 16, "seed": 12345}, "eval": {"seed": 12345, "episodes": 16},
                                       "env": {"scenario_weights": {"random": 1.0}}})
    env = TrackingEnv(config)
    stage = make_stage(config, env, {"random": 1.0}, np.array([4.0, 0.2]))
    state = jax.jit(make_train(config, env).init)(jax.random.PRNGKey(config.train.seed), stage)
    reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    training, starts = [], state.env_state
    for _ in range(EPISODES_PER_ENV):  # an episode's autoreset key is the info["rng"] its reset kept
        training.append(starts.info["target"])
        starts = reset(jax.vmap(jax.random.wrap_key_data)(starts.info["rng"]), stage.env)
    test = reset(episode_keys(config, "test", "random"), stage.env).info["target"]
    times = jnp.linspace(0.0, config.env.episode_seconds, 50)
    path = jax.jit(jax.vmap(jax.vmap(target_position, in_axes=(0, None, None)), in_axes=(None, 0, None)))
    train_paths = np.concatenate([np.asarray(path(times, t, stage.env.scenarios)) for t in training])  # (E, T, 2)
    test_paths = np.asarray(path(times, test, stage.env.scenarios))
    assert np.all(np.asarray(test.scenario_id) == np.asarray(training[0].scenario_id))  # all random paths
    gap = np.abs(train_paths[:, None] - test_paths[None]).max(axis=(2, 3))  # (train, test) largest distance
    assert gap.min() > 0.01, gap.min()
    same_stream = np.abs(test_paths[:, None] - test_paths[None]).max(axis=(2, 3))
    assert np.all(np.diag(same_stream) == 0)  # the check can see equal paths
