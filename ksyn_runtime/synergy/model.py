"""The trained synergy model: a subspace plus one probabilistic reference per primitive.

A `SynergyModel` bundles what training produces — the synergy subspace (Ê, q0), and for each
primitive ("tripod", "precision", "power" grasps; "rotation", "translation", "press"
manipulations) a reference trajectory (t, mean, cov) in synergy space, typically sampled from GMR —
with the settings of the KMP that adapts those references at run time. It plans:

* `SynergyModel.plan_grasp` — an object (label, extent) → end point (the object's own
  `end_point`, else virtual-object mapping, Eq. 7) → the grasp reference adapted by KMP to end
  there (Eq. 2) → θ(t) = Ê e(t) + q0 (Eq. 8).
* `SynergyModel.plan_manipulation` — a manipulation reference adapted to a start and
  via-points; with priorities, one sub-plan per finger group fused with Eq. 3.

**Finger-group priorities.** A priority `{"joints": [...], "weight": Υ, "via_points": [...]}` names
a finger group. Its sub-plan is the primitive's KMP adapted to the start and to the group's own
via-points (or the shared ones when it has none). Via-points may be given in synergy space
(`"e"`) or, for a group, as joint targets (`"theta": {joint: rad}`), converted to the synergy
Gaussian that constrains only those joints. The group's Gaussian in synergy space constrains only the
group's joints: with Ê_g the group's rows of Ê and 𝒩(μ_g, Σ_g) its sub-plan,

    Λ_g = Ê_gᵀ (Ê_g Σ_g Ê_gᵀ)⁺ Ê_g + δ Σ_g⁻¹,       𝒩(μ_g, Λ_g⁻¹)

(δ = 1e-3 keeps the directions that do not move the group's joints barely informative), and the M
group Gaussians are fused per time step with precisions scaled by Υ_g (Eq. 3).

**Files.** `save`/`load` use the layout of `ksyn_runtime.modelfile` (an `.npz` of numeric
arrays with a `metadata` entry holding JSON): format name and version, hand, joint order, units,
training objects, primitive names and kinds, KMP settings, package versions. Loading never unpickles;
a file for another hand, with other joints, wrong-typed metadata or arrays of the wrong shape is
refused with `ModelFileError`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ksyn_runtime import modelfile
from ksyn_runtime.errors import ModelFileError
from ksyn_runtime.messages import SynergyTrajectory
from ksyn_runtime.synergy._validate import as_array, check_increasing, check_shape, check_spd
from ksyn_runtime.synergy.fusion import fuse
from ksyn_runtime.synergy.kmp import KMP
from ksyn_runtime.synergy.mapping import HandGeometry, integrate_end_point
from ksyn_runtime.synergy.subspace import SynergySubspace

FORMAT_NAME = "ksyn-synergy-model"
#: 2: metadata as UTF-8 JSON bytes (`ksyn_runtime.modelfile`); version 1 files still load.
FORMAT_VERSION = 2
#: The command quoted when a file is too new or unreadable.
RETRAIN = "ksyn train synergies DEMOS --out FILE"
PRIMITIVE_KINDS = ("grasp", "manipulation")
#: Regulariser δ of a finger group's synergy precision (see the module docstring).
GROUP_DELTA = 1e-3
#: Covariance (per synergy, times I) of an end point or via-point given without one.
DEFAULT_VIA_COV = 1e-6


@dataclass(kw_only=True)
class Primitive:
    """One primitive's reference in synergy space: t (N,) s, mean (N, n_e), cov (N, n_e, n_e)."""

    name: str
    kind: str
    t: np.ndarray
    mean: np.ndarray
    cov: np.ndarray

    def __post_init__(self) -> None:
        if self.kind not in PRIMITIVE_KINDS:
            raise ValueError(f"primitive {self.name!r}: kind must be one of {PRIMITIVE_KINDS}, got {self.kind!r}")
        self.t = as_array(self.t, f"primitive {self.name!r} t", ndim=1)
        check_increasing(self.t, f"primitive {self.name!r} t")
        n = self.t.shape[0]
        if n < 2:
            raise ValueError(f"primitive {self.name!r}: need at least 2 reference points, got {n}")
        self.mean = as_array(self.mean, f"primitive {self.name!r} mean", ndim=2)
        check_shape(self.mean, f"primitive {self.name!r} mean", (n, None))
        d = self.mean.shape[1]
        self.cov = as_array(self.cov, f"primitive {self.name!r} cov", ndim=3)
        check_shape(self.cov, f"primitive {self.name!r} cov", (n, d, d))
        check_spd(self.cov, f"primitive {self.name!r} cov")

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])


def _field(obj: Any, key: str, default: Any = None) -> Any:
    if isinstance(obj, Mapping):
        return obj.get(key, default)
    return getattr(obj, key, default)


class SynergyModel:
    """Subspace + per-primitive references + KMP settings; plans grasps and manipulations.

    Args:
        subspace: the synergy subspace (with `joint_names`: the hand's joint order).
        primitives: the references, as `Primitive` objects or a mapping name → Primitive.
        hand: the hand the model is for (a model file for another hand is refused).
        objects: names of the training objects (metadata).
        geometry: the hand's contact model for virtual-object mapping (`HandSpec.geometry()` or a
            calibrated one); None = no Eq. 7 mapping (grasps then need an `end_point`).
        kmp: KMP settings `length_scale` (s; None = 5 % of each reference's duration), `lam`,
            `lam_cov`.
        metadata: extra JSON-able metadata kept in the file.
    """

    def __init__(self, subspace: SynergySubspace, primitives, hand: str,
                 objects: Sequence[str] = (), geometry: HandGeometry | None = None,
                 kmp: Mapping[str, Any] | None = None, metadata: Mapping[str, Any] | None = None) -> None:
        if subspace.joint_names is None:
            raise ValueError("subspace: joint_names are required (the hand's joint order)")
        self.subspace = subspace
        prims = list(primitives.values()) if isinstance(primitives, Mapping) else list(primitives)
        if not prims:
            raise ValueError("primitives: a model needs at least one primitive")
        self.primitives: dict[str, Primitive] = {}
        for p in prims:
            if p.name in self.primitives:
                raise ValueError(f"primitives: duplicate name {p.name!r}")
            if p.mean.shape[1] != subspace.n_components:
                raise ValueError(f"primitive {p.name!r}: mean has {p.mean.shape[1]} synergies, the subspace "
                                 f"{subspace.n_components}")
            self.primitives[p.name] = p
        self.hand = str(hand)
        self.objects = tuple(objects)
        self.geometry = geometry
        self.kmp_settings = {"length_scale": None, "lam": 1.0, "lam_cov": 1.0}
        self.kmp_settings.update(dict(kmp or {}))
        self.metadata = dict(metadata or {})
        self._kmps: dict[str, KMP] = {}

    # ---- accessors ------------------------------------------------------------------------------
    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.subspace.joint_names)

    @property
    def E(self) -> np.ndarray:
        return self.subspace.E

    @property
    def q0(self) -> np.ndarray:
        return self.subspace.q0

    def primitive(self, name: str) -> Primitive:
        """The primitive called `name`; a ValueError lists the known ones."""
        try:
            return self.primitives[name]
        except KeyError:
            raise ValueError(f"unknown primitive {name!r}; this model has: {', '.join(self.primitives)}") from None

    def primitive_names(self, kind: str | None = None) -> list[str]:
        return [n for n, p in self.primitives.items() if kind is None or p.kind == kind]

    def kmp(self, name: str) -> KMP:
        """A fresh copy of the fitted KMP of primitive `name` (the fit is cached)."""
        if name not in self._kmps:
            p = self.primitive(name)
            k = self._new_kmp(p).fit(p.t, p.mean, p.cov)
            k.predict_mean(float(p.t[0]))          # factorise once; copies share the result
            self._kmps[name] = k
        return self._kmps[name].copy()

    def _new_kmp(self, p: Primitive) -> KMP:
        ell = self.kmp_settings.get("length_scale") or max(0.05 * p.duration_s, 1e-3)
        return KMP(ell, self.kmp_settings["lam"], self.kmp_settings["lam_cov"])

    def retargeted_kmp(self, name: str, vias: Sequence[tuple[float, np.ndarray, np.ndarray]]) -> Any:
        """The KMP of primitive `name` moved onto `vias` and adapted to them.

        A KMP follows a via-point only within about one kernel length scale of it, and between
        points it shrinks towards its zero prior wherever the reference's covariance is wide; with
        the task's two via-points two seconds apart the bulb's plan fell back to the learned
        reference (e1 swung to −0.66 between −0.19 and −0.05) and the lemon's dipped towards 0.
        So the plan is the chord through the via-points (piecewise linear in time, held beyond the
        first and last) plus a KMP of the reference's own deviation from its chord at the same
        times: the plan keeps the learned shape of the motion, passes each via-point exactly, and
        the KMP only ever models small residuals. Times are on the primitive's reference axis.
        With no via-points this is `kmp(name)`.
        """
        p = self.primitive(name)
        if not vias:
            return self.kmp(name)
        chord = _Chord([float(v[0]) for v in vias], [np.asarray(v[1], float) for v in vias])
        reference_chord = _Chord(chord.t, [_interp_rows(p.t, p.mean, t) for t in chord.t])
        residual = p.mean - reference_chord(p.t)
        k = self._new_kmp(p).fit(p.t, residual, p.cov)
        k.add_via_points([(t, np.zeros_like(e), cov) for t, e, cov in vias])
        return _OnChord(k, chord)

    # ---- planning -------------------------------------------------------------------------------
    def grasp_end_point(self, obj: Any) -> np.ndarray:
        """The synergy end point for `obj`: its `end_point` if given, else Eq. 7 mapping.

        `obj` (dict or object) has `extent_m` (3,) and optionally `offset_m` (3,, hand frame).
        The hand closes across the smaller horizontal side, so the extent is reordered to
        (min(x, y), max(x, y), z) in the hand frame.
        """
        end = _field(obj, "end_point")
        if end is not None:
            end = as_array(end, "end_point", ndim=1)
            check_shape(end, "end_point", (self.subspace.n_components,))
            return end
        if self.geometry is None:
            raise ValueError("this model has no hand geometry: give the object an 'end_point'")
        ext = _field(obj, "extent_m")
        if ext is None:                       # a perception Detection carries its extent per frame
            ext = _field(obj, "extent_base")
        if ext is None:
            ext = _field(obj, "extent_camera")
        if ext is None:
            raise ValueError("object: needs 'extent_m' (3 side lengths, m) or an 'end_point'")
        ext = as_array(ext, "extent_m", ndim=1)
        check_shape(ext, "extent_m", (3,))
        hand_ext = np.array([min(ext[0], ext[1]), max(ext[0], ext[1]), ext[2]])
        return integrate_end_point(self.subspace, self.geometry, hand_ext, _field(obj, "offset_m"))

    def _grasp_primitive(self, obj: Any, primitive: str | None) -> str:
        primitive = primitive or _field(obj, "primitive")
        if primitive:
            self.primitive(primitive)
            return primitive
        label = _field(obj, "label") or _field(obj, "name")     # Detection.label, ObjectModel.name
        if label:
            from ksyn_runtime.objects import OBJECTS

            known = OBJECTS.get(label)
            if known is not None and known.grasp in self.primitives:
                return known.grasp
        grasps = self.primitive_names("grasp")
        if not grasps:
            raise ValueError("this model has no grasp primitive")
        return grasps[0]

    def plan_grasp(self, obj: Any, primitive: str | None = None, duration_s: float | None = None,
                   dt_s: float = 0.01) -> SynergyTrajectory:
        """A grasp plan for `obj`: a dict or object with `label` (or `name`), `extent_m` (or a
        Detection's `extent_base`/`extent_camera`), optional `end_point`, `offset_m`,
        `primitive`, `duration_s` — so a request dict, a `Detection` or an `ObjectModel` work.

        The primitive is `primitive`, else the object's, else the known object's grasp type, else
        the model's first grasp. The plan's time runs from 0 to `duration_s` (default: the
        reference's duration), sampled every `dt_s`.
        """
        name = self._grasp_primitive(obj, primitive)
        p = self.primitive(name)
        end = self.grasp_end_point(obj)
        k = self.kmp(name)
        k.add_via_point(float(p.t[-1]), end, DEFAULT_VIA_COV)
        duration_s = duration_s if duration_s is not None else _field(obj, "duration_s")
        return self._sample(k, p, name, duration_s, dt_s)

    def plan_manipulation(self, primitive: str, via_points: Sequence[Any] = (),
                          priorities: Sequence[Mapping[str, Any]] | None = None, start=None,
                          duration_s: float | None = None, dt_s: float = 0.01) -> SynergyTrajectory:
        """A manipulation plan through `via_points`, optionally fused from finger-group sub-plans.

        Args:
            primitive: a manipulation (or grasp) primitive of the model.
            via_points: each `{"t": s, "e": [...], "cov": optional}` or `(t, e[, cov])`; t in
                seconds of the plan (0..duration_s).
            priorities: finger groups `{"joints": [...], "weight": Υ, "via_points": optional}`; see
                the module docstring. None or empty: one plan through `via_points`.
            start: synergy values at t = 0 (e.g. the grasp's end point); None = the reference's.
            duration_s: the plan's duration (default the reference's); dt_s: sampling step.
        """
        p = self.primitive(primitive)
        scale = self._time_scale(p, duration_s)
        first: list[tuple[float, np.ndarray, np.ndarray]] = []
        if start is not None:
            start = as_array(start, "start", ndim=1)
            check_shape(start, "start", (self.subspace.n_components,))
            first = [(float(p.t[0]), start, DEFAULT_VIA_COV * np.eye(self.subspace.n_components))]
        shared = [self._via(v, f"via_points[{i}]", p, scale) for i, v in enumerate(via_points)]
        if not priorities:
            return self._sample(self.retargeted_kmp(primitive, first + shared), p, primitive,
                                duration_s, dt_s)
        groups = []
        for gi, g in enumerate(priorities):
            where = f"priorities[{gi}]"
            joints = _field(g, "joints")
            if isinstance(joints, str) or not joints:
                raise ValueError(f"{where}: 'joints' must be a non-empty list of joint names, got {joints!r}")
            idx = self.subspace.joint_index(joints)
            weight = float(_field(g, "weight", 1.0))
            if not np.isfinite(weight) or weight < 0:
                raise ValueError(f"{where}: 'weight' must be a finite number >= 0, got {weight!r}")
            own = _field(g, "via_points")
            vias = shared if own is None else [self._via(v, f"{where}.via_points[{i}]", p, scale, idx)
                                               for i, v in enumerate(own)]
            groups.append((idx, weight, self.retargeted_kmp(primitive, first + vias)))
        t_ref = self._grid(p, duration_s, dt_s) / scale + p.t[0]
        means, covs = [], []
        for idx, _, k in groups:
            mu, cov = k.predict(t_ref)
            means.append(mu)
            c = np.linalg.inv(self._group_precision(idx, cov))
            covs.append(0.5 * (c + np.swapaxes(c, 1, 2)))
        weights = np.array([w for _, w, _ in groups])
        mean, cov = fuse(np.stack(means), np.stack(covs), weights)
        return self._trajectory((t_ref - p.t[0]) * scale, mean, cov, primitive)

    # ---- helpers --------------------------------------------------------------------------------
    def _group_precision(self, idx: np.ndarray, cov: np.ndarray) -> np.ndarray:
        Eg = self.subspace.E[idx]                                      # (|g|, n_e)
        joint_cov = Eg @ cov @ Eg.T                                    # (Q, |g|, |g|)
        lam = Eg.T @ np.linalg.pinv(joint_cov, hermitian=True) @ Eg
        return lam + GROUP_DELTA * np.linalg.inv(cov)

    def _via(self, v: Any, where: str, p: Primitive, scale: float,
             group: np.ndarray | None = None) -> tuple[float, np.ndarray, np.ndarray]:
        if isinstance(v, Mapping):
            t, e, cov, theta = v.get("t"), v.get("e"), v.get("cov"), v.get("theta")
        else:
            seq = list(v)
            if len(seq) not in (2, 3):
                raise ValueError(f"{where}: expected (t, e) or (t, e, cov), got {len(seq)} items")
            t, e, cov, theta = seq[0], seq[1], seq[2] if len(seq) == 3 else None, None
        if t is None:
            raise ValueError(f"{where}: needs 't' (seconds)")
        t = float(as_array(t, f"{where}.t", ndim=0))
        t_ref = t / scale + p.t[0]
        n_e = self.subspace.n_components
        if theta is not None:
            e, cov = self._synergy_from_joint_targets(theta, where, cov)
        elif e is None:
            raise ValueError(f"{where}: needs 'e' (synergy values) or 'theta' (joint targets)")
        e = as_array(e, f"{where}.e", ndim=1)
        check_shape(e, f"{where}.e", (n_e,))
        if cov is None:
            cov = DEFAULT_VIA_COV * np.eye(n_e)
        cov = as_array(cov, f"{where}.cov", ndim=(0, 2))
        if cov.ndim == 0:
            if cov <= 0:
                raise ValueError(f"{where}.cov: must be > 0, got {float(cov)}")
            cov = float(cov) * np.eye(n_e)
        check_shape(cov, f"{where}.cov", (n_e, n_e))
        check_spd(cov, f"{where}.cov")
        return t_ref, e, cov

    def _synergy_from_joint_targets(self, theta: Any, where: str, cov: Any) -> tuple[np.ndarray, np.ndarray]:
        if not isinstance(theta, Mapping) or not theta:
            raise ValueError(f"{where}.theta: expected a mapping joint name -> radians")
        idx = self.subspace.joint_index(list(theta))
        target = as_array([theta[j] for j in theta], f"{where}.theta", ndim=1)
        Eg = self.subspace.E[idx]
        e = np.linalg.pinv(Eg) @ (target - self.subspace.q0[idx])
        # σ² is the largest synergy-space variance along the directions these joints constrain:
        # information ÊgᵀÊg / (σ² s_min²), s_min the smallest non-zero singular value of Êg; the
        # directions they leave free get the uninformative 1/δ.
        sigma2 = DEFAULT_VIA_COV if cov is None else float(as_array(cov, f"{where}.cov", ndim=0))
        if not sigma2 > 0:
            raise ValueError(f"{where}.cov: must be > 0, got {sigma2}")
        sv = np.linalg.svd(Eg, compute_uv=False)
        s_min = sv[sv > 1e-9 * sv.max()].min() if sv.max() > 0 else 1.0
        info = Eg.T @ Eg / (sigma2 * s_min**2) + GROUP_DELTA * np.eye(self.subspace.n_components)
        return e, np.linalg.inv(info)

    def _time_scale(self, p: Primitive, duration_s: float | None) -> float:
        if duration_s is None:
            return 1.0
        d = float(duration_s)
        if not np.isfinite(d) or d <= 0:
            raise ValueError(f"duration_s: must be > 0, got {duration_s!r}")
        return d / p.duration_s

    def _grid(self, p: Primitive, duration_s: float | None, dt_s: float) -> np.ndarray:
        total = p.duration_s * self._time_scale(p, duration_s)
        if not np.isfinite(dt_s) or dt_s <= 0:
            raise ValueError(f"dt_s: must be > 0, got {dt_s!r}")
        n = max(2, int(round(total / dt_s)) + 1)
        return np.linspace(0.0, total, n)

    def _sample(self, k: KMP, p: Primitive, name: str, duration_s: float | None,
                dt_s: float) -> SynergyTrajectory:
        scale = self._time_scale(p, duration_s)
        t = self._grid(p, duration_s, dt_s)
        mean, cov = k.predict(t / scale + p.t[0])
        return self._trajectory(t, mean, cov, name)

    def _trajectory(self, t: np.ndarray, mean: np.ndarray, cov: np.ndarray, name: str) -> SynergyTrajectory:
        return SynergyTrajectory(t=t, mean=mean, cov=cov, E=self.subspace.E.copy(),
                                 theta0=self.subspace.q0.copy(), theta=self.subspace.reconstruct(mean),
                                 primitive=name, joint_names=self.joint_names)

    # ---- files ----------------------------------------------------------------------------------
    def to_metadata(self) -> dict[str, Any]:
        """The JSON metadata written with the arrays."""
        from ksyn_runtime import __version__

        return {
            "format": FORMAT_NAME, "format_version": FORMAT_VERSION,
            "hand": self.hand, "joint_names": list(self.joint_names),
            "units": {"theta": "rad", "t": "s", "synergy": "dimensionless (Eq. 1 coefficients)"},
            "n_joints": self.subspace.n_joints, "n_components": self.subspace.n_components,
            "objects": list(self.objects),
            "primitives": [{"name": p.name, "kind": p.kind, "n_points": int(p.t.shape[0])}
                           for p in self.primitives.values()],
            "kmp": self.kmp_settings,
            "geometry": None if self.geometry is None else self.geometry.to_json(),
            "versions": {"ksyn": __version__, "numpy": np.__version__},
            "extra": self.metadata,
        }

    def to_bytes(self) -> bytes:
        """The model file's bytes (`ksyn_runtime.modelfile`: numeric arrays and JSON metadata)."""
        arrays: dict[str, np.ndarray] = {
            "E": self.subspace.E, "q0": self.subspace.q0,
            "explained_variance_ratio": self.subspace.explained_variance_ratio,
        }
        for i, p in enumerate(self.primitives.values()):
            arrays[f"p{i}_t"], arrays[f"p{i}_mean"], arrays[f"p{i}_cov"] = p.t, p.mean, p.cov
        return modelfile.to_bytes(FORMAT_NAME, FORMAT_VERSION, self.to_metadata(), arrays)

    def save(self, path: str | Path) -> Path:
        """Write the model to `path` atomically (a crash never leaves half a file)."""
        from ksyn_runtime.paths import atomic_write_bytes

        path = Path(path)
        atomic_write_bytes(path, self.to_bytes())
        return path

    @classmethod
    def load(cls, path: str | Path, hand: str | None = None,
             joint_names: Sequence[str] | None = None) -> SynergyModel:
        """Read a model file; refuse (ModelFileError) another hand/joint order, bad fields or shapes, pickles."""
        mf = modelfile.read(path, FORMAT_NAME, FORMAT_VERSION, what="synergy model", retrain=RETRAIN)
        return cls._from_file(mf, hand, joint_names)

    @classmethod
    def _from_file(cls, mf: modelfile.ModelFile, hand: str | None,
                   joint_names: Sequence[str] | None) -> SynergyModel:
        def fail(msg: str) -> ModelFileError:
            return ModelFileError(msg, path=mf.path)

        meta = mf.meta
        file_hand = meta.text("hand")
        if hand is not None and file_hand != hand:
            raise fail(f"model is for hand {file_hand!r}, expected {hand!r}")
        names = meta.texts("joint_names", min_items=1, unique=True)
        if joint_names is not None and tuple(joint_names) != names:
            raise fail(f"joint order {list(names)} differs from the expected {list(joint_names)}")
        n_comp = meta.integer("n_components", lo=1, hi=len(names))
        objects = meta.texts("objects", ())
        kmp = meta.mapping("kmp", None)
        kmp_settings = None if kmp is None else {
            "length_scale": kmp.number("length_scale", None, positive=True),
            "lam": kmp.number("lam", 1.0, positive=True), "lam_cov": kmp.number("lam_cov", 1.0, positive=True)}
        extra = meta.mapping("extra", None)
        geo = meta.mapping("geometry", None)
        E = mf.array("E", ndim=2)
        q0 = mf.array("q0", ndim=1)
        evr = mf.array("explained_variance_ratio", ndim=1, finite=False)
        if E.shape != (len(names), n_comp):
            raise fail(f"E has shape {E.shape}, expected ({len(names)}, {n_comp}) for joints {list(names)}")
        if q0.shape != (len(names),):
            raise fail(f"q0 has shape {q0.shape}, expected ({len(names)},)")
        prims = []
        for i, pm in enumerate(meta.records("primitives")):
            name, kind = pm.text("name"), pm.text("kind")
            t, mean, cov = (mf.array(f"p{i}_{k}") for k in ("t", "mean", "cov"))
            n = t.shape[0] if t.ndim == 1 else -1
            if t.ndim != 1 or mean.shape != (n, n_comp) or cov.shape != (n, n_comp, n_comp):
                raise fail(f"primitive {name!r}: arrays of shapes t {t.shape}, mean {mean.shape}, "
                           f"cov {cov.shape}; expected (N,), (N, {n_comp}), (N, {n_comp}, {n_comp})")
            try:
                prims.append(Primitive(name=name, kind=kind, t=t, mean=mean, cov=cov))
            except ValueError as exc:
                raise fail(str(exc)) from None
        try:
            sub = SynergySubspace(E, q0, evr, joint_names=names)
            geometry = None if geo is None else HandGeometry.from_json(geo.data)
            return cls(sub, prims, hand=file_hand, objects=objects, geometry=geometry, kmp=kmp_settings,
                       metadata=None if extra is None else extra.data)
        except (ValueError, TypeError) as exc:
            raise fail(str(exc)) from None

    def describe(self) -> dict[str, Any]:
        """A summary for `ksyn model info`: the metadata plus explained variance."""
        d = self.to_metadata()
        d["explained_variance_ratio"] = self.subspace.explained_variance_ratio.tolist()
        d["explained_variance_ratio_total"] = self.subspace.explained_variance_ratio_total
        return d


def _interp_rows(t_grid: np.ndarray, rows: np.ndarray, t: float) -> np.ndarray:
    """`rows` (N, D) sampled at `t_grid` (N,), linearly interpolated at `t`."""
    return np.array([np.interp(t, t_grid, rows[:, d]) for d in range(rows.shape[1])])


class _Chord:
    """The piecewise-linear path through `(t_k, e_k)`, held constant before the first and after the last."""

    def __init__(self, t: Sequence[float], e: Sequence[np.ndarray]) -> None:
        order = np.argsort(np.asarray(t, float), kind="stable")
        self.t = np.asarray(t, float)[order]
        self.e = np.stack(e)[order]

    def __call__(self, t) -> np.ndarray:
        t = np.asarray(t, float)
        out = np.stack([np.interp(t, self.t, self.e[:, d]) for d in range(self.e.shape[1])], axis=-1)
        return out


class _OnChord:
    """A KMP of residuals from a chord: predictions are the chord plus the KMP's mean."""

    def __init__(self, kmp: KMP, chord: _Chord) -> None:
        self.kmp = kmp
        self.chord = chord

    def predict(self, t) -> tuple[np.ndarray, np.ndarray]:
        mean, cov = self.kmp.predict(t)
        return mean + self.chord(t), cov
