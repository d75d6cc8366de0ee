"""Shared test fixtures: the real frames folder (skipped when absent) and hypothesis profiles."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# The real frames live beside the project (../shared/data/real) and are never committed.
REAL_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"

settings.register_profile("ci", deadline=None, derandomize=True, max_examples=60)
settings.register_profile("dev", deadline=None, max_examples=100)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture
def real_dir() -> Path:
    """Folder of real frames; the test is skipped when it is absent."""
    if not REAL_DIR.is_dir():
        pytest.skip(f"real frames not found at {REAL_DIR}")
    return REAL_DIR
