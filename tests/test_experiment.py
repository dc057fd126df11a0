"""The experiment runner end to end at smoke size: vmapped seeds, selection, test, report."""

import json

import pytest

from experiments.run_experiment import LEARNER_LABEL, agent_types, run
from uavjax.config import ConfigError

METHOD_SMOKE_TYPES = ["F-lin", "FM-multistage-lin", "F-exp+ach", "FM-multistage-exp+ach"]


def test_an_unknown_agent_type_is_refused_before_any_work(tmp_path):
    with pytest.raises(ConfigError, match="unknown agent type FM-nope .*known: uavjax-default, F-lin"):
        run("smoke", [0], tmp_path / "out", smoke=True, log=lambda *_: None, types=["F-lin", "FM-nope"])
    assert not (tmp_path / "out").exists()


@pytest.mark.slow  # ~110 s: 4 agent types x 2 seeds compiled and trained
def test_experiment_smoke_writes_report_tables_claims_and_figures(tmp_path):
    results = run("smoke", [0, 1], tmp_path, smoke=True, log=lambda *_: None, types=METHOD_SMOKE_TYPES)
    labels = set(results["agents"])
    assert labels == set(METHOD_SMOKE_TYPES)
    assert len(agent_types(smoke=False)) == 12  # 4 rewards x (F, FM multistage, FM one-stage)
    for agent in results["agents"].values():
        assert len(agent["chosen"]) == 2  # one chosen agent per seed
        per_seed = agent["test"]["fixed"]["rl"]["mean_error"]
        assert len(per_seed) == 2 and len(per_seed[0]) == 3  # seeds x episodes
    # the reward kind reaches training: the linear reward is never positive, exp+ach is not linear
    assert results["agents"]["F-lin"]["last_train_reward"] < 0
    linear, exp_ach = (results["agents"][a]["last_train_reward"] for a in ("F-lin", "F-exp+ach"))
    assert linear != pytest.approx(exp_ach, abs=1e-3), (linear, exp_ach)  # not just float noise apart
    saved = json.loads((tmp_path / "results.json").read_text())
    assert set(saved["agents"]) == labels
    report = (tmp_path / "report.md").read_text()
    for text in ("Multistage beats one-stage", "Maximum error reduction", "Where RL does not beat the tuned PD",
                 "### fixed", "### square", "### blinking", "PD tuned", "PD default"):
        assert text in report
    for scenario in ("fixed", "square", "blinking"):
        assert (tmp_path / f"box_{scenario}.png").stat().st_size > 1000


@pytest.mark.slow  # ~3 min on 2 cores: uavjax.train at toy size (baselines, TD3, refinement, selection) and one method type
def test_the_projects_learner_runs_beside_the_method_and_a_finished_run_is_reused(tmp_path):
    results = run("smoke", [0], tmp_path, smoke=True, log=lambda *_: None, types=[LEARNER_LABEL, "F-lin"])
    assert list(results["agents"]) == [LEARNER_LABEL, "F-lin"]  # the project's learner first
    learner = results["agents"][LEARNER_LABEL]
    assert len(learner["chosen"]) == 1 and len(learner["test"]["random"]["rl"]["mean_error"][0]) == 3
    assert set(learner["test"]["fixed"]) >= {"rl", "pd_tuned", "pd_ff_avg", "pd_ff_per_scenario"}
    assert (tmp_path / "learner" / "seed_0" / "summary.json").is_file()
    report = (tmp_path / "report.md").read_text()
    assert "Against the strongest classical baseline" in report and "the project's learner" in report
    logged = []
    again = run("smoke", [0], tmp_path, smoke=True, log=logged.append, types=[LEARNER_LABEL])
    assert not any("training" in line and "seed_0" in line for line in logged)  # the finished run was reused
    assert again["agents"][LEARNER_LABEL]["test"] == learner["test"]
