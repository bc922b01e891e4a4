"""What every verb's argument parser shares (``curiofly train`` and ``eval`` parse their config with tyro,
after a first pass of this parser in train's case) so that a user's mistake gets one clear line and exit
status 2, not a usage block or a traceback: a parser whose usage errors are one line, and an early check
that the output can be written."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import NoReturn

__all__ = ["OneLineErrorParser", "ensure_writable_folder"]


class OneLineErrorParser(argparse.ArgumentParser):
    """`argparse.ArgumentParser` that reports a usage error as ``PROG: error: MESSAGE`` alone.

    >>> parser = OneLineErrorParser(prog="curiofly demo")
    >>> _ = parser.add_argument("--format", choices=["a", "b"])
    >>> try:
    ...     parser.parse_args(["--format", "c"])
    ... except SystemExit as stop:
    ...     print(stop.code)
    2
    """

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)

    def parse_or_status(self, argv: list[str] | None) -> argparse.Namespace | int:
        """The parsed arguments, or the exit status where parsing ended the command (2: a usage error,
        0: --help), returned rather than raised so that ``main(argv)`` returns it like any other."""
        try:
            return self.parse_args(argv)
        except SystemExit as stop:
            return stop.code if isinstance(stop.code, int) else 2


def ensure_writable_folder(folder: Path, out: str | Path) -> None:
    """Make ``folder`` (where ``--out out`` goes) before any work is done.

    Raises:
        ValueError: it cannot be made (e.g. a file is in the way) or it is not writable.
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"--out {out}: cannot create the folder {folder} ({err.strerror or err})") from None
    if not os.access(folder, os.W_OK):
        raise ValueError(f"--out {out}: the folder {folder} is not writable")
