"""Object recognition: an RBF support-vector machine with calibrated probabilities, saved without pickle.

Training (`Classifier.fit`) uses scikit-learn: `StandardScaler` on the features, then
`SVC(kernel="rbf")` (one-vs-one). Each class's *margin* is its worst duel, `m_k = min_j d_kj`
over the one-vs-one decision values: positive only for the class that wins all its duels (the
vote winner when there is one). Probabilities are `p = softmax(m / T)` with one temperature
`T` fit by (label-smoothed) maximum likelihood on cross-validated margins, so the most probable
class is the SVM's answer and a close duel gives a low score. (Per-class Platt sigmoids, as
`CalibratedClassifierCV` fits them, were seen to overturn correct SVM answers with only 10
instances per class; `SVC(probability=True)` is deprecated since scikit-learn 1.9.) Prediction does not use
scikit-learn: the fitted numbers are copied out into arrays and the decision function is evaluated
in numpy, exactly as scikit-learn computes it:

1. scale `z = (x - mean) / scale`; kernel `K(z, s) = exp(-gamma ||z - s||²)` with each support
   vector `s`;
2. one-vs-one decision values (libsvm's layout): for the pair of classes (i, j), the sum of
   `dual_coef[j-1, s] K` over the support vectors s of class i, plus `dual_coef[i, s] K` over
   those of class j, plus `intercept[pair]`;
3. margins `m_k = min_j d_kj` (with `d_jk = -d_kj`) and `p = softmax(m / T)`; the label is
   the most probable class. (`decision_function` also gives scikit-learn's one-vs-rest values.)

An SVM always answers with some class, and its probabilities say which known class is likeliest,
not whether the object is one of them: a cup gets a confident "cream". So the model also keeps its
training features and answers "unknown" when an object is far from every training instance of the
class it was given: `novelty` = (distance in scaled feature space to the nearest training
instance of the predicted class) / (that class's radius, the largest leave-one-out nearest-
neighbour distance inside the class). Known objects score about 0.5 (at most ~1.5 on fresh
renders), the paper's six test objects 2.2 and more; the limit is `novelty_limit` (default 2).

The file has the layout of `ksyn_runtime.modelfile` (an `.npz` holding only numeric arrays plus the
metadata as UTF-8 JSON bytes), read without unpickling and within size bounds, so loading an untrusted
file executes no code. Anything wrong with a file raises `ModelFileError` naming the file and the
problem.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ksyn_runtime import modelfile
from ksyn_runtime.errors import ModelFileError

FORMAT = "ksyn-perception-svm"
#: 2: the layout of `ksyn_runtime.modelfile` (`metadata`, `format_version`); version 1 files still load.
FORMAT_VERSION = 2
#: The command quoted when a file is too new.
RETRAIN = "ksyn train perception"
UNKNOWN = "unknown"
#: A detection whose best class probability is below this is labelled `UNKNOWN`.
DEFAULT_UNKNOWN_THRESHOLD = 0.5
#: Label smoothing of the temperature fit (see `fit_temperature`).
LABEL_SMOOTHING = 0.05
#: ... and so is one whose novelty (see the module docstring) is above this.
DEFAULT_NOVELTY_LIMIT = 2.0

_ARRAYS = ("mean", "scale", "support_vectors", "dual_coef", "intercept", "n_support",
           "train_features", "train_labels", "class_radius")


class Classifier:
    """A fitted recognition model: feature vector -> (label, score, probabilities).

    Build it with `Classifier.fit` or `Classifier.load`; both give the same numpy predictor.
    """

    def __init__(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        self.arrays = {k: np.asarray(arrays[k]) for k in _ARRAYS}
        self.meta = dict(meta)
        self.classes: tuple[str, ...] = tuple(meta["classes"])
        self.gamma = float(meta["gamma"])
        self.temperature = float(meta["temperature"])
        self.unknown_threshold = float(meta.get("unknown_threshold", DEFAULT_UNKNOWN_THRESHOLD))
        self.novelty_limit = float(meta.get("novelty_limit", DEFAULT_NOVELTY_LIMIT))
        a = self.arrays
        # which support vectors belong to which class (libsvm keeps them grouped by class)
        bounds = np.concatenate([[0], np.cumsum(a["n_support"])]).astype(int)
        self._sv_starts = bounds[:-1]
        self._no_sv = np.flatnonzero(a["n_support"] == 0)
        self._pairs = np.triu_indices(len(self.classes), 1)      # (0,1), (0,2), ...: libsvm's order
        self._sv_sq = np.einsum("ij,ij->i", a["support_vectors"], a["support_vectors"])

    @property
    def n_features(self) -> int:
        return int(self.arrays["mean"].shape[0])

    # -- fitting (scikit-learn) ---------------------------------------------------------------
    @classmethod
    def fit(cls, X: np.ndarray, y: Sequence[str], *, C: float = 10.0, gamma: float | str = "scale",
            unknown_threshold: float = DEFAULT_UNKNOWN_THRESHOLD, novelty_limit: float = DEFAULT_NOVELTY_LIMIT,
            seed: int = 0, cv: int = 5,
            meta: dict[str, Any] | None = None) -> Classifier:
        """Fit scaler, SVM and calibration on features `X` (n, F) with labels `y`; returns the model."""
        from sklearn.model_selection import StratifiedKFold
        from sklearn.preprocessing import StandardScaler
        from sklearn.svm import SVC

        X = np.asarray(X, dtype=np.float64)
        y = np.asarray(y)
        if X.ndim != 2 or len(X) != len(y):
            raise ValueError(f"X must be (n, F) with one label per row; got X {X.shape} and {len(y)} labels")
        classes, counts = np.unique(y, return_counts=True)
        if len(classes) < 3:
            raise ValueError("need at least 3 classes to train the recognition model")
        if counts.min() < 2:
            raise ValueError(f"need at least 2 instances of every class to calibrate; "
                             f"{classes[np.argmin(counts)]!r} has {counts.min()}")
        scaler = StandardScaler().fit(X)
        Z = scaler.transform(X)
        # the temperature is fit on margins of instances the fold's SVM did not see
        folds = StratifiedKFold(n_splits=int(min(cv, counts.min())), shuffle=True, random_state=seed)
        held_out = np.zeros((len(y), len(classes)))
        with warnings.catch_warnings():
            # 24 classes of 2 instances each trip scikit-learn's "is this regression?" heuristic
            warnings.filterwarnings("ignore", message="The number of unique classes is greater than 50%")
            svc = SVC(kernel="rbf", C=C, gamma=gamma).fit(Z, y)
            for fit_rows, test_rows in folds.split(Z, y):
                fold = SVC(kernel="rbf", C=C, gamma=gamma, decision_function_shape="ovo").fit(Z[fit_rows],
                                                                                             y[fit_rows])
                held_out[test_rows] = margins_from_ovo(fold.decision_function(Z[test_rows]), len(classes))
        temperature = fit_temperature(held_out, np.searchsorted(classes, y))
        labels = np.searchsorted(svc.classes_, y)
        arrays = {
            "mean": scaler.mean_, "scale": scaler.scale_,
            "support_vectors": svc.support_vectors_, "dual_coef": svc._dual_coef_,
            "intercept": svc._intercept_, "n_support": svc._n_support.astype(np.int64),
            "train_features": Z, "train_labels": labels.astype(np.int64),
            "class_radius": _class_radii(Z, labels, len(svc.classes_)),
        }
        info = {"format": FORMAT, "format_version": FORMAT_VERSION, "classes": [str(c) for c in svc.classes_],
                "gamma": float(svc._gamma), "C": float(C), "kernel": "rbf", "temperature": temperature,
                "unknown_threshold": float(unknown_threshold), "novelty_limit": float(novelty_limit),
                "n_train": int(len(X))}
        info.update(meta or {})
        out = cls(arrays, info)
        out.sklearn_model = (scaler, svc)   # kept for tests that compare with scikit-learn
        return out

    # -- prediction (numpy only) ---------------------------------------------------------------
    def _check(self, features: np.ndarray) -> np.ndarray:
        X = np.asarray(features, dtype=np.float64)
        if X.ndim == 1:
            X = X[None, :]
        if X.ndim != 2 or X.shape[1] != self.n_features:
            raise ValueError(f"expected features of length {self.n_features}, got shape {np.shape(features)}")
        return X

    def decision_function_ovo(self, features: np.ndarray) -> np.ndarray:
        """One-vs-one decision values, shape (n, k(k-1)/2), pairs (0,1), (0,2), ..., (k-2,k-1)."""
        a = self.arrays
        Z = (self._check(features) - a["mean"]) / a["scale"]
        d2 = np.einsum("ij,ij->i", Z, Z)[:, None] + self._sv_sq[None, :] - 2.0 * Z @ a["support_vectors"].T
        K = np.exp(-self.gamma * np.maximum(d2, 0.0))
        # per class c and coefficient row r: the sum over c's support vectors of coef[r] * K, (n, k-1, k).
        # One zero column at the end keeps every segment start a valid index for reduceat, and
        # classes without support vectors (reduceat does not sum empty segments to 0) are zeroed.
        terms = np.zeros((len(Z), a["dual_coef"].shape[0], K.shape[1] + 1))
        terms[:, :, :-1] = K[:, None, :] * a["dual_coef"][None, :, :]
        per_class = np.add.reduceat(terms, self._sv_starts, axis=2)
        per_class[:, :, self._no_sv] = 0.0
        i, j = self._pairs
        return per_class[:, j - 1, i] + per_class[:, i, j] + a["intercept"]

    def margins(self, features: np.ndarray) -> np.ndarray:
        """Each class's worst one-vs-one decision value, shape (n, k) (see the module docstring)."""
        return margins_from_ovo(self.decision_function_ovo(features), len(self.classes))

    def decision_function(self, features: np.ndarray) -> np.ndarray:
        """scikit-learn's one-vs-rest decision values (votes + squashed confidences), shape (n, k)."""
        dec = self.decision_function_ovo(features)
        k = len(self.classes)
        votes = np.zeros((len(dec), k))
        conf = np.zeros((len(dec), k))
        p = 0
        for i in range(k):
            for j in range(i + 1, k):
                conf[:, i] += dec[:, p]
                conf[:, j] -= dec[:, p]
                votes[:, i] += dec[:, p] >= 0
                votes[:, j] += dec[:, p] < 0
                p += 1
        return votes + conf / (3.0 * (np.abs(conf) + 1.0))

    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        """Calibrated class probabilities, shape (n, k), rows summing to 1, columns in `classes` order."""
        return softmax(self.margins(features) / self.temperature)

    def novelty(self, features: np.ndarray, class_index: np.ndarray | None = None) -> np.ndarray:
        """How far each object is from the training instances of its class (see the module docstring).

        `class_index` (n,): the class to measure against; default the most probable one.
        """
        a = self.arrays
        X = self._check(features)
        if class_index is None:
            class_index = self.predict_proba(X).argmax(axis=1)
        Z = (X - a["mean"]) / a["scale"]
        T = a["train_features"]
        d2 = np.einsum("ij,ij->i", Z, Z)[:, None] + np.einsum("ij,ij->i", T, T)[None, :] - 2.0 * Z @ T.T
        d2 = np.where(a["train_labels"][None, :] == np.asarray(class_index)[:, None], d2, np.inf)
        return np.sqrt(np.maximum(d2.min(axis=1), 0.0)) / a["class_radius"][class_index]

    def predict(self, features: np.ndarray) -> list[tuple[str, float, dict[str, float]]]:
        """`(label, score, probabilities)` per feature vector (one vector (F,) or a batch (n, F)).

        `label` is the most probable class, or `"unknown"` when its probability `score` is
        below `unknown_threshold` or its `novelty` above `novelty_limit`; `probabilities`
        maps every class to its probability.
        """
        P = self.predict_proba(features)
        best_all = P.argmax(axis=1)
        novel = self.novelty(features, best_all) > self.novelty_limit
        out = []
        for row, best, is_novel in zip(P, best_all, novel, strict=True):
            score = float(row[best])
            label = self.classes[best] if score >= self.unknown_threshold and not is_novel else UNKNOWN
            out.append((label, score, {c: float(v) for c, v in zip(self.classes, row, strict=True)}))
        return out

    # -- files --------------------------------------------------------------------------------
    def to_bytes(self) -> bytes:
        """The model file's content (`ksyn_runtime.modelfile`: numeric arrays and JSON metadata)."""
        meta = {k: v for k, v in self.meta.items() if k not in ("format", "format_version", "version")}
        return modelfile.to_bytes(FORMAT, FORMAT_VERSION, meta, self.arrays)

    def save(self, path: str | Path) -> Path:
        """Write the model to `path` atomically; returns the path."""
        from ksyn_runtime.paths import atomic_write_bytes

        path = Path(path)
        atomic_write_bytes(path, self.to_bytes())
        return path

    @classmethod
    def load(cls, path: str | Path) -> Classifier:
        """Read a model file; no code runs. Raises `ModelFileError` for anything wrong with it."""
        mf = modelfile.read(path, FORMAT, FORMAT_VERSION, what="perception model", retrain=RETRAIN)
        return cls._from_file(mf)

    @classmethod
    def _from_file(cls, mf: modelfile.ModelFile) -> Classifier:
        meta = mf.meta
        checked = {
            **meta.data,
            "classes": list(meta.texts("classes", min_items=2, unique=True)),
            "gamma": meta.number("gamma", positive=True),
            "temperature": meta.number("temperature", positive=True),
            "unknown_threshold": meta.number("unknown_threshold", DEFAULT_UNKNOWN_THRESHOLD, lo=0.0),
            "novelty_limit": meta.number("novelty_limit", DEFAULT_NOVELTY_LIMIT, positive=True),
        }
        data = {k: mf.array(k) for k in _ARRAYS}
        _check_shapes(data, checked, mf.path)
        return cls(data, checked)


def _check_shapes(d: dict[str, np.ndarray], meta: dict[str, Any], name: str) -> None:
    """Every array of the right shape for `meta`'s classes (types and finiteness checked on reading)."""
    k = len(meta["classes"])
    F = d["mean"].shape[0] if d["mean"].ndim == 1 else -1
    n_sv = int(d["n_support"].sum()) if d["n_support"].ndim == 1 else -1
    n_train = d["train_labels"].shape[0] if d["train_labels"].ndim == 1 else -1
    expected = {"mean": (F,), "scale": (F,), "support_vectors": (n_sv, F), "dual_coef": (k - 1, n_sv),
                "intercept": (k * (k - 1) // 2,), "n_support": (k,), "train_features": (n_train, F),
                "train_labels": (n_train,), "class_radius": (k,)}
    for key, shape in expected.items():
        if F <= 0 or n_sv <= 0 or n_train <= 0 or d[key].shape != shape:
            raise ModelFileError(f"array {key!r} has shape {d[key].shape}, expected {shape} "
                                 f"for {k} classes and {F} features", name)
    if d["n_support"].dtype.kind not in "iu":
        raise ModelFileError(f"array 'n_support' must hold integers, got dtype {d['n_support'].dtype}", name)
    if np.any(d["scale"] <= 0) or np.any(d["n_support"] < 0) or np.any(d["class_radius"] <= 0):
        raise ModelFileError("arrays 'scale' and 'class_radius' must be positive, 'n_support' non-negative", name)
    labels = d["train_labels"]
    if labels.dtype.kind not in "iu" or labels.min() < 0 or labels.max() >= k or len(np.unique(labels)) != k:
        raise ModelFileError(f"array 'train_labels' must hold every class index 0..{k - 1}", name)


def margins_from_ovo(dec: np.ndarray, k: int) -> np.ndarray:
    """`m_k = min_j d_kj` from one-vs-one values (n, k(k-1)/2) in libsvm's pair order, shape (n, k)."""
    i, j = np.triu_indices(k, 1)          # (0,1), (0,2), ..., (k-2,k-1): libsvm's order
    D = np.full((len(dec), k, k), np.inf)
    D[:, i, j] = dec
    D[:, j, i] = -dec
    return D.min(axis=2)


def softmax(f: np.ndarray) -> np.ndarray:
    """Row-wise softmax, shifted by the row maximum so that exp never overflows."""
    e = np.exp(f - f.max(axis=1, keepdims=True))
    return e / e.sum(axis=1, keepdims=True)


def fit_temperature(decision: np.ndarray, labels: np.ndarray, smoothing: float = LABEL_SMOOTHING) -> float:
    """The T > 0 that maximises the likelihood of `labels` under softmax(decision / T).

    The targets are smoothed (1 - `smoothing` on the label, the rest spread evenly): on cleanly
    separated training data the plain maximum-likelihood T goes to 0 and every answer would claim
    certainty; smoothing caps the confidence of a clear answer near 1 - `smoothing`.
    """
    from scipy.optimize import minimize_scalar

    k = decision.shape[1]
    target = np.full(decision.shape, smoothing / (k - 1))
    target[np.arange(len(labels)), labels] = 1.0 - smoothing

    def nll(log_t: float) -> float:
        z = decision / np.exp(log_t)
        z = z - z.max(axis=1, keepdims=True)
        log_p = z - np.log(np.exp(z).sum(axis=1, keepdims=True))
        return float(-np.mean(np.sum(target * log_p, axis=1)))

    # a bounded search over log T: T from 0.01 to 100 decision units
    res = minimize_scalar(nll, bounds=(np.log(0.01), np.log(100.0)), method="bounded")
    return float(np.exp(res.x))


def _class_radii(Z: np.ndarray, labels: np.ndarray, k: int) -> np.ndarray:
    """Per class the largest leave-one-out nearest-neighbour distance inside the class (scaled space).

    A class radius of 0 (duplicate instances) would make every new instance infinitely novel: radii
    are floored at a tenth of the median radius.
    """
    radii = np.zeros(k)
    for c in range(k):
        Zc = Z[labels == c]
        d = np.linalg.norm(Zc[:, None, :] - Zc[None, :, :], axis=2)
        np.fill_diagonal(d, np.inf)
        radii[c] = d.min(axis=1).max() if len(Zc) > 1 else 0.0
    floor = 0.1 * np.median(radii[radii > 0]) if np.any(radii > 0) else 1.0
    return np.maximum(radii, floor)
