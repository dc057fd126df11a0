"""The package's stores (uavjax/stores): shipped for the default plant, found by their key, packaged, never stale."""

from __future__ import annotations

import fnmatch
import pathlib
import tomllib

from uavjax.config import override
from uavjax.env.tracking import make_env
from uavjax.evaluation import baselines as bl
from uavjax.presets import DEFAULT_PRESET, build_config
from uavjax.training.checkpoint import read_json

ROOT = pathlib.Path(__file__).resolve().parents[1]
STORES = ROOT / "uavjax" / "stores"


def test_every_store_file_is_package_data():
    patterns = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["uavjax"]
    files = [p.relative_to(ROOT / "uavjax").as_posix() for p in STORES.rglob("*") if p.is_file()]
    assert files, "uavjax/stores is empty"
    unlisted = [f for f in files if not any(fnmatch.fnmatch(f, pattern) for pattern in patterns)]
    assert not unlisted, f"not in pyproject's package-data: {unlisted}"


def test_the_default_runs_classical_baselines_are_shipped():
    """Fails when the plant, the tuning grid or the episodes change: run `python -m uavjax.pd_baseline --ship`.
    (The gpu preset's wider grid on 64 episodes is tuned in seconds there, and not shipped.)"""
    preset = DEFAULT_PRESET
    wanted = bl.fingerprint(build_config(preset))
    path = bl.shipped_path(wanted)
    assert path.is_file(), f"no shipped baselines for the {preset} preset: run python -m uavjax.pd_baseline --ship"
    saved = read_json(path)
    assert saved["fingerprint"] == wanted
    assert set(bl.BASELINE_SCENARIOS) <= set(saved["tuned"]["scenarios"])
    assert not any(saved["tuned"][family]["average"]["at_edge"] for family in ("pd", "ff"))


def test_a_fresh_store_loads_the_shipped_baselines_without_tuning(tmp_path, monkeypatch):
    def no_tuning(*args, **kwargs):
        raise AssertionError("tuned although the package ships these baselines")

    monkeypatch.setattr(bl, "tune_baselines", no_tuning)
    config = override(build_config(DEFAULT_PRESET), [f"pd.baseline_store={tmp_path / 'store'}"])
    lines = []
    tuned = bl.load_or_tune_baselines(make_env(config), config, tmp_path / "baselines.json", log=lines.append)
    assert tuned["pd"]["average"]["gains"] and (tmp_path / "baselines.json").is_file()
    copies = list((tmp_path / "store").glob("*.json")) + [tmp_path / "baselines.json"]
    assert len(copies) == 2, "the shipped baselines are copied to the user's store"
    assert any("the package's" in line for line in lines)
    written = [c.stat().st_mtime_ns for c in copies]
    assert bl.load_or_tune_baselines(make_env(config), config, tmp_path / "baselines.json") == tuned
    assert [c.stat().st_mtime_ns for c in copies] == written, "a store that holds them already is not rewritten"


def test_no_store_means_no_shipped_baselines_either(monkeypatch):
    monkeypatch.setattr(bl, "tune_baselines", lambda *args, **kwargs: {"tuned": "fresh"})
    config = override(build_config(DEFAULT_PRESET), ["pd.baseline_store="])
    assert bl.load_or_tune_baselines(make_env(config), config, None) == {"tuned": "fresh"}


def test_every_shipped_bound_is_the_default_plants_and_loads_for_its_test_episodes():
    """A shipped bound (uavjax/stores/bounds, from benchmarks/gpu_bound_session.sh) must match the default config;
    after a change of the plant or the env, recompute it (or delete it): the tables would show a stale bound."""
    from uavjax.evaluation import bound
    from uavjax.evaluation.pd_tuning import scenario_keys

    default = build_config(DEFAULT_PRESET)
    records = {path: read_json(path) for path in sorted((STORES / "bounds").glob("*.json"))}
    causal = {path for path, record in records.items() if "causal_jump_m" in record["identity"]}
    assert sorted(r["scenario"] for p, r in records.items() if p not in causal) == sorted(
        ["fixed", "square", "blinking", "circle", "random"])  # every built-in path, once
    assert [records[p]["scenario"] for p in causal] == ["blinking"]  # the causal bound where paths jump
    for path, record in records.items():
        config = override(default, ["bound.causal=true"]) if path in causal else default
        scenario, episodes = record["scenario"], int(record["episodes"])
        keys = scenario_keys(config.eval.seed, scenario, episodes)
        assert record["identity"] == bound.bound_identity(config, scenario, keys), f"{path.name} is stale"
        assert path.with_suffix(".npz").is_file(), f"{path.name} has no actions (.npz)"
        stored = bound.load_stored_bound(override(config, ["bound.store_dir=/nonexistent"]), scenario, keys)
        assert stored is not None and len(stored) == episodes
