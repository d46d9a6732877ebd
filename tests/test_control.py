"""The control laws: eq 13/16 linearises exactly, eq 24/25 signs and the per-joint threshold."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from common.core.control import (CTCController, Gains, MasterLaw, SlaveLaw, Thresholds, computed_torque)
from common.model.dynamics import OmniParameters, PhantomOmni
from common.hal.sim.plant import SimulatedOmni

MODEL = PhantomOmni()
GAINS = Gains((400.0, 400.0, 400.0), (40.0, 40.0, 40.0))
EPS = Thresholds.degrees(3, 7, 7)

q_st = st.tuples(st.floats(-0.9, 0.9), st.floats(0.1, 1.4), st.floats(0.0, 1.4))
v_st = st.tuples(*[st.floats(-3, 3)] * 3)


@settings(max_examples=200, deadline=None)
@given(q_st, v_st, v_st)
def test_ctc_with_exact_model_gives_qdd_equal_u(q, qd, u):
    # eqs 13-15: with the hats equal to the plant, q'' = u
    if not MODEL.within_limits(q):
        return
    tau = computed_torque(MODEL, q, qd, u)
    assert np.allclose(MODEL.forward_dynamics(q, qd, tau), u, atol=1e-9)


def test_gains_and_thresholds_are_validated():
    for kp, kd in [((0, 1, 1), (1, 1, 1)), ((1, 1, 1), (1, -1, 1)), ((1, 1, math.nan), (1, 1, 1))]:
        with pytest.raises(ValueError):
            Gains(kp, kd)
    # not three numbers: refused by the check (source) or at the door by the compiled build
    with pytest.raises((ValueError, TypeError)):
        Gains((1, 1), (1, 1, 1))
    with pytest.raises(ValueError):
        Thresholds((0.1, -0.1, 0.1))
    assert Thresholds.degrees(3, 7, 7).eps == pytest.approx((math.radians(3), math.radians(7), math.radians(7)))


def test_slave_law_is_eq24_and_errors_are_master_minus_slave():
    law = SlaveLaw(MODEL, GAINS)
    qm, qmd, qmdd = (0.2, 0.5, 0.4), (0.1, -0.2, 0.3), (1.0, 2.0, -1.0)
    qs, qsd, qsdd = (0.1, 0.6, 0.3), (0.0, 0.1, 0.2), (0.5, 0.5, 0.5)
    out = law.compute(qm, qmd, qmdd, qs, qsd, qsdd)
    e = np.subtract(qm, qs)
    ed = np.subtract(qmd, qsd)
    assert np.allclose(out.e, e) and np.allclose(out.ed, ed) and np.allclose(out.edd, np.subtract(qmdd, qsdd))
    u = np.array(qmdd) + 40 * ed + 400 * e
    expected = MODEL.inertia(qs) @ u + MODEL.coriolis(qs, qsd) @ qsd + MODEL.gravity(qs)
    assert np.allclose(out.tau, expected, atol=1e-12)


def test_master_law_is_zero_below_threshold_on_every_joint():
    law = MasterLaw(MODEL, GAINS, EPS)
    es = (math.radians(2.9), math.radians(-6.9), math.radians(6.99))
    out = law.compute((0.0, 0.5, 0.5), (0.3, 0.3, 0.3), (5.0, 5.0, 5.0), es, (1.0, 1.0, 1.0), (9.0, 9.0, 9.0))
    assert out.tau == (0.0, 0.0, 0.0)
    assert out.active == (False, False, False)
    assert out.e == pytest.approx(tuple(-x for x in es))


@pytest.mark.parametrize("joint", [0, 1, 2])
def test_master_law_feeds_back_only_the_joint_past_its_threshold(joint):
    law = MasterLaw(MODEL, GAINS, EPS)
    es = [0.0, 0.0, 0.0]
    es[joint] = EPS.eps[joint] * 1.5
    qm, qmd = (0.1, 0.5, 0.6), (0.2, -0.1, 0.1)
    out = law.compute(qm, qmd, (0.0, 0.0, 0.0), tuple(es), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    for j in range(3):
        if j == joint:
            em = -np.array(es)
            full = MODEL.inertia(qm) @ (400 * em) + MODEL.coriolis(qm, qmd) @ qmd + MODEL.gravity(qm)
            assert out.tau[j] == pytest.approx(full[j], abs=1e-12)
            assert out.tau[j] != 0.0
        else:
            assert out.tau[j] == 0.0


def test_master_feedback_pulls_the_master_towards_the_blocked_slave():
    # slave stuck behind the master (e_s > 0 means theta_m > theta_s): feedback must push the master back
    law = MasterLaw(MODEL, GAINS, EPS)
    out = law.compute((0.3, 0.5, 0.5), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.2, 0.0, 0.0), (0, 0, 0), (0, 0, 0))
    assert out.tau[0] < 0.0


def test_master_law_reconstructed_slave_acceleration_option():
    law = MasterLaw(MODEL, GAINS, EPS, slave_accel="reconstructed")
    zero = MasterLaw(MODEL, GAINS, EPS)
    args = ((0.1, 0.5, 0.6), (0.0, 0.0, 0.0), (3.0, 0.0, 0.0), (0.2, 0.0, 0.0), (0, 0, 0), (1.0, 0.0, 0.0))
    d = law.compute(*args).tau[0] - zero.compute(*args).tau[0]
    assert d == pytest.approx(MODEL.inertia(args[0])[0, 0] * (3.0 - 1.0))
    with pytest.raises(ValueError):
        MasterLaw(MODEL, GAINS, EPS, slave_accel="guess")


def test_ctc_tracks_a_reference_on_the_simulated_device_with_model_error():
    plant = PhantomOmni(OmniParameters.paper().scaled([1.1, 0.9, 1.1, 0.95, 1.1, 1.05, 0.9, 1.05, 0.95, 1.05]))
    dev = SimulatedOmni(plant=plant, q0=(0.0, 0.5, 0.4), encoder_quantum=0.0)
    dev.configure()
    dev.activate()
    ctl = CTCController(MODEL, GAINS)
    dt = 1 / 1600
    worst = 0.0
    qd_est = (0.0, 0.0, 0.0)
    for i in range(1, 4800):
        t = i * dt
        q = dev.read(t).q
        w = 2 * math.pi * 0.5
        ref = (0.2 * math.sin(w * t), 0.5 + 0.2 * math.sin(w * t), 0.4 + 0.2 * math.sin(w * t))
        refd = (0.2 * w * math.cos(w * t),) * 3
        refdd = (-0.2 * w * w * math.sin(w * t),) * 3
        qd_est = tuple(dev.qd)
        dev.write(ctl.torque(q, qd_est, ref, refd, refdd), t)
        if t > 1.0:
            worst = max(worst, max(abs(a - b) for a, b in zip(ref, q)))
    assert worst < math.radians(2.0)


def test_the_laws_fused_torque_is_eq13_of_eq16s_acceleration():
    # computed_torque_pd (what the laws call every tick) against the two equations composed
    import random

    from common.core import control

    rng = random.Random(7)
    gains = Gains((400.0, 300.0, 200.0), (40.0, 30.0, 20.0))
    for form in ("christoffel", "printed"):
        model = PhantomOmni(coriolis_form=form)
        for _ in range(300):
            v = [tuple(rng.uniform(-3, 3) for _ in range(3)) for _ in range(5)]
            fused = control.computed_torque_pd(model.params.k, form == "printed", gains.kp, gains.kd, *v)
            assert fused == control.computed_torque(model, v[0], v[1], control.pd_acceleration(gains, v[2], v[3], v[4]))
