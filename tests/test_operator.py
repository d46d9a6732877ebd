"""The simulated operator feels what a hand feels, and a trace shows what it did.

Identities first (the hand's mass in the plant's inertia, the felt interaction), then the
outcome measured from a trace alone: the felt torque recomputed from the trace's own
columns, the operator's holds against what it perceived a reaction time earlier, the same
operator under two schemes (docs/operator.md).
"""

import random

import numpy as np
import pytest

from common.experiments.trace import OPERATOR_COLUMNS, TRACE_COLUMNS
from common.hal.sim.environment import HAND_MASS_KG, HandImpedance, Operator
from common.hal.sim.motion import ReferenceMotion
from common.model.dynamics import OmniParameters, PhantomOmni, gravity3, tip_jacobian


def test_a_hand_at_the_tip_adds_half_its_mass_times_the_tip_speed_squared_to_the_kinetic_energy():
    rng = random.Random(7)
    bare = PhantomOmni()
    held = PhantomOmni(params=OmniParameters().with_tip_mass(HAND_MASS_KG))
    for _ in range(500):
        q = [rng.uniform(-0.9, 0.9), rng.uniform(0.0, 1.5), rng.uniform(-0.5, 2.0)]
        v = [rng.uniform(-5, 5) for _ in range(3)]
        J = np.array(tip_jacobian(*q)).reshape(3, 3)
        tip = J @ np.array(v)
        gained = held.kinetic_energy(q, v) - bare.kinetic_energy(q, v)
        assert gained == pytest.approx(0.5 * HAND_MASS_KG * float(tip @ tip), rel=1e-9, abs=1e-15)
        assert (held.gravity(q) == bare.gravity(q)).all()  # the hand's weight is the person's


def _hand(support=1.0):
    motion = ReferenceMotion([[0.0, 0.0, 0.5, 0.4]], [])
    return Operator(motion, HandImpedance(gravity_support=support), OmniParameters())


def test_the_felt_torque_is_what_the_device_applies_beyond_what_holds_the_stylus_weight():
    k = OmniParameters().k
    rng = random.Random(3)
    for support in (1.0, 0.5):
        hand = _hand(support)
        for _ in range(200):
            q = [rng.uniform(-0.9, 0.9), rng.uniform(0.0, 1.5), rng.uniform(-0.5, 2.0)]
            n = gravity3(k, q[1], q[2])
            extra = tuple(rng.uniform(-0.1, 0.1) for _ in range(3))
            # the device carries the weight (w = 0): what it applies beyond N is felt, under any scheme
            felt = hand.interaction(tuple(a + b for a, b in zip(n, extra)), q, 0.0, 0.0)
            assert felt == pytest.approx(extra, abs=1e-15)
            # the device applies nothing and the hand carries its share: the unsupported rest pulls
            felt = hand.interaction((0.0, 0.0, 0.0), q, 1.0, 1.0)
            assert felt == pytest.approx((0.0, -(1 - support) * n[1], -(1 - support) * n[2]), abs=1e-15)


def _run(scheme, scenario="config/scenarios/wall.yaml", delay_ms=0.0):
    from common.experiments.virtual import run_virtual
    from common.settings import load_scenario, load_side_config
    m = load_side_config("config/master.yaml", "master", scheme=scheme)
    s = load_side_config("config/slave.yaml", "slave", scheme=scheme)
    sc = load_scenario(scenario)
    res = run_virtual(sc, m, s, delay_ms=delay_ms)
    return sc, {c: res.trace[:, i] for i, c in enumerate(TRACE_COLUMNS)}


def _felt_from_the_trace(tr, sc):
    """The interaction the hand felt, recomputed from the trace alone: its weight support w
    follows whether the master applied torque (first order, adapt_s), felt = tau_h - (1 - s w) N(q_m)."""
    k = OmniParameters().scaled(sc.model_error.k_scale).k
    sup, adapt = sc.hand.gravity_support, sc.reactive.adapt_s
    t, n = tr["t"], len(tr["t"])
    w = np.ones(3)
    out = np.zeros((n, 3))
    for i in range(n):
        q = (tr["q_m1"][i], tr["q_m2"][i], tr["q_m3"][i])
        tau = np.array([tr["tau_h1"][i], tr["tau_h2"][i], tr["tau_h3"][i]])
        g = np.array(gravity3(k, q[1], q[2]))
        out[i] = tau - (1.0 - sup * w) * g
        a = min(1.0, (t[i] - t[i - 1]) / adapt) if i else 0.0
        w += (np.where(np.abs(tau) > 0.0, 0.0, 1.0) - w) * a
    return out


@pytest.mark.slow
@pytest.mark.parametrize("scheme", ["paper", "tdpa"])
def test_a_trace_holds_what_the_operator_felt_and_did(scheme):
    sc, tr = _run(scheme)
    felt = np.column_stack([tr[f"felt_op{j}"] for j in (1, 2, 3)])
    assert np.abs(felt - _felt_from_the_trace(tr, sc)).max() < 1e-9
    # it holds only when what it felt a reaction time earlier passed the hold level
    state, t = tr["op_state"], tr["t"]
    holds = np.flatnonzero((state[1:] == 1) & (state[:-1] == 0)) + 1
    assert len(holds) >= 3  # the wall is met three times
    level = np.abs(felt).max(axis=1)
    for i in holds:
        seen = np.searchsorted(t, t[i] - sc.reactive.reaction_s, side="right") - 1
        assert level[seen] > sc.reactive.hold_level
    # the hand's torque is the master's environment: nonzero, bounded by its impedance
    hand = np.column_stack([tr[f"tau_op{j}"] for j in (1, 2, 3)])
    assert 0.0 < np.abs(hand).max() < 0.35
    assert set(OPERATOR_COLUMNS) == set(TRACE_COLUMNS[-8:])


def _contact_time(tr):
    c = tr["contact"] > 0.5
    return float(c.sum()) * float(tr["t"][1] - tr["t"][0])


@pytest.mark.slow
def test_the_same_operator_under_tdpa_touches_the_wall_about_as_long_as_under_the_paper_scheme():
    # at zero delay a passivity layer should barely act: the operator is the same person under both
    _, paper = _run("paper")
    _, tdpa = _run("tdpa")
    a, b = _contact_time(paper), _contact_time(tdpa)
    assert a > 3.0
    assert abs(b - a) <= 0.15 * a, (a, b)
    for tr in (paper, tdpa):  # never stuck withdrawn, as an operator who felt the weight as resistance was
        assert np.mean(tr["op_state"] == 2) < 0.25
