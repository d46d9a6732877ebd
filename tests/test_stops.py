"""Hard stops obey physics: an impact in the metric of M never adds kinetic energy.

Every stop type is thrown at many times with random poses and velocities: each joint's
lower and upper stop, the shoulder's upper stop, the elbow's relative stops (q3 - q2), and
corners where two are hit at once; with restitution 0 (the default) and random ones.
"""

import random

import numpy as np
import pytest

from common.hal.sim.plant import SimulatedOmni
from common.model import kernels
from common.model.dynamics import JointLimits, OmniParameters, PhantomOmni

LIM = JointLimits()
K = OmniParameters().k
STOPS = ["q1_lower", "q1_upper", "q2_lower", "q2_upper", "elbow_lower", "elbow_upper", "corner_q2_upper_elbow_lower",
         "corner_q1_upper_elbow_upper"]


def ke(q, qd):
    return PhantomOmni().kinetic_energy(q, qd)


def throw(kind: str, rng: random.Random):
    """A pose just past the stop ``kind`` and a velocity with a part into it."""
    lo, hi = LIM.lower, LIM.upper
    q = [rng.uniform(lo[0] + 0.1, hi[0] - 0.1), rng.uniform(0.3, 1.2), 0.0]
    q[2] = q[1] + rng.uniform(LIM.elbow_lower + 0.1, LIM.elbow_upper - 0.1)
    past = rng.uniform(1e-6, 5e-3)
    if kind.startswith("q1") or kind == "corner_q1_upper_elbow_upper":
        q[0] = (hi[0] + past) if "upper" in kind.split("_")[1] else (lo[0] - past)
    if kind.startswith("q2") or kind == "corner_q2_upper_elbow_lower":
        q[1] = (hi[1] + past) if kind.startswith("q2_upper") or kind.startswith("corner_q2") else (lo[1] - past)
        q[2] = q[1] + rng.uniform(LIM.elbow_lower + 0.05, LIM.elbow_upper - 0.05) if kind.startswith("q2") else q[2]
    if "elbow_lower" in kind:
        q[2] = q[1] + LIM.elbow_lower - past
    if "elbow_upper" in kind:
        q[2] = q[1] + LIM.elbow_upper + past
    qd = [rng.uniform(-6, 6) for _ in range(3)]
    return q, qd


@pytest.mark.slow
@pytest.mark.parametrize("kind", STOPS)
def test_an_impact_at_every_stop_type_never_adds_kinetic_energy(kind):
    rng = random.Random(hash(kind) & 0xFFFF)
    hits = gains = 0
    for n in range(20000):
        q, qd = throw(kind, rng)
        e = 0.0 if n % 2 == 0 else rng.uniform(0.0, 1.0)
        q_after, qd_after = list(q), list(qd)
        assert LIM.project(q_after, qd_after, K, e)
        assert LIM.contains(*q_after) or abs(q_after[2] - q_after[1] - LIM.elbow_upper) < 1e-12 \
            or abs(q_after[2] - q_after[1] - LIM.elbow_lower) < 1e-12
        before, after = ke(q_after, qd), ke(q_after, qd_after)  # the same pose: the impact alone
        if after > before * (1 + 1e-12) + 1e-18:
            gains += 1
        if qd_after != qd:
            hits += 1
        if e > 0.0:
            continue  # (with restitution, at a corner one stop's rebound may push into the other: the next step's)
        # inelastic: each coordinate that was past its stop no longer moves into it
        q1, q2, q3 = q_after
        tol = 1e-9
        if q1 != q[0]:
            assert (qd_after[0] <= tol) if q1 == LIM.upper[0] else (qd_after[0] >= -tol)
        if q2 != q[1]:
            assert (qd_after[1] <= tol) if q2 == LIM.upper[1] else (qd_after[1] >= -tol)
        if q3 != q[2]:
            if abs(q3 - q2 - LIM.elbow_lower) < 1e-12:
                assert qd_after[2] - qd_after[1] >= -tol
            elif abs(q3 - q2 - LIM.elbow_upper) < 1e-12:
                assert qd_after[2] - qd_after[1] <= tol
    assert gains == 0
    assert hits > 5000  # about half the throws move into the stop


def test_an_elastic_single_impact_keeps_the_energy_and_an_inelastic_one_loses_the_normal_part():
    rng = random.Random(3)
    for _ in range(2000):
        q, qd = throw("q2_upper", rng)
        if qd[1] <= 0.1:
            continue
        a, b = list(q), list(qd)
        LIM.project(a, b, K, 1.0)
        assert ke(a, b) == pytest.approx(ke(a, qd), rel=1e-9)
        c, d = list(q), list(qd)
        LIM.project(c, d, K, 0.0)
        assert abs(d[1]) < 1e-12 and ke(c, d) < ke(c, qd)


def _free_plant():
    # no gravity: k8..k10 = 0, so kinetic energy is the whole of it
    return PhantomOmni(params=OmniParameters().scaled([1.0] * 7 + [0.0] * 3))


@pytest.mark.slow
@pytest.mark.parametrize("compiled", [True, False])
def test_thrown_into_the_stops_the_simulated_device_never_gains_energy_at_a_hit(compiled):
    if compiled and kernels.plant is None:
        pytest.skip("the compiled step was not built here (no C compiler at install) or TELEOP_PURE_PYTHON is set")
    plant = _free_plant()
    rng = np.random.default_rng(11)
    hits = 0
    worst = drift = 0.0  # the largest relative gain of a step with a hit, and of one without
    throws = 400 if compiled else 60
    for _ in range(throws):
        q0 = (rng.uniform(-0.7, 0.7), rng.uniform(0.3, 1.2), 0.0)
        q0 = (q0[0], q0[1], q0[1] + rng.uniform(-0.6, 0.7))
        d = SimulatedOmni(plant=plant, q0=q0, viscous=(0, 0, 0), coulomb=(0, 0, 0), encoder_quantum=0.0,
                          restitution=float(rng.choice([0.0, 0.5])))
        if not compiled:
            d._compiled = None
        d.configure()
        d.activate()
        d.qd = list(rng.uniform(-8, 8, 3))
        t = 0.0
        for _ in range(1200):
            e0 = plant.kinetic_energy(d.q, d.qd)
            t += 1 / 1600
            d.read(t)
            gain = plant.kinetic_energy(d.q, d.qd) / e0 - 1.0 if e0 > 1e-9 else 0.0
            if d.at_stop:
                hits += 1
                worst = max(worst, gain)
            else:
                drift = max(drift, gain)
    # the semi-implicit Euler step itself drifts, first order in the step (a few 1e-4 of the
    # energy at 8 rad/s): a step with a hit may show that drift (its other substep), never
    # more; the impact alone is exactly non-increasing (the test above, and the compiled
    # step equals the Python one through the stops: tests/test_sim.py)
    assert hits > (2000 if compiled else 300)
    assert worst <= max(1.5 * drift, 1e-6), (worst, drift)
