"""Shared fixtures and tolerances."""

from __future__ import annotations

import numpy as np
import pytest

# One tolerance table, in one place (float64 throughout).
ROUND_TRIP_TOL = 1e-12
SCIPY_TOL = 1e-12


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def human():
    from twistcap.body import load_default_human

    return load_default_human("decimated")


@pytest.fixture(scope="session")
def human_full():
    from twistcap.body import load_default_human

    return load_default_human("full")
