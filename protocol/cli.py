"""The error contract of every WindSAR command line: a bad argument is ONE line on stderr that names the flag, the
value and what is expected, and the exit status is 2, before anything heavy starts.

``OneLineParser`` is an ``argparse.ArgumentParser`` whose own errors (a bad type, an unknown flag, a bad choice,
a missing argument) print that one line with a pointer to ``--help`` instead of the usage block; its subparsers
are ``OneLineParser`` too. ``InputError`` is what a CLI's checks raise after parsing; ``report`` prints it.
"""

from __future__ import annotations

import argparse
import re
import sys
from typing import NoReturn


class InputError(ValueError):
    """A command-line argument or an input file is wrong; the message names the flag (and the file)."""


def one_line(text: str) -> str:
    return " ".join(str(text).split())


def report(e: BaseException | str) -> int:
    """Print ``error: <message>`` as one line on stderr; returns the exit status 2."""
    print(f"error: {one_line(str(e))}", file=sys.stderr)
    return 2


class OneLineParser(argparse.ArgumentParser):
    """argparse with one-line errors: ``error: --flag: <what was wrong>; see <prog> --help``, exit status 2."""

    def error(self, message: str) -> NoReturn:
        msg = re.sub(r"^argument ([^:]+): ", lambda m: m.group(1).split("/")[0] + ": ", one_line(message))
        self.exit(2, f"error: {msg}; see {self.prog} --help\n")


def exit_code(e: SystemExit) -> int:
    """The status of a ``SystemExit`` as an int (argparse exits with 0 for --help, 2 for an error)."""
    if e.code is None:
        return 0
    if isinstance(e.code, int):
        return e.code
    print(one_line(str(e.code)), file=sys.stderr)
    return 1
