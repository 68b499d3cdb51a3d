"""The hand of the MuJoCo cell: the cell's published `HandSpec` (`ksyn_runtime.hands`), and its URDF.

The world and the hand backend use the spec's joint names, limits (radians, upper = open), speeds,
closing mask, compliance, current model and grasp threshold, and `spec.urdf` / `spec.urdf_joints`
(the URDF's mimic joints follow from the URDF). A spec without a URDF cannot be simulated.
"""

from __future__ import annotations

from typing import Any

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hands.goals import check_command as _check_command
from ksyn_runtime.hands.goals import check_goal as _check_goal
from ksyn_runtime.hands.spec import HandSpec

#: What the plugin calls the hand's facts: the spec itself.
HandFacts = HandSpec


def hand_facts(name: str = "inspire", registry: Any = None) -> HandSpec:
    """The published hand spec `name`, with a URDF naming every actuated joint; UserInputError otherwise."""
    if registry is None:
        from ksyn_runtime.registry import default_registry

        registry = default_registry()
    spec = registry.hand_spec(name)
    if not spec.urdf:
        raise UserInputError(f"hand {name!r} has no robot description (HandSpec.urdf): the MuJoCo cell needs one")
    missing = [j for j in spec.joint_names if j not in spec.urdf_joints]
    if missing:
        raise UserInputError(f"hand {name!r}: urdf_joints names no URDF joint for {', '.join(missing)}")
    return spec


def object_parts(name: str) -> tuple:
    """The primitives (`ksyn_sim.shapes.Part`) of catalogue object `name`: shapes, sizes, offsets, colours."""
    from ksyn_sim.shapes import object_parts as parts_of

    return tuple(parts_of(name))


def check_goal(goal: Any, spec: HandSpec) -> Any:
    """The goal checked against the spec (joint names, shapes) and clamped to its limits."""
    return _check_goal(goal, spec)


def check_command(cmd: Any, spec: HandSpec) -> Any:
    """The command checked; the clamped target of a "position" command, else None."""
    return _check_command(cmd, spec)
