"""HandSpec: the INSPIRE spec's limits and vendor units, closure kinematics, the motor model; specs in general."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ksyn_inspire import spec as ins
from ksyn_inspire.spec import SPEC as hm

from ksyn_runtime.errors import UserInputError
from ksyn_runtime.hands.cell import cell_hand_name
from ksyn_runtime.hands.spec import HandSpec
from ksyn_runtime.registry import get_plugin_manager

widths = st.floats(min_value=0.0, max_value=0.2, allow_nan=False)
grasps = st.sampled_from(hm.grasp_types)


def test_limits_are_the_manuals_ranges_and_1000_is_open():
    assert hm.joint_names == ins.JOINT_NAMES == ("little", "ring", "middle", "index", "thumb_bend", "thumb_rotation")
    np.testing.assert_allclose(np.rad2deg(hm.lower_rad), [19, 19, 19, 19, -13, 90])
    np.testing.assert_allclose(np.rad2deg(hm.upper_rad), [176.7, 176.7, 176.7, 176.7, 53.6, 165])
    np.testing.assert_allclose(ins.raw_from_rad(hm.open_posture_rad), 1000)
    np.testing.assert_allclose(ins.raw_from_rad(hm.lower_rad), 0, atol=1e-9)
    # a finger at vendor 500 is half way: (19 + 176.7) / 2 degrees
    assert np.rad2deg(ins.rad_from_raw(np.full(6, 500))[3]) == pytest.approx(97.85)
    assert hm.urdf is not None and hm.urdf.endswith("inspire_hand_right.urdf")
    assert set(hm.urdf_joints) == set(hm.joint_names)
    # a full stroke in 0.8 s: fingers 157.7 deg / 0.8 s
    assert np.rad2deg(hm.max_speed_rad_s[0]) == pytest.approx(157.7 / 0.8)


@given(st.lists(st.floats(-1000, 2000), min_size=6, max_size=6))
def test_raw_round_trip(raw):
    np.testing.assert_allclose(ins.raw_from_rad(ins.rad_from_raw(raw)), raw, atol=1e-9)


def test_clamp_reports_what_it_changed():
    theta = hm.open_posture_rad.copy()
    theta[3] += 0.5
    theta[4] = -2.0
    clamped, changed = hm.clamp(theta)
    assert changed.tolist() == [False, False, False, True, True, False]
    assert clamped[3] == hm.upper_rad[3] and clamped[4] == hm.lower_rad[4]
    with pytest.raises(ValueError, match="NaN"):
        hm.clamp(np.full(6, np.nan))
    with pytest.raises(ValueError, match="shape"):
        hm.clamp(np.zeros(5))


@settings(max_examples=60)
@given(widths, widths, grasps)
def test_contact_posture_closes_more_for_thinner_objects(w1, w2, grasp):
    a, b = sorted((w1, w2))
    thin, wide = hm.contact_posture(a, grasp), hm.contact_posture(b, grasp)
    engaged = hm.engaged_mask(grasp)
    assert np.all(thin[engaged] <= wide[engaged] + 1e-12)     # smaller angle = more closed
    for theta in (thin, wide):
        assert np.all(theta >= hm.lower_rad - 1e-12) and np.all(theta <= hm.upper_rad + 1e-12)


@settings(max_examples=60)
@given(st.floats(min_value=0.0, max_value=hm.max_width_m), grasps)
def test_engaged_tips_touch_the_object_at_the_contact_posture(width, grasp):
    theta = hm.contact_posture(width, grasp)
    engaged = hm.engaged_mask(grasp)
    np.testing.assert_allclose(hm.tip_distance_m(theta)[engaged], width / 2, atol=1e-9)
    # unengaged fingers are tucked further than the engaged digits' mean closure
    s = hm.closure(theta)
    tucked = hm.closing_mask & ~engaged
    assert np.all(s[tucked] >= s[engaged].mean() - 1e-12)


def test_contact_posture_examples_and_bad_input():
    bulb = hm.contact_posture(0.06, "tripod")
    assert np.rad2deg(bulb[3]) == pytest.approx(134.09, abs=0.01)     # index
    assert np.rad2deg(bulb[5]) == pytest.approx(100.0)               # thumb rotation for tripod
    np.testing.assert_allclose(hm.contact_posture(0.5, "power")[:5], hm.upper_rad[:5])   # too wide: open
    squeezed = hm.grasp_posture(0.06, "tripod")
    np.testing.assert_allclose((bulb - squeezed)[[2, 3, 4]], hm.grasp_squeeze_rad)
    np.testing.assert_allclose((bulb - squeezed)[[0, 1, 5]], 0.0)
    with pytest.raises(ValueError, match="unknown grasp type 'pinch'"):
        hm.contact_posture(0.05, "pinch")
    with pytest.raises(ValueError, match="width"):
        hm.contact_posture(-0.01, "tripod")


def test_motor_model_and_grasp_threshold():
    assert hm.current_from_force(np.full(6, 2.0))[0] == pytest.approx(0.2)
    assert hm.current_from_force(np.full(6, 2.0), moving=True)[0] == pytest.approx(0.25)
    assert hm.current_from_force(np.full(6, 100.0))[0] == pytest.approx(hm.stall_current_a[0])
    np.testing.assert_allclose(hm.force_from_current(hm.grasp_current_threshold_a, moving=True), hm.grasp_force_n)


def test_closing_oriented_flips_opening_synergies():
    E = np.array([[0.5, 0.0], [0.5, 0.0], [0.5, 0.1], [0.3, -0.6], [0.2, 0.05], [0.3, 0.8]])
    out = hm.closing_oriented(E)
    np.testing.assert_allclose(out[:, 0], -E[:, 0])
    np.testing.assert_allclose(out[:, 1], E[:, 1])
    assert np.all(out[hm.closing_mask].sum(axis=0) <= 0)


def test_the_inspire_spec_is_published_and_a_wrong_name_is_a_clear_error():
    reg = get_plugin_manager()
    assert reg.hand_spec("inspire") is hm and reg.hand_plugins()["inspire"] == "inspire"
    with pytest.raises(UserInputError, match="no hand spec named 'inspir'.*did you mean 'inspire'"):
        reg.hand_spec("inspir")


def test_json_round_trip_keeps_every_figure():
    back = HandSpec.from_json(hm.to_json())
    assert back.same_hand(hm) and back.grasp_fingers == hm.grasp_fingers
    np.testing.assert_allclose(back.grasp_current_threshold_a, hm.grasp_current_threshold_a)
    np.testing.assert_allclose(back.contact_posture(0.06, "tripod"), hm.contact_posture(0.06, "tripod"))
    with pytest.raises(ValueError, match="missing keys"):
        HandSpec.from_json({"name": "x"})
    with pytest.raises(ValueError, match="unknown keys"):
        HandSpec.from_json(hm.to_json() | {"colour": "red"})


def _opening_up_hand(**kw):
    """A 3-joint hand whose digits close by raising the angle (the opposite of the INSPIRE's)."""
    args = dict(name="up", joint_names=("a", "b", "c"), lower_rad=0.0, upper_rad=[1.5, 1.5, 1.0],
                max_speed_rad_s=2.0, open_posture_rad=[0.0, 0.0, 0.5], closing_sign=[1, 1, 0],
                grasp_fingers={"power": ("a", "b")}, grasp_preshape_rad={"power": {"c": 0.8}},
                link_length_m=[0.05, 0.05, 0.0], base_offset_m=[0.04, 0.04, 0.0])
    return HandSpec(**(args | kw))


@settings(max_examples=60)
@given(st.floats(min_value=0.0, max_value=0.08), st.floats(min_value=0.0, max_value=0.08))
def test_a_hand_closing_upwards_touches_and_closes_more_for_thinner_objects(w1, w2):
    spec = _opening_up_hand()
    a, b = sorted((w1, w2))
    thin, wide = spec.contact_posture(a, "power"), spec.contact_posture(b, "power")
    assert np.all(thin[:2] >= wide[:2] - 1e-12)                # larger angle = more closed
    np.testing.assert_allclose(spec.tip_distance_m(wide)[:2], min(b, 0.08) / 2, atol=1e-9)
    assert thin[2] == wide[2] == 0.8                            # the preshape of the fixed joint
    squeezed = spec.grasp_posture(b, "power")
    assert np.all(squeezed[:2] >= wide[:2])


def test_spec_validation_names_the_problem():
    with pytest.raises(ValueError, match="lower_rad must be below"):
        _opening_up_hand(lower_rad=2.0)
    with pytest.raises(ValueError, match="grasp_fingers.*unknown joints"):
        _opening_up_hand(grasp_fingers={"power": ("a", "z")})
    with pytest.raises(ValueError, match="engages no closing joint"):
        _opening_up_hand(grasp_fingers={"power": ("c",)})
    with pytest.raises(ValueError, match="3 finite numbers"):
        _opening_up_hand(link_length_m=[0.1, 0.1])
    with pytest.raises(ValueError, match="no joint 'd'"):
        _opening_up_hand().joint_index("d")


def test_geometry_is_the_spec_kinematics_at_the_open_posture():
    g = hm.geometry()
    np.testing.assert_allclose(g.theta_open, hm.open_posture_rad)
    np.testing.assert_allclose(g.open_distance_m[:5], 0.065)
    # the contact coordinate moves like the tip distance near the open posture (its derivative there)
    theta = hm.open_posture_rad - np.r_[np.full(5, 1e-4), 0.0]
    np.testing.assert_allclose(g.contact_coordinates(theta)[:5], hm.tip_distance_m(theta)[:5], atol=1e-7)
    assert g.transfer_m_per_rad[5, 5] == 0.0 and g.pad_m == 0.0


def test_cell_names_its_hand_spec():
    assert cell_hand_name({"hand": {"plugin": "sim", "params": {"spec": "allegro"}}}) == "allegro"
    assert cell_hand_name({"hand": {"plugin": "inspire", "params": {"port": "/dev/x"}}}) == "inspire"
    assert cell_hand_name({"hand": {"plugin": "sim"}}) == "inspire"          # the sim hand's default spec
    assert cell_hand_name({"hand": {"plugin": "shadow"}}) == "shadow"        # not installed: its own name
    with pytest.raises(ValueError, match="names no hand"):
        cell_hand_name({})


@settings(max_examples=25, deadline=None)
@given(st.floats(min_value=0.05, max_value=0.12), grasps)
def test_eq7_on_the_spec_geometry_closes_the_engaged_digits_onto_the_object(width, grasp):
    """With every joint a synergy, Eq. 7 on `geometry()` ends where the spec's digits touch the object
    (up to the linearisation of the tip's arc: under 0.08 rad for these widths)."""
    from ksyn_runtime.synergy import SynergySubspace, integrate_end_point

    sub = SynergySubspace(np.eye(6), np.zeros(6), joint_names=hm.joint_names)
    e = integrate_end_point(sub, hm.geometry(), [width, 0.1, 0.1])
    engaged = hm.engaged_mask(grasp)
    np.testing.assert_allclose(sub.reconstruct(e)[engaged], hm.contact_posture(width, grasp)[engaged], atol=0.08)


def test_a_spec_from_a_file_is_bounded():
    with pytest.raises(ValueError, match="1..64 unique names"):
        _opening_up_hand(joint_names=tuple(f"j{i}" for i in range(65)), lower_rad=0.0, upper_rad=1.0,
                         open_posture_rad=0.0, closing_sign=1, link_length_m=0.05, base_offset_m=0.04,
                         grasp_fingers={"power": ("j0",)}, grasp_preshape_rad={})
    with pytest.raises(ValueError, match="at most 64 entries"):
        _opening_up_hand(finger_groups={f"g{i}": ("a",) for i in range(65)})
    with pytest.raises(ValueError, match="1..64 characters"):
        _opening_up_hand(joint_names=("a", "b", "c" * 65), grasp_fingers={"power": ("a", "b")},
                         grasp_preshape_rad={})
