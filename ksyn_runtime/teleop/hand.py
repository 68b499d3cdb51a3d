"""Where teaching meets the cell's hand: its spec, its robot description and its retargeting setup.

The one place that obtains the hand's `HandSpec` (joint names, limits, speeds, closure map, URDF),
reads the URDF file and builds the retargeter, so the rest of `ksyn_runtime.teleop` stays pure.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hands.cell import cell_hand_name as _cell_hand_name
from ksyn_runtime.hands.spec import HandSpec
from ksyn_runtime.messages import HandCommand
from ksyn_runtime.teleop.config import METHODS, VectorRetargetConfig
from ksyn_runtime.teleop.kinematics import MAX_URDF_BYTES, HandKinematics
from ksyn_runtime.teleop.retarget import VectorRetargeter
from ksyn_runtime.teleop.stream import JointMap


def cell_hand_name(cell: Any, registry: Any = None) -> str:
    """The hand spec a cell's hand backend drives (`ksyn_runtime.hands.cell.cell_hand_name`)."""
    return _cell_hand_name(cell, registry)


def position_command(spec: HandSpec, theta: np.ndarray) -> HandCommand:
    """A position command for the spec's joints, at full speed (the speed limit is applied before)."""
    return HandCommand(mode="position", position_rad=np.asarray(theta, dtype=float), speed=1.0,
                       joint_names=tuple(spec.joint_names))


def read_urdf(path: str | Path) -> str:
    """The URDF text at `path` (bounded in size); UserInputError names the file."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_URDF_BYTES:
            raise UserInputError(f"robot description larger than {MAX_URDF_BYTES} bytes", str(path))
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserInputError("robot description not found", str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserInputError(f"cannot read robot description: {exc}", str(path)) from None


@dataclass
class Teaching:
    """Everything needed to turn keypoints into commands for one hand."""

    spec: HandSpec
    config: VectorRetargetConfig
    retargeter: VectorRetargeter
    joint_map: JointMap
    urdf: str


def _check_against_spec(spec: HandSpec, config: VectorRetargetConfig) -> None:
    """The configuration's joint map must name the URDF joints the spec says its joints are."""
    for joint, (urdf_joint, _, _) in config.joint_map.items():
        named = dict(spec.urdf_joints).get(joint)
        if named is not None and named != urdf_joint:
            raise UserInputError(f"retargeting {config.hand!r}: joint {joint!r} maps to URDF joint {urdf_joint!r}, "
                                 f"but hand spec {spec.name!r} says {named!r}")


#: Retargeting settings a user may override (`--set teleop.params.scaling=1.2`); the last four are DexPilot's.
OVERRIDABLE = ("scaling", "low_pass_alpha", "huber_delta", "norm_delta", "project_dist", "escape_dist", "eta1", "eta2")


def build_teaching(hand: str, registry: Any, overrides: dict[str, Any] | None = None,
                   method: str = "vector") -> Teaching:
    """The retargeter and joint map of hand `hand` from its spec and its published configuration.

    `method` picks the published setup (`vector`, the default, or `dexpilot`); `overrides` may
    replace any of `OVERRIDABLE` (e.g. from `--set teleop.params.scaling=1.2`).
    """
    if method not in METHODS:
        raise UserInputError(f"retargeting must be one of {', '.join(METHODS)}, got {method!r}")
    spec = registry.hand_spec(hand)
    config = registry.retarget_config(hand, method)
    if overrides:
        bad = sorted(set(overrides) - set(OVERRIDABLE))
        if bad:
            raise UserInputError(f"retargeting: unknown setting(s) {', '.join(bad)}; known: {', '.join(OVERRIDABLE)}")
        try:
            config = dataclasses.replace(config, **overrides)
        except (TypeError, ValueError) as exc:
            raise UserInputError(f"retargeting: {exc}") from None
    _check_against_spec(spec, config)
    urdf = config.urdf or spec.urdf
    if not urdf:
        raise UserInputError(f"hand {hand!r} publishes no robot description (HandSpec.urdf): it cannot be "
                             f"taught by hand tracking")
    try:
        kin = HandKinematics(read_urdf(urdf))
        retargeter = VectorRetargeter(kin, config)
        joint_map = JointMap(spec, config, kin.joint_names)
    except ValueError as exc:
        raise UserInputError(str(exc), str(urdf)) from None
    return Teaching(spec=spec, config=config, retargeter=retargeter, joint_map=joint_map, urdf=str(urdf))
