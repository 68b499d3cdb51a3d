"""KMP speed benchmark (`ksyn bench kmp`): each figure against a naive implementation, same run.

The cases are the budgets of issue 2, on a reference of N = 200 points over 3 s:

* `query`: one mean query of a fitted KMP (D = 2) plus θ = Ê e + θ0 (6 joints); budget 10 µs
  median. Naive: build K + λΣ, invert it with `np.linalg.inv` and multiply, every query.
* `traj_1khz`: a 3 s trajectory at 1 kHz (3000 mean queries, vectorised) plus θ; budget 5 ms.
  Naive: a Python loop of 3000 queries with an explicit k* (D × N·D) and a precomputed inverse.
* `traj_cov_100hz`: 300 queries with covariances, from a freshly fitted KMP (so the figure includes
  both factorisations); budget 100 ms. Naive: explicit inverse, explicit k* per query.
* `adapt`: a KMP with derivatives (D = 4, matrix 800 × 800) adapted to 3 new via-points (one
  replacing a reference point, two appended) and predicted again (mean, 300 queries at 100 Hz);
  budget 20 ms. Naive: rebuild and `np.linalg.inv` the whole system. `adapt_cov_ms` adds the
  covariances (no budget).

BLAS is limited to `blas_threads` threads while measuring (default 1), for the naive code too. The
KMP limits BLAS to one thread around its own factorisations anyway (`ksyn_runtime.blas`:
on a shared 2-core machine OpenBLAS's worker threads contend with other processes and make these
small solves several times slower). Each fast result is checked against its naive twin
(`*_max_abs_diff`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ksyn_runtime.bench.timing import Stopwatch, median_s
from ksyn_runtime.synergy.kmp import KMP

#: Budgets of issue 2 (units in the key names).
BUDGETS: dict[str, float] = {
    "query_us_median": 10.0,
    "traj_1khz_ms": 5.0,
    "traj_cov_100hz_ms": 100.0,
    "adapt_ms": 20.0,
}

N_POINTS = 200
DURATION_S = 3.0
LENGTH_SCALE = 0.1
LAM = 0.5
LAM_COV = 1.0


def _reference(dim: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.linspace(0.0, DURATION_S, N_POINTS)
    mean = np.stack([np.sin((i + 1) * t) * (0.5 + 0.1 * i) for i in range(dim)], axis=1)
    a = rng.normal(scale=0.05, size=(N_POINTS, dim, dim))
    cov = a @ np.swapaxes(a, 1, 2) + 1e-3 * np.eye(dim)
    return t, mean, cov


class _NaiveKMP:
    """Textbook KMP: explicit block matrices and np.linalg.inv (the baseline, never cached)."""

    def __init__(self, kmp: KMP) -> None:
        self.k = kmp
        self.t, self.mu, self.sigma = kmp.t, kmp.mu, kmp.sigma

    def _row(self, t: float) -> np.ndarray:
        phi = self.k.kernel_blocks(np.array([t]), self.t)[0]      # (R, N, R)
        r = phi.shape[0]
        d = self.mu.shape[1] // r
        return np.kron(phi.reshape(r, -1), np.eye(d))             # (D, N·D)

    def _matrix(self, lam: float) -> np.ndarray:
        n, dd = self.mu.shape
        K = np.vstack([self._row(t) for t in self.t])
        S = np.zeros_like(K)
        for i in range(n):
            S[i * dd:(i + 1) * dd, i * dd:(i + 1) * dd] = self.sigma[i]
        return K + lam * S

    def weights(self) -> np.ndarray:
        return np.linalg.inv(self._matrix(self.k.lam)) @ self.mu.reshape(-1)

    def mean(self, t: float, w: np.ndarray | None = None) -> np.ndarray:
        return self._row(t) @ (self.weights() if w is None else w)

    def cov(self, t: float, inv: np.ndarray) -> np.ndarray:
        row = self._row(t)
        n = self.mu.shape[0]
        return n / self.k.lam_cov * (self.k.prior_cov() - row @ inv @ row.T)


def run_kmp_bench(repeats: int = 20, blas_threads: int | None = 1, seed: int = 0) -> dict[str, Any]:
    """Measure every case; returns the figures, ratios, budgets and agreement checks."""
    from ksyn_runtime.blas import blas_threads as limit_blas

    if blas_threads is None:
        return _run(repeats, seed, None)
    with limit_blas(max(1, int(blas_threads))):
        return _run(repeats, seed, int(blas_threads))


def _run(repeats: int, seed: int, blas_threads: int | None) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    out: dict[str, Any] = {"n_points": N_POINTS, "repeats": repeats, "blas_threads": blas_threads}
    E = np.linalg.qr(rng.normal(size=(6, 2)))[0]
    theta0 = rng.uniform(0.0, 1.0, 6)

    # ---- one mean query + θ --------------------------------------------------------------------
    t, mean, cov = _reference(2, rng)
    kmp = KMP(LENGTH_SCALE, LAM, LAM_COV).fit(t, mean, cov)
    kmp.predict_mean(0.0)
    queries = [float(x) for x in rng.uniform(0.0, DURATION_S, 64)]
    batch = 50
    per_call = []
    for b in range(max(40, 10 * repeats)):
        with Stopwatch() as sw:
            for i in range(batch):
                e = kmp.predict_mean(queries[(b + i) & 63])
                E @ e + theta0
        per_call.append(sw.s / batch)
    naive = _NaiveKMP(kmp)
    naive_times = []
    for i in range(max(5, repeats // 2)):
        with Stopwatch() as sw:
            e_naive = naive.mean(queries[i])
            E @ e_naive + theta0
        naive_times.append(sw.s)
    out["query_us_median"] = float(np.median(per_call)) * 1e6
    out["naive_query_us_median"] = float(np.median(naive_times)) * 1e6
    out["ratio"] = out["naive_query_us_median"] / out["query_us_median"]
    out["query_max_abs_diff"] = float(np.max(np.abs(kmp.predict_mean(queries[i]) - e_naive)))

    # ---- 3 s at 1 kHz, vectorised ---------------------------------------------------------------
    t1k = np.linspace(0.0, DURATION_S, 3000)
    out["traj_1khz_ms"] = median_s(lambda: kmp.predict_mean(t1k) @ E.T + theta0, repeats) * 1e3
    w = naive.weights()
    out["naive_traj_1khz_ms"] = median_s(
        lambda: np.array([E @ naive.mean(x, w) + theta0 for x in t1k]), max(1, repeats // 10)) * 1e3
    out["traj_1khz_ratio"] = out["naive_traj_1khz_ms"] / out["traj_1khz_ms"]
    out["traj_1khz_max_abs_diff"] = float(np.max(np.abs(
        kmp.predict_mean(t1k[::100]) - np.array([naive.mean(x, w) for x in t1k[::100]]))))

    # ---- 300 queries with covariances, from a fresh fit ------------------------------------------
    t100 = np.linspace(0.0, DURATION_S, 300)
    out["traj_cov_100hz_ms"] = median_s(
        lambda: KMP(LENGTH_SCALE, LAM, LAM_COV).fit(t, mean, cov).predict(t100), repeats) * 1e3

    def naive_cov() -> np.ndarray:
        inv = np.linalg.inv(naive._matrix(LAM_COV))
        wn = naive.weights()
        return np.array([naive.cov(x, inv) for x in t100]), np.array([naive.mean(x, wn) for x in t100])

    out["naive_traj_cov_100hz_ms"] = median_s(naive_cov, max(1, repeats // 10)) * 1e3
    out["traj_cov_100hz_ratio"] = out["naive_traj_cov_100hz_ms"] / out["traj_cov_100hz_ms"]
    c_fast = kmp.predict(t100[::30])[1]
    c_naive = naive_cov()[0][::30]
    out["traj_cov_100hz_max_abs_diff"] = float(np.max(np.abs(c_fast - c_naive)))

    # ---- adapt a derivative KMP to 3 via-points and predict again -------------------------------
    td, md, cd = _reference(4, rng)
    base = KMP(LENGTH_SCALE, LAM, LAM_COV, derivatives=True).fit(td, md, cd)
    base.predict_mean(0.0)
    vias = [(float(td[100]) + 1e-4, np.full(4, 0.3), 1e-6),      # replaces reference point 100
            (1.2345, np.full(4, -0.2), 1e-6), (2.5432, np.full(4, 0.1), 1e-6)]

    def adapt() -> np.ndarray:
        return base.copy().add_via_points(vias).predict_mean(t100)

    out["adapt_ms"] = median_s(adapt, repeats) * 1e3
    out["adapt_cov_ms"] = median_s(lambda: base.copy().add_via_points(vias).predict(t100),
                                    max(3, repeats // 4)) * 1e3
    adapted = base.copy().add_via_points(vias)
    naive_d = _NaiveKMP(adapted)

    def naive_adapt() -> np.ndarray:
        wn = naive_d.weights()
        return np.array([naive_d.mean(x, wn) for x in t100])

    out["naive_adapt_ms"] = median_s(naive_adapt, max(1, repeats // 10)) * 1e3
    out["adapt_ratio"] = out["naive_adapt_ms"] / out["adapt_ms"]
    out["adapt_max_abs_diff"] = float(np.max(np.abs(adapt() - naive_adapt())))

    out["budgets"] = {k: {"value": out[k], "budget": b, "ok": bool(out[k] <= b)} for k, b in BUDGETS.items()}
    out["all_ok"] = all(v["ok"] for v in out["budgets"].values())
    return out


def format_report(r: dict[str, Any]) -> str:
    """Human-readable lines of a `run_kmp_bench` result."""
    rows = [
        ("one mean query + theta (N=200, D=2)", "query_us_median", "naive_query_us_median", "ratio", "us"),
        ("3 s at 1 kHz, vectorised (3000 queries)", "traj_1khz_ms", "naive_traj_1khz_ms", "traj_1khz_ratio", "ms"),
        ("300 queries with covariances (fresh fit)", "traj_cov_100hz_ms", "naive_traj_cov_100hz_ms",
         "traj_cov_100hz_ratio", "ms"),
        ("adapt derivative KMP (D=4) to 3 via-points + 300 means", "adapt_ms", "naive_adapt_ms", "adapt_ratio", "ms"),
    ]
    lines = [f"KMP benchmark: N={r['n_points']} reference points, median of {r['repeats']} runs, "
             f"BLAS threads {r['blas_threads'] or 'default'}"]
    for label, key, nkey, rkey, unit in rows:
        b = r["budgets"][key]
        lines.append(f"  {label:<58} {r[key]:9.3f} {unit}  (naive {r[nkey]:10.1f} {unit}, x{r[rkey]:.0f})  "
                     f"budget {b['budget']:g} {unit}: {'ok' if b['ok'] else 'MISSED'}")
    lines.append(f"  adapt with covariances (no budget)                         {r['adapt_cov_ms']:9.3f} ms")
    diffs = {k: v for k, v in r.items() if k.endswith("max_abs_diff")}
    lines.append("  fast vs naive max |diff|: " + ", ".join(f"{k[:-13]} {v:.1e}" for k, v in diffs.items()))
    lines.append("all budgets hold" if r["all_ok"] else "some budgets MISSED")
    return "\n".join(lines)
