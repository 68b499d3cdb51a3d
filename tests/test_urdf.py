"""The numpy URDF forward kinematics used to draw the hand, and the hand-to-URDF retargeting."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ksyn_runtime.urdf import Robot, UrdfError, retarget, rpy_matrix

ARM = """<robot name="two">
  <link name="base"/><link name="upper"/><link name="lower"/><link name="tip"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="upper"/><origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper"/><child link="lower"/><origin xyz="0.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1"/><mimic joint="shoulder" multiplier="0.5" offset="0"/>
  </joint>
  <joint name="tool" type="fixed"><parent link="lower"/><child link="tip"/><origin xyz="0.25 0 0"/></joint>
</robot>"""


def test_planar_two_link_matches_the_closed_form():
    robot = Robot(ARM)
    assert robot.root == "base" and [j.name for j in robot.joints] == ["shoulder", "elbow", "tool"]
    q = 0.6
    tip = robot.link_poses({"shoulder": q})["tip"][:3, 3]
    expected = [0.5 * math.cos(q) + 0.25 * math.cos(1.5 * q), 0.5 * math.sin(q) + 0.25 * math.sin(1.5 * q), 0.1]
    np.testing.assert_allclose(tip, expected, atol=1e-12)


def test_limits_clamp_and_mimic_follows_the_clamped_source():
    values = Robot(ARM).joint_values({"shoulder": 5.0})
    assert values == {"shoulder": 3.0, "elbow": 1.0}          # 0.5 * 3 = 1.5, clamped to the elbow's limit


@settings(max_examples=50, deadline=None)
@given(r=st.floats(-3, 3), p=st.floats(-1.5, 1.5), y=st.floats(-3, 3))
def test_rpy_is_a_rotation(r, p, y):
    R = rpy_matrix(r, p, y)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_malformed_descriptions_are_refused():
    with pytest.raises(UrdfError):
        Robot("<robot><joint name='j'><parent link='a'/></joint></robot>")
    with pytest.raises(UrdfError):
        Robot("not xml")
    with pytest.raises(UrdfError):
        Robot("<robot><link name='a'/><link name='b'/><joint name='j' type='fixed'><parent link='a'/>"
              "<child link='b'/><origin xyz='1 2'/></joint></robot>")


def test_retarget_maps_open_to_the_urdf_lower_limit_and_closed_to_the_upper():
    lower, upper = np.deg2rad(19.0), np.deg2rad(176.7)
    out = retarget(np.array([upper, lower, 0.5 * (lower + upper)]), lower, upper, upper, 0.0, 1.47)
    np.testing.assert_allclose(out, [0.0, 1.47, 0.735])
    assert retarget(np.nan, lower, upper, upper, 0.0, 1.47) == 0.0
