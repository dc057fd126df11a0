"""The relative (worst-scenario ratio) choice and its successive halving: exact, hand-checked cases."""

import numpy as np
import pytest

from uavjax.evaluation.relative_choice import halving_rounds, last_snapshots, successive_halving, worst_ratio


def test_worst_ratio_is_the_largest_per_scenario_ratio():
    errors = np.array([[0.02, 0.03, 0.01], [0.10, 0.05, 0.20]])  # (S=2, P=3)
    reference = np.array([0.02, 0.10])
    np.testing.assert_allclose(worst_ratio(errors, reference), [1.0, 1.5, 2.0])


def test_worst_ratio_refuses_mismatched_shapes():
    with pytest.raises(ValueError, match="errors must be"):
        worst_ratio(np.ones((2, 3)), np.ones(3))


def test_halving_rounds_double_episodes_and_halve_candidates_to_the_full_count():
    assert halving_rounds(20, 16, 128) == [(20, 16), (10, 32), (5, 64), (3, 128)]
    assert halving_rounds(1, 16, 128) == [(1, 128)]
    assert halving_rounds(5, 128, 128) == [(5, 128)]
    with pytest.raises(ValueError):
        halving_rounds(3, 64, 32)


def test_successive_halving_finds_the_best_and_scores_it_on_all_episodes():
    # candidate k has worst ratio 1 + |k - 6| / 10 (plus noise shrinking with episodes): 6 is best
    calls = []

    def score(indices, episodes):
        calls.append((list(indices), episodes))
        noise = 0.2 / np.sqrt(episodes) * np.sin(np.asarray(indices) * 7.0)
        errors = np.stack([1.0 + np.abs(np.asarray(indices) - 6) / 10 + noise, np.full(len(indices), 0.5)])
        return errors, np.array([1.0, 1.0])

    result = successive_halving(score, 12, 16, 128)
    assert result["chosen"] == 6
    assert calls[-1][1] == 128 and 6 in calls[-1][0]
    assert [episodes for _, episodes in calls] == [16, 32, 64, 128]
    assert len(calls[0][0]) == 12 and len(calls[-1][0]) == 2


def test_last_snapshots_per_stage():
    stages = [1, 1, 1, 1, 2, 2, 2]
    np.testing.assert_array_equal(last_snapshots(stages, 2), [2, 3, 5, 6])
    np.testing.assert_array_equal(last_snapshots(stages, 10), np.arange(7))


def test_validation_cells_add_every_scenario_behind_every_selection_variant():
    from uavjax.config import Config, override
    from uavjax.env.tracking import make_env
    from uavjax.evaluation.selection import validation_cells

    config = override(Config(), ["eval.selection_variants=overshoot_60,double_latency"])
    cells = validation_cells(make_env(config), config, ("fixed", "square"))
    assert list(cells) == ["fixed", "square", "fixed@overshoot_60", "square@overshoot_60", "fixed@double_latency",
                           "square@double_latency"]
    scenario, params = cells["square@overshoot_60"]
    assert scenario == "square" and float(params.randomization.velocity_gain_scale[0]) == 3.0
    np.testing.assert_array_equal(params.scenarios.scenario_weights, cells["square"][1].scenarios.scenario_weights)
    assert int(cells["fixed@double_latency"][1].randomization.latency_steps[1]) == 1
    assert float(cells["fixed"][1].randomization.velocity_gain_scale[1]) == 1.0


@pytest.mark.slow  # trains a tiny residual run: ~40 s on a quiet 2-core CPU, 3 min under load
def test_select_on_a_residual_run_uses_the_relative_rule(tmp_path):
    """A tiny residual run: select halves over the last snapshots, scores them against the prior, says so; with
    eval.selection_variants also behind the 60%-overshoot autopilot."""
    from uavjax.config import override
    from uavjax.evaluation.selection import prior_actor
    from uavjax.td3.networks import layer_names
    from uavjax.presets import preset
    from uavjax.train import train
    from uavjax.training import checkpoint as ckpt
    from uavjax.training.rundir import RunDir

    config = override(preset("tiny"), {"curriculum": {"training_type": "F"}, "train": {"total_env_steps": 480,
                                       "actor_prior": "pd_ff"},
                                       "eval": {"selection_episodes": 4, "selection_first_episodes": 2,
                                                "selection_last_per_stage": 3, "selection_variants": "overshoot_60"}})
    ckpt.write_json(tmp_path / "pd.json", {"tuned_gains": [4.0, 0.2]})
    ckpt.write_json(tmp_path / "prior.json", {"kind": "pd_ff", "gains": [6.0, 0.4, 1.0]})
    config = override(config, {"pd": {"baseline_store": ""}, "eval": {"episodes": 2}})
    summary = train(config, tmp_path, progress=False)  # train selects the agent its closing table shows
    result = RunDir(tmp_path).selection()
    assert summary["selected_agent"]["index"] == result["chosen"]
    assert {"RL (selected)", "RL (final)"} <= set(summary["final_comparison"]["fixed"]["controllers"])
    assert result["rule"] == "relative"
    assert result["candidates"] == [3, 4, 5]  # the last 3 of the 6 snapshots of the one stage
    assert [r["episodes"] for r in result["rounds"]] == [2, 4]
    assert result["cells"] == ["fixed", "fixed@overshoot_60"] and "vehicle variants overshoot_60" in result["criterion"]
    reference = np.asarray(result["rounds"][-1]["reference"])  # each cell against its scenario's own reference
    assert reference.shape == (2,) and reference[0] == reference[1]
    assert result["chosen"] in result["candidates"]
    assert result["beats_prior_on_validation"] == (result["worst_ratio_to_prior"] < 1.0)
    assert (tmp_path / "selection.png").is_file()
    actors, _ = RunDir(tmp_path).pool()
    prior = prior_actor(actors)  # the zeroed-output actor acts as tanh(obs @ prior) exactly
    np.testing.assert_array_equal(prior["params"]["prior"][0], np.asarray(actors["params"]["prior"][0]))
    last = layer_names(prior["params"]["MLP_0"])[-1]
    assert not np.any(prior["params"]["MLP_0"][last]["kernel"])
