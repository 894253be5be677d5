"""A run's clock: the input's frame numbers and the run's positions in its input, made into
the stride between tracked frames and their times."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def input_step(frames: NDArray[np.int64], index: NDArray[np.int64]) -> int:
    """How many input frames one step of the run spans (its stride): ``n`` when the input's
    frame numbers are ``frames[0] + n * (index - index[0])`` for the positions ``index`` in the
    run, else 1 (the exports then take the frame numbers as they are)."""
    if frames.size < 2 or np.any(np.diff(index) <= 0):
        return 1
    span, steps = int(frames[-1] - frames[0]), int(index[-1] - index[0])
    n = span // steps if steps and span % steps == 0 else 0
    if n >= 1 and np.array_equal(frames - frames[0], n * (index - index[0])):
        return n
    return 1


def run_times_s(index: NDArray[np.int64], fps: float) -> Array:
    """``(N,)`` seconds from the run's first frame: positions in the run's input over its rate
    (``arange`` when they do not increase, which no run writes)."""
    steps = index - index[0] if index.size and np.all(np.diff(index) > 0) else np.arange(index.size)
    return steps / fps
