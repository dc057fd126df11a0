"""The experiment runner end to end at smoke size: vmapped seeds, selection, test, report."""

import json

import pytest

from experiments.run_experiment import agent_types, run


@pytest.mark.slow  # ~110 s: 4 agent types x 2 seeds compiled and trained
def test_experiment_smoke_writes_report_tables_claims_and_figures(tmp_path):
    results = run("smoke", [0, 1], tmp_path, smoke=True, log=lambda *_: None)
    labels = set(results["agents"])
    assert labels == {"F-lin", "FM-multistage-lin", "F-exp+ach", "FM-multistage-exp+ach"}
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
