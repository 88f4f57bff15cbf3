"""Shared fixtures of the Python tests.

Rayon's pool is limited to one thread per process before the package is first used, so a
`push` occupies one core and the GIL test can see two threads share two cores.
"""

import os
from pathlib import Path

os.environ.setdefault("RAYON_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

DATA = Path(__file__).parent / "data"
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def fixtures():
    """The Rust API's outputs on one small NURD video (tests/suite/python_fixtures.rs)."""
    return {p.stem: np.load(p) for p in DATA.glob("*.npy")}


@pytest.fixture(scope="session")
def repo():
    return REPO
