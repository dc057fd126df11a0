"""The one shape of every uavjax command line: bad input is one `error: ...` line on stderr and exit code 2.

    parser = cli.Parser("python -m uavjax.select", __doc__)
    parser.add_argument("run_dir")
    return cli.run(parser, body, argv)        # body(args) -> exit code

argparse's own failures (an unknown flag, `--episodes abc`, a missing value or argument) print
`error: PROG: MESSAGE` (no usage block; `-h` prints it); the project's bad-input errors raised by
the body (ConfigError, CheckpointError, ModelError: all ValueErrors; OSError; plus what a command
adds) print `error: MESSAGE`, the first line of the message only. Ctrl-C is exit code 130 and one line,
`interrupted` (with what to do next where the interrupt carries it); a Ctrl-C that Python swallowed
(raised inside a callback from C, e.g. JAX's) is still recorded, so the command never exits 0 after one.
Imports nothing of uavjax, so the lowest layer (sim/wrap.py) can use it.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pathlib
import signal
import sys
import threading
from typing import Callable

BAD_INPUT: tuple[type[BaseException], ...] = (ValueError, OSError)  # ConfigError, CheckpointError, ModelError included
EXIT_BAD_INPUT, EXIT_INTERRUPTED = 2, 130


_CTRL_C = threading.Event()  # set by every Ctrl-C cli.run's handler sees, even where the raise is swallowed


def _on_ctrl_c(signum, frame):
    _CTRL_C.set()
    raise KeyboardInterrupt


def check_interrupted() -> None:
    """Raises KeyboardInterrupt if a Ctrl-C came while a command ran (call before writing results)."""
    if _CTRL_C.is_set():
        raise KeyboardInterrupt


def interrupted_line(interrupt: BaseException | None = None) -> str:
    """The one line a Ctrl-C prints: `interrupted`, and what the interrupt says to do next where it says."""
    detail = one_line(interrupt) if interrupt is not None and str(interrupt).strip() else ""
    return f"interrupted: {detail.removeprefix('interrupted: ')}" if detail else "interrupted (Ctrl-C)"


def entry(module: str) -> Callable[[], int]:
    """A main() that imports `module` (whose main it calls) only when run: a Ctrl-C during the imports is
    then exit code 130 and one line, not a traceback."""

    def main(argv=None) -> int:
        try:
            body = importlib.import_module(module).main
        except KeyboardInterrupt:
            print(interrupted_line(), file=sys.stderr)
            return EXIT_INTERRUPTED
        return body(argv)

    return main


class OutputError(ValueError):
    """An output path that cannot be written; the message names it and why (checked before the work starts)."""


def writable_folder(path, flag: str) -> pathlib.Path:
    """An output folder that exists or can be made, and is writable (else OutputError naming it and `flag`)."""
    path = pathlib.Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{path}: {flag} is a file, not a folder")
    base = path.absolute()
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise OutputError(f"{path}: {flag} cannot be made: {base} is a file")
    if not os.access(base, os.W_OK | os.X_OK):
        raise OutputError(f"{path}: {flag} is not writable ({base} does not allow it)")
    return path


def writable_file(path, flag: str) -> pathlib.Path:
    """An output file that can be written: not a folder, writable if it exists, its folder as writable_folder."""
    path = pathlib.Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: {flag} is a folder, not a file")
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"{path}: {flag} is not writable")
    writable_folder(path.parent, f"the folder of {flag}")
    return path


def one_line(message) -> str:
    """The first non-empty line of a message (an exception's str, else its class name)."""
    lines = [line.strip() for line in str(message).splitlines() if line.strip()]
    if lines:
        return lines[0]
    return type(message).__name__ if isinstance(message, BaseException) else ""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose failures are one line on stderr, `error: PROG: MESSAGE`, and exit code 2."""

    def __init__(self, prog: str, description: str | None = None, **kwargs):
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(prog=prog, description=description, **kwargs)

    def error(self, message: str):
        """One line instead of argparse's usage block plus message (the usage stays with -h)."""
        print(f"error: {self.prog}: {one_line(message)}", file=sys.stderr)
        self.exit(EXIT_BAD_INPUT)


def run(parser: argparse.ArgumentParser, body: Callable[[argparse.Namespace], int], argv=None,
        errors: tuple[type[BaseException], ...] = BAD_INPUT) -> int:
    """body(parsed argv)'s exit code; a parse failure or one of `errors` -> one `error:` line and 2, Ctrl-C -> 130."""
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, _on_ctrl_c) if main_thread else None
    _CTRL_C.clear()
    try:
        try:
            args = parser.parse_args(argv)
        except SystemExit as done:  # -h (0) or a parse failure (2, its line already printed): returned, not raised
            return 0 if done.code is None else done.code if isinstance(done.code, int) else EXIT_BAD_INPUT
        code = body(args)
        check_interrupted()
        return code
    except errors as error:
        print(f"error: {one_line(error)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as interrupt:
        print(interrupted_line(interrupt), file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        if main_thread and previous is not None:
            signal.signal(signal.SIGINT, previous)
