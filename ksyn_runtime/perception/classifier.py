"""Object recognition: an RBF support-vector machine with calibrated probabilities, saved without pickle.

Training (``Classifier.fit``) uses scikit-learn: ``StandardScaler`` on the features, then
``CalibratedClassifierCV(SVC(kernel="rbf"), method="sigmoid", ensemble=False)`` (the SVM fit on all
the data, one-vs-rest sigmoids fit on cross-validated decision values; this replaces
``SVC(probability=True)``, deprecated in scikit-learn 1.9). Prediction does not use scikit-learn:
the fitted numbers are copied out into arrays and the decision function is evaluated in numpy,
exactly as scikit-learn computes it:

1. scale ``z = (x - mean) / scale``; kernel ``K(z, s) = exp(-gamma ||z - s||²)`` with each support
   vector ``s``;
2. one-vs-one decision values (libsvm's layout): for the pair of classes (i, j), the sum of
   ``dual_coef[j-1, s] K`` over the support vectors s of class i, plus ``dual_coef[i, s] K`` over
   those of class j, plus ``intercept[pair]``;
3. scikit-learn's one-vs-rest aggregation: votes plus the confidences squashed into (-1/3, 1/3);
4. per class the Platt sigmoid ``p_k = 1 / (1 + exp(a_k f_k + b_k))``, then normalised to sum 1.

The file is one ``.npz`` holding only numeric arrays plus the metadata as UTF-8 JSON bytes; it is
read with ``np.load(allow_pickle=False)`` and ``json.loads``, so loading an untrusted file executes no
code. Anything wrong with a file raises ``ModelFileError`` naming the file and the problem.
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ksyn_runtime.errors import ModelFileError

FORMAT = "ksyn-perception-svm"
FORMAT_VERSION = 1
UNKNOWN = "unknown"
#: A detection whose best class probability is below this is labelled ``UNKNOWN``.
DEFAULT_UNKNOWN_THRESHOLD = 0.35

_ARRAYS = ("mean", "scale", "support_vectors", "dual_coef", "intercept", "n_support", "calib_a", "calib_b")


class Classifier:
    """A fitted recognition model: feature vector -> (label, score, probabilities).

    Build it with ``Classifier.fit`` or ``Classifier.load``; both give the same numpy predictor.
    """

    def __init__(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        self.arrays = {k: np.asarray(arrays[k]) for k in _ARRAYS}
        self.meta = dict(meta)
        self.classes: tuple[str, ...] = tuple(meta["classes"])
        self.gamma = float(meta["gamma"])
        self.unknown_threshold = float(meta.get("unknown_threshold", DEFAULT_UNKNOWN_THRESHOLD))
        a = self.arrays
        # which support vectors belong to which class (libsvm keeps them grouped by class)
        bounds = np.concatenate([[0], np.cumsum(a["n_support"])]).astype(int)
        self._sv_slices = [slice(bounds[i], bounds[i + 1]) for i in range(len(self.classes))]
        self._sv_sq = np.einsum("ij,ij->i", a["support_vectors"], a["support_vectors"])

    @property
    def n_features(self) -> int:
        return int(self.arrays["mean"].shape[0])

    # -- fitting (scikit-learn) ---------------------------------------------------------------
    @classmethod
    def fit(cls, X: np.ndarray, y: Sequence[str], *, C: float = 10.0, gamma: float | str = "scale",
            unknown_threshold: float = DEFAULT_UNKNOWN_THRESHOLD, seed: int = 0, cv: int = 5,
            meta: dict[str, Any] | None = None) -> Classifier:
        """Fit scaler, SVM and calibration on features ``X`` (n, F) with labels ``y``; returns the model."""
        from sklearn.calibration import CalibratedClassifierCV
        from sklearn.model_selection import StratifiedKFold
        from sklearn.preprocessing import StandardScaler
        from sklearn.svm import SVC

        X = np.asarray(X, dtype=np.float64)
        y = np.asarray(y)
        if X.ndim != 2 or len(X) != len(y):
            raise ValueError(f"X must be (n, F) with one label per row; got X {X.shape} and {len(y)} labels")
        if len(np.unique(y)) < 3:
            raise ValueError("need at least 3 classes to train the recognition model")
        scaler = StandardScaler().fit(X)
        Z = scaler.transform(X)
        folds = StratifiedKFold(n_splits=cv, shuffle=True, random_state=seed)
        model = CalibratedClassifierCV(SVC(kernel="rbf", C=C, gamma=gamma, random_state=seed),
                                       method="sigmoid", cv=folds, ensemble=False).fit(Z, y)
        calibrated = model.calibrated_classifiers_[0]
        svc = calibrated.estimator
        arrays = {
            "mean": scaler.mean_, "scale": scaler.scale_,
            "support_vectors": svc.support_vectors_, "dual_coef": svc._dual_coef_,
            "intercept": svc._intercept_, "n_support": svc._n_support.astype(np.int64),
            "calib_a": np.array([c.a_ for c in calibrated.calibrators], float),
            "calib_b": np.array([c.b_ for c in calibrated.calibrators], float),
        }
        info = {"format": FORMAT, "version": FORMAT_VERSION, "classes": [str(c) for c in svc.classes_],
                "gamma": float(svc._gamma), "C": float(C), "kernel": "rbf",
                "unknown_threshold": float(unknown_threshold), "n_train": int(len(X))}
        info.update(meta or {})
        out = cls(arrays, info)
        out.sklearn_model = (scaler, model)   # kept for tests that compare with scikit-learn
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
        coef = a["dual_coef"]
        k = len(self.classes)
        out = np.empty((len(Z), k * (k - 1) // 2))
        p = 0
        for i in range(k):
            si = self._sv_slices[i]
            for j in range(i + 1, k):
                sj = self._sv_slices[j]
                out[:, p] = K[:, si] @ coef[j - 1, si] + K[:, sj] @ coef[i, sj] + a["intercept"][p]
                p += 1
        return out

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
        """Calibrated class probabilities, shape (n, k), rows summing to 1, columns in ``classes`` order."""
        f = self.decision_function(features)
        with np.errstate(over="ignore"):
            p = 1.0 / (1.0 + np.exp(self.arrays["calib_a"] * f + self.arrays["calib_b"]))
        total = p.sum(axis=1, keepdims=True)
        return np.divide(p, total, out=np.full_like(p, 1.0 / p.shape[1]), where=total != 0)

    def predict(self, features: np.ndarray) -> list[tuple[str, float, dict[str, float]]]:
        """``(label, score, probabilities)`` per feature vector (one vector (F,) or a batch (n, F)).

        ``label`` is the most probable class, or ``"unknown"`` when its probability ``score`` is
        below ``unknown_threshold``; ``probabilities`` maps every class to its probability.
        """
        P = self.predict_proba(features)
        out = []
        for row in P:
            best = int(np.argmax(row))
            score = float(row[best])
            label = self.classes[best] if score >= self.unknown_threshold else UNKNOWN
            out.append((label, score, {c: float(v) for c, v in zip(self.classes, row, strict=True)}))
        return out

    # -- files --------------------------------------------------------------------------------
    def to_bytes(self) -> bytes:
        """The model file's content (npz of numeric arrays + JSON metadata bytes)."""
        buf = io.BytesIO()
        meta = json.dumps(self.meta, sort_keys=True).encode("utf-8")
        np.savez_compressed(buf, meta_json=np.frombuffer(meta, dtype=np.uint8),
                            **{k: np.ascontiguousarray(v) for k, v in self.arrays.items()})
        return buf.getvalue()

    def save(self, path: str | Path) -> Path:
        """Write the model to ``path`` atomically; returns the path."""
        from ksyn_runtime.paths import atomic_write_bytes

        path = Path(path)
        atomic_write_bytes(path, self.to_bytes())
        return path

    @classmethod
    def load(cls, path: str | Path) -> Classifier:
        """Read a model file; no code runs. Raises ``ModelFileError`` for anything wrong with it."""
        path = Path(path)
        name = str(path)
        try:
            with open(path, "rb") as f:
                magic = f.read(4)
            if magic != b"PK\x03\x04":       # an npz is a zip archive; anything else is refused here
                raise ModelFileError("not a ksyn perception model (not an .npz archive)", name)
            with np.load(path, allow_pickle=False) as npz:
                data = {k: npz[k] for k in npz.files}
        except ModelFileError:
            raise
        except FileNotFoundError:
            raise ModelFileError("perception model file not found", name) from None
        except IsADirectoryError:
            raise ModelFileError("is a directory, not a perception model file", name) from None
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
            raise ModelFileError(f"not a ksyn perception model (unreadable npz: {exc})", name) from None
        return cls._from_arrays(data, name)

    @classmethod
    def _from_arrays(cls, data: dict[str, np.ndarray], name: str) -> Classifier:
        if "meta_json" not in data:
            raise ModelFileError("not a ksyn perception model (no meta_json entry)", name)
        try:
            meta = json.loads(data["meta_json"].astype(np.uint8).tobytes().decode("utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            raise ModelFileError(f"corrupt metadata: {exc}", name) from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ModelFileError(f"not a ksyn perception model (format {meta.get('format') if isinstance(meta, dict) else meta!r}, "
                                 f"expected {FORMAT!r})", name)
        if meta.get("version") != FORMAT_VERSION:
            raise ModelFileError(f"model format version {meta.get('version')!r} is not supported "
                                 f"(this ksyn reads version {FORMAT_VERSION}); retrain with 'ksyn train perception'", name)
        missing = [k for k in _ARRAYS if k not in data]
        if missing:
            raise ModelFileError(f"model file lacks arrays: {', '.join(missing)}", name)
        _check_shapes(data, meta, name)
        return cls({k: data[k] for k in _ARRAYS}, meta)


def _check_shapes(d: dict[str, np.ndarray], meta: dict[str, Any], name: str) -> None:
    """Every array of the right kind and shape for ``meta``'s classes, finite numbers."""
    classes = meta.get("classes")
    if not isinstance(classes, list) or len(classes) < 2 or not all(isinstance(c, str) for c in classes):
        raise ModelFileError("metadata 'classes' must be a list of at least 2 names", name)
    gamma = meta.get("gamma")
    if not isinstance(gamma, int | float) or not gamma > 0:
        raise ModelFileError(f"metadata 'gamma' must be a positive number, got {gamma!r}", name)
    k = len(classes)
    for key in _ARRAYS:
        if d[key].dtype.kind not in "fiu":
            raise ModelFileError(f"array {key!r} is not numeric (dtype {d[key].dtype})", name)
        if not np.all(np.isfinite(d[key])):
            raise ModelFileError(f"array {key!r} holds NaN or infinite values", name)
    F = d["mean"].shape[0] if d["mean"].ndim == 1 else -1
    n_sv = int(d["n_support"].sum()) if d["n_support"].ndim == 1 else -1
    expected = {"mean": (F,), "scale": (F,), "support_vectors": (n_sv, F), "dual_coef": (k - 1, n_sv),
                "intercept": (k * (k - 1) // 2,), "n_support": (k,), "calib_a": (k,), "calib_b": (k,)}
    for key, shape in expected.items():
        if F <= 0 or n_sv <= 0 or d[key].shape != shape:
            raise ModelFileError(f"array {key!r} has shape {d[key].shape}, expected {shape} "
                                 f"for {k} classes and {F} features", name)
    if np.any(d["scale"] <= 0) or np.any(d["n_support"] < 0):
        raise ModelFileError("array 'scale' must be positive and 'n_support' non-negative", name)


# -- the default model ---------------------------------------------------------------------------
def default_model_settings() -> dict[str, Any]:
    """The settings of the cached default model (they key its file name)."""
    from ksyn_runtime.perception.features import N_FEATURES
    from ksyn_runtime.perception.training import DEFAULT_TRAINING

    return {**DEFAULT_TRAINING, "n_features": N_FEATURES}


def default_model_path() -> Path:
    """Where the default perception model is cached (``ksyn_runtime.paths.cache_dir()``)."""
    from ksyn_runtime.paths import cache_dir, cache_key

    return cache_dir() / f"{cache_key('perception-svm', default_model_settings())}.npz"


def ensure_default_model(progress: Callable[[str], None] | None = None) -> Path:
    """The default model's path, training it first (about half a minute) when it is not cached."""
    path = default_model_path()
    if path.is_file():
        try:
            Classifier.load(path)
            return path
        except ModelFileError:
            if progress:
                progress(f"cached perception model {path} is unreadable; retraining")
    from ksyn_runtime.perception.training import train_default

    if progress:
        progress(f"training the default perception model into {path} (first use only)")
    clf, _ = train_default(progress=progress)
    clf.save(path)
    return path
