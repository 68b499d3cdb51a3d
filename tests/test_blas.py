"""The one BLAS-thread limiter (`ksyn_runtime.blas`)."""

import pytest

from ksyn_runtime import blas

threadpoolctl = pytest.importorskip("threadpoolctl")
pytest.importorskip("scipy.linalg")            # loads scipy's BLAS, which the limiter also covers


def _blas_threads() -> set[int]:
    return {p["num_threads"] for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas"}


def test_limits_inside_and_restores_after(monkeypatch):
    monkeypatch.delenv("KSYN_BLAS_THREADS", raising=False)
    before = _blas_threads()
    with blas.blas_threads():
        assert _blas_threads() == {1}
    assert _blas_threads() == before
    monkeypatch.setenv("KSYN_BLAS_THREADS", "0")
    with blas.blas_threads(1):              # an explicit count wins over the environment
        assert _blas_threads() == {1}
    assert _blas_threads() == before


def test_environment_sets_the_default(monkeypatch):
    monkeypatch.setenv("KSYN_BLAS_THREADS", "0")
    assert blas.configured_threads() == 0
    before = _blas_threads()
    with blas.blas_threads():               # 0: the library's own setting stays
        assert _blas_threads() == before
    monkeypatch.setenv("KSYN_BLAS_THREADS", "many")
    assert blas.configured_threads() == 1
    monkeypatch.setenv("KSYN_BLAS_THREADS", "-3")
    assert blas.configured_threads() == 0
