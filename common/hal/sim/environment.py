"""What pushes on a simulated device: obstacles on the slave, the operator's hand on the master.

Each is an ``Environment``: ``torque(t, q, qd)`` on the joints, evaluated by the plant at
every physics step (obstacles) or once per control tick (the hand), with ``t`` the
scenario's clock.  Obstacles are fixed in space, so contact times follow the motion.
"""

from __future__ import annotations

import math
import struct
from array import array
from dataclasses import dataclass
from typing import Any, Final, Protocol, Sequence

from ...model import kernels
from ...model.dynamics import LINK_1, LINK_2, OmniParameters, gravity3, tip_jacobian
from .motion import ReferenceMotion

Vec3 = tuple[float, float, float]
_plant: Any = kernels.plant  # the module, or None where it was not built
TABLE_BLOCK: Final = 2048  # samples of the operator's script evaluated at a time
_hand_torque: Final[Any] = _plant.hand_torque if _plant is not None else None  # bound once (no lookup per call)


class Environment(Protocol):
    """Something that pushes on the device's joints."""

    def torque(self, t: float, q: list[float], qd: list[float]) -> Vec3: ...

    in_contact: bool
    contact_mask: int


# ---------------------------------------------------------------------------
# Slave environment: obstacles
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class JointWall:
    """A unilateral spring-damper stop in joint space at ``position`` (rad).

    ``side`` = "upper" blocks q > position, "lower" blocks q < position.
    """

    joint: int
    position: float
    side: str = "upper"
    stiffness: float = 3.0   # N*m/rad
    damping: float = 0.01    # N*m*s/rad

    def torque_on(self, q: Sequence[float], qd: Sequence[float], out: list[float]) -> bool:
        j = self.joint
        if self.side == "upper":
            pen = q[j] - self.position
            if pen <= 0.0:
                return False
            f = self.stiffness * pen + self.damping * qd[j]
            if f > 0.0:
                out[j] -= f
        else:
            pen = self.position - q[j]
            if pen <= 0.0:
                return False
            f = self.stiffness * pen - self.damping * qd[j]
            if f > 0.0:
                out[j] += f
        return True


@dataclass(frozen=True)
class Sponge:
    """A soft surface in Cartesian space: the half-space behind a plane.

    ``point`` lies on the surface, ``normal`` points out of the sponge (unit
    vector, base frame of ``tip_position``).  Penetration d gives a normal force
    k d - b v_n (never pulling) and a tangential viscous drag ``friction`` * v_t
    while touching, so it can be touched perpendicular and slid along (parallel).
    """

    point: Vec3
    normal: Vec3
    stiffness: float = 300.0  # N/m
    damping: float = 2.0      # N*s/m
    friction: float = 1.0     # N*s/m

    def torque_on(self, q: Sequence[float], qd: Sequence[float], out: list[float]) -> bool:
        q1, q2, q3 = q
        # tip_position, written out: this test runs at every physics step
        r = LINK_1 * math.cos(q2) + LINK_2 * math.sin(q3)
        x0 = -math.sin(q1) * r
        x1 = LINK_2 - LINK_2 * math.cos(q3) + LINK_1 * math.sin(q2)
        x2 = -LINK_1 + math.cos(q1) * r
        n0, n1, n2 = self.normal
        p = self.point
        depth = -((x0 - p[0]) * n0 + (x1 - p[1]) * n1 + (x2 - p[2]) * n2)
        if depth <= 0.0:
            return False
        J = tip_jacobian(q[0], q[1], q[2])
        v0 = J[0] * qd[0] + J[1] * qd[1] + J[2] * qd[2]
        v1 = J[3] * qd[0] + J[4] * qd[1] + J[5] * qd[2]
        v2 = J[6] * qd[0] + J[7] * qd[1] + J[8] * qd[2]
        vn = v0 * n0 + v1 * n1 + v2 * n2
        fn = self.stiffness * depth - self.damping * vn
        if fn < 0.0:
            fn = 0.0
        mu = self.friction
        f0 = fn * n0 - mu * (v0 - vn * n0)
        f1 = fn * n1 - mu * (v1 - vn * n1)
        f2 = fn * n2 - mu * (v2 - vn * n2)
        out[0] += J[0] * f0 + J[3] * f1 + J[6] * f2
        out[1] += J[1] * f0 + J[4] * f1 + J[7] * f2
        out[2] += J[2] * f0 + J[5] * f1 + J[8] * f2
        return True


class Obstacles:
    """The slave's surroundings; fixed in space, so contact times follow the motion."""

    def __init__(self, items: Sequence[JointWall | Sponge] = ()) -> None:
        self.items = tuple(items)
        self.in_contact = False
        self.contact_mask = 0
        """Bit i set while obstacle i (scenario order) is touched."""

    def torque(self, t: float, q: list[float], qd: list[float]) -> Vec3:
        out = [0.0, 0.0, 0.0]
        mask = 0
        for i, item in enumerate(self.items):
            if item.torque_on(q, qd, out):
                mask |= 1 << i
        self.contact_mask = mask
        self.in_contact = mask != 0
        return (out[0], out[1], out[2])


def describe(items) -> list[dict]:
    """Obstacles as the plain dicts of ``GroundTruth.scene()`` (for a 3D view)."""
    out = []
    for item in items:
        if isinstance(item, Sponge):
            out.append({"type": "sponge", "point": list(item.point), "normal": list(item.normal),
                        "stiffness": item.stiffness})
        elif isinstance(item, JointWall):
            out.append({"type": "joint_wall", "joint": item.joint + 1, "position": item.position, "side": item.side})
    return out


# ---------------------------------------------------------------------------
# Master environment: the operator's hand
# ---------------------------------------------------------------------------

HAND_MASS_KG: Final = 0.55
"""The arm's apparent mass at the hand, kg: a mass-damper-spring fit of postural arm dynamics
at a haptic device's handle gave M = 0.554 kg, B = 6.45 N*s/m, K = 135 N/m (one trial of one
participant: van Beek, Bergmann Tiest, Mugge and Kappers, "Haptic perception of force magnitude
and its relation to postural arm dynamics in 3D", Sci. Rep. 5, 18004, 2015, Fig. 3).  Its
B and K are those of the hand below (3.3 N*s/m, 220 N/m at the 0.135 m links)."""

# the interaction's codes in a trace's op_state column
PUSH_CODE: Final = 0
HOLD_CODE: Final = 1
WITHDRAWN_CODE: Final = 2
SCRIPTED_CODE: Final = 3


@dataclass(frozen=True)
class HandImpedance:
    """The operator's hand: a mass gripping the stylus, and a stiffness and damping around
    where the person means it to be (joint space).

    Stiffness and damping from human arm endpoint stiffness of a few hundred N/m and damping
    of a few N*s/m, mapped to joint space through the 0.135 m links; the mass (``HAND_MASS_KG``)
    moves with the stylus tip, so it is added to the master plant's inertia
    (``OmniParameters.with_tip_mass``): a mass-spring-damper hand, Z_h = m s + b + k/s, the
    form of Hogan's and of Hashtrudi-Zaad and Salcudean's operator models.
    """

    stiffness: Vec3 = (4.0, 4.0, 4.0)       # N*m/rad
    damping: Vec3 = (0.06, 0.06, 0.04)      # N*m*s/rad
    gravity_support: float = 1.0             # fraction of the stylus weight the hand carries
    mass: float = HAND_MASS_KG               # kg at the stylus tip


class Operator:
    """A simulated operator: drags the master along a scripted motion through a hand impedance.

    The hand feels the device's torque (it is simply another torque on the
    joints), so feedback deflects the master away from the script, as it
    deflects a real hand.
    """

    in_contact = False
    contact_mask = 0
    reactive = False
    """A scripted operator feels nothing it acts on (``operator.ReactiveOperator`` does)."""

    def __init__(self, motion: ReferenceMotion, hand: HandImpedance, plant_params: OmniParameters,
                 resample_s: float = 1.0 / 1600.0, duration_s: float | None = None) -> None:
        self.motion = motion
        self.hand = hand
        self._k = plant_params.k
        k = self._k
        self._consts = (*hand.stiffness, *hand.damping, hand.gravity_support, k[7], k[8], k[9])
        # When the duration is known the script's samples are computed up front,
        # vectorised, instead of evaluating the motion at every tick: a flat float64
        # array (q1 q2 q3 qd1 qd2 qd3 per sample), which the garbage collector never walks.
        self.resample_s = resample_s
        self._table: array | None = None
        self._samples = 0
        if duration_s is not None:
            import numpy as np
            n = int(duration_s / resample_s) + 2
            self._table = array("d", bytes(48 * n))
            rows = np.frombuffer(self._table, dtype=float).reshape(n, 6)  # the array's own memory
            # in blocks: numpy's temporaries for the whole span (0.6 MB each, some 60 of them)
            # are new memory in a fresh process, page by page; a block's stay in the cache and
            # the heap (the same values, element by element; docs/performance.md, session 9)
            for a in range(0, n, TABLE_BLOCK):
                b = min(n, a + TABLE_BLOCK)
                qs, qds = motion.evaluate_many(np.arange(a, b, dtype=float) * resample_s)
                rows[a:b, :3] = qs
                rows[a:b, 3:] = qds
            del rows  # (the array stays resizable)
            self._samples = n
        self._t_ref = -math.inf
        self._held: Vec3 = (0.0, 0.0, 0.0)
        self._spec = struct.pack("10d", *self._consts) if _plant is not None else None

    def feel(self, tau: Vec3, t: float, q: list[float]) -> None:
        """The torque the device applies at ``t`` with the stylus at ``q``: a scripted operator
        ignores it."""

    def interaction(self, tau: Vec3, q: list[float], w2: float, w3: float) -> Vec3:
        """What the hand feels of the stylus: the device's torque ``tau`` beyond what holds the
        stylus's weight.  The weight N(q) (the plant's own) is held by the hand's share
        (gravity_support times w, the fraction it carries on that joint) and by the device:
        the rest of it, (1 - support w) N, is the device's to carry; what it applies beyond that
        is felt.  On a joint where the device applies nothing and the hand carries the whole
        weight, nothing is felt; where the device carries it (eq 25's N̂ past the threshold,
        tdpa, wave, ``gravity_compensation: always``) what is felt is the device's torque less
        the weight, N̂ - N (model error) included.  The same rule under every scheme."""
        _, g2, g3 = gravity3(self._k, q[1], q[2])
        s = self._consts[6]
        return (tau[0], tau[1] - (1.0 - s * w2) * g2, tau[2] - (1.0 - s * w3) * g3)

    def audit(self, tau: Vec3, q: list[float]) -> tuple[float, float, float, float, float]:
        """(felt1, felt2, felt3, state code, script clock) for a trace: the scripted hand carries
        its share of the weight always (w = 1), is always on its script (SCRIPTED_CODE)."""
        f = self.interaction(tau, q, 1.0, 1.0)
        return (f[0], f[1], f[2], float(SCRIPTED_CODE), self._t_ref if self._t_ref > -math.inf else 0.0)

    def torque(self, t: float, q: list[float], qd: list[float]) -> Vec3:
        # The hand is sampled, not continuous: its torque is recomputed once per
        # resample_s (the control period by default) and held in between.  Human
        # neuromuscular bandwidth is below 10 Hz; holding for 0.6 ms changes
        # nothing physical and halves the cost of the master's physics steps.
        if 0.0 <= t - self._t_ref < self.resample_s - 1e-12:
            return self._held
        i = int(t / self.resample_s + 1e-9)
        tab = self._table
        self._t_ref = t
        if tab is not None and 0 <= i < self._samples:
            j = 6 * i
            dt = t - i * self.resample_s
            if self._spec is not None:  # the arithmetic below, compiled (common/_plant.c)
                self._held = _hand_torque(self._spec, tab, j, dt, q, qd)
                return self._held
            r1, r2, r3, rd1, rd2, rd3 = tab[j], tab[j + 1], tab[j + 2], tab[j + 3], tab[j + 4], tab[j + 5]
        else:
            (r1, r2, r3), (rd1, rd2, rd3), _ = self.motion.evaluate(t)
            dt = 0.0
        K1, K2, K3, B1, B2, B3, s = self._consts[:7]
        # the hand carries the stylus's weight: N(q) of the plant (n1 = 0)
        _, g2, g3 = gravity3(self._k, q[1], q[2])
        self._held = (K1 * (r1 + rd1 * dt - q[0]) + B1 * (rd1 - qd[0]),
                      K2 * (r2 + rd2 * dt - q[1]) + B2 * (rd2 - qd[1]) + s * g2,
                      K3 * (r3 + rd3 * dt - q[2]) + B3 * (rd3 - qd[2]) + s * g3)
        return self._held


