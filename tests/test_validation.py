"""Every input validated: config values (table and fuzz), config files, trajectory CSVs, MJCF wrapping.

A bad value is a one-line ConfigError/ModelError naming the field and what is allowed; on the command
line, exit code 2, one line on stderr, no traceback, and nothing written.
"""

import dataclasses
import json
import math
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uavjax.config import (MAX_BATCH_ENVS, RENAMED_KEYS, RULES, Config, ConfigError, EnvConfig, episode_steps,
                           from_dict, load_file, override, physics_substeps, to_dict, validate,
                           visible_half_extent_m)
from uavjax.env.target_paths import load_trajectory_csv
from uavjax.presets import PRESETS, build_config
from uavjax.sim.model import ModelError, allocation_is_singular, load_quadrotor
from uavjax.sim.wrap import main as wrap_main

ROOT = pathlib.Path(__file__).resolve().parents[1]
MJCF = ROOT / "mjcf" / "quadrotor.xml"
MICRO = ROOT / "mjcf" / "micro_quadrotor.xml"
FIELDS = [f"{s.name}.{f.name}" for s in dataclasses.fields(Config) for f in dataclasses.fields(getattr(Config(), s.name))]


def _one_line(error_type, call, *needles) -> str:
    with pytest.raises(error_type) as info:
        call()
    message = str(info.value)
    assert message and "\n" not in message and message.strip() == message and len(message) < 600, repr(message)
    for needle in needles:
        assert needle in message, (needle, message)
    return message


# ----------------------------------------------------------------------------- the rule table


def test_every_field_has_one_rule_with_bounds():
    assert sorted(RULES) == sorted(FIELDS)
    for name in FIELDS:
        section, field = name.split(".")
        default = getattr(getattr(Config(), section), field)
        rule = RULES[name]
        numeric = not isinstance(default, (bool, str)) and not (isinstance(default, tuple) and not default)
        if numeric:
            assert rule.low is not None and rule.high is not None and math.isfinite(rule.high), name


def test_defaults_and_presets_are_valid():
    validate(Config())
    for name in PRESETS:
        build_config(name)


@pytest.mark.parametrize("change,needles", [
    ("train.seed=1e30", ["train.seed", "[0, 2147483647]", "32-bit", "got 1e+30"]),
    ("train.seed=-1", ["train.seed"]),
    ("train.num_envs=1e30", ["train.num_envs", f"[1, {MAX_BATCH_ENVS}]"]),
    ("td3.buffer_size=1e30", ["td3.buffer_size", "GB"]),
    ("td3.hidden_sizes=64,1e30", ["td3.hidden_sizes", "[1, 4096]"]),
    ("td3.hidden_sizes=[]", ["td3.hidden_sizes", "1 to 8"]),
    ("env.physics_rate_hz=1e30", ["env.physics_rate_hz", "(0, 10000]"]),
    ("flight.velocity_gain=nan", ["flight.velocity_gain", "finite", "got nan"]),
    ("flight.rate_gain=-60", ["flight.rate_gain", "(0, 10000]"]),
    ("flight.attitude_gain=inf", ["flight.attitude_gain"]),
    ("flight.max_command_tilt_deg=-30", ["flight.max_command_tilt_deg", "(0, 90)"]),
    ("flight.max_command_tilt_deg=90", ["flight.max_command_tilt_deg", "(0, 90)", "no vertical thrust"]),
    ("pd.tune_episodes=0", ["pd.tune_episodes", "[1, "]),
    ("pd.kp=-1", ["pd.kp", "[0, 1000]"]),
    ("disturbance.offset_noise_std=-0.1", ["disturbance.offset_noise_std", "[0, 10]"]),
    ("disturbance.gust_force_std_n=nan", ["disturbance.gust_force_std_n"]),
    ("eval.episodes=1e9", ["eval.episodes", "kB of env state"]),
    ("eval.episodes=200000", ["eval.episodes", "traced steps", "GB", "at most 167772"]),
    ("env.episode_seconds=0.001", ["env.episode_seconds", "one policy step"]),
    ("td3.buffer_size=100;td3.batch_size=32;train.num_envs=128", ["td3.buffer_size", "train.num_envs"]),
    ("train.vector_steps_per_epoch=100000;train.updates_per_step=100", ["gradient updates per epoch"]),
    ("env.camera_stabilized=2", ["env.camera_stabilized", "true or false"]),
    ("env.square_side_m=0.9,0.3", ["env.square_side_m", "low <= high"]),
    ("env.circle_radius_m=0,0.5", ["env.circle_radius_m", "(0, 100]"]),
    ("env.scenario_weights=fixed:inf", ["env.scenario_weights[fixed]"]),
    ("randomization.latency_steps=0,9", ["randomization.latency_steps", "[0, 8]"]),
    ("env.mjcf_path=", ["env.mjcf_path"]),
])
def test_bad_values_are_one_line_errors_saying_what_is_allowed(change, needles):
    _one_line(ConfigError, lambda: override(Config(), change.split(";")), *needles)


@pytest.mark.parametrize("old", sorted(RENAMED_KEYS))
def test_renamed_keys_name_their_replacement_everywhere(old, tmp_path):
    new = RENAMED_KEYS[old].split()[0]
    assert new in FIELDS
    section, field = old.split(".")
    _one_line(ConfigError, lambda: override(Config(), [f"{old}=3"]), old, new)  # --set
    _one_line(ConfigError, lambda: override(Config(), {section: {field: 3}}), old, new)  # a config file
    from uavjax.training.checkpoint import CheckpointError, write_json
    from uavjax.training.rundir import RunDir, run_header

    saved = to_dict(Config())
    saved[section][field] = saved[section].pop(new.split(".")[1])
    write_json(tmp_path / "config.json", {**run_header(), "label": "x", "config": saved})  # a saved run config
    _one_line(CheckpointError, lambda: RunDir(tmp_path), "config.json", old, new)


# ----------------------------------------------------------------------------- fuzz

def _values():
    numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10 ** 40, 10 ** 40),
                        st.sampled_from([0, 1, -1, 0.5, 1e30, 1e39, -1e-30, 2 ** 31, 2 ** 20 + 1, 1e9]))
    scalars = st.one_of(numbers, st.booleans(), st.none(), st.text(max_size=12),
                        st.sampled_from(["nan", "inf", "-1", "1e30", "fixed:1", "[1, 2]", "true", "csv:1", ""]))
    return st.one_of(scalars, st.lists(numbers, max_size=4), st.lists(scalars, max_size=3),
                     st.dictionaries(st.sampled_from(["fixed", "square", "zigzag", "csv"]), numbers, max_size=3))


def _check_accepted(config: Config) -> None:
    """An accepted config is one the code can use: validate passes, sizes bounded, round trip exact."""
    validate(config)
    assert physics_substeps(config.env) >= 1 and episode_steps(config.env) >= 1
    assert 1 <= config.train.num_envs <= MAX_BATCH_ENVS and config.eval.episodes <= MAX_BATCH_ENVS
    for values in dataclasses.asdict(config).values():
        for value in values.values():
            items = value.values() if isinstance(value, dict) else value if isinstance(value, tuple) else [value]
            assert all(math.isfinite(v) for v in items if isinstance(v, (int, float))), value
    assert from_dict(json.loads(json.dumps(to_dict(config)))) == config


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fields=st.lists(st.sampled_from(FIELDS + sorted(RENAMED_KEYS) + ["env.nope", "nope.x"]), min_size=1,
                       max_size=3), data=st.data())
def test_fuzz_config_values_give_a_valid_config_or_one_line_error(fields, data):
    values = {name: data.draw(_values(), label=name) for name in fields}
    as_file: dict = {}
    for name, value in values.items():
        section, field = name.split(".")
        as_file.setdefault(section, {})[field] = value
    as_strings = [f"{name}={json.dumps(v) if isinstance(v, (list, dict)) else v}" for name, v in values.items()]
    for changes in (as_file, as_strings):
        try:
            config = override(Config(), changes)
        except ConfigError as error:
            message = str(error)
            assert message and "\n" not in message and len(message) < 600, repr(message)
        else:
            _check_accepted(config)


def _csv_rows():
    cell = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64), st.integers(-10 ** 7, 10 ** 7),
                     st.sampled_from([0.0, 0.5, -0.5, 1e6, 1e39, -1e39, 8.0, 100.0, 1e-9]),
                     st.sampled_from(["x", "", "nan", "1e39", "inf"]))
    return st.lists(st.tuples(cell, cell, cell), max_size=8)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(header=st.sampled_from(["t,y,z", "t, y, z", "time,y,z", "t,y", "", "z,y,t"]), rows=_csv_rows(),
       sort=st.booleans())
def test_fuzz_trajectory_csv_loads_a_usable_path_or_one_line_error(tmp_path, header, rows, sort):
    env = EnvConfig()
    if sort:
        rows = sorted(rows, key=lambda r: r[0] if isinstance(r[0], (int, float)) and not math.isnan(r[0]) else 0)
    path = tmp_path / "fuzz.csv"
    path.write_text(header + "\n" + "".join(",".join(map(str, row)) + "\n" for row in rows))
    try:
        times, yz = load_trajectory_csv(path, env)
    except ConfigError as error:
        assert "\n" not in str(error) and len(str(error)) < 600, repr(str(error))
        return
    assert np.all(np.isfinite(times)) and np.all(np.isfinite(yz)) and np.all(np.diff(times) > 0)
    assert np.all(np.abs(yz) <= np.asarray(visible_half_extent_m(env)) + 1e-6)
    assert times[0] < env.episode_seconds and times[-1] > 0


# ----------------------------------------------------------------------------- config files


@pytest.mark.parametrize("name,text,needles", [
    ("list.json", '["cpu"]', ["top level must be a table", "list"]),
    ("string.json", '"cpu"', ["top level must be a table", "str"]),
    ("number.json", "3", ["top level must be a table"]),
    ("preset_list.toml", 'preset = ["cpu"]\n', ["'preset' must be one preset name", "['cpu']"]),
    ("preset_unknown.toml", 'preset = "huge"\n', ["unknown preset 'huge'", "known: cpu"]),
    ("section_value.toml", "env = 3\n", ["'env' must be a section"]),
    ("section_list.json", '{"train": [1, 2]}', ["'train' must be a section"]),
    ("weights_list.json", '{"env": {"scenario_weights": [1]}}', ["env.scenario_weights", "cannot read"]),
    ("string_for_number.toml", '[train]\nseed = "many"\n', ["train.seed", "'many'"]),
    ("list_for_string.toml", '[reward]\nkind = ["linear"]\n', ["reward.kind", "a string"]),
    ("bool_for_int.json", '{"train": {"num_envs": true}}', ["train.num_envs", "an integer"]),
    ("huge.toml", "[env]\nstandoff_m = 1e400\n", ["env.standoff_m", "inf"]),
    ("binary.toml", None, ["cannot parse"]),
])
def test_config_files_of_the_wrong_shape(tmp_path, name, text, needles):
    path = tmp_path / name
    if text is None:
        path.write_bytes(b"\xff\xfe\x00garbage")
    else:
        path.write_text(text)
    _one_line(ConfigError, lambda: build_config(None, str(path)), *needles)


def test_a_directory_as_config_file(tmp_path):
    _one_line(ConfigError, lambda: load_file(tmp_path), "not found", "a directory")


def test_a_config_file_names_its_preset_and_the_flag_wins(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('preset = "tiny"\n[train]\nseed = 3\n')
    config = build_config(None, str(path))
    assert config.train.num_envs == 4 and config.train.seed == 3  # tiny's num_envs
    assert build_config("cpu", str(path), ["train.seed=5"]).train.num_envs == 32
    assert build_config("cpu", str(path), ["train.seed=5"]).train.seed == 5


# ----------------------------------------------------------------------------- trajectory CSV


def _csv(tmp_path, rows) -> pathlib.Path:
    path = tmp_path / "path.csv"
    path.write_text("t,y,z\n" + "".join(f"{t},{y},{z}\n" for t, y, z in rows))
    return path


@pytest.mark.parametrize("rows,needles", [
    ([(0, 0, 0), (1, 1e39, 0)], ["line 3", "not finite in float32"]),
    ([(0, 0, 0), (1, 1e6, 0)], ["line 3", "outside what the camera sees", "|y| <= 3.9"]),
    ([(0, 0, 0), (1, 0, -3)], ["line 3", "|z| <= 2.44"]),
    ([(9, 0, 0), (12, 0.5, 0)], ["t = 9 to 12 s", "outside the episode (0 to 8 s)", "stand still"]),
    ([(-5, 0, 0), (-1, 0.5, 0)], ["outside the episode"]),
    ([(0, 0, 0), (1e6, 0, 0), (1e6 + 0.01, 0, 0)], ["closer than float32 resolves"]),
])
def test_bad_trajectories(tmp_path, rows, needles):
    path = _csv(tmp_path, rows)
    _one_line(ConfigError, lambda: load_trajectory_csv(path, EnvConfig()), str(path), *needles)


def test_a_trajectory_that_covers_part_of_the_episode_loads(tmp_path):
    times, yz = load_trajectory_csv(_csv(tmp_path, [(1, 0, 0), (4, 2.0, -1.0)]), EnvConfig())
    assert times.tolist() == [1.0, 4.0] and yz[1].tolist() == [2.0, -1.0]


def test_the_env_checks_the_csv_against_its_episode(tmp_path):
    from uavjax.env.tracking import TrackingEnv

    path = _csv(tmp_path, [(3, 0, 0), (4, 0.5, 0)])
    config = override(Config(), [f"env.trajectory_csv={path}", "env.scenario_weights=csv:1", "env.episode_seconds=2"])
    _one_line(ConfigError, lambda: TrackingEnv(config), "outside the episode (0 to 2 s)")


# ----------------------------------------------------------------------------- MJCF


def _crazyflie_like(gear: float) -> str:
    """micro_quadrotor.xml actuated as Menagerie's Crazyflie 2: moment gears `gear`, ctrlrange +-1."""
    text = MICRO.read_text()
    for axis, limit in (("0 0 0 1 0 0", "0.0095"), ("0 0 0 0 1 0", "0.0095"), ("0 0 0 0 0 1", "0.0017")):
        scaled = axis.replace("1", f"{-gear:g}")
        text = text.replace(f'gear="{axis}"', f'gear="{scaled}"', 1)
        text = text.replace(f'ctrlrange="-{limit} {limit}"', 'ctrlrange="-1 1"', 1)
    assert text.count('ctrlrange="-1 1"') == 3
    return text


def test_crazyflie_2_moment_gears_of_1e_5_load(tmp_path):
    path = tmp_path / "cf2_like.xml"
    path.write_text(_crazyflie_like(1e-5))
    quad = load_quadrotor(path)
    assert quad.layout == "wrench"
    np.testing.assert_allclose(np.diag(quad.allocation), [1.0, -1e-5, -1e-5, -1e-5], rtol=1e-6)
    np.testing.assert_allclose(quad.mixer @ quad.allocation, np.eye(4), atol=1e-9)


def test_allocation_test_is_scale_free_and_still_finds_singular_layouts(tmp_path):
    for scale in (1e-8, 1e-5, 1.0, 1e5):
        assert not allocation_is_singular(np.diag([1.0, scale, scale, scale]))
    allocation = load_quadrotor(MJCF).allocation.copy()
    assert not allocation_is_singular(allocation)
    same_spin = allocation.copy()
    same_spin[3] = np.abs(same_spin[3])
    for scale in (1e-5, 1.0, 1e5):
        assert allocation_is_singular(same_spin * [[1.0], [1.0], [1.0], [scale]])
    path = tmp_path / "two_roll.xml"  # two moment actuators about x: refused with the right diagnosis
    path.write_text(_crazyflie_like(1e-5).replace('gear="0 0 0 0 -1e-05 0"', 'gear="0 0 0 -1e-05 0 0"'))
    _one_line(ModelError, lambda: load_quadrotor(path), "three different body axes")


def test_wrap_refuses_out_equal_to_in_and_leaves_it_byte_for_byte(tmp_path, capsys):
    source = tmp_path / "quad.xml"
    source.write_text(MJCF.read_text())
    before = source.read_bytes()
    link = tmp_path / "link.xml"
    link.symlink_to(source)
    for out in (source, tmp_path / "." / "quad.xml", link):
        assert wrap_main([str(source), str(out)]) == 2
        assert "is the source file" in capsys.readouterr().err
        assert source.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.xml", "quad.xml"]


def test_wrap_writes_nothing_for_a_refused_model_or_bad_flags(tmp_path, capsys):
    source = tmp_path / "quad.xml"
    source.write_text(MJCF.read_text().replace('<site name="camera"', '<site name="eye"')
                      .replace('<body name="target"', '<body name="goal"'))
    out = tmp_path / "wrapped.xml"
    out.write_text("keep me")
    # the wrapper adds camera and target; a ctrlrange that cannot hover makes load_quadrotor refuse it
    assert wrap_main([str(source), str(out), "--ctrlrange", "thrust1=0,0.1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot hover" in err and "(not written)" in err and ".tmp" not in err
    assert out.read_text() == "keep me"
    for flags in (["--motor-lag", "nan"], ["--motor-lag", "-1"], ["--camera-pos", "0", "inf", "0"],
                  ["--ctrlrange", "thrust1=1,0"], ["--gear", "thrust1=nan,0,1,0,0,0"]):
        assert wrap_main([str(source), str(out)] + flags) == 2
        assert capsys.readouterr().err.count("\n") == 1
        assert out.read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["quad.xml", "wrapped.xml"]
    assert wrap_main([str(source), str(out), "--motor-lag", "0.02"]) == 0
    assert load_quadrotor(out).layout == "rotors"


# ----------------------------------------------------------------------------- command lines


def _cli(args, cwd) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m"] + args, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)


def _tree(folder: pathlib.Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("case", ["train_seed", "train_file_list", "pd_baseline_preset_file", "overwrite_refused"])
def test_cli_bad_input_exit_2_one_line_nothing_changed(tmp_path, case):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text('{"kept": true}')
    (run / "metrics.jsonl").write_text('{"epoch": 1}\n')
    listed = tmp_path / "list.json"
    listed.write_text('["cpu"]')
    named = tmp_path / "named.toml"
    named.write_text('preset = "tiny"\n[flight]\nvelocity_gain = -5.0\n')
    args, needles = {
        "train_seed": (["uavjax.train", "--run-dir", str(run), "--set", "train.seed=1e30"], ["train.seed"]),
        "train_file_list": (["uavjax.train", "--config", str(listed)], ["top level must be a table"]),
        "pd_baseline_preset_file": (["uavjax.pd_baseline", "--config", str(named)], ["flight.velocity_gain"]),
        "overwrite_refused": (["uavjax.train", "--run-dir", str(run), "--overwrite", "--set", "eval.episodes=1e9"],
                              ["eval.episodes"]),
    }[case]
    before = _tree(tmp_path)
    result = _cli(args, tmp_path)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert "Traceback" not in result.stderr + result.stdout
    for needle in needles:
        assert needle in lines[0]
    assert _tree(tmp_path) == before


def test_other_numeric_flags(capsys):
    from uavjax.deploy import fly_c_engine
    from uavjax.training.sharding import device_count

    for flags, needle in ((["--episodes", "0"], "--episodes must be in [1, 10000]"),
                          (["--episodes", "1000000000"], "--episodes"), (["--seed", "-1"], "--seed must be in [0, "),
                          (["--latency-steps", "-1"], "--latency-steps"), (["--motor-lag-scale", "nan"], "factor")):
        assert fly_c_engine.main(["missing.npz"] + flags) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and needle in err, err
    _one_line(ConfigError, lambda: device_count(-1), "devices must be a whole number >= 0")
