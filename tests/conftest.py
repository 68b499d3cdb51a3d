"""Shared test set-up: nothing written into the checkout, a private model cache, ../shared/data.

The suite never writes into the checkout: the default models' cache and hypothesis's storage live
outside it. The model cache is keyed by this checkout's path, so a fresh clone measures the real
cost of training and never sees another checkout's files, while a second run here reuses it.
Hypothesis keeps no example database (every run starts from its seeds).
"""

from __future__ import annotations

import atexit
import hashlib
import os
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import settings

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"

_checkout = hashlib.sha256(str(ROOT).encode()).hexdigest()[:12]
os.environ.setdefault("KSYN_CACHE_DIR", str(Path(tempfile.gettempdir()) / f"ksyn-test-cache-{_checkout}"))

# hypothesis writes `.hypothesis/` into the working directory unless told otherwise; it reads the
# variable lazily, so setting it here (before any test runs) is in time.
_hypothesis_home = tempfile.mkdtemp(prefix="ksyn-hypothesis-")
atexit.register(shutil.rmtree, _hypothesis_home, ignore_errors=True)
os.environ["HYPOTHESIS_STORAGE_DIRECTORY"] = _hypothesis_home
settings.register_profile("ksyn", database=None)
settings.load_profile("ksyn")


@pytest.fixture
def shared_data() -> Path:
    """`../shared/data`, or skip when a fresh clone does not have it."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"test data not available: {SHARED_DATA} is absent (a fresh clone has no ../shared)")
    return SHARED_DATA
