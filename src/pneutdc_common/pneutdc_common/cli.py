"""What every pneutdc command line shares: a refusal is one line and exit status 2."""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
from typing import NoReturn

__all__ = ['ArgumentParser', 'directory_argument', 'path_argument']


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser, whose errors are one line (not the usage block before it).

    ``prog: error: MESSAGE (see prog --help)`` on stderr, exit status 2, as every other
    refusal of the project's commands; ``--help`` still prints the usage.

    Examples
    --------
    >>> p = ArgumentParser(prog='demo')
    >>> _ = p.add_argument('--n', type=int)
    >>> import contextlib, io
    >>> err = io.StringIO()
    >>> with contextlib.redirect_stderr(err):
    ...     try:
    ...         p.parse_args(['--n', 'abc'])
    ...     except SystemExit as exc:
    ...         print(exc.code)
    2
    >>> print(err.getvalue().strip())
    demo: error: argument --n: invalid int value: 'abc' (see demo --help)
    """

    def error(self, message: str) -> NoReturn:
        """Print ``message`` in one line and exit with status 2."""
        sys.stderr.write(f'{self.prog}: error: {message} (see {self.prog} --help)\n')
        sys.exit(2)


def path_argument(text: str) -> Path:
    """An ``argparse`` type: a path, never empty (``Path('')`` would be the current directory).

    Examples
    --------
    >>> path_argument('runs/a')
    PosixPath('runs/a')
    >>> path_argument(' ')
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: empty path ' '
    """
    if not text.strip():
        raise argparse.ArgumentTypeError(f'empty path {text!r}')
    return Path(text)


def directory_argument(text: str) -> Path:
    """An ``argparse`` type: an output directory, new or existing, not empty, not a file.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.NamedTemporaryFile() as f:
    ...     directory_argument(f.name)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: .../... exists and is not a directory
    """
    path = path_argument(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f'{text} exists and is not a directory')
    return path
