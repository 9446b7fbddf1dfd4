"""Silencing solvers: drop what they print, at the Python and at the C level."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from typing import Iterator

_LIBC = ctypes.CDLL(None)


@contextlib.contextmanager
def silenced() -> Iterator[None]:
    """Send standard output and error to the null device for the duration of the block.

    Both levels are redirected: Python's ``sys.stdout`` and ``sys.stderr`` (CasADi
    routes its plugins' logs and warnings, e.g. ipopt's and bonmin's iteration and node
    logs and its NaN warnings, through them, so under pytest they would land in the
    captured output) and the process' file descriptors 1 and 2 (solver code that
    prints from C directly). C-buffered output is flushed before the descriptors are
    restored, so it goes to the null device too.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "w") as null, contextlib.redirect_stdout(null), contextlib.redirect_stderr(null):
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            try:
                yield
            finally:
                _LIBC.fflush(None)
    finally:
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)
