"""Forward kinematics and frame Jacobians of a robot hand from its URDF text (pinocchio), mimic joints.

The robot description comes in as text (the caller reads the file), so this module does no I/O.
Pinocchio builds the kinematic tree with every movable joint as a degree of freedom, the URDF's
`<mimic>` joints included; `mimic` lists their couplings q_mimic = multiplier * q_source + offset,
which the retargeting applies itself (as dex-retargeting does), so the optimised variables are the
actuated joints only.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

#: Bounds on the robot description accepted.
MAX_URDF_BYTES = 4 * 1024 * 1024
MAX_DOF = 128


@dataclass(frozen=True)
class Mimic:
    """One mimic coupling of the URDF: `joint` = `multiplier` * `source` + `offset` (radians)."""

    joint: str
    source: str
    multiplier: float
    offset: float


def parse_mimic(urdf_xml: str) -> list[Mimic]:
    """The `<mimic>` couplings of a URDF, in document order; ValueError on a malformed one."""
    root = ET.fromstring(urdf_xml)
    out = []
    for joint in root.iter("joint"):
        m = joint.find("mimic")
        if m is None:
            continue
        try:
            out.append(Mimic(joint.attrib["name"], m.attrib["joint"], float(m.attrib.get("multiplier", 1.0)),
                             float(m.attrib.get("offset", 0.0))))
        except (KeyError, ValueError) as exc:
            raise ValueError(f"URDF: malformed <mimic> in joint {joint.attrib.get('name', '?')!r}: {exc}") from None
    return out


class HandKinematics:
    """A pinocchio model of the hand: joint names and limits, frame positions and Jacobians.

    `urdf_xml` is the URDF text. Raises ValueError if it is too large, does not parse, or has a joint
    with more than one coordinate (a floating or planar joint: not a hand).
    """

    def __init__(self, urdf_xml: str) -> None:
        import pinocchio as pin

        if len(urdf_xml) > MAX_URDF_BYTES:
            raise ValueError(f"URDF: larger than {MAX_URDF_BYTES // (1024 * 1024)} MiB")
        try:
            self.mimic = parse_mimic(urdf_xml)
        except ET.ParseError as exc:
            raise ValueError(f"URDF: not valid XML: {exc}") from None
        try:
            self.model = pin.buildModelFromXML(urdf_xml)
        except (RuntimeError, ValueError) as exc:
            raise ValueError(f"URDF: pinocchio cannot build a model: {exc}") from None
        if self.model.nq != self.model.nv or self.model.nq > MAX_DOF:
            raise ValueError(f"URDF: {self.model.nq} coordinates for {self.model.nv} velocities; only revolute "
                             f"and prismatic joints (at most {MAX_DOF}) are supported")
        self.data = self.model.createData()
        self._pin = pin
        nqs = list(self.model.nqs)
        self.joint_names: tuple[str, ...] = tuple(n for i, n in enumerate(self.model.names) if nqs[i] > 0)
        idx_q = [self.model.joints[i].idx_q for i in range(len(nqs)) if nqs[i] > 0]
        if idx_q != list(range(len(idx_q))):
            raise ValueError("URDF: unexpected coordinate layout")
        self.lower = np.array(self.model.lowerPositionLimit, dtype=float)
        self.upper = np.array(self.model.upperPositionLimit, dtype=float)
        bodies = {f.name: i for i, f in enumerate(self.model.frames) if f.type == pin.FrameType.BODY}
        self.link_names: tuple[str, ...] = tuple(bodies)
        self._bodies = bodies
        self._lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    def joint_index(self, name: str) -> int:
        """Coordinate index of joint `name`; ValueError lists the joints."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise ValueError(f"URDF has no movable joint {name!r}; joints: {', '.join(self.joint_names)}") from None

    def frame_ids(self, links: tuple[str, ...] | list[str]) -> list[int]:
        """Pinocchio frame ids of the links `links`; ValueError lists the links."""
        out = []
        for name in links:
            if name not in self._bodies:
                raise ValueError(f"URDF has no link {name!r}; links: {', '.join(self.link_names)}")
            out.append(self._bodies[name])
        return out

    def positions(self, q: np.ndarray, frame_ids: list[int]) -> np.ndarray:
        """Positions (k, 3) of the frames `frame_ids` in the root frame at joint positions `q` (dof,)."""
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return np.array([self.data.oMf[f].translation for f in frame_ids])

    def positions_and_jacobians(self, q: np.ndarray, frame_ids: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Positions (k, 3) and translational Jacobians (k, 3, dof) of the frames, root-frame axes."""
        pin = self._pin
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, np.asarray(q, dtype=float))
        pin.updateFramePlacements(model, data)
        pos = np.empty((len(frame_ids), 3))
        jac = np.empty((len(frame_ids), 3, self.dof))
        for k, f in enumerate(frame_ids):
            pos[k] = data.oMf[f].translation
            jac[k] = pin.getFrameJacobian(model, data, f, self._lwa)[:3]
        return pos, jac
