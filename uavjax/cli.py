"""The one shape of every uavjax command line: bad input is one `error: ...` line on stderr and exit code 2.

    parser = cli.Parser("python -m uavjax.select", __doc__)
    parser.add_argument("run_dir")
    return cli.run(parser, body, argv)        # body(args) -> exit code

argparse's own failures (an unknown flag, `--episodes abc`, a missing value or argument) print
`error: PROG: MESSAGE` (no usage block; `-h` prints it); the project's bad-input errors raised by
the body (ConfigError, CheckpointError, ModelError: all ValueErrors; OSError; plus what a command
adds) print `error: MESSAGE`, the first line of the message only. Ctrl-C is exit code 130.
Imports nothing of uavjax, so the lowest layer (sim/wrap.py) can use it.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable

BAD_INPUT: tuple[type[BaseException], ...] = (ValueError, OSError)  # ConfigError, CheckpointError, ModelError included
EXIT_BAD_INPUT, EXIT_INTERRUPTED = 2, 130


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
    try:
        args = parser.parse_args(argv)
    except SystemExit as done:  # -h (0) or a parse failure (2, its line already printed): returned, not raised
        return 0 if done.code is None else done.code if isinstance(done.code, int) else EXIT_BAD_INPUT
    try:
        return body(args)
    except errors as error:
        print(f"error: {one_line(error)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
