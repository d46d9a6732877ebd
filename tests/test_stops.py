"""Hard stops obey physics: the event (the clamp onto the stop and the velocity jump
together) never adds energy, kinetic plus potential, at any restitution in [0, 1].

Every stop type is thrown at many times with random poses and velocities: each joint's
lower and upper stop, the shoulder's upper stop, the elbow's relative stops (q3 - q2), and
corners where two are hit at once; with restitution 0 (the default), 1 and random ones.
The energy is measured from outside: T + V of the plant's model (PhantomOmni's
kinetic_energy and potential_energy, numpy) at the positions and velocities before and after.
"""

import random

import numpy as np
import pytest
from conftest import examples

from common.hal.sim.plant import SimulatedOmni
from common.model import kernels
from common.model.dynamics import JointLimits, OmniParameters, PhantomOmni

LIM = JointLimits()
K = OmniParameters().k
STOPS = ["q1_lower", "q1_upper", "q2_lower", "q2_upper", "elbow_lower", "elbow_upper", "corner_q2_upper_elbow_lower",
         "corner_q1_upper_elbow_upper"]


OMNI = PhantomOmni()


def ke(q, qd):
    return OMNI.kinetic_energy(q, qd)


def energy(q, qd):
    return OMNI.kinetic_energy(q, qd) + OMNI.potential_energy(q)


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
    qd = [rng.uniform(-6, 6) for _ in range(3)] if rng.random() < 0.7 else [rng.uniform(-60, 60) for _ in range(3)]
    return q, qd


@pytest.mark.slow
@pytest.mark.parametrize("kind", STOPS)
def test_an_impact_at_every_stop_type_never_adds_energy_at_any_restitution(kind):
    rng = random.Random(hash(kind) & 0xFFFF)
    hits = gains = at_rest = 0
    for n in range(20000):
        q, qd = throw(kind, rng)
        e = (0.0, 1.0, rng.uniform(0.0, 1.0))[n % 3]
        q_after, qd_after = list(q), list(qd)
        assert LIM.project(q_after, qd_after, K, e)
        assert LIM.contains(*q_after) or abs(q_after[2] - q_after[1] - LIM.elbow_upper) < 1e-12 \
            or abs(q_after[2] - q_after[1] - LIM.elbow_lower) < 1e-12
        before, after = energy(q, qd), energy(q_after, qd_after)  # the clamp and the jump together
        if OMNI.potential_energy(q_after) > before:
            # the stop's own potential is more than the device brought: no velocity can pay for
            # it; the event leaves the device at rest on the stop
            assert qd_after == [0.0, 0.0, 0.0]
            at_rest += 1
        elif after > before + 1e-12 * (abs(before) + ke(q, qd)) + 1e-15:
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
    assert at_rest < 200  # (the thrown velocities are far from rest)


def test_an_elastic_impact_keeps_the_energy_unless_the_clamp_would_add_some_and_an_inelastic_one_loses_the_normal_part():
    rng = random.Random(3)
    kept = capped = 0
    for _ in range(4000):
        q, qd = throw("q2_upper", rng)
        if qd[1] <= 0.1:
            continue
        a, b = list(q), list(qd)
        LIM.project(a, b, K, 1.0)
        # at the clamped pose the elastic jump keeps T; the event keeps the lesser of what the
        # device had and what the clamp alone would give it
        found, clamped = energy(q, qd), energy(a, qd)
        assert energy(a, b) == pytest.approx(min(found, clamped), rel=1e-9, abs=1e-15)
        kept += clamped <= found
        capped += clamped > found
        c, d = list(q), list(qd)
        LIM.project(c, d, K, 0.0)
        assert abs(d[1]) < 1e-12 and energy(c, d) <= energy(q, qd) + 1e-12 * energy(q, qd)
    assert kept > 100 and capped > 100  # both cases met


def test_restitution_1_against_a_stop_at_high_speed_no_longer_pumps_the_velocity():
    # the case of issue 27: at 40 rad/s the elbow's clamp once gave +5 mJ per hit at e = 1
    q, qd = [0.2, 0.8, 0.8 + LIM.elbow_upper + 0.016], [-1.25, -12.7, 40.9]
    a, b = list(q), list(qd)
    LIM.project(a, b, K, 1.0)
    assert energy(a, qd) > energy(q, qd) + 5e-3  # the clamp alone would add 5 mJ
    assert energy(a, b) <= energy(q, qd) + 1e-12 * energy(q, qd)  # (rounding of two sums)
    assert b[2] - b[1] < 0.0  # and it still rebounds


def _free_plant():
    # no gravity: k8..k10 = 0, so kinetic energy is the whole of it
    return PhantomOmni(params=OmniParameters().scaled([1.0] * 7 + [0.0] * 3))


@pytest.mark.slow
@pytest.mark.draws
@pytest.mark.parametrize("gravity", [False, True])
@pytest.mark.parametrize("compiled", [True, False])
def test_thrown_into_the_stops_the_simulated_device_never_gains_energy_at_a_hit(compiled, gravity):
    if compiled and kernels.plant is None:
        pytest.skip("the compiled step was not built here (no C compiler at install) or TELEOP_PURE_PYTHON is set")
    plant = PhantomOmni() if gravity else _free_plant()
    rng = np.random.default_rng(11)
    hits = 0
    worst = drift = 0.0  # the largest relative gain of a step with a hit, and of one without
    throws = examples(400 if compiled else 60)  # all of them under TELEOP_HYPOTHESIS=thorough (CI)
    for _ in range(throws):
        q0 = (rng.uniform(-0.7, 0.7), rng.uniform(0.3, 1.2), 0.0)
        q0 = (q0[0], q0[1], q0[1] + rng.uniform(-0.6, 0.7))
        d = SimulatedOmni(plant=plant, q0=q0, viscous=(0, 0, 0), coulomb=(0, 0, 0), encoder_quantum=0.0,
                          restitution=float(rng.choice([0.0, 0.5, 1.0])))
        if not compiled:
            d._compiled = None
        d.configure()
        d.activate()
        d.qd = list(rng.uniform(-8, 8, 3))
        t = 0.0
        for _ in range(1200):
            e0 = plant.kinetic_energy(d.q, d.qd) + plant.potential_energy(d.q)
            t += 1 / 1600
            d.read(t)
            # relative to the kinetic energy (the potential's zero is arbitrary)
            scale = plant.kinetic_energy(d.q, d.qd)
            gain = (plant.kinetic_energy(d.q, d.qd) + plant.potential_energy(d.q) - e0) / scale if scale > 1e-9 else 0.0
            if d.at_stop:
                hits += 1
                worst = max(worst, gain)
            else:
                drift = max(drift, gain)
    # the semi-implicit Euler step itself drifts, first order in the step (a few 1e-4 of the
    # energy at 8 rad/s): a step with a hit may show that drift (its other substep), never
    # more; the impact alone is exactly non-increasing (the test above, and the compiled
    # step equals the Python one through the stops: tests/test_sim.py)
    assert hits > 5 * throws  # (a throw meets the stops some 8-10 times in its 1200 steps)
    assert worst <= max(1.5 * drift, 1e-6), (worst, drift)


@pytest.mark.parametrize("restitution", [0.0, 0.6, 1.0])
def test_the_compiled_stop_equals_the_python_stop_bit_for_bit(restitution):
    if kernels.plant is None:
        pytest.skip("the compiled step was not built here (no C compiler at install) or TELEOP_PURE_PYTHON is set")
    rng = np.random.default_rng(int(restitution * 10) + 2)
    capped = 0
    for _ in range(40):
        q0 = (rng.uniform(-0.7, 0.7), rng.uniform(0.3, 1.2), 0.0)
        q0 = (q0[0], q0[1], q0[1] + rng.uniform(-0.6, 0.7))
        pair = []
        for compiled in (True, False):
            d = SimulatedOmni(q0=q0, restitution=restitution, encoder_quantum=0.0)
            if not compiled:
                d._compiled = None
            d.configure()
            d.activate()
            d.qd = [float(v) for v in rng.uniform(-30, 30, 3)] if compiled else list(pair[0].qd)
            pair.append(d)
        a, b = pair
        assert a.kernel == "compiled"
        for i in range(1, 400):
            tau = (0.35, -0.35, 0.35) if i % 200 < 100 else (-0.35, 0.35, -0.35)
            for d in (a, b):
                d.write(tau, i / 1600)
                d.read(i / 1600)
            assert a.q == b.q and a.qd == b.qd, i
            capped += a.at_stop
    assert capped > 100  # the pairs ended many ticks on their stops (seeded: the same count every run)
