"""What native libraries print: silenced where it means nothing to a user."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def native_output_silenced(fd: int) -> Iterator[None]:
    """File descriptor ``fd`` (1: standard output, 2: standard error) sent to /dev/null while
    the block runs, for what C++ libraries (MediaPipe, OpenSim) write there directly; Python
    exceptions pass through, and what the C library buffered meanwhile is dropped with it."""
    (sys.stdout if fd == 1 else sys.stderr).flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), fd)
        yield
    finally:
        _flush_c_stdio()
        os.dup2(saved, fd)
        os.close(saved)


def _flush_c_stdio() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library to ask: nothing buffered to lose
        pass
