"""Config and model errors are one-line messages naming the problem; overrides round-trip."""

import dataclasses
import json
import pathlib
import re

import numpy as np

import pytest

from uavjax.config import (Config, ConfigError, episode_steps, from_dict, load_file, override, physics_substeps,
                           policy_dt, to_dict)
from uavjax.env.targets import load_trajectory_csv
from uavjax.sim.model import ModelError, load_quadrotor

MJCF = pathlib.Path(__file__).resolve().parents[1] / "mjcf" / "quadrotor.xml"


def _raises(error_type, call, *needles):
    with pytest.raises(error_type) as info:
        call()
    message = str(info.value)
    assert "\n" not in message, repr(message)
    assert message.strip() == message and message
    for needle in needles:
        assert needle in message, (needle, message)
    return message


# ----------------------------------------------------------------------------- bad values


@pytest.mark.parametrize("change,needles", [
    ("env.scenario_weights=square:1,zigzag:1", ["unknown scenario 'zigzag'", "env.scenario_weights"]),
    ("curriculum.moving_weights=fixed:1,spiral:1", ["unknown scenario 'spiral'", "curriculum.moving_weights"]),
    ("reward.kind=quadratic", ["unknown reward.kind 'quadratic'", "exponential+achievement"]),
    ("env.physics_rate_hz=0", ["env.physics_rate_hz", "in (0, 10000]", "got 0.0"]),
    ("env.policy_rate_hz=-1", ["env.policy_rate_hz", "in (0, 1000]", "got -1.0"]),
    ("env.policy_rate_hz=30", ["env.physics_rate_hz / env.policy_rate_hz", "whole number", "6.667"]),
    ("env.policy_rate_hz=400", ["env.policy_rate_hz", "must not exceed"]),
    ("td3.lrr=0.1", ["unknown config key 'td3.lrr'", "actor_lr"]),
    ("tdd.actor_lr=0.1", ["unknown config section 'tdd'"]),
    ("env.episode_seconds=abc", ["env.episode_seconds", "'abc'"]),
    ("train.num_envs=2.5", ["train.num_envs", "'2.5'"]),
    ("env.fixed_half_range_m=0.5,0.4,0.3", ["env.fixed_half_range_m", "expected 2 values"]),
    ("env.scenario_weights=csv:1", ["csv", "env.trajectory_csv"]),
    ("reward.achievement_bands=[0.1,0.2];reward.achievement_levels=[0.5,0.5]", ["reward.achievement_bands", "decreasing"]),
    ("reward.achievement_bands=[0.2,0.1]", ["reward.achievement_bands", "reward.achievement_levels", "same"]),
    ("env.camera_hfov_deg=180", ["env.camera_hfov_deg"]),
])
def test_bad_override_is_a_one_line_config_error(change, needles):
    _raises(ConfigError, lambda: override(Config(), change.split(";")), *needles)


def test_override_without_equals_sign():
    _raises(ConfigError, lambda: override(Config(), ["env.episode_seconds"]), "env.episode_seconds", "section.field=value")


def test_override_dict_must_have_sections():
    _raises(ConfigError, lambda: override(Config(), {"env": 3}), "'env'", "section")


def test_derived_rates():
    config = override(Config(), ["env.physics_rate_hz=500", "env.policy_rate_hz=50", "env.episode_seconds=3"])
    assert physics_substeps(config.env) == 10
    assert policy_dt(config.env) == pytest.approx(0.02)
    assert episode_steps(config.env) == 150


# ----------------------------------------------------------------------------- CSV


def test_csv_with_missing_columns(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("t,y\n0,0\n1,0.5\n")
    _raises(ConfigError, lambda: load_trajectory_csv(path), "missing column(s) z (", str(path))


def test_csv_with_non_increasing_time(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("t,y,z\n0,0,0\n1,0.1,0\n1,0.2,0\n2,0.3,0\n")
    _raises(ConfigError, lambda: load_trajectory_csv(path), "strictly increasing", "line 4")


def test_csv_not_numeric_and_too_short(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("t,y,z\n0,0,0\n1,x,0\n")
    _raises(ConfigError, lambda: load_trajectory_csv(path), "line 3", "not numeric")
    path.write_text("t,y,z\n0,0,0\n")
    _raises(ConfigError, lambda: load_trajectory_csv(path), "at least 2 waypoints")
    _raises(ConfigError, lambda: load_trajectory_csv(tmp_path / "none.csv"), "not found", "none.csv")


def test_env_with_a_bad_csv_raises_config_error(tmp_path):
    from uavjax.env.tracking import TrackingEnv

    path = tmp_path / "bad.csv"
    path.write_text("time,y,z\n0,0,0\n1,0.5,0\n")
    config = override(Config(), [f"env.mjcf_path={MJCF}", f"env.trajectory_csv={path}", "env.scenario_weights=csv:1"])
    _raises(ConfigError, lambda: TrackingEnv(config), "missing column(s) t (")


# ----------------------------------------------------------------------------- MJCF


def test_missing_mjcf_file(tmp_path):
    missing = tmp_path / "nowhere" / "quad.xml"
    _raises(ModelError, lambda: load_quadrotor(missing), "not found", str(missing))


def _without_rotor3(drop_actuator: bool) -> str:
    text = MJCF.read_text()
    text, count = re.subn(r'\s*<site name="rotor3"[^>]*/>', "", text)
    assert count == 1
    if drop_actuator:
        text, count = re.subn(r'\s*<general name="thrust3"[^>]*/>', "", text)
        assert count == 1
    return text


def test_mjcf_without_rotor_site(tmp_path):
    path = tmp_path / "no_rotor3.xml"
    path.write_text(_without_rotor3(drop_actuator=True))
    message = _raises(ModelError, lambda: load_quadrotor(path), str(path), "no rotor thrust actuators",
                      "no body-wrench actuators", "need 4 actuators on sites")
    assert "found 3 thrust (thrust1, thrust2, thrust4), 0 moment" in message


def test_mjcf_with_a_sideways_actuator(tmp_path):
    path = tmp_path / "sideways.xml"
    path.write_text(MJCF.read_text().replace('name="thrust2" site="rotor2" gear="0 0 1 0 0 0.016"',
                                             'name="thrust2" site="rotor2" gear="1 0 0 0 0 0.016"'))
    message = _raises(ModelError, lambda: load_quadrotor(path), "no rotor thrust actuators", "1 other (thrust2)")
    assert message.startswith(f"MJCF {path}:")


def test_mjcf_without_ctrlrange_or_camera(tmp_path):
    path = tmp_path / "unlimited.xml"
    path.write_text(MJCF.read_text().replace('dynprm="0.03" ctrlrange="0 3.0"/>\n    <general name="thrust2"',
                                             'dynprm="0.03"/>\n    <general name="thrust2"'))
    _raises(ModelError, lambda: load_quadrotor(path), "'thrust1'", "ctrlrange")
    path.write_text(MJCF.read_text().replace('<site name="camera"', '<site name="eye"'))
    _raises(ModelError, lambda: load_quadrotor(path), "site named 'camera'")


def test_mjcf_whose_actuator_names_a_missing_site(tmp_path):
    path = tmp_path / "dangling.xml"
    path.write_text(_without_rotor3(drop_actuator=False))  # MuJoCo itself rejects it: one line, naming the site
    _raises(ModelError, lambda: load_quadrotor(path), "rotor3", str(path))


def test_mjcf_with_a_parse_error(tmp_path):
    path = tmp_path / "broken.xml"
    path.write_text(MJCF.read_text().replace("</worldbody>", ""))
    _raises(ModelError, lambda: load_quadrotor(path), str(path))


def test_mjcf_with_actuators_in_another_order_gets_a_matching_mixer(tmp_path):
    """The mixer follows the actuators, so any order flies: the same wrench gives the same rotor thrusts."""
    text = MJCF.read_text()
    one = re.search(r'<general name="thrust1"[^>]*/>', text).group(0)
    two = re.search(r'<general name="thrust2"[^>]*/>', text).group(0)
    path = tmp_path / "swapped.xml"
    path.write_text(text.replace(one, "@@").replace(two, one).replace("@@", two))
    swapped, original = load_quadrotor(path), load_quadrotor(MJCF)
    wrench = [5.0, 0.01, -0.02, 0.003]
    np.testing.assert_allclose(swapped.mixer @ wrench, (original.mixer @ wrench)[[1, 0, 2, 3]], atol=1e-12)


def test_env_with_a_missing_mjcf_raises_model_error(tmp_path):
    from uavjax.env.tracking import TrackingEnv

    config = override(Config(), [f"env.mjcf_path={tmp_path / 'missing.xml'}"])
    _raises(ModelError, lambda: TrackingEnv(config), "missing.xml")


# ----------------------------------------------------------------------------- round trips


CHANGES = {
    "env": {"episode_seconds": 3.0, "scenario_weights": {"square": 1.0, "circle": 2.0},
            "fixed_half_range_m": [0.5, 0.4], "camera_stabilized": False},
    "reward": {"kind": "linear", "achievement_bands": [0.3, 0.1], "achievement_levels": [0.5, 0.25]},
    "train": {"num_envs": 8, "pd_mix_schedule": "constant"},
    "td3": {"hidden_sizes": [32, 16], "actor_lr": 0.001},
}
STRINGS = [
    "env.episode_seconds=3", "env.scenario_weights=square:1,circle:2", "env.fixed_half_range_m=0.5,0.4",
    "env.camera_stabilized=false", "reward.kind=linear", "reward.achievement_bands=[0.3, 0.1]",
    "reward.achievement_levels=0.5,0.25", "train.num_envs=8", "train.pd_mix_schedule=constant",
    "td3.hidden_sizes=32,16", "td3.actor_lr=1e-3",
]


def _check_changes(config):
    assert config.env.episode_seconds == 3.0
    assert config.env.scenario_weights == {"square": 1.0, "circle": 2.0}
    assert config.env.fixed_half_range_m == (0.5, 0.4)
    assert config.env.camera_stabilized is False
    assert config.reward.kind == "linear"
    assert config.reward.achievement_bands == (0.3, 0.1) and config.reward.achievement_levels == (0.5, 0.25)
    assert config.train.num_envs == 8 and isinstance(config.train.num_envs, int)
    assert config.td3.hidden_sizes == (32, 16) and config.td3.actor_lr == 1e-3
    # untouched fields keep their defaults
    assert config.env.physics_rate_hz == Config().env.physics_rate_hz
    assert config.flight == Config().flight


def test_override_from_strings():
    _check_changes(override(Config(), STRINGS))


def test_override_from_dict_and_files_agree_with_strings(tmp_path):
    from_strings = override(Config(), STRINGS)
    assert override(Config(), CHANGES) == from_strings
    toml = tmp_path / "run.toml"
    toml.write_text(
        "[env]\nepisode_seconds = 3.0\nfixed_half_range_m = [0.5, 0.4]\ncamera_stabilized = false\n"
        "[env.scenario_weights]\nsquare = 1.0\ncircle = 2.0\n"
        "[reward]\nkind = \"linear\"\nachievement_bands = [0.3, 0.1]\nachievement_levels = [0.5, 0.25]\n"
        "[train]\nnum_envs = 8\npd_mix_schedule = \"constant\"\n"
        "[td3]\nhidden_sizes = [32, 16]\nactor_lr = 1e-3\n"
    )
    assert override(Config(), load_file(toml)) == from_strings
    js = tmp_path / "run.json"
    js.write_text(json.dumps(CHANGES))
    assert override(Config(), load_file(js)) == from_strings


def test_bad_config_files(tmp_path):
    _raises(ConfigError, lambda: load_file(tmp_path / "none.toml"), "not found")
    broken = tmp_path / "broken.toml"
    broken.write_text("[env\nepisode_seconds = 3\n")
    _raises(ConfigError, lambda: load_file(broken), "cannot parse", str(broken))


def test_to_dict_from_dict_round_trip():
    for config in (Config(), override(Config(), STRINGS)):
        values = to_dict(config)
        json.dumps(values)  # JSON-ready
        assert from_dict(values) == config
        assert from_dict(json.loads(json.dumps(values))) == config
        assert values["env"]["scenario_weights"] == dict(config.env.scenario_weights)
        assert set(values) == {f.name for f in dataclasses.fields(Config)}


def test_override_leaves_the_original_alone():
    base = Config()
    changed = override(base, ["env.episode_seconds=3"])
    assert base == Config() and changed.env.episode_seconds == 3.0
    assert override(base, []) == base
