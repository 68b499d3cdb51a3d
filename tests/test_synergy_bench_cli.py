"""`ksyn bench kmp`: the command is registered, bad flags exit 2 with one line; the bench
module's figures are consistent (fast equals naive). No timing is asserted here."""

import numpy as np

from ksyn_runtime.bench import kmp as bench
from ksyn_runtime.cli import main


def test_bad_repeats_exit_2_without_traceback(capsys):
    assert main(["bench", "kmp", "--repeats", "0"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "ksyn: error: --repeats must be >= 1, got 0"


def test_naive_baseline_agrees_with_kmp():
    """The benchmark's naive twin computes the same numbers (so the ratios compare like with like)."""
    rng = np.random.default_rng(0)
    t, mean, cov = bench._reference(4, rng)
    k = bench.KMP(bench.LENGTH_SCALE, bench.LAM, bench.LAM_COV, derivatives=True).fit(t[::5], mean[::5], cov[::5])
    k.add_via_point(1.0, np.zeros(4), 1e-4)
    naive = bench._NaiveKMP(k)
    w = naive.weights()
    for x in (0.1, 1.0, 2.9):
        np.testing.assert_allclose(naive.mean(x, w), k.predict_mean(x), atol=1e-8)
    inv = np.linalg.inv(naive._matrix(bench.LAM_COV))
    np.testing.assert_allclose(naive.cov(1.3, inv), k.predict([1.3])[1][0], atol=1e-8)
