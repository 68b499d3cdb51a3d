"""Shared test set-up: a private model cache per checkout, and the location of ../shared/data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"

# Default models (synergy, perception) are trained on first use and cached; keep that cache inside
# the checkout so a fresh clone measures the real cost and never sees another checkout's files.
os.environ.setdefault("KSYN_CACHE_DIR", str(ROOT / ".cache" / "ksyn"))


@pytest.fixture
def shared_data() -> Path:
    """``../shared/data``, or skip when a fresh clone does not have it."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"test data not available: {SHARED_DATA} is absent (a fresh clone has no ../shared)")
    return SHARED_DATA
