"""The one BLAS-thread limiter of ksyn: small matrices run faster on one thread.

The matrices ksyn factorises are small (at most a few thousand rows: N·D for a KMP reference; n × 3
products in perception; at most 7 × 7 in GMR's EM). On a shared machine OpenBLAS's worker threads
then cost far more than they bring: measured on the 2-core build machine under load, fitting and
predicting a 200 × 200 KMP with covariances took 20× longer with two BLAS threads than with one, a
25-column Cholesky solve of an 812 × 812 system 4× longer, each 3 × 3 triangular solve of GMR ~850 µs
instead of 15 µs, and the perception plane fit five times the CPU time. So that work runs inside
`blas_threads`, which limits BLAS to `$KSYN_BLAS_THREADS` threads (default 1; 0 = leave the
library's setting alone) for its duration. The limit is process-wide while it lasts. The controller
is built once (about 5 ms) and entering the limit costs about 10 µs, so it is used around
millisecond-scale work only, never on a per-query path. Without threadpoolctl (it comes with
scikit-learn) there is no limit.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any

_controller: Any = None


def configured_threads() -> int:
    """`$KSYN_BLAS_THREADS` as a count (default 1; 0 = no limit; a malformed value counts as 1)."""
    try:
        return max(0, int(os.environ.get("KSYN_BLAS_THREADS", "1")))
    except ValueError:
        return 1


def _get_controller() -> Any:
    global _controller
    if _controller is None:
        try:
            import scipy.linalg  # noqa: F401  (load scipy's BLAS too, so the controller sees it)
            from threadpoolctl import ThreadpoolController
        except ImportError:
            _controller = False
        else:
            _controller = ThreadpoolController()
    return _controller


@contextlib.contextmanager
def blas_threads(n: int | None = None, *, openmp: bool = False) -> Iterator[None]:
    """Limit BLAS (and OpenMP too when `openmp`) to `n` threads inside the `with` block.

    Args:
        n: the thread count; None = `configured_threads()`; 0 = no limit.
        openmp: also limit OpenMP pools (scikit-learn's k-means, used to start GMR's EM).
    """
    n = configured_threads() if n is None else max(0, int(n))
    controller = _get_controller() if n else False
    if not controller:
        yield
        return
    with controller.limit(limits=n, user_api=None if openmp else "blas"):
        yield
