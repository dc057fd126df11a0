"""Every experiment config under experiments/configs/ loads, names a preset and validates."""

from __future__ import annotations

import argparse
import pathlib

import pytest

from uavjax.config import ConfigError, load_file, to_dict
from uavjax.training.curriculum import stages
from uavjax.presets import PRESETS, preset
from uavjax.train import build_config, epochs_per_stage

CONFIGS = sorted((pathlib.Path(__file__).resolve().parents[1] / "experiments" / "configs").glob("*.toml"))


def _args(config=None, preset_name=None, sets=()):
    return argparse.Namespace(config=config and str(config), preset=preset_name, set=list(sets))


def test_there_are_experiment_configs():
    assert {p.name for p in CONFIGS} >= {"method.toml", "fm_multistage_expach.toml", "gpu_time_to_solve.toml"}


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_config_file_loads_and_validates(path):
    values = load_file(path)
    assert values.get("preset") in PRESETS, "each file names its base preset"
    config = build_config(_args(path))  # override() validates every field
    plan = stages(config)
    assert all(n >= 1 for n in epochs_per_stage(config, plan))
    assert path.read_text().count("python -m uavjax.train") >= 1, "each file shows its command"


def test_method_file_spells_out_the_method_preset():
    assert to_dict(build_config(_args(CONFIGS[0].parent / "method.toml"))) == to_dict(preset("method"))


def test_preset_flag_overrides_the_files_preset_and_set_comes_last(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('preset = "gpu"\n[train]\nnum_envs = 8\n')
    assert build_config(_args(path)).td3.batch_size == preset("gpu").td3.batch_size != preset("cpu").td3.batch_size
    config = build_config(_args(path, "tiny", ["train.num_envs=2"]))
    assert config.td3.batch_size == 32 and config.train.num_envs == 2
    path.write_text('preset = "nope"\n')
    with pytest.raises(ConfigError, match="unknown preset"):
        build_config(_args(path))
