"""Simulated Phantom Omni: rigid-body dynamics, friction, stops, encoders, environment.

The plant integrates q'' = M^-1 (tau + tau_env - tau_friction - C q' - N) with
its *own* model (``plant``), normally the paper's model with parameter error,
separate from the controller's model.  Integration is semi-implicit
(symplectic) Euler at a fixed internal step of 1/(rate * substeps) s, advanced
by the caller's clock: ``read(now)`` first integrates every whole internal step
between the previous call and ``now`` with the torque last written (zero-order
hold, as a DAC does).

What makes it behave like the device rather than echo commands:
* joint ranges are inelastic hard stops (``JointLimits.project``);
* commanded torque is saturated to the motor limits;
* viscous and Coulomb friction (Coulomb regularised by tanh over a small
  velocity band, so the step stays stable);
* angles are read through encoders quantized to ``encoder_quantum`` rad;
* an environment adds torque: obstacles on the slave, the operator's hand on
  the master.
"""

from __future__ import annotations

import math
import os
import struct
from array import array
from dataclasses import dataclass
from typing import Protocol, Sequence

from .dynamics import (HALF_PI, LINK_1, LINK_2, JointLimits, OmniParameters, PhantomOmni, tip_jacobian)
from .hal import Device, DeviceError, JointReading, Lifecycle, Status
from .messages import new as _new
from .motion import ReferenceMotion

Vec3 = tuple[float, float, float]

# Encoder resolution: the Omni's nominal position resolution is about 0.055 mm
# at the stylus (> 450 dpi); over the 0.135 m links that is ~4e-4 rad per count.
DEFAULT_ENCODER_QUANTUM = 4.0e-4
# Torque limit per joint, N*m.  The Omni exerts at most 3.3 N at the stylus;
# through 0.135 m links that is ~0.45 N*m; we keep a margin below it.
DEFAULT_TORQUE_LIMIT: Vec3 = (0.35, 0.35, 0.35)


class Environment(Protocol):
    """Something that pushes on the device's joints."""

    def torque(self, t: float, q: Sequence[float], qd: Sequence[float]) -> Vec3: ...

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

    def torque(self, t: float, q: Sequence[float], qd: Sequence[float]) -> Vec3:
        out = [0.0, 0.0, 0.0]
        mask = 0
        for i, item in enumerate(self.items):
            if item.torque_on(q, qd, out):
                mask |= 1 << i
        self.contact_mask = mask
        self.in_contact = mask != 0
        return (out[0], out[1], out[2])


# ---------------------------------------------------------------------------
# Master environment: the operator's hand
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class HandImpedance:
    """Joint-space stiffness and damping of the operator's grip.

    Defaults from human arm endpoint stiffness of a few hundred N/m and damping
    of a few N*s/m, mapped to joint space through the 0.135 m links.
    """

    stiffness: Vec3 = (4.0, 4.0, 4.0)       # N*m/rad
    damping: Vec3 = (0.06, 0.06, 0.04)      # N*m*s/rad
    gravity_support: float = 1.0             # fraction of the stylus weight the hand carries


class Operator:
    """A simulated operator: drags the master along a scripted motion through a hand impedance.

    The hand feels the device's torque (it is simply another torque on the
    joints), so feedback deflects the master away from the script, as it
    deflects a real hand.
    """

    in_contact = False
    contact_mask = 0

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
            qs, qds = motion.evaluate_many(np.arange(n, dtype=float) * resample_s)
            self._table = array("d", np.hstack((qs, qds)).tobytes())
            self._samples = n
        self._t_ref = -math.inf
        self._held: Vec3 = (0.0, 0.0, 0.0)
        self._spec = (struct.pack("10d", *self._consts)
                      if _plant is not None and not os.environ.get("TELEOP_PURE_PYTHON") else None)

    def torque(self, t: float, q: Sequence[float], qd: Sequence[float]) -> Vec3:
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
                self._held = _plant.hand_torque(self._spec, tab, j, dt, q, qd)
                return self._held
            r1, r2, r3, rd1, rd2, rd3 = tab[j], tab[j + 1], tab[j + 2], tab[j + 3], tab[j + 4], tab[j + 5]
        else:
            (r1, r2, r3), (rd1, rd2, rd3), _ = self.motion.evaluate(t)
            dt = 0.0
        K1, K2, K3, B1, B2, B3, s, k8, k9, k10 = self._consts
        q2 = q[1]
        # the hand carries the stylus's weight: N(q) of the plant (n1 = 0)
        g2 = k8 * math.cos(q2) + k10 * (q2 - HALF_PI)
        g3 = k9 * math.sin(q[2])
        self._held = (K1 * (r1 + rd1 * dt - q[0]) + B1 * (rd1 - qd[0]),
                      K2 * (r2 + rd2 * dt - q2) + B2 * (rd2 - qd[1]) + s * g2,
                      K3 * (r3 + rd3 * dt - q[2]) + B3 * (rd3 - qd[2]) + s * g3)
        return self._held


# ---------------------------------------------------------------------------
# The device
# ---------------------------------------------------------------------------

try:  # the optional compiled step (setup.py builds it where a C compiler is available)
    from . import _plant
except ImportError:  # pragma: no cover - exercised on machines without a compiler
    _plant = None

_ZERO = (0.0, 0.0, 0.0)
_MAX_OBST, _HEAD, _OBST = 16, 27, 13


def _compiled_params(dev: "SimulatedOmni") -> bytes | None:
    """The flat float64 parameter buffer of common/_plant.c, or None to run the Python step."""
    env = dev.environment
    if _plant is None or os.environ.get("TELEOP_PURE_PYTHON"):
        return None
    if not (env is None or type(env) is Obstacles or type(env) is Operator):
        return None  # another environment: only the Python step knows how to call it
    items = env.items if type(env) is Obstacles else ()
    if len(items) > _MAX_OBST:
        return None
    lim = dev.limits
    head = (list(dev._k) + list(dev.viscous) + list(dev.coulomb) + [1.0 / dev.coulomb_velocity]
            + list(lim.lower) + list(lim.upper) + [lim.elbow_lower, lim.elbow_upper, float(dev._printed),
                                                    float(len(items))])
    body: list[float] = []
    for it in items:
        if isinstance(it, JointWall):
            body += [0.0, float(it.joint), float(it.side == "upper"), it.position, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                     it.stiffness, it.damping, 0.0]
        else:
            body += [1.0, 0.0, 0.0, 0.0, *it.point, *it.normal, it.stiffness, it.damping, it.friction]
    body += [0.0] * (_OBST * (_MAX_OBST - len(items)))
    assert len(head) == _HEAD
    return struct.pack(f"{_HEAD + _OBST * _MAX_OBST}d", *head, *body)


class SimulatedOmni(Device):
    """HAL backend: a simulated Phantom Omni (see module docstring)."""

    name = "simulated"

    def __init__(self, plant: PhantomOmni | None = None, q0: Sequence[float] = (0.0, 0.3, 0.3),
                 rate_hz: float = 1600.0, substeps: int = 2,
                 encoder_quantum: float = DEFAULT_ENCODER_QUANTUM,
                 viscous: Sequence[float] = (2e-4, 2e-4, 2e-4),
                 coulomb: Sequence[float] = (3e-3, 3e-3, 3e-3),
                 coulomb_velocity: float = 5e-3,
                 torque_limit: Sequence[float] = DEFAULT_TORQUE_LIMIT,
                 environment: Environment | None = None,
                 t0: float = 0.0) -> None:
        super().__init__(tuple(torque_limit))  # type: ignore[arg-type]
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise DeviceError(f"rate_hz must be positive, got {rate_hz}")
        if int(substeps) != substeps or substeps < 1:
            raise DeviceError(f"substeps must be a positive integer, got {substeps}")
        if not (encoder_quantum >= 0.0):
            raise DeviceError(f"encoder_quantum must be >= 0, got {encoder_quantum}")
        self.plant = plant or PhantomOmni()
        self.limits: JointLimits = self.plant.limits
        self.h = 1.0 / (rate_hz * substeps)
        self.quantum = float(encoder_quantum)
        self.viscous = tuple(float(v) for v in viscous)
        self.coulomb = tuple(float(v) for v in coulomb)
        self.coulomb_velocity = float(coulomb_velocity)
        self.environment = environment
        q = [float(v) for v in q0]
        if not self.limits.contains(*q):
            raise DeviceError(f"initial position {q} is outside the joint limits")
        self.q = q
        self.qd = [0.0, 0.0, 0.0]
        self.t = float(t0)
        self._tau: Vec3 = (0.0, 0.0, 0.0)
        self.applied: Vec3 = (0.0, 0.0, 0.0)
        self.env_torque: Vec3 = (0.0, 0.0, 0.0)
        self.in_contact = False
        self.contact_mask = 0
        self.at_stop = False
        self._printed = self.plant.printed
        self._k = self.plant.params.k
        self.t_origin = float(t0)
        """The environment's clock runs from here (a scenario's time zero)."""
        self.substeps = int(substeps)
        self._hand = environment if type(environment) is Operator else None
        self._compiled = _compiled_params(self)
        self.kernel = "compiled" if self._compiled is not None else "python"
        """Which physics step runs: the C one of common/_plant.c when it was built, else Python."""

    # -- lifecycle hooks ---------------------------------------------------------
    def _on_deactivate(self) -> None:
        self._tau = (0.0, 0.0, 0.0)

    def _on_shutdown(self) -> None:
        self._tau = (0.0, 0.0, 0.0)

    # -- physics -----------------------------------------------------------------
    def _step(self) -> None:
        self._integrate(1)

    def advance(self, now: float) -> None:
        n = int((now - self.t) / self.h + 1e-6)
        if n > 0:
            if self._compiled is not None:
                self._integrate_compiled(n)
            else:
                self._integrate(n)

    def _integrate_compiled(self, n: int) -> Vec3:
        """``_integrate`` in C (common/_plant.c): same steps, same arithmetic, same clock.

        Returns the encoders' reading after the steps (``n`` may be 0: the reading only).
        """
        params = self._compiled
        if n <= 0:
            return _plant.integrate(params, self.q, self.qd, 0, self.h, self._tau, _ZERO, self.t, self.quantum)[6]
        hand = self._hand
        if hand is not None:
            # the hand is sampled once per control tick, exactly as in the Python step
            substeps = self.substeps
            while True:  # normally once: n is substeps at the control rate
                chunk = n if n < substeps else substeps
                ext = hand.torque(self.t - self.t_origin, self.q, self.qd)
                out = _plant.integrate(params, self.q, self.qd, chunk, self.h, self._tau, ext, self.t, self.quantum)
                self.t = out[0]
                n -= chunk
                if n <= 0:
                    break
            self.env_torque = ext
            self.at_stop = out[2] != 0
            return out[6]
        t, mask, stop, e1, e2, e3, meas = _plant.integrate(params, self.q, self.qd, n, self.h, self._tau, _ZERO,
                                                           self.t, self.quantum)
        self.t = t
        self.at_stop = stop != 0
        env = self.environment
        if env is not None:
            self.env_torque = (e1, e2, e3)
            self.contact_mask = env.contact_mask = mask
            self.in_contact = env.in_contact = mask != 0
        return meas

    def _integrate(self, n: int) -> None:
        # n semi-implicit Euler steps.  M, C q' + N and the 3x3 solve are written
        # out here (the same arithmetic as dynamics.mass_and_bias and solve_sym3,
        # which a test holds equal), and everything constant over a control tick
        # is loaded once, because this runs substeps x 1600 times a second per
        # device and dominates the cost of a virtual-time run.
        h = self.h
        q, qd = self.q, self.qd
        k0, k1, k2, k3, k4, k5, k6, k7, k8, k9 = self._k
        hk4 = 0.5 * k3
        env = self.environment
        tau1, tau2, tau3 = self._tau
        v1, v2, v3 = self.viscous
        f1, f2, f3 = self.coulomb
        inv_vb = 1.0 / self.coulomb_velocity
        printed = self._printed
        lim = self.limits
        lo1, lo2, lo3 = lim.lower
        hi1, hi2, hi3 = lim.upper
        elo, ehi = lim.elbow_lower, lim.elbow_upper
        sin, cos, tanh = math.sin, math.cos, math.tanh
        e1 = e2 = e3 = 0.0
        t = self.t
        t_origin = self.t_origin
        at_stop = False
        for _ in range(n):
            if env is not None:
                e1, e2, e3 = env.torque(t - t_origin, q, qd)
            qd1, qd2, qd3 = qd
            q1, q2, q3 = q
            s2, c2, s3, c3 = sin(q2), cos(q2), sin(q3), cos(q3)
            k3s33 = 2.0 * k2 * s3 * c3
            hk4c2c3 = hk4 * c2 * c3
            a = 2.0 * k1 * s2 * c2 + hk4 * s2 * s3
            b = -k3s33 + hk4c2c3
            b13 = -k3s33 - hk4c2c3 if printed else b
            hk4c23 = hk4 * (c2 * c3 + s2 * s3)
            m11 = k0 + k1 * (1.0 - 2.0 * s2 * s2) + k2 * (1.0 - 2.0 * s3 * s3) + k3 * c2 * s3
            m12 = k4 * s2
            m23 = -hk4 * (s2 * c3 - c2 * s3)
            r1 = (tau1 + e1 + 2.0 * a * qd1 * qd2 - (b + b13) * qd1 * qd3 - k4 * c2 * qd2 * qd2
                  - v1 * qd1 - f1 * tanh(qd1 * inv_vb))
            r2 = (tau2 + e2 - a * qd1 * qd1 - hk4c23 * qd3 * qd3 - k7 * c2 - k9 * (q2 - HALF_PI)
                  - v2 * qd2 - f2 * tanh(qd2 * inv_vb))
            r3 = (tau3 + e3 + b13 * qd1 * qd1 + hk4c23 * qd2 * qd2 - k8 * s3
                  - v3 * qd3 - f3 * tanh(qd3 * inv_vb))
            # adjugate solve of the symmetric M (m13 = 0, m22 = k6, m33 = k7)
            a11 = k5 * k6 - m23 * m23
            a12 = -m12 * k6
            a13 = m12 * m23
            a22 = m11 * k6
            a23 = -m11 * m23
            a33 = m11 * k5 - m12 * m12
            inv = h / (m11 * a11 + m12 * a12)
            qd1 += (a11 * r1 + a12 * r2 + a13 * r3) * inv
            qd2 += (a12 * r1 + a22 * r2 + a23 * r3) * inv
            qd3 += (a13 * r1 + a23 * r2 + a33 * r3) * inv
            q1 += h * qd1
            q2 += h * qd2
            q3 += h * qd3
            q[0], q[1], q[2] = q1, q2, q3
            qd[0], qd[1], qd[2] = qd1, qd2, qd3
            if not (lo1 <= q1 <= hi1 and lo2 <= q2 <= hi2 and lo3 <= q3 <= hi3 and elo <= q3 - q2 <= ehi):
                at_stop = lim.project(q, qd)
            else:
                at_stop = False
            t += h
        self.t = t
        self.at_stop = at_stop
        if env is not None:
            self.env_torque = (e1, e2, e3)
            self.in_contact = env.in_contact
            self.contact_mask = env.contact_mask

    # -- hot path ----------------------------------------------------------------
    def read(self, now: float) -> JointReading:
        status = Status.OK if self.state is Lifecycle.ACTIVE else Status.NOT_ACTIVE
        n = int((now - self.t) / self.h + 1e-6)
        if self._compiled is not None:
            return _new(JointReading, (now, self._integrate_compiled(n), status))
        if n > 0:
            self._integrate(n)
        qz = self.quantum
        q = self.q
        if qz > 0.0:
            meas = (round(q[0] / qz) * qz, round(q[1] / qz) * qz, round(q[2] / qz) * qz)
        else:
            meas = (q[0], q[1], q[2])
        return _new(JointReading, (now, meas, status))

    def write(self, tau: Vec3, now: float) -> Status:
        if self.state is not Lifecycle.ACTIVE:
            self._tau = (0.0, 0.0, 0.0)
            self.applied = self._tau
            return Status.FAULT if self.state is Lifecycle.FAULT else Status.NOT_ACTIVE
        clipped, status = self.saturate(tau)
        self._tau = clipped
        self.applied = clipped
        return status

    @property
    def true_state(self) -> tuple[Vec3, Vec3]:
        return (self.q[0], self.q[1], self.q[2]), (self.qd[0], self.qd[1], self.qd[2])
