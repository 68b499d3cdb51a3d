"""ksyn's built-in skills: the py_trees behaviours a task YAML names.

`SKILLS` maps each YAML name to its class; the core plugin returns it from `ksyn_skills`, so a
third-party plugin adds skills exactly the same way. Every class declares its `PARAMETERS`
(`ksyn_runtime.skills.params`) so `ksyn validate` checks a task without running it.
"""

from __future__ import annotations

from ksyn_runtime.skills.base import Skill
from ksyn_runtime.skills.detect import DetectObject
from ksyn_runtime.skills.grasp import CloseHandOnSynergy, PreGraspApproach
from ksyn_runtime.skills.manipulate import ManipulateInSynergySpace
from ksyn_runtime.skills.motion import MoveArm, OpenHand, Wait
from ksyn_runtime.skills.params import Param

SKILLS: dict[str, type] = {cls.SKILL_NAME: cls for cls in (
    DetectObject, PreGraspApproach, CloseHandOnSynergy, ManipulateInSynergySpace, MoveArm, OpenHand, Wait)}

__all__ = ["SKILLS", "Skill", "Param", "DetectObject", "PreGraspApproach", "CloseHandOnSynergy",
           "ManipulateInSynergySpace", "MoveArm", "OpenHand", "Wait"]
