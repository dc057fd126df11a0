"""The refinement's start (refine.start): TD3's actor, or its bare prior where TD3 did not beat it everywhere; its
learning-rate schedule."""

import jax
import numpy as np
import pytest

from uavjax.config import SCENARIOS, ConfigError, override, Config
from uavjax.td3.networks import actor_init, bare_prior, layer_names
from uavjax.training.refine import choose_start, learning_rate_schedule, scale_of

FIXED, SQUARE = SCENARIOS.index("fixed"), SCENARIOS.index("square")


def _residual_actor(output_scale: float):
    """A residual actor (obs 4, act 2) whose output layer is output_scale everywhere (0 = its prior alone)."""
    params = actor_init((8,), 4, 2, jax.random.PRNGKey(0), prior=np.ones((4, 2), np.float32))
    params = jax.tree.map(np.asarray, params)
    mlp = dict(params["params"]["MLP_0"])
    last = layer_names(mlp)[-1]
    mlp[last] = jax.tree.map(lambda x: np.full_like(x, output_scale), mlp[last])
    return {"params": {**params["params"], "MLP_0": mlp}}


def _output_layer_zero(params) -> bool:
    """Whether every leaf of the actor's MLP output layer is zero."""
    mlp = params["params"]["MLP_0"]
    return all(not np.any(leaf) for leaf in jax.tree.leaves(mlp[layer_names(mlp)[-1]]))


def _reference(trained_errors: dict, prior_errors: dict):
    """A stand-in for make_reference's program: episodes alternate fixed and square; an actor whose output layer is
    zero (the bare prior) scores prior_errors, any other trained_errors."""
    def reference(params, keys):
        table = prior_errors if _output_layer_zero(params) else trained_errors
        scenario = np.array([FIXED, SQUARE] * (len(keys) // 2))
        return np.array([table[s] for s in scenario], np.float32), scenario
    return reference


def test_better_start_keeps_the_trained_actor_only_where_it_beats_its_prior_everywhere():
    trained = _residual_actor(0.1)
    key = jax.random.PRNGKey(1)
    worse_on_fixed = _reference({FIXED: 0.026, SQUARE: 0.030}, {FIXED: 0.025, SQUARE: 0.035})
    actor, errors, start, worst = choose_start(worse_on_fixed, trained, key, 8, "better")
    assert start == "prior" and worst == pytest.approx(0.026 / 0.025)
    assert _output_layer_zero(actor)
    np.testing.assert_allclose(errors[[FIXED, SQUARE]], [0.025, 0.035])  # the prior's: they set the loss scale
    assert np.isnan(errors[SCENARIOS.index("blinking")])  # a scenario not flown has no error and no weight
    assert scale_of(errors)[SCENARIOS.index("blinking")] == 0.0

    better_everywhere = _reference({FIXED: 0.024, SQUARE: 0.030}, {FIXED: 0.025, SQUARE: 0.035})
    actor, errors, start, worst = choose_start(better_everywhere, trained, key, 8, "better")
    assert start == "trained" and actor is trained and worst == pytest.approx(0.024 / 0.025)
    np.testing.assert_allclose(errors[[FIXED, SQUARE]], [0.024, 0.030])

    actor, _, start, worst = choose_start(worse_on_fixed, trained, key, 8, "trained")  # the method's way: as trained
    assert start == "trained" and actor is trained and worst is None


def test_better_start_without_a_prior_is_the_trained_actor():
    plain = jax.tree.map(np.asarray, actor_init((8,), 4, 2, jax.random.PRNGKey(0)))
    reference = lambda params, keys: (np.full(len(keys), 0.03, np.float32), np.zeros(len(keys), int))  # noqa: E731
    actor, _, start, worst = choose_start(reference, plain, jax.random.PRNGKey(1), 4, "better")
    assert actor is plain and start == "trained" and worst is None


def test_bare_prior_zeroes_only_the_output_layer():
    actor = _residual_actor(0.1)
    prior = bare_prior(actor)
    layers = layer_names(actor["params"]["MLP_0"])
    assert _output_layer_zero(prior) and not _output_layer_zero(actor)
    for name in layers[:-1]:
        for a, b in zip(jax.tree.leaves(actor["params"]["MLP_0"][name]), jax.tree.leaves(prior["params"]["MLP_0"][name])):
            np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(prior["params"]["prior"], actor["params"]["prior"])


def test_refine_start_is_checked():
    with pytest.raises(ConfigError, match="refine.start"):
        override(Config(), ["refine.start=prior"])


def test_learning_rate_is_constant_by_default():
    settings = override(Config(), ["refine.iterations=100", "refine.learning_rate=0.002"]).refine
    assert learning_rate_schedule(settings) == 0.002


def test_learning_rate_ramps_up_then_decays_to_its_final_fraction():
    config = override(Config(), ["refine.iterations=100", "refine.learning_rate=0.002", "refine.warmup_steps=10",
                                 "refine.final_rate_fraction=0.1"])
    rate = learning_rate_schedule(config.refine)
    assert float(rate(0)) == pytest.approx(0.002 / 11)
    assert float(rate(10)) == pytest.approx(0.002)
    assert float(rate(55)) == pytest.approx(0.002 * (0.1 + 0.9 * 0.5), rel=1e-5)  # half-way down the cosine
    assert float(rate(100)) == pytest.approx(0.0002, rel=1e-5)
    no_warmup = learning_rate_schedule(override(config, ["refine.warmup_steps=0"]).refine)
    assert float(no_warmup(0)) == pytest.approx(0.002) and float(no_warmup(100)) == pytest.approx(0.0002, rel=1e-5)


def test_final_rate_fraction_is_checked():
    with pytest.raises(ConfigError, match="refine.final_rate_fraction"):
        override(Config(), ["refine.final_rate_fraction=1.5"])
