"""The INSPIRE hand model: limits and vendor units, closure kinematics, the motor model."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ksyn_runtime import hand_model as hm
from ksyn_runtime.messages import INSPIRE_JOINTS

widths = st.floats(min_value=0.0, max_value=0.2, allow_nan=False)
grasps = st.sampled_from(hm.GRASP_TYPES)


def test_limits_are_the_manuals_ranges_and_1000_is_open():
    assert hm.JOINT_NAMES == INSPIRE_JOINTS
    np.testing.assert_allclose(np.rad2deg(hm.LOWER_RAD), [19, 19, 19, 19, -13, 90])
    np.testing.assert_allclose(np.rad2deg(hm.UPPER_RAD), [176.7, 176.7, 176.7, 176.7, 53.6, 165])
    np.testing.assert_allclose(hm.raw_from_rad(hm.OPEN_POSTURE_RAD), 1000)
    np.testing.assert_allclose(hm.raw_from_rad(hm.LOWER_RAD), 0, atol=1e-9)
    # a finger at vendor 500 is half way: (19 + 176.7) / 2 degrees
    assert np.rad2deg(hm.rad_from_raw(np.full(6, 500))[3]) == pytest.approx(97.85)
    # a full stroke in 0.8 s: fingers 157.7 deg / 0.8 s
    assert np.rad2deg(hm.MAX_SPEED_RAD_S[0]) == pytest.approx(157.7 / 0.8)


@given(st.lists(st.floats(-1000, 2000), min_size=6, max_size=6))
def test_raw_round_trip(raw):
    np.testing.assert_allclose(hm.raw_from_rad(hm.rad_from_raw(raw)), raw, atol=1e-9)


def test_clamp_reports_what_it_changed():
    theta = hm.OPEN_POSTURE_RAD.copy()
    theta[3] += 0.5
    theta[4] = -2.0
    clamped, changed = hm.clamp_posture(theta)
    assert changed.tolist() == [False, False, False, True, True, False]
    assert clamped[3] == hm.UPPER_RAD[3] and clamped[4] == hm.LOWER_RAD[4]
    with pytest.raises(ValueError, match="NaN"):
        hm.clamp_posture(np.full(6, np.nan))
    with pytest.raises(ValueError, match="shape"):
        hm.clamp_posture(np.zeros(5))


@settings(max_examples=60)
@given(widths, widths, grasps)
def test_contact_posture_closes_more_for_thinner_objects(w1, w2, grasp):
    a, b = sorted((w1, w2))
    thin, wide = hm.contact_posture(a, grasp), hm.contact_posture(b, grasp)
    engaged = hm.engaged_mask(grasp) & hm.CLOSING_MASK
    assert np.all(thin[engaged] <= wide[engaged] + 1e-12)     # smaller angle = more closed
    for theta in (thin, wide):
        assert np.all(theta >= hm.LOWER_RAD - 1e-12) and np.all(theta <= hm.UPPER_RAD + 1e-12)


@settings(max_examples=60)
@given(st.floats(min_value=0.0, max_value=hm.MAX_WIDTH_M), grasps)
def test_engaged_tips_touch_the_object_at_the_contact_posture(width, grasp):
    theta = hm.contact_posture(width, grasp)
    engaged = hm.engaged_mask(grasp) & hm.CLOSING_MASK
    np.testing.assert_allclose(hm.tip_distance_m(theta)[engaged], width / 2, atol=1e-9)
    # unengaged fingers are tucked further than the engaged digits' mean closure
    s = hm.closure_from_rad(theta)
    tucked = hm.CLOSING_MASK & ~engaged
    assert np.all(s[tucked] >= s[engaged].mean() - 1e-12)


def test_contact_posture_examples_and_bad_input():
    bulb = hm.contact_posture(0.06, "tripod")
    assert np.rad2deg(bulb[3]) == pytest.approx(134.09, abs=0.01)     # index
    assert np.rad2deg(bulb[5]) == pytest.approx(100.0)               # thumb rotation for tripod
    np.testing.assert_allclose(hm.contact_posture(0.5, "power")[:5], hm.UPPER_RAD[:5])   # too wide: open
    squeezed = hm.grasp_posture(0.06, "tripod")
    np.testing.assert_allclose((bulb - squeezed)[[2, 3, 4]], hm.GRASP_SQUEEZE_RAD)
    np.testing.assert_allclose((bulb - squeezed)[[0, 1, 5]], 0.0)
    with pytest.raises(ValueError, match="unknown grasp type 'pinch'"):
        hm.contact_posture(0.05, "pinch")
    with pytest.raises(ValueError, match="width"):
        hm.contact_posture(-0.01, "tripod")


def test_motor_model_and_grasp_threshold():
    assert hm.current_from_force(np.full(6, 2.0))[0] == pytest.approx(0.2)
    assert hm.current_from_force(np.full(6, 2.0), moving=True)[0] == pytest.approx(0.25)
    assert hm.current_from_force(np.full(6, 100.0))[0] == pytest.approx(hm.STALL_CURRENT_A[0])
    np.testing.assert_allclose(hm.force_from_current(hm.GRASP_CURRENT_THRESHOLD_A, moving=True), hm.GRASP_FORCE_N)


def test_closing_oriented_flips_opening_synergies():
    E = np.array([[0.5, 0.0], [0.5, 0.0], [0.5, 0.1], [0.3, -0.6], [0.2, 0.05], [0.3, 0.8]])
    out = hm.closing_oriented(E)
    np.testing.assert_allclose(out[:, 0], -E[:, 0])
    np.testing.assert_allclose(out[:, 1], E[:, 1])
    assert np.all(out[hm.CLOSING_MASK].sum(axis=0) <= 0)
