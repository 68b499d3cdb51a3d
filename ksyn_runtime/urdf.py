"""A small URDF forward kinematics in numpy: link poses from joint angles, for drawing the hand.

Parses `<joint>` elements (fixed, revolute, continuous, prismatic; `<mimic>` followed) of a URDF
text and computes each child link's pose in its parent link, so the recorder can publish one
`FrameTransform` per link and Foxglove's URDF layer draws the meshes where the joints put them.
No I/O: the caller reads the file.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

MAX_URDF_BYTES = 4 * 1024 * 1024
MAX_JOINTS = 512


class UrdfError(ValueError):
    """The robot description is malformed or too big."""


@dataclass(frozen=True)
class Joint:
    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray                 # 4x4, child joint frame in the parent link at zero angle
    axis: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    lower: float = -math.inf
    upper: float = math.inf
    mimic: tuple[str, float, float] | None = None   # (joint, multiplier, offset)


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation about a unit `axis` by `angle` radians."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    C = 1 - c
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


def _floats(text: str | None, n: int, what: str) -> np.ndarray:
    try:
        values = np.array([float(x) for x in (text or " ".join(["0"] * n)).split()])
    except ValueError:
        raise UrdfError(f"{what}: not {n} numbers: {text!r}") from None
    if values.shape != (n,) or not np.isfinite(values).all():
        raise UrdfError(f"{what}: not {n} finite numbers: {text!r}")
    return values


def retarget(theta: np.ndarray, lower: np.ndarray, upper: np.ndarray, open_rad: np.ndarray,
             urdf_lower: np.ndarray, urdf_upper: np.ndarray) -> np.ndarray:
    """Hand joint angles onto URDF joints by the fraction of stroke from the open posture.

    A hand's own angle convention (e.g. INSPIRE's 176.7 deg open, 19 deg closed) and its URDF's
    (0 open, 1.47 rad bent) differ; the fraction |theta - open| / (upper - lower), clipped to 0..1,
    is the same in both, and the URDF's open side is its lower limit.
    """
    span = np.maximum(np.asarray(upper, float) - np.asarray(lower, float), 1e-9)
    f = np.clip(np.abs(np.nan_to_num(np.asarray(theta, float) - open_rad)) / span, 0.0, 1.0)
    return np.asarray(urdf_lower, float) + f * (np.asarray(urdf_upper, float) - np.asarray(urdf_lower, float))


class Robot:
    """The kinematic tree of a URDF: `root`, `joints` in parent-before-child order, `link_poses(q)`."""

    def __init__(self, urdf_text: str) -> None:
        if len(urdf_text) > MAX_URDF_BYTES:
            raise UrdfError(f"robot description larger than {MAX_URDF_BYTES} bytes")
        try:
            root = ET.fromstring(urdf_text)
        except ET.ParseError as exc:
            raise UrdfError(f"robot description is not XML: {exc}") from None
        self.name = root.get("name", "")
        joints = [self._joint(j) for j in root.findall("joint")]
        if len(joints) > MAX_JOINTS:
            raise UrdfError(f"more than {MAX_JOINTS} joints")
        links = [link.get("name", "") for link in root.findall("link")]
        children = {j.child for j in joints}
        roots = [n for n in links if n not in children] or [j.parent for j in joints if j.parent not in children]
        if not roots:
            raise UrdfError("robot description has no root link")
        self.root = roots[0]
        self.links = links
        by_parent: dict[str, list[Joint]] = {}
        for j in joints:
            by_parent.setdefault(j.parent, []).append(j)
        ordered: list[Joint] = []
        stack = [self.root]
        while stack:
            link = stack.pop()
            for j in by_parent.get(link, []):
                ordered.append(j)
                stack.append(j.child)
        self.joints = ordered
        self.by_name = {j.name: j for j in ordered}
        self.by_child = {j.child: j for j in ordered}

    @staticmethod
    def _joint(el: ET.Element) -> Joint:
        name = el.get("name", "")
        parent, child = el.find("parent"), el.find("child")
        if parent is None or child is None:
            raise UrdfError(f"joint {name!r}: needs <parent> and <child>")
        origin = el.find("origin")
        T = np.eye(4)
        if origin is not None:
            T[:3, :3] = rpy_matrix(*_floats(origin.get("rpy"), 3, f"joint {name!r} rpy"))
            T[:3, 3] = _floats(origin.get("xyz"), 3, f"joint {name!r} xyz")
        axis_el = el.find("axis")
        axis = _floats(axis_el.get("xyz") if axis_el is not None else "1 0 0", 3, f"joint {name!r} axis")
        norm = float(np.linalg.norm(axis))
        axis = axis / norm if norm > 0 else np.array([1.0, 0.0, 0.0])
        limit = el.find("limit")
        lower = float(limit.get("lower", "-inf")) if limit is not None else -math.inf
        upper = float(limit.get("upper", "inf")) if limit is not None else math.inf
        mimic_el = el.find("mimic")
        mimic = None
        if mimic_el is not None:
            mimic = (mimic_el.get("joint", ""), float(mimic_el.get("multiplier", "1")),
                     float(mimic_el.get("offset", "0")))
        return Joint(name=name, kind=el.get("type", "fixed"), parent=parent.get("link", ""),
                     child=child.get("link", ""), origin=T, axis=axis, lower=lower, upper=upper, mimic=mimic)

    def joint_values(self, positions: dict[str, float]) -> dict[str, float]:
        """Every movable joint's value: given ones clamped to their limits, mimic joints followed, others 0."""
        out: dict[str, float] = {}
        for j in self.joints:
            if j.kind == "fixed":
                continue
            if j.mimic is not None and j.mimic[0] in self.by_name:
                src = self.by_name[j.mimic[0]]
                v = positions.get(src.name, 0.0)
                v = min(max(float(v), src.lower), src.upper) if math.isfinite(v) else 0.0
                v = j.mimic[1] * v + j.mimic[2]
            else:
                v = positions.get(j.name, 0.0)
                v = float(v) if math.isfinite(v) else 0.0
            out[j.name] = min(max(v, j.lower), j.upper)
        return out

    def local_transforms(self, positions: dict[str, float]) -> list[tuple[str, str, np.ndarray]]:
        """(parent link, child link, 4x4 child-in-parent) of every joint at `positions` (radians, metres)."""
        values = self.joint_values(positions)
        out = []
        for j in self.joints:
            M = np.eye(4)
            q = values.get(j.name, 0.0)
            if j.kind in ("revolute", "continuous"):
                M[:3, :3] = axis_angle_matrix(j.axis, q)
            elif j.kind == "prismatic":
                M[:3, 3] = j.axis * q
            out.append((j.parent, j.child, j.origin @ M))
        return out

    def link_poses(self, positions: dict[str, float]) -> dict[str, np.ndarray]:
        """Each link's 4x4 pose in the root link's frame."""
        poses = {self.root: np.eye(4)}
        for parent, child, T in self.local_transforms(positions):
            poses[child] = poses.get(parent, np.eye(4)) @ T
        return poses
