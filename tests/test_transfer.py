"""benchmarks/transfer.py's pieces that need no flight: which PD+FF gains it flies and its two tables."""

import json

from _benchmark_module import benchmark_module

transfer = benchmark_module("transfer")


def test_pd_ff_gains_prefer_the_average_baseline_then_the_prior(tmp_path):
    assert transfer.pd_ff_gains(tmp_path) is None
    (tmp_path / "prior.json").write_text(json.dumps({"kind": "pd_ff", "gains": [8.0, 0.8, 1.0]}))
    assert transfer.pd_ff_gains(tmp_path) == [8.0, 0.8, 1.0]
    tuned = {"ff": {"average": {"gains": [12.0, 2.0, 1.2]}, "fixed": {"gains": [8.0, 1.2, 0.0]}}}
    (tmp_path / "baselines.json").write_text(json.dumps({"tuned": tuned}))
    assert transfer.pd_ff_gains(tmp_path) == [12.0, 2.0, 1.2]


def test_tables_show_every_controller():
    cell = lambda e, c: {"mean_error": e, "failed": c, "crashed": c, "saturated_fraction": 0.1, "episodes": 2}  # noqa: E731
    gain = {"gain_m_s_per_m": [5.8, 8.0], "full_scale_error_m": [0.172, 0.125], "saturated_fraction": 0.051,
            "action_rate": 0.0106, "centred_steps": 10, "live_steps": 20}
    report = {"results": {"nominal": {"fixed": {"rl": cell(0.02, 0), "pd_tuned": cell(0.03, 1), "pd_ff": cell(0.04, 2)}}},
              "command_gain": {"rl": gain}}
    lines = transfer.table(report).splitlines()
    assert "fixed RL / PD / PD+FF" in lines[0]
    assert lines[2] == "| nominal | 0.0200 (0) / 0.0300 (1) / 0.0400 (2) |"
    assert transfer.gain_table(report).splitlines()[2] == "| RL | 5.8, 8.0 | 17.2, 12.5 | 0.051 | 0.0106 | 10 |"
