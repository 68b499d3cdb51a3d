"""Soft synergies and grasp forces (Eq. 4); virtual-object mapping (Eq. 7)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ksyn_inspire.spec import SPEC

from ksyn_runtime.synergy import (
    HandGeometry,
    SoftSynergyHand,
    SynergySubspace,
    contact_forces,
    fit_hand_geometry,
    integrate_end_point,
    internal_force_map,
    joint_displacement,
    posture_from_torque,
    synergy_rate,
    torque_from_posture,
    virtual_object_contacts,
)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), diagonal=st.booleans())
def test_torque_posture_round_trip(seed, diagonal):
    """Δq = Δq_ref − C_h Δτ and Δτ = C_h⁻¹(Δq_ref − Δq) invert each other (diagonal or full C_h)."""
    rng = np.random.default_rng(seed)
    n = 6
    if diagonal:
        C = rng.uniform(0.1, 2.0, n)
    else:
        a = rng.normal(size=(n, n))
        C = a @ a.T + 0.5 * np.eye(n)
    dq_ref = rng.normal(size=(3, n))
    dtau = rng.normal(size=(3, n))
    dq = posture_from_torque(dq_ref, dtau, C)
    np.testing.assert_allclose(torque_from_posture(dq_ref, dq, C), dtau, atol=1e-9)
    Cm = np.diag(C) if diagonal else C
    np.testing.assert_allclose(dq, dq_ref - dtau @ Cm.T, atol=1e-12)


def test_joint_displacement_is_E_delta_e():
    E = np.arange(12.0).reshape(6, 2)
    np.testing.assert_allclose(joint_displacement(E, [1.0, -1.0]), E @ [1.0, -1.0])
    assert joint_displacement(E, np.zeros((4, 2))).shape == (4, 6)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_contact_forces_balance_the_wrench_with_internal_forces(seed):
    """ξ from internal_force_map lies in null(G), so G f_c = ω for f_c = G⁺ω + ξΔe, any Δe."""
    rng = np.random.default_rng(seed)
    n_f, n_q, n_e = 9, 6, 2
    G = rng.normal(size=(6, n_f))
    J = rng.normal(scale=0.05, size=(n_f, n_q))
    E = np.linalg.qr(rng.normal(size=(n_q, n_e)))[0]
    xi = internal_force_map(G, J, E, rng.uniform(0.1, 1.0, n_q), 800.0)
    np.testing.assert_allclose(G @ xi, 0.0, atol=1e-8 * max(1.0, np.abs(xi).max()))
    w = rng.normal(size=6)
    de = rng.normal(size=n_e)
    f = contact_forces(G, w, xi, de)
    np.testing.assert_allclose(G @ f, w, atol=1e-8 * max(1.0, np.abs(f).max()))


def test_internal_force_map_blocked_single_finger():
    """One joint, one contact, G = 0: Δf = k J / (1 + C J² k) per unit Δq_ref (series springs)."""
    k, J, C = 1000.0, 0.05, 2.0
    xi = internal_force_map(np.zeros((1, 1)), [[J]], [[1.0]], C, k)
    np.testing.assert_allclose(xi, [[k * J / (1 + C * J * J * k)]])


def test_soft_synergy_hand_forces():
    """A finger blocked short of its reference presses with τ/arm; one pulled away presses 0."""
    hand = SoftSynergyHand(compliance=np.full(2, 0.5), moment_arm_m=np.array([0.05, 0.1]))
    f = hand.fingertip_forces([0.3, 0.0], [0.2, 0.1])
    np.testing.assert_allclose(f, [(0.1 / 0.5) / 0.05, 0.0])
    with pytest.raises(ValueError, match="moment_arm_m: must be > 0"):
        SoftSynergyHand(compliance=1.0, moment_arm_m=np.array([0.0, 0.1]))


def test_compliance_bad_input():
    with pytest.raises(ValueError, match=r"C_h: expected shape \(3\)"):
        posture_from_torque(np.zeros(3), np.zeros(3), np.ones(4))
    with pytest.raises(ValueError, match="C_h: compliance must be > 0"):
        torque_from_posture(np.zeros(2), np.zeros(2), [1.0, 0.0])
    with pytest.raises(ValueError, match=r"delta_tau: expected shape \(\.\.\., 3\)"):
        posture_from_torque(np.zeros(3), np.zeros(2), 1.0)
    with pytest.raises(ValueError, match=r"wrench: expected shape \(6\)"):
        contact_forces(np.zeros((6, 3)), np.zeros(5), np.zeros((3, 1)), [0.0])


# ---- mapping (Eq. 7) ---------------------------------------------------------------------------

def _geometry(n: int, seed: int) -> HandGeometry:
    rng = np.random.default_rng(seed)
    return HandGeometry(joint_names=tuple(f"j{i}" for i in range(n)), theta_open=np.zeros(n),
                        open_distance_m=rng.uniform(0.06, 0.1, n),
                        transfer_m_per_rad=-rng.uniform(0.03, 0.07, n),
                        directions=np.tile([1.0, 0.0, 0.0], (n, 1)), compliance=rng.uniform(0.2, 1.0, n))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_synergy_rate_square_case_is_inverse_chain(seed):
    """A_m and Ê square and invertible: ė = Ê⁻¹ A_m⁻¹ Ṗ whatever the compliance."""
    rng = np.random.default_rng(seed)
    n = 3
    E = rng.normal(size=(n, n)) + 3 * np.eye(n)
    A = rng.normal(size=(n, n)) + 3 * np.eye(n)
    p_dot = rng.normal(size=n)
    want = np.linalg.solve(E, np.linalg.solve(A, p_dot))
    for C in (np.ones(n), rng.uniform(0.1, 5.0, n)):
        np.testing.assert_allclose(synergy_rate(p_dot, E, A, C), want, atol=1e-9)


def test_virtual_object_contacts_from_size_and_offset():
    """P*_j = h(u_j) + offset·u_j + pad, with h the box support function."""
    g = SPEC.geometry()
    P = virtual_object_contacts([0.06, 0.08, 0.1], g)
    np.testing.assert_allclose(P, 0.03 + g.pad_m)
    P_off = virtual_object_contacts([0.06, 0.08, 0.1], g, offset_m=[0.01, 0.0, 0.0])
    np.testing.assert_allclose(P_off - P, g.directions[:, 0] * 0.01)
    with pytest.raises(ValueError, match="extent_m: sides must be > 0"):
        virtual_object_contacts([0.0, 0.1, 0.1], g)


def test_end_point_full_rank_hand_reaches_the_virtual_object():
    """With as many synergies as joints, the Euler-integrated end point puts every contact on P*."""
    g = _geometry(4, 1)
    sub = SynergySubspace(np.linalg.qr(np.random.default_rng(0).normal(size=(4, 4)))[0], np.zeros(4),
                          joint_names=g.joint_names)
    e, t, path = integrate_end_point(sub, g, [0.05, 0.07, 0.1], return_path=True)
    assert t.shape == (1001,) and np.isclose(t[1] - t[0], 1e-3) and path.shape == (1001, 4)
    np.testing.assert_allclose(g.contact_coordinates(sub.reconstruct(e)),
                               virtual_object_contacts([0.05, 0.07, 0.1], g), atol=1e-9)


def test_end_point_reduced_subspace_is_least_squares_and_monotone():
    """Two synergies on the INSPIRE spec's six joints (closing lowers the angles): the end point
    closes more for a smaller object, and the contact residual is smaller than the open hand's."""
    rng = np.random.default_rng(4)
    closing = np.array([1.0, 1.0, 1.0, 1.0, 0.7, 0.3])
    configs = SPEC.open_posture_rad - np.outer(rng.uniform(0, 1.4, 60), closing) + 0.05 * rng.normal(size=(60, 6))
    g = SPEC.geometry()
    sub = SynergySubspace.fit(configs, 2, joint_names=g.joint_names)
    small, big = ([w, 0.06, 0.1] for w in (0.03, 0.08))
    th_small = sub.reconstruct(integrate_end_point(sub, g, small))
    th_big = sub.reconstruct(integrate_end_point(sub, g, big))
    assert np.all(th_small[:4] < th_big[:4])
    target = virtual_object_contacts(small, g)
    e_open = sub.project(g.theta_open)
    res_open = np.linalg.norm(g.contact_coordinates(sub.reconstruct(e_open)) - target)
    res_end = np.linalg.norm(g.contact_coordinates(th_small) - target)
    assert res_end < 0.5 * res_open


def test_posture_dependent_transfer_is_integrated_step_by_step():
    """A transfer that halves once the hand is half closed gives a different, still exact, end point."""
    g = _geometry(2, 3)
    sub = SynergySubspace(np.eye(2), np.zeros(2), joint_names=g.joint_names)
    A0 = g.transfer_m_per_rad
    e_const = integrate_end_point(sub, g, [0.04, 0.04, 0.04])
    e_var = integrate_end_point(sub, g, [0.04, 0.04, 0.04], transfer=lambda th: A0 * (1 + th.sum()))
    assert not np.allclose(e_const, e_var)
    assert np.all(np.abs(e_var) < np.abs(e_const))


def test_fit_hand_geometry_recovers_a_known_geometry():
    g = _geometry(3, 7)
    widths = np.linspace(0.02, 0.09, 8)
    ext = np.c_[widths, np.full(8, 0.05), np.full(8, 0.1)]
    targets = np.stack([virtual_object_contacts(e, g) for e in ext])
    postures = (targets - g.open_distance_m) / np.diag(g.transfer_m_per_rad)
    fit = fit_hand_geometry(ext, postures, np.zeros(3), g.joint_names, pad_m=g.pad_m)
    np.testing.assert_allclose(np.diag(fit.transfer_m_per_rad), np.diag(g.transfer_m_per_rad), rtol=1e-9)
    np.testing.assert_allclose(fit.open_distance_m, g.open_distance_m, rtol=1e-9)
    again = HandGeometry.from_json(fit.to_json())
    np.testing.assert_allclose(again.transfer_m_per_rad, fit.transfer_m_per_rad)


def test_mapping_bad_input():
    g = _geometry(3, 0)
    sub = SynergySubspace(np.eye(3)[:, :2], np.zeros(3), joint_names=("a", "b", "c"))
    with pytest.raises(ValueError, match="joint order"):
        integrate_end_point(sub, g, [0.05, 0.05, 0.05])
    with pytest.raises(ValueError, match=r"directions: row 1 is zero"):
        HandGeometry(joint_names=("a", "b"), theta_open=np.zeros(2), open_distance_m=np.ones(2),
                     transfer_m_per_rad=np.ones(2), directions=[[1, 0, 0], [0, 0, 0]])
    with pytest.raises(ValueError, match=r"P_dot: expected shape \(\.\.\., 3\)"):
        synergy_rate(np.zeros(2), np.eye(3), np.eye(3), np.ones(3))
