"""Shared fixtures: a seeded random generator and the path to the real captures in ../shared/data."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

_DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

# tests read CAD files afresh and never write to the user's cache (the cache's own tests set a folder); set
# here, before any fixture of any scope runs, and inherited by the commands tests start
os.environ["ASBUILT_CACHE_DIR"] = "off"


@pytest.fixture
def rng() -> np.random.Generator:
    """A generator seeded the same way in every test, so that failures reproduce."""
    return np.random.default_rng(20261212)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real-capture folder (``$ASBUILT_DATA`` or ``../shared/data``); skips the test when absent."""
    path = Path(os.environ.get("ASBUILT_DATA", _DEFAULT_DATA))
    if not path.is_dir():
        pytest.skip(f"real captures not found at {path} (set ASBUILT_DATA to their folder)")
    return path
