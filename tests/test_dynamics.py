"""Identities of the Phantom Omni model (eqs 1-7), checked at random states within the limits."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from common.model.dynamics import (JointLimits, OmniParameters, PhantomOmni, bias_terms, mass_and_bias,
                             mass_matrix6)

MODEL = PhantomOmni()
PRINTED = PhantomOmni(coriolis_form="printed")
RNG = np.random.default_rng(20240720)


def random_states(n, model=MODEL, vmax=4.0):
    lo, hi = model.joint_limits
    out = []
    while len(out) < n:
        q = RNG.uniform(lo, hi)
        if model.within_limits(q):
            out.append((q, RNG.uniform(-vmax, vmax, 3)))
    return out


STATES = random_states(3000)


def dM_dq(model, q, h=1e-6):
    """Partial derivatives of M by central differences: D[i] = dM/dq_i."""
    D = np.zeros((3, 3, 3))
    for i in range(3):
        dq = np.zeros(3)
        dq[i] = h
        D[i] = (model.inertia(q + dq) - model.inertia(q - dq)) / (2 * h)
    return D


def christoffel_C(model, q, qd):
    D = dM_dq(model, q)
    C = np.zeros((3, 3))
    for k in range(3):
        for j in range(3):
            C[k, j] = sum(0.5 * (D[i][k, j] + D[j][k, i] - D[k][i, j]) * qd[i] for i in range(3))
    return C


def test_inertia_symmetric_positive_definite_everywhere_within_limits():
    mins = []
    for q, _ in STATES:
        M = MODEL.inertia(q)
        assert np.array_equal(M, M.T)
        mins.append(np.linalg.eigvalsh(M).min())
    assert min(mins) > 0.5e-4  # Property 1: mu_1 > 0 with margin (kg m^2)


def test_inertia_positive_definite_on_a_grid_of_the_allowed_set():
    lo, hi = MODEL.joint_limits
    worst = np.inf
    count = 0
    for q2 in np.linspace(lo[1], hi[1], 60):
        for q3 in np.linspace(lo[2], hi[2], 120):
            if not MODEL.limits.contains(0.0, q2, q3):
                continue
            count += 1
            worst = min(worst, np.linalg.eigvalsh(MODEL.inertia([0.0, q2, q3])).min())
    assert count > 2000
    assert worst > 0.5e-4


def test_the_unnarrowed_device_ranges_would_include_an_indefinite_inertia():
    # the ROS description's ranges reach where the published model is not positive definite,
    # which is why JointLimits narrows them
    wide = JointLimits(lower=(-0.98, 0.0, -0.81), upper=(0.98, 1.75, 3.0), elbow_lower=-0.81, elbow_upper=1.25)
    bad = [(q2, q3) for q2 in np.linspace(0, 1.75, 40) for q3 in np.linspace(-0.81, 3.0, 80)
           if wide.contains(0.0, q2, q3) and np.linalg.eigvalsh(MODEL.inertia([0, q2, q3])).min() <= 0]
    assert bad


def test_property2_skew_symmetry_of_mdot_minus_2c():
    for q, qd in STATES[:500]:
        Mdot = np.einsum("i,ijk->jk", qd, dM_dq(MODEL, q))
        S = Mdot - 2 * MODEL.coriolis(q, qd)
        assert np.allclose(S, -S.T, atol=1e-9)
        a = RNG.normal(size=3)
        assert abs(a @ (0.5 * Mdot - MODEL.coriolis(q, qd)) @ a) < 1e-9


def test_coriolis_matrix_equals_christoffel_symbols_of_m():
    for q, qd in STATES[:500]:
        assert np.allclose(MODEL.coriolis(q, qd), christoffel_C(MODEL, q, qd), atol=1e-9)


def test_coriolis_vector_matches_the_lagrangian_of_m():
    # C(q,q')q' = M'(q) q' - 1/2 d/dq (q'^T M q'), whatever factorisation C uses
    for q, qd in STATES[:500]:
        D = dM_dq(MODEL, q)
        Mdot = np.einsum("i,ijk->jk", qd, D)
        grad = np.array([qd @ D[i] @ qd for i in range(3)])
        expected = Mdot @ qd - 0.5 * grad
        assert np.allclose(MODEL.coriolis(q, qd) @ qd, expected, atol=1e-9)


def test_printed_coriolis_passes_skew_symmetry_but_fails_christoffel():
    worst = 0.0
    for q, qd in STATES[:300]:
        Mdot = np.einsum("i,ijk->jk", qd, dM_dq(PRINTED, q))
        S = Mdot - 2 * PRINTED.coriolis(q, qd)
        assert np.allclose(S, -S.T, atol=1e-9)  # the check that cannot see the typo
        worst = max(worst, np.abs(PRINTED.coriolis(q, qd) @ qd - christoffel_C(PRINTED, q, qd) @ qd).max())
    assert worst > 1e-4  # N*m: the printed eq 6 is not the C of the printed M


def test_printed_and_consistent_forms_differ_only_in_c13_c31():
    for q, qd in STATES[:200]:
        diff = PRINTED.coriolis(q, qd) - MODEL.coriolis(q, qd)
        mask = np.ones((3, 3), bool)
        mask[0, 2] = mask[2, 0] = False
        assert np.allclose(diff[mask], 0.0)
        k4 = MODEL.k[3]
        expected = -k4 * math.cos(q[1]) * math.cos(q[2]) * qd[0]
        assert diff[0, 2] == pytest.approx(expected, abs=1e-15)
        assert diff[2, 0] == pytest.approx(-expected, abs=1e-15)


def test_gravity_is_the_gradient_of_the_potential_and_bounded():
    h = 1e-6
    for q, _ in STATES[:500]:
        grad = np.array([(MODEL.potential_energy(q + h * e) - MODEL.potential_energy(q - h * e)) / (2 * h)
                         for e in np.eye(3)])
        assert np.allclose(grad, MODEL.gravity(q), atol=1e-8)
    mu3 = max(np.linalg.norm(MODEL.gravity(q)) for q, _ in STATES)
    assert 0.0 < mu3 < 0.2  # Property 3, N*m


def test_inverse_dynamics_at_rest_is_gravity_and_inverts_forward_dynamics():
    for q, qd in STATES[:500]:
        assert np.allclose(MODEL.inverse_dynamics(q, np.zeros(3), np.zeros(3)), MODEL.gravity(q), atol=1e-15)
        tau = RNG.uniform(-0.3, 0.3, 3)
        qdd = MODEL.forward_dynamics(q, qd, tau)
        assert np.allclose(MODEL.inverse_dynamics(q, qd, qdd), tau, atol=1e-12)


def _eq5_as_printed(k, q2, q3):
    """Eq 5 written as the paper prints it, independently of mass_and_bias's rewriting."""
    m11 = k[0] + k[1] * np.cos(2 * q2) + k[2] * np.cos(2 * q3) + k[3] * np.cos(q2) * np.sin(q3)
    return np.array([[m11, k[4] * np.sin(q2), 0.0],
                     [k[4] * np.sin(q2), k[5], -0.5 * k[3] * np.sin(q2 - q3)],
                     [0.0, -0.5 * k[3] * np.sin(q2 - q3), k[6]]])


def test_the_one_definition_of_m_and_h_matches_eq_5_and_the_matrix_c():
    for printed in (False, True):
        model = PhantomOmni(coriolis_form="printed" if printed else "christoffel")
        for q, qd in STATES[:300]:
            mb = mass_and_bias(MODEL.k, q[1], q[2], *qd, printed=printed)
            m11, m12, m13, m22, m23, m33 = mb[:6]
            M = np.array([[m11, m12, m13], [m12, m22, m23], [m13, m23, m33]])
            assert np.allclose(M, _eq5_as_printed(MODEL.k, q[1], q[2]), rtol=1e-12, atol=1e-15)
            h = model.coriolis(q, qd) @ np.asarray(qd) + model.gravity(q)
            assert np.allclose(mb[6:], h, rtol=1e-12, atol=1e-15)
            assert mass_matrix6(MODEL.k, q[1], q[2]) == mb[:6]
            assert bias_terms(MODEL.k, q[1], q[2], *qd, printed=printed) == mb[6:]


def test_energy_is_conserved_without_torque_or_friction():
    # dE/dt = q'^T (tau - C q' - N - M q'') + q'^T (1/2 M' q') + q'^T N = 0 for the consistent C
    for model in (MODEL,):
        for q, qd in STATES[:300]:
            qdd = model.forward_dynamics(q, qd, np.zeros(3))
            D = dM_dq(model, q)
            Mdot = np.einsum("i,ijk->jk", qd, D)
            dE = qd @ model.inertia(q) @ qdd + 0.5 * qd @ Mdot @ qd + qd @ model.gravity(q)
            assert abs(dE) < 1e-9


def test_energy_balance_cannot_see_the_printed_typo_but_the_motion_differs():
    # q'^T C q' is the same for both forms (their difference is skew), so energy checks pass
    # for the printed eq 6 too; the accelerations, however, differ.
    worst_dE, worst_acc = 0.0, 0.0
    for q, qd in STATES[:300]:
        qdd = PRINTED.forward_dynamics(q, qd, np.zeros(3))
        Mdot = np.einsum("i,ijk->jk", qd, dM_dq(PRINTED, q))
        dE = qd @ PRINTED.inertia(q) @ qdd + 0.5 * qd @ Mdot @ qd + qd @ PRINTED.gravity(q)
        worst_dE = max(worst_dE, abs(dE))
        worst_acc = max(worst_acc, np.abs(qdd - MODEL.forward_dynamics(q, qd, np.zeros(3))).max())
    assert worst_dE < 1e-9
    assert worst_acc > 1.0  # rad/s^2


def test_jacobian_is_the_derivative_of_forward_kinematics():
    h = 1e-7
    for q, _ in STATES[:300]:
        J = MODEL.jacobian(q)
        num = np.column_stack([(MODEL.forward_kinematics(q + h * e) - MODEL.forward_kinematics(q - h * e)) / (2 * h)
                               for e in np.eye(3)])
        assert np.allclose(J, num, atol=1e-8)


def test_forward_kinematics_home_and_reach():
    assert np.allclose(MODEL.forward_kinematics([0, 0, 0]), 0.0)
    # arm stretched horizontally forward: tip 2 links from the shoulder axis
    x = MODEL.forward_kinematics([0, 0, math.pi / 2])
    assert x == pytest.approx([0.0, 0.135, 0.135])


def test_constants_of_paper_and_public_copy():
    assert OmniParameters.paper().k[7] == 164.158e-3
    assert OmniParameters.public_copy().k[7] == 164.458e-3
    assert OmniParameters.paper().k[:7] == OmniParameters.public_copy().k[:7]
    with pytest.raises(ValueError):
        OmniParameters((1.0,) * 9)
    with pytest.raises(ValueError):
        PhantomOmni(coriolis_form="wrong")


def test_within_limits_applies_the_coupled_elbow_range():
    assert MODEL.within_limits([0.0, 0.5, 0.5])
    assert not MODEL.within_limits([0.0, 0.1, 1.2])   # elbow opened past q3 - q2 = 0.95
    assert not MODEL.within_limits([0.0, 1.2, 0.2])   # elbow folded past q3 - q2 = -0.81
    assert not MODEL.within_limits([1.2, 0.5, 0.5])


@settings(max_examples=300, deadline=None)
@given(st.floats(-0.98, 0.98), st.floats(0.0, 1.55), st.floats(-0.81, 2.5),
       st.tuples(*[st.floats(-10, 10)] * 3))
def test_property_forward_dynamics_is_finite_and_consistent(q1, q2, q3, qd):
    q = np.array([q1, q2, q3])
    if not MODEL.within_limits(q):
        return
    tau = np.array([0.1, -0.2, 0.05])
    qdd = MODEL.forward_dynamics(q, qd, tau)
    assert np.all(np.isfinite(qdd))
    assert np.allclose(MODEL.inertia(q) @ qdd + MODEL.coriolis(q, qd) @ np.array(qd) + MODEL.gravity(q), tau,
                       atol=1e-10)
