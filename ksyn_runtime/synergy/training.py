"""Training: demonstrations → a `SynergyModel` (the paper's Sec. II-A).

Steps, each a function here so that the baselines and the comparison reuse them:

1. `fit_subspace`: PCA over every sample of every demonstration (all grasps and manipulations
   share one subspace — the point of kernelized synergies), q0 = the mean configuration (Eq. 1).
2. `phase_resample`: each demonstration is resampled on a normalised phase u ∈ [0, 1] and
   mapped onto the primitive's nominal duration (the median of its demonstrations), so that
   demonstrations of different lengths line up.
3. `fit_references`: per primitive, GMR over the synergy trajectories [t, e(t)] of all its
   demonstrations (`n_gaussians` Gaussians, scikit-learn) sampled at `n_reference` times:
   the reference {t_n, μ_n, Σ_n} a KMP is fitted on (Eq. 2).
4. `fit_via_maps`: per primitive, the synergy values at a few fixed phases (start, end and
   points between, `VIA_PHASES`) regressed on the object's grasp width (least squares on
   [1, w, w²]) — a learned counterpart of the virtual-object mapping (Eq. 7) that turns a perceived
   object size into the via- and end points the KMP is adapted to.

The core makes no demonstrations and keeps no default model: a cell's synergy backend without a
model file asks the plugins (`ksyn_default_model`, kind "synergy"); the built-in `sim` plugin answers
for a simulated cell with a model it trains on simulated demonstrations and caches.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from ksyn_runtime.blas import blas_threads
from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hands.spec import HandSpec
from ksyn_runtime.objects import OBJECTS
from ksyn_runtime.synergy.demos import GRASPS, MANIPULATIONS, Demonstration
from ksyn_runtime.synergy.gmr import GMR
from ksyn_runtime.synergy.subspace import SynergySubspace

#: Regularisation added to reference covariances (synergy units²) so they stay positive definite.
COV_FLOOR = 1e-6


@dataclass(frozen=True, kw_only=True)
class TrainingSettings:
    """Every setting that changes the trained model (part of the cache key)."""

    n_components: int = 2         # synergies kept (the paper uses two)
    n_gaussians: int = 6          # GMR components per primitive
    n_reference: int = 60         # reference points per primitive for the KMP
    n_phase: int = 50             # phase samples per demonstration fed to GMR
    seed: int = 0                 # GMR initialisation
    kmp_length_scale_s: float = 0.3   # RBF length scale of the model's KMPs: via-points bend ~±0.3 s


DEFAULT_SETTINGS = TrainingSettings()

@dataclass(frozen=True)
class Reference:
    """A primitive's reference: times (s), GMR means (N, n) and covariances (N, n, n)."""

    t: np.ndarray
    mean: np.ndarray
    cov: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])


# ------------------------------------------------------------------------------------------------
# data helpers (shared with the baselines and the comparison)
# ------------------------------------------------------------------------------------------------
def object_width(demo: Demonstration) -> float | None:
    """The grasp width (m) of a demonstration's object: `# width_m` if recorded, else the object table."""
    if "width_m" in demo.meta:
        try:
            return float(demo.meta["width_m"])
        except ValueError:
            raise UserInputError(f"width_m is not a number: {demo.meta['width_m']!r}", demo.source) from None
    obj = OBJECTS.get(demo.object)
    return obj.grasp_width_m if obj is not None else None


def phase_resample(demo: Demonstration, n_phase: int) -> np.ndarray:
    """The demonstration's joint angles at `n_phase` evenly spaced phases u ∈ [0, 1], (n_phase, J)."""
    u = (demo.t - demo.t[0]) / (demo.t[-1] - demo.t[0])
    grid = np.linspace(0.0, 1.0, n_phase)
    return np.stack([np.interp(grid, u, demo.theta[:, j]) for j in range(demo.theta.shape[1])], axis=1)


def by_primitive(demos: Sequence[Demonstration]) -> dict[str, list[Demonstration]]:
    """Demonstrations grouped by primitive, in first-seen order."""
    out: dict[str, list[Demonstration]] = {}
    for d in demos:
        out.setdefault(d.primitive, []).append(d)
    return out


def nominal_duration(demos: Sequence[Demonstration]) -> float:
    """The median duration (s) of `demos`."""
    return float(np.median([d.duration_s for d in demos]))


def check_demos(demos: Sequence[Demonstration], min_per_primitive: int = 1) -> None:
    """Training needs demonstrations of one hand, with at least `min_per_primitive` of each primitive.

    The synergy model trains from a single demonstration of a primitive (one `ksyn teach` session):
    GMR over that demonstration's time-synergy samples is still defined, but the reference then
    carries no variability across demonstrations (`single_demo_primitives` says which; the model
    records it). Methods that need a spread over demonstrations ask for 2.
    """
    if not demos:
        raise UserInputError("no demonstrations to train on")
    hands = {d.hand for d in demos}
    if len(hands) != 1:
        raise UserInputError(f"demonstrations of several hands: {', '.join(sorted(hands))}")
    names = {d.joint_names for d in demos}
    if len(names) != 1:
        raise UserInputError("demonstrations with different joint orders")
    for primitive, group in by_primitive(demos).items():
        if len(group) < min_per_primitive:
            raise UserInputError(f"primitive {primitive!r} has only {len(group)} demonstration(s); need at least "
                                 f"{min_per_primitive}", group[0].source)


def single_demo_primitives(demos: Sequence[Demonstration]) -> list[str]:
    """The primitives with exactly one demonstration (their variability across demos is not learned)."""
    return [p for p, group in by_primitive(demos).items() if len(group) == 1]


SINGLE_DEMO_NOTE = ("one demonstration of {names}: the reference follows it, and the variability across "
                    "demonstrations cannot be learned from one (the covariance is its spread over time only); "
                    "record more sessions to learn it")


# ------------------------------------------------------------------------------------------------
# training steps
# ------------------------------------------------------------------------------------------------
def fit_subspace(demos: Sequence[Demonstration], n_components: int, spec: HandSpec | None = None) -> SynergySubspace:
    """PCA over every sample of every demonstration (step 1); `n_components` ≤ the number of joints.

    With the hand's `spec` each synergy's sign is then chosen so that increasing e closes the hand
    (`HandSpec.closing_oriented`): PCA leaves the sign arbitrary, and the paper's manipulation
    via-points (bulb e_m1 −0.19 → −0.05, ...) squeeze harder as e grows.
    """
    configs = np.concatenate([d.theta for d in demos])
    n_joints = configs.shape[1]
    if not 1 <= n_components <= n_joints:
        raise UserInputError(f"n_components must be in 1..{n_joints} (the hand's joints), got {n_components}")
    sub = SynergySubspace.fit(configs, n_components, joint_names=demos[0].joint_names)
    if spec is not None:
        _check_spec(demos, spec)
        sub = SynergySubspace(spec.closing_oriented(sub.E), sub.q0, sub.explained_variance_ratio,
                              joint_names=sub.joint_names)
    return sub


def fit_references(subspace: SynergySubspace, demos: Sequence[Demonstration],
                   settings: TrainingSettings = DEFAULT_SETTINGS) -> dict[str, Reference]:
    """Per primitive, the GMR reference over its synergy trajectories (steps 2 and 3)."""
    out: dict[str, Reference] = {}
    for primitive, group in by_primitive(demos).items():
        duration = nominal_duration(group)
        t_phase = np.linspace(0.0, duration, settings.n_phase)
        e = np.stack([subspace.project(phase_resample(d, settings.n_phase)) for d in group])   # (K, P, n)
        if primitive in MANIPULATIONS:
            # A manipulation is a motion relative to the grasp it starts from: align every demo at
            # the mean start, so the reference's shape and covariance describe the motion and not
            # the spread of grasp postures over 24 objects (which made the mean wiggle by more
            # than the motion itself). Plans place it absolutely through their via-points.
            e = e - e[:, :1, :] + e[:, :1, :].mean(axis=0, keepdims=True)
        t_all = np.tile(t_phase, len(group))
        k = int(min(settings.n_gaussians, max(1, settings.n_phase // 4)))
        gmr = GMR.fit(t_all, e.reshape(-1, e.shape[-1]), k, seed=settings.seed)
        t_ref = np.linspace(0.0, duration, settings.n_reference)
        mean, cov = gmr.predict(t_ref)
        cov = cov + COV_FLOOR * np.eye(cov.shape[-1])
        out[primitive] = Reference(t_ref, mean, cov)
    return out


#: Phases (share of the demonstration) at which the width map gives via-points: the start, the
#: ends of a manipulation's holds (15 % and 85 %), the end, and points in between.
VIA_PHASES: tuple[float, ...] = (0.0, 0.15, 0.3, 0.5, 0.7, 0.85, 1.0)


@dataclass(frozen=True)
class ViaPointMap:
    """Synergy values at fixed phases of a primitive as quadratic functions of the object width.

    `phases`: shape (P,), 0..1; `coef`: shape (P, 3, n_components), for the features [1, w, w²]
    (w in metres); `cov`: the residual covariances (P, n, n); `width_range`: the widths seen in
    training (predictions clamp w to it: no extrapolation beyond the demonstrated sizes).
    """

    phases: np.ndarray
    coef: np.ndarray
    cov: np.ndarray
    width_range: tuple[float, float]

    def predict(self, width_m: float) -> np.ndarray:
        """Synergy values at `phases`, shape (P, n_components), for an object of `width_m`."""
        w = float(np.clip(width_m, *self.width_range))
        return np.einsum("f,pfn->pn", np.array([1.0, w, w * w]), self.coef)


def fit_via_maps(subspace: SynergySubspace, demos: Sequence[Demonstration],
                 phases: Sequence[float] = VIA_PHASES) -> dict[str, ViaPointMap]:
    """Per primitive, the synergy values at `phases` regressed on the object width (step 4).

    Primitives whose demonstrations have no known object width, or fewer than three distinct widths,
    get no map (the model then plans with the unadapted reference there).
    """
    phases = np.asarray(phases, float)
    out: dict[str, ViaPointMap] = {}
    for primitive, group in by_primitive(demos).items():
        rows = [(object_width(d), d) for d in group]
        rows = [(w, d) for w, d in rows if w is not None]
        widths = np.array([w for w, _ in rows])
        if len(np.unique(np.round(widths, 4))) < 3:
            continue
        feats = np.stack([np.ones_like(widths), widths, widths ** 2], axis=1)
        coefs, covs = [], []
        for u in phases:
            values = subspace.project(np.stack([_at_phase(d, u) for _, d in rows]))
            coef, cov = _lstsq(feats, values)
            coefs.append(coef)
            covs.append(cov)
        out[primitive] = ViaPointMap(phases, np.stack(coefs), np.stack(covs),
                                     (float(widths.min()), float(widths.max())))
    return out


def _at_phase(demo: Demonstration, u: float) -> np.ndarray:
    """Joint angles of `demo` at phase `u` (0..1), linearly interpolated."""
    s = (demo.t - demo.t[0]) / (demo.t[-1] - demo.t[0])
    return np.array([np.interp(u, s, demo.theta[:, j]) for j in range(demo.theta.shape[1])])


def _lstsq(feats: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    coef, *_ = np.linalg.lstsq(feats, y, rcond=None)
    resid = y - feats @ coef
    cov = resid.T @ resid / max(len(y) - feats.shape[1], 1) + COV_FLOOR * np.eye(y.shape[1])
    return coef, cov


def grasp_primitives(demos: Sequence[Demonstration]) -> list[str]:
    """The grasp primitives present in `demos`."""
    return [p for p in by_primitive(demos) if p in GRASPS]


def _check_spec(demos: Sequence[Demonstration], spec: HandSpec) -> None:
    if demos and (demos[0].hand != spec.name or tuple(demos[0].joint_names) != spec.joint_names):
        raise UserInputError(f"demonstrations of hand {demos[0].hand!r} ({', '.join(demos[0].joint_names)}) "
                             f"do not match hand spec {spec.name!r} ({', '.join(spec.joint_names)})")


def settings_dict(settings: TrainingSettings) -> dict:
    return asdict(settings)


# ------------------------------------------------------------------------------------------------
# the model
# ------------------------------------------------------------------------------------------------
def fit_geometry(demos: Sequence[Demonstration], spec: HandSpec | None = None):
    """The hand's contact model for Eq. 7, calibrated on the grasp demonstrations' end postures.

    Object extents are put in the hand frame (x = the grasp width, the side the hand closes across);
    the open posture is the spec's. With fewer than three grasp demonstrations of known objects the
    spec's own geometry (`HandSpec.geometry()`) is used; None without a spec.
    """
    from ksyn_runtime.synergy.mapping import fit_hand_geometry

    if spec is None:
        return None

    rows = []
    for d in demos:
        obj = OBJECTS.get(d.object)
        if d.primitive in GRASPS and obj is not None:
            e = obj.extent_m
            rows.append(([min(e[0], e[1]), max(e[0], e[1]), e[2]], d.theta[-1]))
    if len(rows) < 3:
        return spec.geometry()
    extents, postures = (np.array(x) for x in zip(*rows, strict=True))
    return fit_hand_geometry(extents, postures, spec.open_posture_rad, spec.joint_names)


def demo_source(demo: Demonstration) -> str:
    """Where a demonstration came from: its teleoperation source (`# teleop`, e.g. `keypoints:FILE`,
    written by `ksyn teach`) when it has one, else its `# source` line ("recorded" without either)."""
    return demo.meta.get("teleop") or demo.meta.get("source", "recorded")


def demo_counts(demos: Sequence[Demonstration]) -> dict[str, dict[str, int]]:
    """How many demonstrations there are per object, per primitive and per source (model metadata)."""
    out: dict[str, dict[str, int]] = {"object": {}, "primitive": {}, "source": {}}
    for d in demos:
        for field_name, value in (("object", d.object), ("primitive", d.primitive), ("source", demo_source(d))):
            out[field_name][value] = out[field_name].get(value, 0) + 1
    return {k: dict(sorted(v.items())) for k, v in out.items()}


def train_model(demos: Sequence[Demonstration], settings: TrainingSettings = DEFAULT_SETTINGS,
                spec: HandSpec | None = None):
    """Demonstrations → `SynergyModel` (steps 1–4 of the module docstring).

    `spec` is the demonstrations' hand: it orients the synergies (increasing e closes), gives the
    open posture of the Eq. 7 geometry and is kept in the metadata (`extra.hand_spec`). Without
    it the model has neither orientation nor geometry. The width maps of step 4 are kept in the
    model's metadata (`extra.width_maps`) as JSON lists.
    """
    from ksyn_runtime.synergy.model import Primitive, SynergyModel

    check_demos(demos)
    subspace = fit_subspace(demos, settings.n_components, spec)
    with blas_threads(openmp=True):
        refs = fit_references(subspace, demos, settings)
    prims = [Primitive(name=name, kind="grasp" if name in GRASPS else "manipulation", t=r.t, mean=r.mean,
                       cov=r.cov) for name, r in refs.items()]
    maps = fit_via_maps(subspace, demos)
    extra = {
        "training": settings_dict(settings),
        "n_demos": len(demos),
        "sources": sorted({d.meta.get("source", "recorded") for d in demos}),
        "demo_counts": demo_counts(demos),
        "single_demo_primitives": single_demo_primitives(demos),
        "width_maps": {p: {"phases": m.phases.tolist(), "coef": m.coef.tolist(), "cov": m.cov.tolist(),
                           "width_range": list(m.width_range)} for p, m in maps.items()},
    }
    if spec is not None:
        extra["hand_spec"] = spec.to_json()
    objects = sorted({d.object for d in demos})
    return SynergyModel(subspace, prims, hand=demos[0].hand, objects=objects, geometry=fit_geometry(demos, spec),
                        kmp={"length_scale": settings.kmp_length_scale_s}, metadata=extra)


def width_maps(model) -> dict[str, ViaPointMap]:
    """The width maps stored in a model's metadata by `train_model` (empty if none)."""
    out = {}
    for name, m in (model.metadata.get("width_maps") or {}).items():
        out[name] = ViaPointMap(np.asarray(m["phases"], float), np.asarray(m["coef"], float),
                                np.asarray(m["cov"], float), tuple(m["width_range"]))
    return out
