"""Where teaching meets the cell's hand: its spec, its robot description and its retargeting setup.

The one place that obtains the hand's joint names, limits, speeds, closure map and URDF (the
`HandSpec` contract of `ksyn_runtime.hands`), reads the URDF file and builds the retargeter. Until
`ksyn_runtime.hands` is on main this module carries a stand-in built from `ksyn_runtime.hand_model`
(the INSPIRE only); it is the only file that changes when the shared spec lands.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.messages import HandCommand
from ksyn_runtime.teleop.config import VectorRetargetConfig
from ksyn_runtime.teleop.kinematics import MAX_URDF_BYTES, HandKinematics
from ksyn_runtime.teleop.retarget import VectorRetargeter
from ksyn_runtime.teleop.stream import JointMap


@dataclass(frozen=True)
class _LegacySpec:
    """The few `HandSpec` names teaching reads, for the INSPIRE hand of `hand_model` (stand-in)."""

    name: str
    joint_names: tuple[str, ...]
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    max_speed_rad_s: np.ndarray
    urdf: str | None = None

    def closure(self, theta: Any) -> np.ndarray:
        return (self.upper_rad - np.asarray(theta, dtype=float)) / (self.upper_rad - self.lower_rad)

    def from_closure(self, s: Any) -> np.ndarray:
        return self.upper_rad - np.asarray(s, dtype=float) * (self.upper_rad - self.lower_rad)


def cell_hand_name(cell: Any) -> str:
    """The hand spec a cell's hand backend drives: `hand.params.spec`, else the hand plugin's name."""
    try:
        from ksyn_runtime.hands import cell_hand_name as shared
    except ImportError:
        shared = None
    if shared is not None:
        return shared(cell)
    b = cell.backends["hand"]
    name = b.params.get("spec", b.plugin)
    return "inspire" if name == "sim" else str(name)


def hand_spec(name: str, registry: Any) -> Any:
    """The `HandSpec` called `name` (UserInputError if no plugin publishes it)."""
    lookup = getattr(registry, "hand_spec", None)
    if lookup is not None:
        return lookup(name)
    if name != "inspire":
        raise UserInputError(f"no hand spec named {name!r}; published: inspire")
    from ksyn_runtime import hand_model as hm

    return _LegacySpec(name="inspire", joint_names=tuple(hm.JOINT_NAMES), lower_rad=np.asarray(hm.LOWER_RAD),
                       upper_rad=np.asarray(hm.UPPER_RAD), max_speed_rad_s=np.asarray(hm.MAX_SPEED_RAD_S))


def position_command(spec: Any, theta: np.ndarray) -> HandCommand:
    """A position command for the spec's joints (naming them where the message carries joint names)."""
    if "joint_names" in {f.name for f in dataclasses.fields(HandCommand)}:
        return HandCommand(mode="position", position_rad=theta, speed=1.0, joint_names=tuple(spec.joint_names))
    return HandCommand(mode="position", position_rad=theta, speed=1.0)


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

    spec: Any
    config: VectorRetargetConfig
    retargeter: VectorRetargeter
    joint_map: JointMap
    urdf: str


def build_teaching(hand: str, registry: Any, overrides: dict[str, Any] | None = None) -> Teaching:
    """The retargeter and joint map of hand `hand` from its spec and its published configuration.

    `overrides` may replace `scaling`, `low_pass_alpha`, `huber_delta` or `norm_delta` (e.g. from
    `--set teleop.params.scaling=1.2`).
    """
    spec = hand_spec(hand, registry)
    config = registry.retarget_config(hand)
    if overrides:
        bad = sorted(set(overrides) - {"scaling", "low_pass_alpha", "huber_delta", "norm_delta"})
        if bad:
            raise UserInputError(f"retargeting: unknown setting(s) {', '.join(bad)}; known: scaling, "
                                 f"low_pass_alpha, huber_delta, norm_delta")
        try:
            config = dataclasses.replace(config, **overrides)
        except (TypeError, ValueError) as exc:
            raise UserInputError(f"retargeting: {exc}") from None
    urdf = config.urdf or getattr(spec, "urdf", None)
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
