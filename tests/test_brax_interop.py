"""brax Env compatibility: brax's own trainers (SAC, PPO) run a few training steps on a TrackingEnv.

Through uavjax.interop.brax_training: the device_put_replicated stand-in (only where this jax lacks
it) and StageEnv (fixed EnvParams behind the plain brax Env API). Tiny sizes, XLA optimisations off
(the test is about the API, not about learning); the returned policy is then run by uavjax's own
episode evaluator.
"""

import functools

import jax
import numpy as np
import pytest

from uavjax.config import override
from uavjax.env.tracking import TrackingEnv
from uavjax.evaluation.rollout import make_evaluator
from uavjax.interop.brax_training import (StageEnv, _device_put_replicated, brax_policy, ensure_brax_compat,
                                          has_device_put_replicated)
from uavjax.presets import preset

CONFIG = override(preset("tiny"), {"env": {"episode_seconds": 1.0}})


@pytest.fixture(scope="module")
def env():
    ensure_brax_compat()
    return TrackingEnv(CONFIG)


@pytest.fixture(autouse=True)
def fast_compile():
    previous = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", True)
    yield
    jax.config.update("jax_disable_most_optimizations", previous)


def test_device_put_replicated_stand_in():
    ensure_brax_compat()
    assert has_device_put_replicated()
    tree = {"a": np.arange(3.0), "b": np.float32(2.0)}
    out = _device_put_replicated(tree, jax.local_devices()[:1])
    assert out["a"].shape == (1, 3) and out["b"].shape == (1,)
    np.testing.assert_array_equal(np.asarray(out["a"][0]), tree["a"])


def test_stage_env_keeps_wrapper_metrics(env):
    stage = StageEnv(env, env.make_params(scenario_weights={"square": 1.0}))
    state = stage.reset(jax.random.PRNGKey(0))
    assert int(state.info["target"].scenario_id) == 1  # square, from the wrapper's params
    state.metrics["reward"] = state.reward  # as brax's EvalWrapper does on reset
    nxt = stage.step(state, np.zeros(env.action_size, np.float32))
    assert set(nxt.metrics) == set(state.metrics)


def _check_policy(env, make_policy, params):
    evaluate = make_evaluator(env, brax_policy(make_policy))
    stacked = jax.tree.map(lambda x: np.asarray(x)[None], params)
    metrics = jax.device_get(evaluate(stacked, jax.random.split(jax.random.PRNGKey(1), 2), env.params))
    assert metrics["mean_error"].shape == (1, 2) and np.all(np.isfinite(metrics["mean_error"]))


@pytest.mark.slow  # brax's own SAC, ~65 s of compiling; the wrappers are checked by the fast tests above
def test_brax_sac_trains_on_tracking_env(env):
    from brax.training.agents.sac import networks, train as sac

    steps = []
    make_policy, params, metrics = sac.train(
        StageEnv(env, env.params), num_timesteps=64, episode_length=env.episode_steps, num_envs=4, num_eval_envs=2,
        batch_size=8, num_evals=2, min_replay_size=16, max_replay_size=256, grad_updates_per_step=1,
        network_factory=functools.partial(networks.make_sac_networks, hidden_layer_sizes=(8, 8)),
        progress_fn=lambda step, m: steps.append(step))
    assert steps and steps[-1] >= 64 and np.isfinite(metrics["eval/episode_reward"])
    _check_policy(env, make_policy, params)


@pytest.mark.slow
def test_brax_ppo_trains_on_tracking_env(env):
    from brax.training.agents.ppo import networks, train as ppo

    make_policy, params, metrics = ppo.train(
        StageEnv(env, env.params), num_timesteps=64, episode_length=env.episode_steps, num_envs=4, num_eval_envs=2,
        batch_size=4, num_minibatches=1, unroll_length=4, num_updates_per_batch=1, num_evals=2,
        network_factory=functools.partial(networks.make_ppo_networks, policy_hidden_layer_sizes=(8, 8),
                                          value_hidden_layer_sizes=(8, 8)))
    assert np.isfinite(metrics["eval/episode_reward"])
    _check_policy(env, make_policy, params)
