"""Input checks shared by the synergy math: float64 coercion, shapes, finiteness, time, SPD.

Every public entry point of `ksyn_runtime.synergy` funnels its arguments through these helpers so
that a bad value is reported the same way everywhere: a `ValueError` naming the argument, the
offending index and what was expected versus received.
"""

from __future__ import annotations

import numpy as np


def as_array(x, name: str, ndim: int | tuple[int, ...] | None = None) -> np.ndarray:
    """`x` as a finite float64 array; `ndim` (one or several allowed) is checked if given."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: cannot convert to a float array ({exc})") from exc
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else ndim
        if a.ndim not in allowed:
            want = " or ".join(f"{d}-D" for d in allowed)
            raise ValueError(f"{name}: expected a {want} array, got shape {a.shape}")
    check_finite(a, name)
    return a


def check_finite(a: np.ndarray, name: str) -> None:
    """Raise if `a` holds NaN or inf, naming the first bad index."""
    if a.size and not np.all(np.isfinite(a)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
        where = bad[0] if len(bad) == 1 else bad
        raise ValueError(f"{name}: non-finite value {a[bad]} at index {where}")


def check_shape(a: np.ndarray, name: str, shape: tuple[int | None, ...]) -> None:
    """Raise unless `a.shape` matches `shape` (None = any size on that axis)."""
    ok = a.ndim == len(shape) and all(s is None or s == n for s, n in zip(shape, a.shape, strict=True))
    if not ok:
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {a.shape}")


def check_increasing(t: np.ndarray, name: str) -> None:
    """Raise unless the 1-D `t` is strictly increasing, naming the first offending index."""
    if t.size > 1:
        d = np.diff(t)
        if np.any(d <= 0):
            i = int(np.argmax(d <= 0)) + 1
            raise ValueError(f"{name}: time must be strictly increasing, but {name}[{i}] = {t[i]:g} "
                             f"follows {name}[{i - 1}] = {t[i - 1]:g}")


def check_spd(cov: np.ndarray, name: str, rtol: float = 1e-8) -> None:
    """Raise unless every matrix of `cov` (..., D, D) is symmetric positive definite.

    Symmetry is checked relative to the matrix's largest entry; definiteness by a Cholesky factor,
    which numpy attempts on the whole batch at once (the cheap path), falling back to a per-matrix
    search only to name the first bad index.
    """
    if cov.ndim < 2 or cov.shape[-1] != cov.shape[-2]:
        raise ValueError(f"{name}: expected square matrices (..., D, D), got shape {cov.shape}")
    scale = np.max(np.abs(cov), axis=(-2, -1), keepdims=True)
    asym = np.abs(cov - np.swapaxes(cov, -1, -2)) > rtol * np.maximum(scale, 1e-300)
    if np.any(asym):
        idx = np.argwhere(np.any(asym, axis=(-2, -1)))
        where = tuple(int(i) for i in idx[0]) if cov.ndim > 2 else ()
        raise ValueError(f"{name}: covariance {_at(where)}is not symmetric")
    try:
        np.linalg.cholesky(cov)
        return
    except np.linalg.LinAlgError:
        pass
    flat = cov.reshape(-1, cov.shape[-1], cov.shape[-1])
    for i, c in enumerate(flat):
        try:
            np.linalg.cholesky(c)
        except np.linalg.LinAlgError:
            where = np.unravel_index(i, cov.shape[:-2]) if cov.ndim > 2 else ()
            eig = float(np.linalg.eigvalsh(c)[0])
            raise ValueError(f"{name}: covariance {_at(where)}is not positive definite "
                             f"(smallest eigenvalue {eig:.3g})") from None


def _at(where: tuple) -> str:
    if not where:
        return ""
    w = tuple(int(i) for i in where)
    return f"at index {w[0] if len(w) == 1 else w} "


def check_positive(value: float, name: str) -> float:
    """`value` as a float, raising unless it is finite and > 0."""
    v = float(value)
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name}: must be a finite number > 0, got {value!r}")
    return v
