"""The joint-state estimator against quantized encoder angles."""

import math

import numpy as np
import pytest

from common.core.estimation import FiniteDifference, JointStateEstimator

QUANTUM = 4.0e-4
DT = 1 / 1600


def run(est, qfun, n, dt=DT, quantum=QUANTUM, jitter=0.0, seed=0):
    rng = np.random.default_rng(seed)
    t = 0.0
    out = []
    for _ in range(n):
        t += dt * (1 + jitter * rng.uniform(-1, 1))
        q = qfun(t)
        qq = tuple(round(x / quantum) * quantum for x in q) if quantum else q
        out.append((t,) + est.update(qq, t))
    return out


def test_constant_acceleration_is_tracked_without_steady_lag():
    a = (2.0, -1.0, 0.5)
    rows = run(JointStateEstimator(40.0), lambda t: tuple(0.5 * ai * t * t for ai in a), 3200, quantum=0.0)
    t, q, v, acc = rows[-1]
    assert q == pytest.approx(tuple(0.5 * ai * t * t for ai in a), abs=1e-9)
    assert v == pytest.approx(tuple(ai * t for ai in a), abs=1e-6)
    assert acc == pytest.approx(a, abs=1e-4)


def test_irregular_sample_times_are_handled():
    rows = run(JointStateEstimator(40.0), lambda t: (math.sin(t), 0.0, 2 * t), 3200, quantum=0.0, jitter=0.5)
    t, q, v, acc = rows[-1]
    assert v[0] == pytest.approx(math.cos(t), abs=0.02)
    assert v[2] == pytest.approx(2.0, abs=1e-6)
    assert acc[0] == pytest.approx(-math.sin(t), abs=0.2)


def test_filter_removes_the_quantization_noise_that_finite_differences_amplify():
    w = 2 * math.pi * 0.5
    f = lambda t: (0.3 * math.sin(w * t),) * 3
    true_acc = lambda t: -0.3 * w * w * math.sin(w * t)
    def acc_rms(est):
        rows = run(est, f, 8000)[1600:]
        return math.sqrt(np.mean([(r[3][0] - true_acc(r[0])) ** 2 for r in rows]))
    fd, filt = acc_rms(FiniteDifference()), acc_rms(JointStateEstimator(40.0))
    assert fd > 100.0          # rad/s^2: M q'' would be ~0.3 N*m of noise, as much as the motors give
    assert filt < 5.0
    assert fd / filt > 100.0


def test_first_sample_starts_at_rest_and_bad_bandwidth_is_refused():
    est = JointStateEstimator(30.0)
    q, v, a = est.update((0.1, 0.2, 0.3), 5.0)
    assert q == (0.1, 0.2, 0.3) and v == (0.0, 0.0, 0.0) and a == (0.0, 0.0, 0.0)
    assert est.update((0.5, 0.5, 0.5), 5.0)[0] == (0.1, 0.2, 0.3)  # same time: no update
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            JointStateEstimator(bad)


def _reference_step(x, v, a, q, dt, gains):
    """The tracking filter's correction as first written, on lists, joint by joint: the oracle."""
    alpha, beta, gamma = gains
    hdt2 = 0.5 * dt * dt
    for i in range(3):
        r = q[i] - (x[i] + dt * v[i] + hdt2 * a[i])
        x[i] += dt * v[i] + hdt2 * a[i] + alpha * r
        v[i] += dt * a[i] + beta * r
        a[i] += gamma * r
    return tuple(x), tuple(v), tuple(a)


def test_the_estimator_equals_the_list_reference_bit_for_bit_at_irregular_periods():
    """Compiled (mypyc) or not, the same arithmetic in the same order as the oracle, with the
    gains recomputed from each tick's dt (the periods here vary every tick)."""
    import random

    rng = random.Random(3)
    bw = 20.0
    est = JointStateEstimator(bw)
    omega = 2.0 * math.pi * bw
    t = 0.0
    q = (0.1, 0.2, 0.3)
    est.update(q, t)
    x, v, a = list(q), [0.0] * 3, [0.0] * 3
    for i in range(20000):
        dt = 1 / 1600 * rng.uniform(0.5, 1.5)
        t += dt
        q = (math.sin(t) + rng.uniform(-4e-4, 4e-4), 0.3 * t, rng.choice([0.0, 4e-4]))
        t_prev = est._t
        step = t - t_prev
        th = math.exp(-omega * step)
        one = 1.0 - th
        gains = (1.0 - th * th * th, 1.5 * one * one * (1.0 + th) / step, one * one * one / (step * step))
        assert est.update(q, t) == _reference_step(x, v, a, q, step, gains)  # bit for bit
