"""Transfer across vehicles (uavjax/evaluation/transfer.py): the variants' conditions, the C engine's vehicle, the
tables, and one small flight of the whole table."""

import json

import numpy as np
import pytest
from _benchmark_module import benchmark_module

from uavjax.config import Config, ConfigError, override
from uavjax.deploy.fly_c_engine import c_vehicle, fixed_vehicle
from uavjax.deploy.vehicle_response import velocity_step
from uavjax.env.variants import variant_changes, variant_names
from uavjax.evaluation import conditions as cond
from uavjax.evaluation import transfer as tr


def test_pd_ff_gains_prefer_the_average_baseline_then_the_prior(tmp_path):
    assert tr.pd_ff_gains(tmp_path) is None
    (tmp_path / "prior.json").write_text(json.dumps({"kind": "pd_ff", "gains": [8.0, 0.8, 1.0]}))
    assert tr.pd_ff_gains(tmp_path) == [8.0, 0.8, 1.0]
    tuned = {"ff": {"average": {"gains": [12.0, 2.0, 1.2]}, "fixed": {"gains": [8.0, 1.2, 0.0]}}}
    (tmp_path / "baselines.json").write_text(json.dumps({"tuned": tuned}))
    assert tr.pd_ff_gains(tmp_path) == [12.0, 2.0, 1.2]
    assert list(tr.classical_rows([4.0, 0.2], None)) == ["PD"]


def test_a_variant_is_nominal_conditions_with_its_leaves_held_and_latency_on_top():
    conditions = cond.variant("overshoot_60", extra_latency_steps=2)
    randomization = conditions["randomization"]
    assert randomization["velocity_gain_scale"] == [3.0, 3.0] and randomization["latency_steps"] == [2, 2]
    assert randomization["mass_scale"] == [1.0, 1.0] and conditions["disturbance"] == cond.of_config(Config())["disturbance"]
    assert cond.variant("latency_2", 1)["randomization"]["latency_steps"] == [3, 3]
    assert variant_changes("nominal") == [] and variant_names(" overshoot_60, nominal,overshoot_60") == (
        "overshoot_60", "nominal")
    with pytest.raises(ValueError, match="unknown vehicle variant 'x'"):
        variant_names("nominal,x")
    with pytest.raises(ConfigError, match="eval.selection_variants"):
        override(Config(), ["eval.selection_variants=overshoot_99"])


def test_the_c_engine_flies_one_fixed_vehicle_and_its_step_response():
    config = override(Config(), variant_changes("overshoot_60") + ["randomization.latency_steps=2,2"])
    assert fixed_vehicle(config.randomization)["velocity_gain_scale"] == 3.0
    quad, flight, latency = c_vehicle(config, motor_lag_scale=2.0)
    nominal_quad, nominal_flight, _ = c_vehicle(Config())
    assert latency == 2 and flight.velocity_gain == 3 * nominal_flight.velocity_gain
    np.testing.assert_allclose(flight.attitude_gain, nominal_flight.attitude_gain / 3.8, rtol=1e-6)
    np.testing.assert_allclose(quad.mj_model.actuator_dynprm[:, 0], 2 * nominal_quad.mj_model.actuator_dynprm[:, 0])
    for change, message in (("randomization.velocity_gain_scale=1,3", "must be one value"),
                            ("randomization.mass_scale=1.1,1.1", "randomization.mass_scale must stay")):
        with pytest.raises(ConfigError, match=message):
            fixed_vehicle(override(Config(), [change]).randomization)
    ringing = velocity_step(config)  # the same response as the JAX env's (tests/test_randomization.py)
    assert 0.5 < ringing["overshoot"] < 0.7 and 0.85 < ringing["period_s"] < 1.15, ringing


REPORT_CELL = {"mean_error": 0.02, "failed": 0, "crashed": 1, "gain_m_s_per_m": [5.8, 8.0], "saturated_fraction": 0.1}


def test_tables_show_every_controller_side_by_side():
    step = {"overshoot": 0.61, "period_s": 0.99, "rise_time_s": 0.17, "bandwidth_hz": 1.58}
    margin = {"RL": {"steps": 2, "at_search_limit": False}, "PD": {"steps": -1, "at_search_limit": False},
              "PD+FF": {"steps": 4, "at_search_limit": True}}
    report = {"controllers": ["RL", "PD", "PD+FF"], "policy_dt_s": 0.04,
              "variants": {"overshoot_60": {"description": "rings", "velocity_step": step, "latency_margin": margin}},
              "results": {"overshoot_60": {"fixed": {"RL": REPORT_CELL, "PD": {**REPORT_CELL, "crashed": 0},
                                                     "PD+FF": {**REPORT_CELL, "mean_error": 0.5}}}}}
    lines = tr.table(report).splitlines()
    assert "mean error RL / PD / PD+FF" in lines[0] and "gain y, z ((m/s)/m) RL / PD / PD+FF" in lines[0]
    assert lines[2] == ("| overshoot_60 | fixed | 0.0200 / 0.0200 / 0.5000 | 1 / 0 / 1 | 5.8, 8.0 / 5.8, 8.0 / "
                        "5.8, 8.0 |")
    variants = tr.variant_table(report).splitlines()
    assert "steps of 40 ms" in variants[0] and variants[2] == "| overshoot_60 | rings | 61 | 0.99 | 1.58 | 2 / none / >=4 |"


def _fake_fly(crash_from_latency: dict, steps: int = 30, episodes: int = 3):
    """compare.fly's stand-in: controller c crashes from crash_from_latency[c] steps of latency on, else holds centred."""
    from types import SimpleNamespace

    def fly(env, config, scenario, actors, classical, keys, params, detail=False):
        latency = int(np.asarray(params.randomization.latency_steps)[0])
        traces = {}
        for name in list(actors) + list(classical):
            crash = latency >= crash_from_latency[name]
            offset = np.full((steps, episodes, 2), 0.3 if crash else 0.01, np.float32)
            obs = np.zeros((steps, episodes, 13), np.float32)
            obs[..., :2], obs[..., -1] = offset, 1.0
            traces[name] = SimpleNamespace(image_offset=offset, uav_yz_m=np.zeros_like(offset),
                                           target_yz_m=np.zeros_like(offset), action=np.zeros_like(offset),
                                           alive=np.ones((steps, episodes), np.float32), obs=obs,
                                           failed=np.full(episodes, float(crash)), crashed=np.full(episodes, float(crash)))
        return traces

    return fly


def test_the_table_searches_each_controllers_latency_margin(monkeypatch):
    """Flights stood in for (the real ones: tests/test_evaluate.py's slow transfer test): margins, crashes, gains."""
    from uavjax.env.tracking import make_env

    monkeypatch.setattr(tr, "fly", _fake_fly({"PD": 2, "PD+FF": 99}))
    monkeypatch.setattr(tr, "velocity_step", lambda config: {"overshoot": 0.0, "period_s": None, "rise_time_s": 0.3,
                                                             "bandwidth_hz": 1.0})
    config = Config()
    env = make_env(config)
    report = tr.transfer(env, config, {}, tr.classical_rows([8.0, 1.2], [8.0, 1.2, 1.0]), ["nominal", "latency_2"],
                         ["fixed", "square"], 3, max_extra=3)
    margins = {v: report["variants"][v]["latency_margin"] for v in ("nominal", "latency_2")}
    assert margins["nominal"]["PD"] == {"steps": 1, "at_search_limit": False}  # crashes from 2 steps on
    assert margins["latency_2"]["PD"] == {"steps": -1, "at_search_limit": False}  # crashes behind the variant
    assert margins["nominal"]["PD+FF"] == {"steps": 3, "at_search_limit": True}
    cell = report["results"]["latency_2"]["square"]
    assert cell["PD"]["crashed"] == 3 and cell["PD+FF"]["crashed"] == 0
    np.testing.assert_allclose(cell["PD+FF"]["gain_m_s_per_m"], 8.0 * config.env.max_speed_m_s / np.asarray(
        env.offset_scale_m), rtol=1e-4)  # kp, in (m/s) of command per m of target motion
    assert "| latency_2 | square |" in tr.table(report) and "| 1 / >=3 |" in tr.variant_table(report)


def test_the_benchmark_needs_a_run_or_the_shipped_baselines(capsys):
    benchmark = benchmark_module("transfer")
    for argv in ([], ["RUN", "--classical-only"]):
        with pytest.raises(SystemExit) as exit_code:
            benchmark.main(argv)
        assert exit_code.value.code == 2 and "give RUN_DIR or --classical-only" in capsys.readouterr().err
