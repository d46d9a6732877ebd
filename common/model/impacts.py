"""The hard stops' arithmetic: the impact in the metric of M, and the energy an event may
leave (``JointLimits.project`` in ``dynamics`` clamps the pose and calls these).

An inelastic impact is the M-weighted projection of the velocity onto the motions the
blocked constraints allow (Brogliato, Nonsmooth Mechanics, 3rd ed., ch. 4-5), several stops
at once solved together; with restitution e the change is (1 + e) times it.  The clamp moves
the pose, though, and M and V with it, so ``hold_energy`` holds the event to the energy it
found.  ``common/model/_plant.c`` has the same arithmetic in the same order (tests hold the
two equal bit for bit).
"""

from __future__ import annotations

import math
from typing import Final, Sequence

HALF_PI: Final = 0.5 * math.pi


def solve_sym3(m11: float, m12: float, m13: float, m22: float, m23: float, m33: float,
               b1: float, b2: float, b3: float) -> tuple[float, float, float]:
    """Solve M x = b for symmetric 3x3 M by the adjugate.  Raises ZeroDivisionError if singular."""
    a11 = m22 * m33 - m23 * m23
    a12 = m13 * m23 - m12 * m33
    a13 = m12 * m23 - m13 * m22
    a22 = m11 * m33 - m13 * m13
    a23 = m12 * m13 - m11 * m23
    a33 = m11 * m22 - m12 * m12
    det = m11 * a11 + m12 * a12 + m13 * a13
    inv = 1.0 / det
    return ((a11 * b1 + a12 * b2 + a13 * b3) * inv,
            (a12 * b1 + a22 * b2 + a23 * b3) * inv,
            (a13 * b1 + a23 * b2 + a33 * b3) * inv)


def _solve_small(g: list[list[float]], b: list[float]) -> list[float]:
    """g x = b for n = 1, 2, 3 by Cramer's rule (the same arithmetic as _plant.c)."""
    n = len(b)
    if n == 1:
        return [b[0] / g[0][0]]
    if n == 2:
        det = g[0][0] * g[1][1] - g[0][1] * g[1][0]
        return [(b[0] * g[1][1] - g[0][1] * b[1]) / det, (g[0][0] * b[1] - b[0] * g[1][0]) / det]

    def det3(c0, c1, c2):
        return (c0[0] * (c1[1] * c2[2] - c2[1] * c1[2]) - c1[0] * (c0[1] * c2[2] - c2[1] * c0[2])
                + c2[0] * (c0[1] * c1[2] - c1[1] * c0[2]))
    cols = [[g[0][j], g[1][j], g[2][j]] for j in range(3)]
    det = det3(*cols)
    return [det3(*[b if j == i else cols[j] for j in range(3)]) / det for i in range(3)]


# subsets of up to three constraints, smallest first: the first one whose solution is
# consistent is the solution of the impact problem (a strictly convex QP)
_SUBSETS: Final = sorted(range(1, 8), key=lambda s: (bin(s).count("1"), s))


def impact(m: Sequence[float], cons: list, v: Sequence[float]) -> tuple[float, float, float]:
    """The inelastic impact's velocity change: Delta = M^-1 sum mu_j n_j with mu >= 0, the
    least kinetic-energy change that leaves no constraint n_i . (v - Delta) > 0 (n_i = side
    times a_i), complementary (mu_i > 0 only where n_i . (v - Delta) = 0).  Solved exactly
    by trying the active sets, smallest first."""
    n = [(c[0] * c[3], c[1] * c[3], c[2] * c[3]) for c in cons]
    w = [solve_sym3(m[0], m[1], m[2], m[3], m[4], m[5], ni[0], ni[1], ni[2]) for ni in n]
    b = [ni[0] * v[0] + ni[1] * v[1] + ni[2] * v[2] for ni in n]
    if all(x <= 0.0 for x in b):
        return (0.0, 0.0, 0.0)
    cnt = len(n)
    g = [[n[i][0] * w[j][0] + n[i][1] * w[j][1] + n[i][2] * w[j][2] for j in range(cnt)] for i in range(cnt)]
    for subset in _SUBSETS:
        if subset >> cnt:
            continue
        act = [i for i in range(cnt) if subset >> i & 1]
        mu = _solve_small([[g[i][j] for j in act] for i in act], [b[i] for i in act])
        if min(mu) < 0.0:
            continue
        d = [0.0, 0.0, 0.0]
        for mj, j in zip(mu, act):
            d[0] += mj * w[j][0]
            d[1] += mj * w[j][1]
            d[2] += mj * w[j][2]
        ok = True
        for i in range(cnt):
            if i not in act and b[i] - (n[i][0] * d[0] + n[i][1] * d[1] + n[i][2] * d[2]) > 1e-12 * (1.0 + abs(b[i])):
                ok = False
                break
        if ok:
            return (d[0], d[1], d[2])
    return (0.0, 0.0, 0.0)  # not reached for independent constraints


def kinetic(m: Sequence[float], v1: float, v2: float, v3: float) -> float:
    """1/2 v' M v with M given by its six entries (m11, m12, m13, m22, m23, m33), as _plant.c."""
    return 0.5 * (v1 * (m[0] * v1 + m[1] * v2 + m[2] * v3) + v2 * (m[1] * v1 + m[3] * v2 + m[4] * v3)
                  + v3 * (m[2] * v1 + m[4] * v2 + m[5] * v3))


def potential(k: tuple[float, ...], q2: float, q3: float) -> float:
    """V(q) with dV/dq = N(q), zero at q2 = pi/2, q3 = 0 (as _plant.c)."""
    a = q2 - HALF_PI
    return k[7] * (math.sin(q2) - 1.0) + 0.5 * k[9] * a * a + k[8] * (1.0 - math.cos(q3))


def hold_energy(k: tuple[float, ...] | None, m: Sequence[float], qd: list[float], d: Sequence[float],
                restitution: float, e_before: float, q2: float, q3: float) -> None:
    """The velocity jump of an impact, in place on ``qd``: minus (1 + e) ``d`` (``impact``'s
    inelastic change, at the clamped pose q2, q3 whose M is ``m``); with the plant's constants
    ``k``, held to ``e_before``, the T + V the event found before the clamp.

    At the clamped pose the jump changes T by -(1 - e^2)/2 d'Md <= 0, but the clamp moved the
    pose: at a high speed the same velocity may hold more kinetic energy there.  The event may
    not return more than it found: the rebound is cut first (the restitution that spends
    exactly the budget), then, if the clamp alone gained, the inelastic velocity is scaled
    down.  Only a device at rest against its stop can be left with more (the stop's own
    potential, which no velocity can pay for): it is left at rest.  Without ``k`` (M taken as
    the identity, no potential) the clamp changes no energy and the jump is all.
    """
    e1 = 1.0 + restitution
    v1, v2, v3 = qd[0], qd[1], qd[2]
    qd[0] = v1 - e1 * d[0]
    qd[1] = v2 - e1 * d[1]
    qd[2] = v3 - e1 * d[2]
    if k is None:
        return
    v_cl = potential(k, q2, q3)
    p1, p2, p3 = v1 - d[0], v2 - d[1], v3 - d[2]  # the inelastic velocity
    t_in = kinetic(m, p1, p2, p3)
    budget = e_before - v_cl - t_in
    if kinetic(m, qd[0], qd[1], qd[2]) + v_cl <= e_before:
        return
    k_d = kinetic(m, d[0], d[1], d[2])
    if budget > 0.0 and k_d > 0.0:
        r = math.sqrt(budget / k_d)
        if r < restitution:
            qd[0] = p1 - r * d[0]
            qd[1] = p2 - r * d[1]
            qd[2] = p3 - r * d[2]
        return
    s = math.sqrt((e_before - v_cl) / t_in) if e_before > v_cl and t_in > 0.0 else 0.0
    if s < 1.0:
        qd[0] = s * p1
        qd[1] = s * p2
        qd[2] = s * p3
