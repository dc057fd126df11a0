"""Classical baselines: the gain grid widens where the optimum sits on its edge; PD+FF beats the PD on a
constant-velocity target in the steady phase."""

from __future__ import annotations

import numpy as np
import pytest

from uavjax.config import Config, override
from uavjax.control.pd import pd_ff_action
from uavjax.env.observation import OBS_SIZE, OBS_SLICES, target_velocity_estimate
from uavjax.evaluation import baselines as bl


def test_extend_axis_is_geometric_and_edges_are_found():
    assert bl.extend_axis((1.0, 2.0, 4.0), +1) == (1.0, 2.0, 4.0, 8.0)
    assert bl.extend_axis((1.0, 2.0, 4.0), -1) == (0.5, 1.0, 2.0, 4.0)
    assert bl.extend_axis((0.0, 0.4), +1) == (0.0, 0.4, 0.8)  # from 0: doubles
    assert bl.edge_sides((0.0, 0.4, 0.8), 0.8) == [1]
    assert bl.edge_sides((0.0, 0.4, 0.8), 0.0) == []  # 0 is a natural edge, never extended
    assert bl.edge_sides((0.5, 1.0), 0.5) == [-1]
    assert bl.edge_sides((0.5, 1.0, 2.0), 1.0) == []
    assert bl.edge_sides((0.3,), 0.3) == []  # an axis of one value is held fixed


def _synthetic_tuning(monkeypatch, optimum, max_extensions=6):
    """tune_baselines on a quadratic bowl in log-gain space with its minimum at `optimum` (kp, kd, kff)."""
    target = np.log1p(np.asarray(optimum, np.float64))
    flown = []

    def fake_metrics(env, gains, keys, env_params, chunk=None, policy=bl.classical_policy):
        gains = np.asarray(gains, np.float64).reshape(-1, 3)
        flown.append(len(gains))
        error = np.sum((np.log1p(gains) - target) ** 2, axis=1) + 0.01
        return {"mean_error": np.repeat(error[:, None], 2, axis=1)}

    class Env:
        def make_params(self, scenario_weights):
            return None

    monkeypatch.setattr(bl, "classical_metrics", fake_metrics)
    config = override(Config(), ["pd.tune_kp=1,2,4", "pd.tune_kd=0,0.2,0.4", "pd.tune_kff=0.5,1",
                                 f"pd.tune_max_extensions={max_extensions}", "pd.tune_episodes=2"])
    return bl.tune_baselines(Env(), config, ("fixed", "square")), flown


def test_grid_widens_until_the_optimum_is_inside(monkeypatch):
    tuned, flown = _synthetic_tuning(monkeypatch, optimum=(20.0, 1.5, 1.0))
    axes = tuned["axes"]
    assert max(axes["kp"]) > 20.0 and max(axes["kd"]) > 1.5  # widened beyond the optimum
    assert tuned["extensions"] and all(e["at_edge"] == [] for f in ("pd", "ff") for e in tuned[f].values())
    kp, kd, kff = tuned["ff"]["average"]["gains"]
    assert kp == 16.0 and kd == pytest.approx(1.6) and kff == 1.0  # the grid point nearest the optimum in log space
    assert tuned["pd"]["square"]["gains"][2] == 0.0  # the PD is the kff = 0 slice
    assert sum(flown) == 2 * tuned["points"]  # every grid point flown once per scenario, never again


def test_grid_does_not_widen_when_the_optimum_is_inside(monkeypatch):
    tuned, _ = _synthetic_tuning(monkeypatch, optimum=(2.0, 0.2, 0.5))
    assert tuned["extensions"] == [] and tuned["axes"]["kp"] == [1.0, 2.0, 4.0]
    assert tuned["ff"]["fixed"]["gains"] == pytest.approx([2.0, 0.2, 0.5])


def test_an_optimum_beyond_the_extension_budget_is_reported_at_the_edge(monkeypatch):
    tuned, _ = _synthetic_tuning(monkeypatch, optimum=(1000.0, 0.2, 0.5), max_extensions=1)
    assert tuned["pd"]["average"]["at_edge"] == ["kp+"]
    assert bl.at_edge_notes(tuned, "fixed")[bl.PD_AVG] == ["kp+"]


def _bowl(monkeypatch, optimum, max_chunk=3 * 3 * 2):
    """classical_metrics replaced by a bowl in log-gain space with its minimum at optimum; returns the policies asked.

    max_chunk: the most points flown at once (default: the configured grid; the baselines' search: GRID_CHUNK)."""
    target = np.log1p(np.asarray(optimum, np.float64))
    policies = []

    def fake_metrics(env, gains, keys, env_params, chunk=None, policy=bl.classical_policy):
        policies.append(policy)
        gains = np.asarray(gains, np.float64).reshape(-1, 3)
        assert chunk is not None and chunk <= max_chunk  # never more than the configured grid at once
        return {"mean_error": np.repeat((np.sum((np.log1p(gains) - target) ** 2, axis=1) + 0.01)[:, None], 2, axis=1)}

    class Env:
        def make_params(self, scenario_weights):
            return None

    monkeypatch.setattr(bl, "classical_metrics", fake_metrics)
    config = override(Config(), ["pd.tune_kp=1,2,4", "pd.tune_kd=0,0.2,0.4", "pd.tune_kff=0.5,1",
                                 "pd.tune_max_extensions=6", "pd.tune_episodes=2"])
    return Env(), config, policies


def test_the_run_pd_is_tuned_on_the_widening_grid_with_kff_held_at_zero(monkeypatch):
    from uavjax.evaluation.pd_tuning import tune_pd

    env, config, policies = _bowl(monkeypatch, optimum=(20.0, 1.5, 1.0))
    gains, search = tune_pd(env, config, ("fixed", "square"))
    assert gains.shape == (2,) and gains[0] == 16.0 and gains[1] == pytest.approx(1.6)  # beyond the configured grid
    grid = np.asarray(search["grid"])
    assert grid.shape[1] == 2 and len(grid) == len(search["objective"]) == len(search["per_scenario"]["fixed"])
    np.testing.assert_allclose(gains, grid[np.argmin(search["objective"])], rtol=1e-6)
    assert search["extensions"] and search["at_edge"] == []
    assert set(policies) == {bl.classical_policy}  # the clipped PD


def test_the_prior_is_tuned_on_the_same_widening_grid_with_its_tanh_policy(monkeypatch):
    from uavjax.training.prior import prior_policy, tune_prior

    env, config, policies = _bowl(monkeypatch, optimum=(2.0, 0.2, 0.3))
    gains, search = tune_prior(env, config, ("fixed", "square"))
    assert set(policies) == {prior_policy}
    assert gains.tolist() == pytest.approx([2.0, 0.2, 0.25])  # below the low edge 0.5 of kff: widened to 0.5 / 2
    assert ["kff-"] in search["extensions"] and search["at_edge"] == []
    assert np.asarray(search["grid"]).shape[1] == 3
    np.testing.assert_allclose(search["objective"], np.mean([search["per_scenario"][s] for s in ("fixed", "square")], 0))


def test_the_run_pd_and_soft_clip_prior_reuse_the_points_the_baselines_flew(monkeypatch):
    """After the baselines (tuned here, or loaded with their scores into a fresh process), the run's PD and the
    soft_clip prior are chosen without flying a point again, and equal what a fresh search chooses."""
    from uavjax.evaluation.pd_tuning import tune_pd
    from uavjax.training.prior import tune_prior

    env, config, policies = _bowl(monkeypatch, optimum=(3.0, 0.3, 1.0))
    config = override(config, ["td3.actor_squash=soft_clip"])
    fresh_pd, _ = tune_pd(env, config, ("fixed", "square"))
    fresh_prior, _ = tune_prior(env, config, ("fixed", "square"))
    env, _, policies = _bowl(monkeypatch, optimum=(3.0, 0.3, 1.0), max_chunk=bl.GRID_CHUNK)  # a new env: nothing known
    tuned = bl.tune_baselines(env, config, ("fixed", "square"))
    flown = len(policies)
    assert tune_pd(env, config, ("fixed", "square"))[0].tolist() == fresh_pd.tolist()
    assert tune_prior(env, config, ("fixed", "square"))[0].tolist() == fresh_prior.tolist()
    assert len(policies) == flown  # nothing flown again
    env, _, policies = _bowl(monkeypatch, optimum=(3.0, 0.3, 1.0))
    bl.remember_scores(env, config, tuned)  # what load_or_tune_baselines does with stored baselines
    assert tune_pd(env, config, ("fixed", "square"))[0].tolist() == fresh_pd.tolist() and policies == []


def test_pd_ff_adds_the_observed_target_velocity_and_kff_zero_is_the_pd():
    scale = np.array([1.34, 1.0])
    # target 0.3 m/s in y seen from a UAV at 0.1 m/s: the offset drifts at (0.3 - 0.1) / 1.34 per second
    rate, own = np.array([0.2 / 1.34, 0.0]), np.array([0.1, 0.0])
    target = target_velocity_estimate(rate, own, scale)
    np.testing.assert_allclose(target, [0.3, 0.0], atol=1e-9)
    np.testing.assert_allclose(pd_ff_action(np.array([2.0, 0.0, 1.0]), np.array([0.1, 0.0]), rate, target),
                               [0.5, 0.0], atol=1e-9)
    np.testing.assert_allclose(pd_ff_action(np.array([2.0, 0.5, 0.0]), np.array([0.1, 0.0]), rate, target),
                               [0.2 + 0.5 * rate[0], 0.0], atol=1e-9)  # kff = 0 is the PD
    obs = np.zeros(OBS_SIZE, np.float32)
    obs[OBS_SLICES["image_offset"]], obs[OBS_SLICES["target_velocity"]] = [0.1, -0.2], [0.3, 0.1]
    np.testing.assert_allclose(bl.classical_policy(np.array([2.0, 0.0, 1.0]), obs), [0.5, -0.3], atol=1e-6)


@pytest.mark.slow  # one env compile (~40 s on the 2-core CPU)
def test_pd_ff_has_a_lower_steady_error_than_the_pd_on_a_constant_velocity_target(tmp_path):
    from uavjax.env.tracking import TrackingEnv
    from uavjax.evaluation.episode_keys import episode_keys

    path = tmp_path / "line.csv"
    path.write_text("t,y,z\n0,-0.6,-0.1\n6,0.6,0.2\n")  # 0.21 m/s along a straight line
    config = override(Config(), [f"env.trajectory_csv={path}", "env.episode_seconds=6"])
    env = TrackingEnv(config)
    keys = episode_keys(config, "test", "csv", 4)
    params = env.make_params(scenario_weights={"csv": 1.0})
    pd, ff = [12.0, 1.2, 0.0], [12.0, 1.2, 1.0]
    metrics = bl.classical_metrics(env, np.array([pd, ff]), keys, params)
    steady = metrics["steady_error"].mean(axis=1)
    assert np.all(metrics["arrived"] == 1) and np.all(metrics["failed"] == 0)
    assert steady[1] < 0.8 * steady[0], steady  # the PD lags a moving target; the feedforward removes much of the lag
    # (measured 0.0131 vs 0.0211 on this path)


def test_the_baseline_store_key_ignores_the_selection_settings_but_not_the_tuning_seed():
    config = Config()
    same = override(config, ["eval.selection_last_per_stage=3", "eval.selection_episodes=64", "eval.episodes=32"])
    assert bl.fingerprint(same) == bl.fingerprint(config)
    assert bl.fingerprint(override(config, ["eval.seed=7"])) != bl.fingerprint(config)
    assert bl.fingerprint(override(config, ["pd.tune_episodes=8"])) != bl.fingerprint(config)


def test_classical_factors_scale_the_prior_to_the_strongest_classical_tracker():
    """Per scenario: least tuning error of the grid / the prior's point's; 1 where the prior is the best or unknown."""
    tuned = {"scores": {"fixed": [[8.0, 1.2, 1.0, 0.025], [12.0, 2.0, 0.0, 0.020], [16.0, 3.333, 0.0, 0.030]],
                        "square": [[8.0, 1.2, 1.0, 0.035], [12.0, 2.0, 0.0, 0.050]]}}
    factors = bl.classical_factors(tuned, [8.0, 1.2000000476837158, 1.0], ("fixed", "square", "random"))
    assert factors == pytest.approx({"fixed": 0.8, "square": 1.0, "random": 1.0})
    assert bl.classical_factors(None, [8.0, 1.2, 1.0], ("fixed",)) == {"fixed": 1.0}  # no baselines: the prior itself
    assert bl.classical_factors(tuned, [9.0, 1.2, 1.0], ("fixed",)) == {"fixed": 1.0}  # the prior not on the grid
