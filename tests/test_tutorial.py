"""docs/tutorial.md: every command parses with its own CLI (fast); the whole tutorial runs in order at test size (slow)."""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
import os
import pathlib
import re
import shlex
import subprocess
import sys
import tomllib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorial.md"
SETUP_PROGRAMS = {"python3 -m venv", ".", "source", "pip"}
# test size: appended to each command of that module in the slow run (--preset wins over a config file's preset)
TEST_SIZE = {
    "uavjax.train": ["--preset", "tiny", "--no-progress"],
    "uavjax.select": ["--episodes", "2"],
    "uavjax.evaluate": ["--episodes", "2", "--no-video"],
    "uavjax.report": ["--episodes", "2", "--no-video"],
    "uavjax.fly_c_engine": ["--episodes", "1"],
    "benchmarks.transfer": ["--episodes", "1", "--variant", "nominal", "--variant", "no_tilt_cap"],
}
TEST_OVERRIDES = {"uavjax.train": ["train.total_env_steps=400"]}  # joined to the command's own --set


def blocks(language: str) -> list[str]:
    """The fenced code blocks of the tutorial in one language, in order."""
    return re.findall(rf"^```{language}\n(.*?)^```", TUTORIAL.read_text(), flags=re.S | re.M)


def commands_of(block: str) -> list[list[str]]:
    """The commands of one bash block, split on && and into words; comments dropped."""
    out = []
    for line in block.splitlines():
        line = line.split(" #")[0].strip()
        if line and not line.startswith("#"):
            out += [shlex.split(part) for part in line.split("&&")]
    return out


def commands() -> list[list[str]]:
    """Every command of the tutorial's bash blocks, in order."""
    return [words for block in blocks("bash") for words in commands_of(block)]


def is_setup(words: list[str]) -> bool:
    return words[0] in SETUP_PROGRAMS or " ".join(words[:3]) in SETUP_PROGRAMS


def module_of(words: list[str]) -> tuple[str, list[str]]:
    """(dotted module, argv) of `python -m pkg.mod ARGS` or `python path/to/script.py ARGS`."""
    assert words[0] in ("python", "python3"), f"not a python command: {words}"
    if words[1] == "-m":
        return words[2], words[3:]
    assert words[1].endswith(".py"), words
    return words[1][:-3].replace("/", "."), words[2:]


def test_tutorial_has_the_workflow():
    modules = [module_of(w)[0] for w in commands() if not is_setup(w)]
    for needed in ("uavjax.train", "uavjax.select", "uavjax.evaluate", "uavjax.report"):
        assert needed in modules, needed
    assert modules.index("uavjax.train") < modules.index("uavjax.select") < modules.index("uavjax.evaluate")
    assert "## 8. Export" in TUTORIAL.read_text() and "## 9. Deploy from policy.json" in TUTORIAL.read_text()
    assert modules.index("uavjax.export") < modules.index("uavjax.fly_c_engine") < modules.index("benchmarks.transfer")


def test_install_command_names_existing_extras():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    installs = [w for w in commands() if w[0] == "pip"]
    assert installs
    for words in installs:
        assert words[:3] == ["pip", "install", "-e"]
        named = re.fullmatch(r"\.\[(.*)\]", words[3]).group(1).split(",")
        assert set(named) <= set(extras), named


class _Parsed(Exception):
    pass


@pytest.mark.parametrize("words", [w for w in commands() if not is_setup(w)], ids=" ".join)
def test_command_parses_with_its_cli(words, monkeypatch):
    module_name, argv = module_of(words)
    module = importlib.import_module(module_name)
    monkeypatch.setattr(module, "enable_compilation_cache", lambda *a, **k: None, raising=False)
    original = argparse.ArgumentParser.parse_args
    parsed = {}

    def parse_then_stop(self, args=None, namespace=None):
        parsed["args"] = original(self, args, namespace)  # SystemExit(2) on an unknown flag or bad value
        raise _Parsed

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_then_stop)
    monkeypatch.chdir(ROOT)
    with pytest.raises(_Parsed):
        module.main(argv)
    if module_name == "uavjax.train":
        module.build_config(parsed["args"])  # --config and --set validate


def _imports(block: str) -> list[tuple[str, list[str]]]:
    return [(node.module, [a.name for a in node.names]) for node in ast.walk(ast.parse(block))
            if isinstance(node, ast.ImportFrom)]


@pytest.mark.parametrize("index", range(len(blocks("python"))))
def test_python_block_compiles_and_its_names_exist(index):
    block = blocks("python")[index]
    compile(block, f"tutorial python block {index}", "exec")
    for module_name, names in _imports(block):
        module = pytest.importorskip(module_name)
        for name in names:
            assert hasattr(module, name), f"{module_name}.{name}"


def sized(words: list[str]) -> list[str]:
    """A command with the test-size flags added (the command itself unchanged otherwise)."""
    module_name, _ = module_of(words)
    words = list(words)
    extra = TEST_OVERRIDES.get(module_name, [])
    if extra and "--set" in words:
        at = words.index("--set") + 1
        words[at:at] = extra
    elif extra:
        words += ["--set"] + extra
    return [sys.executable] + words[1:] + TEST_SIZE.get(module_name, [])


@pytest.mark.slow
def test_tutorial_runs_in_order_at_test_size(tmp_path):
    for name in ("experiments", "mjcf"):
        (tmp_path / name).symlink_to(ROOT / name)
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    steps = re.findall(r"^```(bash|python)\n(.*?)^```", TUTORIAL.read_text(), flags=re.S | re.M)  # reading order
    for kind, body in steps:
        if kind == "python":
            if "stable_baselines3" in body and importlib.util.find_spec("stable_baselines3") is None:
                continue
            run = [[sys.executable, "-c", body]]
        else:
            run = [sized(w) for w in commands_of(body) if not is_setup(w)]
        for argv in run:
            result = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
            assert result.returncode == 0, f"{' '.join(argv)[:200]}\n{result.stdout[-2000:]}\n{result.stderr[-3000:]}"
    for name in ("selection.json", "evaluation/evaluation.md", "report.md", "training_curves.png"):
        assert (tmp_path / "runs" / "tutorial" / name).stat().st_size > 0, name

