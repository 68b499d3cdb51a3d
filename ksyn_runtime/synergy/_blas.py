"""BLAS threading for the synergy math: one thread by default.

The matrices here are small (at most a few thousand rows: N·D for a KMP reference). On a shared
machine OpenBLAS's worker threads then cost far more than they bring: measured on the 2-core build
machine under load, fitting and predicting a 200 × 200 KMP with covariances took 20× longer with two
BLAS threads than with one, and a 25-column Cholesky solve of an 812 × 812 system 4× longer. So the
factorisations and solves run inside :func:`blas_threads`, which limits BLAS to
``$KSYN_BLAS_THREADS`` threads (default 1; 0 = leave the library's setting alone) for their
duration. The controller is built once (about 5 ms) and entering the limit costs about 10 µs, so it
is used around millisecond-scale work only, never on the per-query path.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

_controller = None


def _threads() -> int:
    try:
        return max(0, int(os.environ.get("KSYN_BLAS_THREADS", "1")))
    except ValueError:
        return 1


@contextlib.contextmanager
def blas_threads() -> Iterator[None]:
    """Limit BLAS to ``$KSYN_BLAS_THREADS`` threads (default 1) inside the ``with`` block."""
    global _controller
    n = _threads()
    if n == 0:
        yield
        return
    if _controller is None:
        try:
            import scipy.linalg  # noqa: F401  (load scipy's BLAS too, so the controller sees it)
            from threadpoolctl import ThreadpoolController
        except ImportError:        # threadpoolctl comes with scikit-learn; without it, no limit
            yield
            return
        _controller = ThreadpoolController()
    with _controller.limit(limits=n, user_api="blas"):
        yield
