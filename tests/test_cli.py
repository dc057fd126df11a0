"""Every CLI answers argparse failures (unknown flag, bad value, missing value or argument) with one stderr line,
`error: PROG: MESSAGE`, and exit code 2, in process through main(argv); uavjax.cli.run's error handling."""

from __future__ import annotations

import argparse
import importlib

import pytest

from uavjax import cli
from uavjax.config import ConfigError

# module: (prog, required positionals, an int (or float) flag)
CLIS = {
    "uavjax.train": ("python -m uavjax.train", [], "--devices"),
    "uavjax.evaluation.selection": ("python -m uavjax.select", ["RUN"], "--episodes"),
    "uavjax.evaluation.evaluate": ("python -m uavjax.evaluate", ["RUN"], "--episodes"),
    "uavjax.reporting.report": ("python -m uavjax.report", ["RUN"], "--episodes"),
    "uavjax.deploy.export": ("python -m uavjax.export", ["RUN"], "--agent"),
    "uavjax.deploy.fly_c_engine": ("python -m uavjax.fly_c_engine", ["policy.npz"], "--episodes"),
    "uavjax.evaluation.pd_tuning": ("python -m uavjax.pd_baseline", [], None),
    "uavjax.evaluation.bound": ("python -m uavjax.bound", [], "--episodes"),
    "uavjax.sim.wrap": ("python -m uavjax.sim.wrap", ["in.xml", "out.xml"], "--motor-lag"),
}
def _argv(module: str, kind: str) -> list[str] | None:
    _, positionals, number_flag = CLIS[module]
    if kind == "bad flag":
        return positionals + ["--no-such-flag"]
    if kind == "missing argument":
        return [] if positionals else None
    if number_flag is None:
        return None
    return positionals + ([number_flag, "abc"] if kind == "bad number" else [number_flag])


# every (CLI, kind of failure) the CLI can have: no CLI without positionals gets a "missing argument" case
CASES = [(module, kind) for module in CLIS for kind in ("bad flag", "bad number", "missing value", "missing argument")
         if _argv(module, kind) is not None]


@pytest.mark.parametrize("module_name,kind", CASES, ids=[f"{m.split('.')[-1]}-{k}" for m, k in CASES])
def test_argparse_failure_is_one_line_and_exit_code_2(module_name, kind, capsys, monkeypatch):
    argv = _argv(module_name, kind)
    module = importlib.import_module(module_name)
    monkeypatch.setattr(module, "enable_compilation_cache", lambda *a, **k: None, raising=False)
    assert module.main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    prog = CLIS[module_name][0]
    assert len(lines) == 1 and lines[0].startswith(f"error: {prog}: "), captured.err
    assert "usage" not in captured.err and captured.out == ""


def test_help_still_prints_the_usage_and_exits_0(capsys):
    from uavjax.evaluation import selection

    assert selection.main(["-h"]) == 0
    assert capsys.readouterr().out.startswith("usage: python -m uavjax.select")


def _parser() -> cli.Parser:
    parser = cli.Parser("prog", "doc")
    parser.add_argument("--n", type=int, default=0)
    return parser


def test_run_turns_bad_input_into_one_line_and_passes_the_body_exit_code(capsys):
    def body(args):
        if args.n == 1:
            raise ConfigError("bad value\nsecond line of detail")
        if args.n == 2:
            raise OSError("no such file")
        if args.n == 3:
            raise KeyboardInterrupt
        return 7

    assert cli.run(_parser(), body, ["--n", "0"]) == 7
    assert cli.run(_parser(), body, ["--n", "1"]) == 2
    assert capsys.readouterr().err == "error: bad value\n"
    assert cli.run(_parser(), body, ["--n", "2"]) == 2
    assert capsys.readouterr().err == "error: no such file\n"
    assert cli.run(_parser(), body, ["--n", "3"]) == 130


def test_run_lets_other_errors_through_unless_added():
    def body(args):
        raise KeyError("config")

    with pytest.raises(KeyError):
        cli.run(_parser(), body, [])
    assert cli.run(_parser(), body, [], errors=cli.BAD_INPUT + (KeyError,)) == 2


def test_parser_is_an_argparse_parser_with_raw_description():
    parser = _parser()
    assert isinstance(parser, argparse.ArgumentParser)
    assert parser.formatter_class is argparse.RawDescriptionHelpFormatter
