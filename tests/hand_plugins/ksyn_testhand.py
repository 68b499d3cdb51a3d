"""A test-only hand plugin: a three-finger, nine-joint hand that closes by raising its angles.

It uses the public hook only (`ksyn_hands`), as a third party's hand plugin would: nothing under
`ksyn_runtime/` names it. Two fingers (a, b) on the +x side of the grasp axis, three joints each,
and a thumb (rotation, proximal, distal) on the -x side. Unlike the INSPIRE hand, every closing
joint closes by increasing its angle from 0 (open) and the open posture is at the lower limits.
"""

from __future__ import annotations

import numpy as np

from ksyn_runtime import hookimpl
from ksyn_runtime.hands.spec import HandSpec

JOINTS = ("a_prox", "a_mid", "a_dist", "b_prox", "b_mid", "b_dist", "t_rot", "t_prox", "t_dist")

SPEC = HandSpec(
    name="testhand",
    description="test-only three-finger hand, nine joints, closing upwards",
    joint_names=JOINTS,
    lower_rad=np.zeros(9),
    upper_rad=[1.6, 1.6, 1.4, 1.6, 1.6, 1.4, 1.2, 1.6, 1.4],
    max_speed_rad_s=2.5,
    open_posture_rad=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0],
    closing_sign=[1, 1, 1, 1, 1, 1, 0, 1, 1],
    grasp_fingers={"power": ("a_prox", "a_mid", "a_dist", "b_prox", "b_mid", "b_dist", "t_prox", "t_dist"),
                   "tripod": ("a_mid", "a_dist", "b_mid", "b_dist", "t_prox", "t_dist"),
                   "precision": ("a_dist", "t_dist")},
    grasp_preshape_rad={"power": {"t_rot": 1.0}, "tripod": {"t_rot": 0.8}, "precision": {"t_rot": 0.7}},
    finger_groups={"a": ("a_prox", "a_mid", "a_dist"), "b": ("b_prox", "b_mid", "b_dist"),
                   "thumb": ("t_rot", "t_prox", "t_dist")},
    link_length_m=[0.06, 0.065, 0.07, 0.06, 0.065, 0.07, 0.0, 0.06, 0.065],
    base_offset_m=[0.07, 0.07, 0.07, 0.07, 0.07, 0.07, 0.0, 0.07, 0.07],
    contact_direction=[[1, 0, 0]] * 6 + [[-1, 0, 0]] * 3,
)


@hookimpl
def ksyn_hands():
    return [SPEC]
