"""experiments/report.py on a hand-made results dict: the headroom table and the strongest-classical line."""

import numpy as np

from experiments.report import strongest_classical_claim, write_report

METRICS = ("mean_error_y", "mean_error_z", "mean_error", "steady_error", "arrival_time_s", "hold_fraction", "failed")


def _rows(mean_error: float, seeds: int | None = None) -> dict:
    shape = (3,) if seeds is None else (seeds, 3)
    return {m: np.full(shape, mean_error if m.startswith(("mean", "steady")) else 0.5).tolist() for m in METRICS}


def _results() -> dict:
    classical = {"pd_tuned": 0.030, "pd_default": 0.070, "pd_avg": 0.029, "pd_per_scenario": 0.028,
                 "pd_ff_avg": 0.027, "pd_ff_per_scenario": 0.026}
    agents = {"uavjax-default": 0.024, "FM-multistage-exp+ach": 0.032}
    test = lambda rl: {sc: {"rl": _rows(rl * scale, 2), **{k: _rows(v * scale) for k, v in classical.items()}}  # noqa: E731
                       for sc, scale in (("fixed", 1.0), ("square", 2.0), ("blinking", 4.0))}
    return {"size": "smoke", "seeds": [0, 1], "device": "cpu", "jax": "0", "pd_gains": [12.0, 1.2],
            "pd_default": [1.0, 0.05], "config": {}, "bound": {"fixed": 0.022, "square": None, "blinking": None},
            "causal_bound": {"fixed": None, "square": None, "blinking": 0.09}, "wall_s": 1.0,
            "learner": {"label": "uavjax-default", "preset": "cpu", "runs": "R/learner"},
            "agents": {label: {"test": test(rl), "chosen": [0, 0], "chosen_epoch": [1, 1]}
                       for label, rl in agents.items()}}


def test_strongest_classical_line_names_the_best_agent_and_the_best_classical_row():
    line, = strongest_classical_claim(_results())
    assert "fixed: uavjax-default 0.0240 vs PD+FF per-scenario 0.0260 (+7.7%)" in line
    assert "square: uavjax-default 0.0480 vs PD+FF per-scenario 0.0520 (+7.7%)" in line


def test_report_has_the_learner_line_and_the_headroom_against_the_bound(tmp_path):
    text = write_report(_results(), tmp_path).read_text()
    assert "uavjax-default: the project's learner, preset 'cpu'" in text
    headroom = text[text.index("### Headroom closed"):]
    # fixed: (0.026 - 0.024) / (0.026 - 0.022) = +0.50; the method's type is worse than the best classical: -1.50
    assert "| uavjax-default | +0.50 | - | - |" in headroom
    assert "| FM-multistage-exp+ach | -1.50 | - | - |" in headroom
    causal = text[text.index("### Headroom closed against the causal bound"):]
    # blinking (x4): PD_best 0.104, the learner 0.096, the causal bound 0.09: (0.104 - 0.096) / (0.104 - 0.09) = 0.57
    assert "| uavjax-default | - | - | +0.57 |" in causal
