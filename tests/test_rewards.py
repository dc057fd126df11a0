"""Reward terms: shapes and bounds, achievement band edges, per-kind weights, staging, env metrics.

Unit checks evaluate the terms on grids; the in-env checks reuse the shared rollouts of
test_env_common (no extra compile) and recompute the terms from the logged image error.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import test_env_common as h
from uavjax.config import REWARDS, ConfigError, RewardConfig
from uavjax.env.rewards import (TERMS, acceleration_term, achievement_term, error_term, make_reward_params,
                                reward_terms, velocity_term)

pytestmark = h.ONE_WORKER  # the shared rollout compiles and runs once, on one worker

# unequal levels, so that a wrong band shows up as a wrong value
CONFIG = RewardConfig(achievement_bands=(0.4, 0.2, 0.1, 0.05, 0.025), achievement_levels=(0.1, 0.2, 0.3, 0.4, 0.5),
                      velocity_weight=0.3, accel_weight=0.2, error_scale=0.5)
PARAMS = make_reward_params(CONFIG, "exponential+achievement")

_terms = jax.jit(jax.vmap(reward_terms, in_axes=(None, 0, 0, 0, 0)))
_achievement = jax.jit(jax.vmap(achievement_term, in_axes=(None, 0)))


def _grid(top, n=401):
    return jnp.linspace(0.0, top, n)


def test_error_term_is_linear_and_decreasing():
    e = _grid(3.0)
    r = np.asarray(jax.vmap(error_term, in_axes=(None, 0))(PARAMS, e))
    assert np.all(np.diff(r) < 0)
    np.testing.assert_allclose(r, -np.asarray(e) / CONFIG.error_scale, rtol=1e-6)
    assert r[0] == 0


@pytest.mark.parametrize("term,weight,scale", [(velocity_term, 0.3, 0.5), (acceleration_term, 0.2, 2.0)])
def test_dynamic_terms_bounded_zero_at_rest_and_monotone(term, weight, scale):
    x = _grid(20 * scale, 2001)
    r = np.asarray(jax.vmap(term, in_axes=(None, 0))(PARAMS, x))
    assert r[0] == 0.0
    assert np.all(r <= 0) and np.all(r >= -weight - 1e-7)
    assert np.all(np.diff(r) <= 0)
    assert np.all(np.diff(r[np.asarray(x) <= 3 * scale]) < 0)  # strictly, where float32 does not yet saturate
    assert r[-1] == pytest.approx(-weight, abs=1e-6)  # saturates at -w
    assert r[np.searchsorted(np.asarray(x), scale)] == pytest.approx(weight * (np.exp(-1) - 1), rel=1e-2)
    # symmetric in the sign of the input (speeds are norms, but the term must not care)
    np.testing.assert_allclose(term(PARAMS, -x), r, rtol=1e-6)


def test_achievement_steps_exactly_at_band_edges():
    bands, levels = np.array(CONFIG.achievement_bands), np.array(CONFIG.achievement_levels)
    eps = 1e-4
    inside = np.asarray(_achievement(PARAMS, jnp.asarray(bands - eps)))
    outside = np.asarray(_achievement(PARAMS, jnp.asarray(bands + eps)))
    # entering band k adds exactly its level; levels of the wider bands are already counted
    np.testing.assert_allclose(inside - outside, levels, atol=1e-6)
    expected_outside = [0.0, 0.1, 0.3, 0.6, 1.0]  # sum of the levels of the wider bands, by hand
    np.testing.assert_allclose(outside, expected_outside, atol=1e-6)
    np.testing.assert_allclose(inside, [0.1, 0.3, 0.6, 1.0, 1.5], atol=1e-6)


def test_achievement_piecewise_constant_between_edges():
    bands = np.array((10.0,) + CONFIG.achievement_bands + (0.0,))
    expected = [0.0, 0.1, 0.3, 0.6, 1.0, 1.5]
    for k in range(len(bands) - 1):
        high, low = bands[k], bands[k + 1]
        e = np.linspace(low + 1e-4, high - 1e-4, 50) if k else np.linspace(0.4 + 1e-4, 10.0, 50)
        np.testing.assert_allclose(_achievement(PARAMS, jnp.asarray(e)), expected[k], atol=1e-6)
    assert float(achievement_term(PARAMS, jnp.float32(0.0))) == pytest.approx(1.5)


def _all_terms(kind, dynamic_terms=True, failed=False):
    params = make_reward_params(CONFIG, kind, dynamic_terms)
    n = 5
    e, v, a = jnp.full(n, 0.03), jnp.full(n, 0.4), jnp.full(n, 1.5)
    out = _terms(params, e, v, a, jnp.full(n, failed))
    return {k: float(v[0]) for k, v in out.items()}


def test_terms_names():
    assert TERMS == ("error", "velocity", "acceleration", "achievement", "precision", "action_rate", "termination")
    assert set(_all_terms("linear")) == set(TERMS)


@pytest.mark.parametrize("kind,active", [
    ("linear", {"error"}),
    ("exponential", {"error", "velocity", "acceleration"}),
    ("achievement", {"achievement"}),
    ("exponential+achievement", {"velocity", "acceleration", "achievement"}),
])
def test_weights_per_kind(kind, active):
    terms = _all_terms(kind)
    for name in ("error", "velocity", "acceleration", "achievement"):
        assert (terms[name] != 0) == (name in active), (kind, name, terms)
    unweighted = {"error": -0.03 / 0.5, "velocity": 0.3 * (np.exp(-(0.4 / 0.5) ** 2) - 1),
                  "acceleration": 0.2 * (np.exp(-(1.5 / 2.0) ** 2) - 1), "achievement": 0.1 + 0.2 + 0.3 + 0.4}
    for name in active:
        assert terms[name] == pytest.approx(unweighted[name], rel=1e-5)
    assert terms["termination"] == 0


def test_every_kind_is_known_and_unknown_raises():
    assert set(REWARDS) == {"linear", "exponential", "achievement", "exponential+achievement"}
    with pytest.raises(ConfigError, match="unknown reward 'quadratic'"):
        make_reward_params(CONFIG, "quadratic")


@pytest.mark.parametrize("kind", REWARDS)
def test_staged_reward_zeroes_the_dynamic_terms(kind):
    full, staged = _all_terms(kind), _all_terms(kind, dynamic_terms=False)
    assert staged["velocity"] == 0 and staged["acceleration"] == 0
    for name in ("error", "achievement", "termination"):
        assert staged[name] == full[name]


def test_termination_term_is_the_penalty():
    config = dataclasses.replace(CONFIG, termination_penalty=7.5)
    params = make_reward_params(config, "linear")
    out = _terms(params, jnp.zeros(2), jnp.zeros(2), jnp.zeros(2), jnp.array([True, False]))
    np.testing.assert_allclose(out["termination"], [-7.5, 0.0])


def test_action_rate_term_is_minus_weight_times_squared_change_for_every_kind():
    """-w |da|^2, whatever the kind; zero with the default weight."""
    change = jnp.array([[0.0, 0.0], [0.3, -0.4], [1.0, 1.0]])
    for kind in REWARDS:
        params = make_reward_params(dataclasses.replace(CONFIG, action_rate_weight=2.0), kind)
        out = jax.vmap(reward_terms, in_axes=(None, 0, 0, 0, 0, 0))(params, jnp.zeros(3), jnp.zeros(3), jnp.zeros(3),
                                                                    jnp.zeros(3, bool), change)
        np.testing.assert_allclose(out["action_rate"], [0.0, -0.5, -4.0], rtol=1e-6)
    default = reward_terms(make_reward_params(CONFIG, "linear"), 0.1, 0.0, 0.0, jnp.array(False), jnp.ones(2))
    assert float(default["action_rate"]) == 0.0


def test_precision_term_is_logarithmic_in_the_error_for_every_kind():
    """-w log(1 + e / s): 0 at zero error, -w log 2 at e = s, its slope at 0 is -w / s; off by default."""
    error = jnp.array([0.0, 0.005, 0.05])
    for kind in REWARDS:
        params = make_reward_params(dataclasses.replace(CONFIG, precision_weight=2.0, precision_scale=0.005), kind)
        out = jax.vmap(reward_terms, in_axes=(None, 0, 0, 0, 0))(params, error, jnp.zeros(3), jnp.zeros(3),
                                                                 jnp.zeros(3, bool))
        np.testing.assert_allclose(out["precision"], [0.0, -2.0 * np.log(2.0), -2.0 * np.log(11.0)], rtol=1e-6)
        slope = jax.grad(lambda e: reward_terms(params, e, 0.0, 0.0, jnp.array(False))["precision"])(0.0)
        np.testing.assert_allclose(slope, -2.0 / 0.005, rtol=1e-5)
    default = reward_terms(make_reward_params(CONFIG, "linear"), 0.1, 0.0, 0.0, jnp.array(False))
    assert float(default["precision"]) == 0.0


# ----------------------------------------------------------------------------- in the env


def _check_sum_and_names(records):
    metrics = records["metrics"]
    assert {k for k in metrics if k.startswith("reward/")} == {f"reward/{t}" for t in TERMS}
    total = sum(metrics[f"reward/{t}"] for t in TERMS)
    np.testing.assert_allclose(records["reward"], total, rtol=1e-5, atol=1e-6)


def _band_sum(error, config):
    total = np.zeros_like(error)
    for band, level in zip(config.achievement_bands, config.achievement_levels):
        total += np.where(error < band, level, 0.0)
    return total


def test_env_reward_is_the_sum_of_logged_terms_default_kind():
    _, r = h.run("mixed")
    _check_sum_and_names(r)
    m, cfg = r["metrics"], h.CONFIG.reward
    assert cfg.kind == "exponential+achievement"
    np.testing.assert_array_equal(m["reward/error"], 0.0)
    np.testing.assert_allclose(m["reward/achievement"], _band_sum(m["image_error"], cfg), atol=1e-6)
    assert m["reward/achievement"].max() >= sum(cfg.achievement_levels) - 1e-6  # PD episodes reach the inner band
    assert m["reward/velocity"].min() < -0.1 and m["reward/acceleration"].min() < -0.01
    assert m["reward/termination"].min() == -cfg.termination_penalty


def test_env_linear_reward_is_minus_the_image_error():
    combo = h.COMBOS[0]
    assert combo[1] == "linear"
    _, r = h.run("mixed", *combo)
    _check_sum_and_names(r)
    m = r["metrics"]
    np.testing.assert_allclose(m["reward/error"], -m["image_error"] / h.CONFIG.reward.error_scale, rtol=1e-6)
    for name in ("velocity", "acceleration", "achievement"):
        np.testing.assert_array_equal(m[f"reward/{name}"], 0.0)


def test_env_staged_reward_has_no_dynamic_terms():
    combo = h.COMBOS[1]
    assert combo[1:] == ("exponential+achievement", False)
    _, r = h.run("mixed", *combo)
    _check_sum_and_names(r)
    m = r["metrics"]
    np.testing.assert_array_equal(m["reward/velocity"], 0.0)
    np.testing.assert_array_equal(m["reward/acceleration"], 0.0)
    assert m["reward/achievement"].max() > 0


def test_env_exponential_reward_has_error_and_dynamic_terms():
    combo = h.COMBOS[2]
    assert combo[1:] == ("exponential", True)
    _, r = h.run("mixed", *combo)
    _check_sum_and_names(r)
    m, cfg = r["metrics"], h.CONFIG.reward
    np.testing.assert_allclose(m["reward/error"], -m["image_error"] / cfg.error_scale, rtol=1e-6)
    np.testing.assert_array_equal(m["reward/achievement"], 0.0)
    velocity_cfg = cfg.velocity_weight, cfg.velocity_scale_m_s
    speed = np.linalg.norm(r["qvel"][..., 1:3], axis=-1)
    expected = velocity_cfg[0] * (np.exp(-(speed / velocity_cfg[1]) ** 2) - 1)
    np.testing.assert_allclose(m["reward/velocity"], expected, atol=1e-5)
