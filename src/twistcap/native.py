"""What native libraries print (silenced where it means nothing to a user), and the C heap's
free memory handed back."""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import sys
from collections.abc import Callable, Iterator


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


def release_free_memory() -> None:
    """Hand the C heap's free pages back to the system (glibc's ``malloc_trim``). Freed numpy
    temporaries of a few MB otherwise stay resident, and a long run's memory creeps up with the
    copies it made once; a no-op where the C library has no ``malloc_trim``."""
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


@functools.cache
def _malloc_trim() -> Callable[[int], int] | None:
    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):
        return None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return trim
