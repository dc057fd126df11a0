"""The window learner (training/window.py): its return against known critic values, its gradient, where windows
start, and its place in the compiled epoch."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavjax.config import ConfigError, override
from uavjax.env.tracking import TrackingEnv
from uavjax.presets import preset
from uavjax.td3 import make_td3
from uavjax.td3.networks import layer_names
from uavjax.training.window import make_window

STEPS, ENVS, CRITIC_VALUE = 3, 2, -40.0


def _config(gradient: str, start: str = "continue"):
    return override(preset("tiny"), {"env": {"episode_seconds": 1.0}, "curriculum": {"training_type": "F"},
                                     "learner": {"actor_gradient": gradient, "window_steps": STEPS,
                                                 "window_envs": ENVS, "window_start": start}})


@pytest.fixture(scope="module")
def env():
    return TrackingEnv(_config("both"))


def _constant_critics(td3, key, constant=CRITIC_VALUE):
    """Critic parameters whose every output is `constant`: the output layers' kernels zero, biases the value."""
    params = td3.init(key).critic_params

    def set_output(tree):
        tree = dict(tree)
        for name, sub in tree.items():
            if isinstance(sub, dict) and "kernel" not in sub:
                tree[name] = set_output(sub)
        dense = [name for name in tree if isinstance(tree[name], dict) and "kernel" in tree[name]]
        if dense:
            last = layer_names({name: tree[name] for name in dense})[-1]
            tree[last] = {"kernel": jnp.zeros_like(tree[last]["kernel"]), "bias": jnp.full_like(tree[last]["bias"],
                                                                                              constant)}
        return tree

    return set_output(params)


def _window_and_td3(env, gradient, start="continue"):
    config = _config(gradient, start)
    td3 = make_td3(config.td3, env.observation_size, env.action_size, learn_actor=False)
    return make_window(config, env, td3), td3, config


def test_both_adds_the_discounted_critic_value_at_the_window_end(env):
    key = jax.random.PRNGKey(3)
    window, td3, config = _window_and_td3(env, "both", "fresh")
    actor = td3.init(key).actor_params
    start = window.begin(window.init(key, env.params, actor), key, env.params)
    np.testing.assert_array_equal(start.info["episode_step"], 0)  # fresh episodes
    returns = jax.jit(window.returns)  # forward only, one program for both critics
    values = {}
    for value in (CRITIC_VALUE, 0.0):
        critics = _constant_critics(td3, key, value)
        np.testing.assert_allclose(td3.critic_values(critics, jnp.zeros((1, env.observation_size)),
                                                     jnp.zeros((1, 2))), value)
        values[value] = float(returns(actor, critics, start, env.params)[1][1])
    # no episode ends within 3 of its 25 steps: the critics add gamma^H V at the end, per env and step
    expected = config.td3.gamma ** STEPS * CRITIC_VALUE / STEPS
    assert values[CRITIC_VALUE] - values[0.0] == pytest.approx(expected, rel=1e-4)


def test_an_update_moves_the_actor_and_continues_its_episodes(env):
    key = jax.random.PRNGKey(4)
    window, td3, _ = _window_and_td3(env, "both")
    td3_state = td3.init(key)
    state = window.init(key, env.params, td3_state.actor_params)
    first = np.asarray(state.env_state.info["episode_step"])
    assert len(set(first.tolist())) > 1  # desynchronised first episodes
    actor, state, metrics = jax.jit(window.update)(td3_state.actor_params, td3_state.target_critic_params, state,
                                                   key, env.params)
    assert np.isfinite(float(metrics["window_return"])) and float(metrics["window_grad_norm"]) > 0
    moved = jax.tree.map(lambda a, b: np.abs(np.asarray(a) - np.asarray(b)).max(), actor, td3_state.actor_params)
    assert max(jax.tree.leaves(moved)) > 0
    # each window continues the last (an episode truncated inside it restarted at step 0)
    np.testing.assert_array_equal(state.env_state.info["episode_step"], (first + STEPS) % env.episode_steps)


def test_learner_options_are_checked():
    with pytest.raises(ConfigError, match="learner.actor_gradient"):
        override(preset("tiny"), ["learner.actor_gradient=simulator"])
    with pytest.raises(ConfigError, match="learner.window_steps"):
        override(preset("tiny"), ["learner.window_steps=0"])
