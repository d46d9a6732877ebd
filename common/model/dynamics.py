"""Rigid-body model of the Phantom Omni (Urgan & Dasdemir 2024, eqs 1-7).

    M(q) q'' + C(q, q') q' + N(q) = tau

All quantities in SI units: rad, rad/s, rad/s^2, N*m, kg*m^2, m.

Two things differ from a literal reading of the paper; both are documented in
docs/model.md and both printed variants stay selectable:

* The printed Coriolis matrix (eq 6) has the wrong sign on the 0.5*k4*cos(q2)cos(q3)
  term of c13 and c31.  The two errors cancel in  M' - 2C, so the skew-symmetry of
  Property 2 still holds, but C q' then disagrees with the Christoffel symbols
  of the printed M.  The default (``coriolis="christoffel"``) is the form derived
  from M; ``coriolis="printed"`` reproduces eq 6 as printed.
* A public copy of the model carries k8 = 164.458e-3 instead of the paper's
  164.158e-3.  The paper's constants are the default
  (``OmniParameters.paper()``); ``OmniParameters.public_copy()`` gives the other.

Joint angles follow the OpenHaptics convention used by the paper: q1 the base
(waist), q2 the shoulder, q3 the elbow measured from the vertical, so that the
elbow's physical stop acts on q3 - q2 (see ``JointLimits``).

The hot path of the simulator and the controllers calls the scalar functions
``mass_and_bias`` (the one definition of M and C q' + N; ``omni.h`` is its C twin)
and ``solve_sym3`` (with the hard stops' impact arithmetic in ``impacts``) on plain
floats: numpy on 3-vectors costs more in call overhead than the arithmetic itself.  The
``PhantomOmni`` class wraps them with numpy arrays for users and tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Final, Sequence

from .impacts import hold_energy, impact, kinetic, potential, solve_sym3  # noqa: F401 (solve_sym3: here for users)

# numpy is imported in PhantomOmni's methods, where it is used: every command imports this
# module early, and numpy's 110 ms would come before the CLI starts its trace writer's process
if TYPE_CHECKING:
    import numpy as np

HALF_PI: Final = 0.5 * math.pi

# Link lengths of the Phantom Omni (Silva et al. 2009, "Phantom Omni haptic
# device: kinematic and manipulability", ref [23] of the paper).
LINK_1: Final = 0.135
LINK_2: Final = 0.135

CORIOLIS_FORMS: Final = ("christoffel", "printed")


@dataclass(frozen=True)
class OmniParameters:
    """The ten lumped dynamic constants of eqs 5-7 (k1..k7 in kg*m^2, k8..k10 in N*m)."""

    k: tuple[float, ...] = (
        1.798e-3, 0.864e-3, 0.486e-3, 2.766e-3, 0.308e-3,
        2.526e-3, 0.652e-3, 164.158e-3, 94.050e-3, 117.294e-3,
    )

    def __post_init__(self) -> None:
        if len(self.k) != 10:
            raise ValueError(f"OmniParameters needs 10 constants k1..k10, got {len(self.k)}")
        if not all(math.isfinite(v) for v in self.k):
            raise ValueError("OmniParameters constants must be finite")

    @classmethod
    def paper(cls) -> "OmniParameters":
        """The constants printed in the paper (its Section 2)."""
        return cls()

    @classmethod
    def public_copy(cls) -> "OmniParameters":
        """The constants of a public copy of the model, which has k8 = 164.458e-3."""
        k = list(cls().k)
        k[7] = 164.458e-3
        return cls(tuple(k))

    def with_tip_mass(self, mass: float) -> "OmniParameters":
        """The constants with a point mass ``mass`` (kg) carried rigidly at the stylus tip: a hand
        that grips it.  Its kinetic energy 1/2 m |v|^2, with v from the kinematics below,
        adds m (l1^2 + l2^2)/2, m l1^2/2, -m l2^2/2, 2 m l1 l2, 0, m l1^2, m l2^2 to k1..k7
        (m11 = m r^2 with r = l1 cos q2 + l2 sin q3, m22 = m l1^2, m33 = m l2^2,
        m23 = m l1 l2 sin(q3 - q2), m12 = 0); C follows from M (Christoffel).  Not k8..k10:
        the hand's own weight is the person's to carry, not the device's."""
        if not (math.isfinite(mass) and mass >= 0.0):
            raise ValueError(f"a tip mass must be >= 0 kg, got {mass}")
        m, a, b = mass, LINK_1, LINK_2
        add = (0.5 * m * (a * a + b * b), 0.5 * m * a * a, -0.5 * m * b * b, 2.0 * m * a * b, 0.0, m * a * a, m * b * b,
               0.0, 0.0, 0.0)
        return replace(self, k=tuple(x + y for x, y in zip(self.k, add)))

    def scaled(self, factors: Sequence[float]) -> "OmniParameters":
        """Constants multiplied one by one by ``factors`` (10 numbers): model error."""
        if len(factors) != 10:
            raise ValueError(f"scaled() needs 10 factors, got {len(factors)}")
        return replace(self, k=tuple(a * b for a, b in zip(self.k, factors)))


@dataclass(frozen=True)
class JointLimits:
    """Joint ranges of the device, in rad.

    ``lower``/``upper`` bound each joint; ``elbow_lower``/``elbow_upper`` bound
    q3 - q2, the physical elbow angle (on the device the elbow stop is relative to
    the shoulder).  Defaults: the ranges of the Phantom Omni's ROS description
    (waist +-0.98, shoulder 0..1.75, elbow -0.81..1.25 relative), narrowed where the
    published model stops being positive definite: shoulder to 1.55 and the
    relative elbow to 0.95 (docs/model.md shows the eigenvalue map).
    """

    lower: tuple[float, float, float] = (-0.98, 0.0, -0.81)
    upper: tuple[float, float, float] = (0.98, 1.55, 2.50)
    elbow_lower: float = -0.81
    elbow_upper: float = 0.95

    def contains(self, q1: float, q2: float, q3: float) -> bool:
        lo, hi = self.lower, self.upper
        if not (lo[0] <= q1 <= hi[0] and lo[1] <= q2 <= hi[1] and lo[2] <= q3 <= hi[2]):
            return False
        d = q3 - q2
        return self.elbow_lower <= d <= self.elbow_upper

    def project(self, q: list[float], qd: list[float], k: tuple[float, ...] | None = None,
                restitution: float = 0.0) -> bool:
        """A hard stop: clamp q in place onto the allowed set, then an impact in the metric of M.

        Each stop that is hit is a constraint a . q on the blocked coordinate (a joint, or the
        elbow angle q3 - q2: a = (0, -1, 1)).  The inelastic impact (``impact``) is the
        M-weighted projection: the velocity that stops every blocked coordinate moving into
        its stop and keeps the rest of the motion with the least change of kinetic energy,
        several stops at once solved together (Brogliato, Nonsmooth Mechanics, 3rd ed.,
        ch. 4-5).  With restitution e in [0, 1] the change is (1 + e) times it, which changes
        kinetic energy by -(1 - e^2)/2 Delta' M Delta <= 0 at the clamped pose.  The clamp moves
        the pose, though, and M and V with it; so the event (clamp and jump together) is held to
        the energy T + V it found: never more, at any e (below, and tests/test_stops.py).
        ``k``: the plant's constants, for M and V; without them M is taken as the identity (the
        older per-joint stop, no potential: the clamp changes no energy).
        Returns True when a stop was hit.  common/model/_plant.c has the same arithmetic.
        """
        lo, hi = self.lower, self.upper
        q1, q2, q3 = q
        if (lo[0] <= q1 <= hi[0] and lo[1] <= q2 <= hi[1] and lo[2] <= q3 <= hi[2]
                and self.elbow_lower <= q3 - q2 <= self.elbow_upper):
            return False
        # the energy the event finds: kinetic in the metric of M where the device is, plus potential
        e_before = 0.0
        if k is not None:
            e_before = kinetic(mass_and_bias(k, q2, q3, 0.0, 0.0, 0.0), qd[0], qd[1], qd[2]) + potential(k, q2, q3)
        # the active constraints: (a1, a2, a3, side) with side +1 at an upper stop, -1 at a lower
        cons = []
        for i in (0, 1):
            if q[i] < lo[i]:
                q[i] = lo[i]
                cons.append(_UNIT[i] + (-1.0,))
            elif q[i] > hi[i]:
                q[i] = hi[i]
                cons.append(_UNIT[i] + (1.0,))
        q3_lo = max(lo[2], q[1] + self.elbow_lower)
        q3_hi = min(hi[2], q[1] + self.elbow_upper)
        if q[2] < q3_lo:
            q[2] = q3_lo
            cons.append((0.0, -1.0, 1.0, -1.0) if q3_lo > lo[2] else (0.0, 0.0, 1.0, -1.0))
        elif q[2] > q3_hi:
            q[2] = q3_hi
            cons.append((0.0, -1.0, 1.0, 1.0) if q3_hi < hi[2] else (0.0, 0.0, 1.0, 1.0))
        if not cons:
            return True
        m: Sequence[float] = (1.0, 0.0, 0.0, 1.0, 0.0, 1.0) if k is None else mass_and_bias(k, q[1], q[2], 0.0, 0.0, 0.0)
        d = impact(m, cons, qd)
        hold_energy(k, m, qd, d, restitution, e_before, q[1], q[2])
        return True


_UNIT = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))


# ---------------------------------------------------------------------------
# Scalar kernels (hot path)
# ---------------------------------------------------------------------------

def mass_matrix6(k: tuple[float, ...], q2: float, q3: float) -> tuple[float, float, float, float, float, float]:
    """The six distinct entries of M (m11, m12, m13, m22, m23, m33), eq 5 (from ``mass_and_bias``)."""
    r = mass_and_bias(k, q2, q3, 0.0, 0.0, 0.0)
    return (r[0], r[1], r[2], r[3], r[4], r[5])


def coriolis_entries(k: Sequence[float], q2: float, q3: float,
                     qd1: float, qd2: float, qd3: float, printed: bool) -> tuple[float, ...]:
    """The nine entries of C row by row.  ``printed`` selects the paper's eq 6."""
    s2, c2, s3, c3 = math.sin(q2), math.cos(q2), math.sin(q3), math.cos(q3)
    s22, s33 = math.sin(2.0 * q2), math.sin(2.0 * q3)
    c23 = math.cos(q2 - q3)
    k2, k3, k4, k5 = k[1], k[2], k[3], k[4]
    a = k2 * s22 + 0.5 * k4 * s2 * s3          # -1/2 dm11/dq2
    b = -k3 * s33 + 0.5 * k4 * c2 * c3         # +1/2 dm11/dq3
    c11 = -a * qd2 + b * qd3
    c12 = -a * qd1 + k5 * c2 * qd2
    c21 = a * qd1
    c23_ = 0.5 * k4 * c23 * qd3
    c32 = -0.5 * k4 * c23 * qd2
    if printed:
        # eq 6 as printed: the k4 term of c13 and c31 carries the opposite sign
        c13 = (-k3 * s33 - 0.5 * k4 * c2 * c3) * qd1
        c31 = (k3 * s33 + 0.5 * k4 * c2 * c3) * qd1
    else:
        c13 = b * qd1
        c31 = -b * qd1
    return (c11, c12, c13, c21, 0.0, c23_, c31, c32, 0.0)


def bias_terms(k: tuple[float, ...], q2: float, q3: float,
               qd1: float, qd2: float, qd3: float, printed: bool = False) -> tuple[float, float, float]:
    """C(q, q') q' + N(q) as three floats (from ``mass_and_bias``)."""
    r = mass_and_bias(k, q2, q3, qd1, qd2, qd3, printed)
    return (r[6], r[7], r[8])


# (m11, m12, m13, m22, m23, m33, h1, h2, h3): a fixed-length tuple, which mypyc keeps unboxed
MassBias = tuple[float, float, float, float, float, float, float, float, float]


def mass_and_bias(k: tuple[float, ...], q2: float, q3: float, qd1: float, qd2: float, qd3: float,
                  printed: bool = False) -> MassBias:
    """(m11, m12, m13, m22, m23, m33, h1, h2, h3) with h = C q' + N, sharing four trig calls.

    The one definition of M and h in Python (eqs 5-7, with the Christoffel c13/c31 unless
    ``printed``): the entries of eq 5 rewritten with the double-angle and difference
    identities, and C q' expanded instead of multiplying a 3x3 matrix, because the
    simulator and both laws call it every tick.  ``omni.h`` has the same arithmetic in C.
    tests/test_dynamics.py holds it against eq 5 as printed and against
    ``coriolis_entries`` (the matrix C, needed where C itself matters: Property 2).
    """
    s2, c2, s3, c3 = math.sin(q2), math.cos(q2), math.sin(q3), math.cos(q3)
    k3, k4 = k[2], k[3]
    s22 = 2.0 * s2 * c2
    k3s33 = 2.0 * k3 * s3 * c3
    hk4 = 0.5 * k4
    hk4c2c3 = hk4 * c2 * c3
    a = k[1] * s22 + hk4 * s2 * s3
    b = -k3s33 + hk4c2c3
    b13 = -k3s33 - hk4c2c3 if printed else b
    hk4c23 = hk4 * (c2 * c3 + s2 * s3)
    m11 = k[0] + k[1] * (1.0 - 2.0 * s2 * s2) + k3 * (1.0 - 2.0 * s3 * s3) + k4 * c2 * s3
    m23 = -hk4 * (s2 * c3 - c2 * s3)
    return (m11, k[4] * s2, 0.0, k[5], m23, k[6],
            -2.0 * a * qd1 * qd2 + (b + b13) * qd1 * qd3 + k[4] * c2 * qd2 * qd2,
            a * qd1 * qd1 + hk4c23 * qd3 * qd3 + k[7] * c2 + k[9] * (q2 - HALF_PI),
            -b13 * qd1 * qd1 - hk4c23 * qd2 * qd2 + k[8] * s3)


def gravity3(k: tuple[float, ...], q2: float, q3: float) -> tuple[float, float, float]:
    """N(q), eq 7."""
    return (0.0, k[7] * math.cos(q2) + k[9] * (q2 - HALF_PI), k[8] * math.sin(q3))


def tip_position(q1: float, q2: float, q3: float) -> tuple[float, float, float]:
    """Stylus gimbal centre in the base frame (x right, y up, z towards the user), m.

    Silva et al. 2009: origin at the tip's home position (q = 0).
    """
    r = LINK_1 * math.cos(q2) + LINK_2 * math.sin(q3)
    return (-math.sin(q1) * r,
            LINK_2 - LINK_2 * math.cos(q3) + LINK_1 * math.sin(q2),
            -LINK_1 + math.cos(q1) * r)


def tip_jacobian(q1: float, q2: float, q3: float) -> tuple[float, ...]:
    """d(tip_position)/dq, 9 floats row by row."""
    s1, c1 = math.sin(q1), math.cos(q1)
    s2, c2 = math.sin(q2), math.cos(q2)
    s3, c3 = math.sin(q3), math.cos(q3)
    r = LINK_1 * c2 + LINK_2 * s3
    return (-c1 * r, s1 * LINK_1 * s2, -s1 * LINK_2 * c3,
            0.0, LINK_1 * c2, LINK_2 * s3,
            -s1 * r, -c1 * LINK_1 * s2, c1 * LINK_2 * c3)


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class PhantomOmni:
    """The Phantom Omni's dynamic model with numpy arrays in and out (SI units)."""

    params: OmniParameters = field(default_factory=OmniParameters.paper)
    coriolis_form: str = "christoffel"
    limits: JointLimits = field(default_factory=JointLimits)

    def __post_init__(self) -> None:
        if self.coriolis_form not in CORIOLIS_FORMS:
            raise ValueError(f"coriolis_form must be one of {CORIOLIS_FORMS}, got {self.coriolis_form!r}")

    @property
    def printed(self) -> bool:
        return self.coriolis_form == "printed"

    @property
    def k(self) -> tuple[float, ...]:
        return self.params.k

    @property
    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        import numpy as np
        return np.array(self.limits.lower), np.array(self.limits.upper)

    def within_limits(self, q) -> bool:
        q1, q2, q3 = (float(v) for v in q)
        return self.limits.contains(q1, q2, q3)

    def inertia(self, q) -> np.ndarray:
        import numpy as np
        m11, m12, m13, m22, m23, m33 = mass_matrix6(self.k, float(q[1]), float(q[2]))
        return np.array([[m11, m12, m13], [m12, m22, m23], [m13, m23, m33]])

    def coriolis(self, q, qd) -> np.ndarray:
        import numpy as np
        c = coriolis_entries(self.k, float(q[1]), float(q[2]),
                             float(qd[0]), float(qd[1]), float(qd[2]), self.printed)
        return np.array(c).reshape(3, 3)

    def gravity(self, q) -> np.ndarray:
        import numpy as np
        return np.array(gravity3(self.k, float(q[1]), float(q[2])))

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """q'' = M^-1 (tau - C q' - N), eq 12."""
        import numpy as np
        q2, q3 = float(q[1]), float(q[2])
        h = bias_terms(self.k, q2, q3, float(qd[0]), float(qd[1]), float(qd[2]), self.printed)
        m = mass_matrix6(self.k, q2, q3)
        return np.array(solve_sym3(*m, float(tau[0]) - h[0], float(tau[1]) - h[1], float(tau[2]) - h[2]))

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """tau = M q'' + C q' + N, eq 1."""
        import numpy as np
        return self.inertia(q) @ np.asarray(qdd, float) + self.coriolis(q, qd) @ np.asarray(qd, float) + self.gravity(q)

    def forward_kinematics(self, q) -> np.ndarray:
        import numpy as np
        return np.array(tip_position(float(q[0]), float(q[1]), float(q[2])))

    def jacobian(self, q) -> np.ndarray:
        import numpy as np
        return np.array(tip_jacobian(float(q[0]), float(q[1]), float(q[2]))).reshape(3, 3)

    def kinetic_energy(self, q, qd) -> float:
        import numpy as np
        qd = np.asarray(qd, float)
        return 0.5 * float(qd @ self.inertia(q) @ qd)

    def potential_energy(self, q) -> float:
        """V with dV/dq = N(q) (zero at q2 = pi/2, q3 = 0)."""
        k = self.k
        q2, q3 = float(q[1]), float(q[2])
        return (k[7] * (math.sin(q2) - 1.0) + 0.5 * k[9] * (q2 - HALF_PI) ** 2
                + k[8] * (1.0 - math.cos(q3)))
