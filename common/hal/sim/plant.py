"""Simulated Phantom Omni, the ``simulated`` HAL backend: rigid-body dynamics, friction,
stops, encoders, with an environment pushing on it (``environment``).

The plant integrates q'' = M^-1 (tau + tau_env - tau_friction - C q' - N) with
its *own* model (``plant``), normally the paper's model with parameter error,
separate from the controller's model.  Integration is semi-implicit Euler
(velocity first, then position with the new velocity) at a fixed internal step of
1/(rate * substeps) s, advanced by the caller's clock: ``read(now)`` first
integrates every whole internal step between the previous call and ``now`` with
the torque last written (zero-order hold, as a DAC does).

What makes it behave like the device rather than echo commands:
* joint ranges are hard stops, impacts in the metric of M that never add kinetic energy
  (``JointLimits.project``; restitution 0 by default: inelastic);
* commanded torque is saturated to the motor limits;
* viscous and Coulomb friction (Coulomb regularised by tanh over a small
  velocity band, so the step stays stable);
* angles are read through encoders quantized to ``encoder_quantum`` rad;
* an environment adds torque: obstacles on the slave, the operator's hand on
  the master, whose mass (``HandImpedance.mass``) is added to the master's inertia at the
  stylus tip.

The step runs in C (``common.model._plant``) where it was built, with the same
arithmetic; ``TELEOP_PURE_PYTHON=1`` runs the Python.
"""

from __future__ import annotations

import math
import struct
from dataclasses import replace
from typing import Any, ClassVar, Final, Sequence

from ...model import kernels
from ...model.dynamics import JointLimits, PhantomOmni, mass_and_bias
from ..device import (DEFAULT_ENCODER_QUANTUM, DEFAULT_TORQUE_LIMIT, NO_OPERATOR, Device, DeviceError, GroundTruth,
                      JointReading, Lifecycle, Status)
from .environment import Environment, JointWall, Obstacles, Operator

Vec3 = tuple[float, float, float]
_plant: Final[Any] = kernels.plant  # the module, or None where it was not built
# its step, bound once: a call through the module is a lookup in its dictionary every time
_integrate_c: Final[Any] = _plant.integrate if _plant is not None else None
_ZERO: Final = (0.0, 0.0, 0.0)
# enum members read every tick, held in C statics (compiled, Lifecycle.ACTIVE is a lookup
# in the class's dict each time)
_ACTIVE: Final = Lifecycle.ACTIVE
_OK: Final = Status.OK
_NOT_ACTIVE: Final = Status.NOT_ACTIVE


def _compiled_params(dev: "SimulatedOmni") -> bytes | None:
    """The flat float64 parameter buffer of common/model/_plant.c, or None to run the Python step.

    Its layout is defined once, in common/model/omni.h, and read here from ``_plant.LAYOUT``.
    """
    env = dev.environment
    if _plant is None:
        return None
    if not (env is None or type(env) is Obstacles or isinstance(env, Operator)):
        return None  # another environment: only the Python step knows how to call it
    L = _plant.LAYOUT
    items = env.items if type(env) is Obstacles else ()
    if len(items) > L["MAX_OBST"]:
        return None
    buf = [0.0] * (L["HEAD_LEN"] + L["OBST_LEN"] * L["MAX_OBST"])

    def put(offset: int, values: Sequence[float]) -> None:
        buf[offset:offset + len(values)] = [float(v) for v in values]

    lim = dev.limits
    put(L["P_K"], dev._k)
    put(L["P_VISC"], dev.viscous)
    put(L["P_COUL"], dev.coulomb)
    put(L["P_INV_VB"], [1.0 / dev.coulomb_velocity])
    put(L["P_LO"], lim.lower)
    put(L["P_HI"], lim.upper)
    put(L["P_ELO"], [lim.elbow_lower])
    put(L["P_EHI"], [lim.elbow_upper])
    put(L["P_PRINTED"], [float(dev._printed)])
    put(L["P_RESTITUTION"], [dev.restitution])
    put(L["P_NOBST"], [float(len(items))])
    for i, it in enumerate(items):
        o = L["HEAD_LEN"] + L["OBST_LEN"] * i
        if isinstance(it, JointWall):
            put(o + L["O_KIND"], [0.0, float(it.joint), float(it.side == "upper"), it.position])
            put(o + L["O_STIFF"], [it.stiffness, it.damping, 0.0])
        else:
            put(o + L["O_KIND"], [1.0])
            put(o + L["O_POINT"], it.point)
            put(o + L["O_NORMAL"], it.normal)
            put(o + L["O_STIFF"], [it.stiffness, it.damping, it.friction])
    return struct.pack(f"{len(buf)}d", *buf)


class SimulatedOmni(Device):
    """HAL backend: a simulated Phantom Omni (see module docstring)."""

    name: ClassVar[str] = "simulated"

    def __init__(self, plant: PhantomOmni | None = None, q0: Sequence[float] = (0.0, 0.3, 0.3),
                 rate_hz: float = 1600.0, substeps: int = 2,
                 encoder_quantum: float = DEFAULT_ENCODER_QUANTUM,
                 viscous: Sequence[float] = (2e-4, 2e-4, 2e-4),
                 coulomb: Sequence[float] = (3e-3, 3e-3, 3e-3),
                 coulomb_velocity: float = 5e-3,
                 restitution: float = 0.0,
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
        plant = plant or PhantomOmni()
        if isinstance(environment, Operator) and environment.hand.mass > 0.0:
            # the hand grips the stylus: its mass moves with the tip, part of what the motors move
            plant = replace(plant, params=plant.params.with_tip_mass(environment.hand.mass))
        self.plant = plant
        self.limits: JointLimits = self.plant.limits
        self.h = 1.0 / (rate_hz * substeps)
        self.quantum = float(encoder_quantum)
        self.viscous = tuple(float(v) for v in viscous)
        self.coulomb = tuple(float(v) for v in coulomb)
        self.coulomb_velocity = float(coulomb_velocity)
        if not 0.0 <= restitution <= 1.0:
            raise DeviceError(f"restitution must be within 0..1, got {restitution}")
        self.restitution = float(restitution)
        """Coefficient of restitution at the hard stops (0: inelastic)."""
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
        self.contact_mask = 0
        self.at_stop = False
        self._printed = self.plant.printed
        self._k = self.plant.params.k
        self.t_origin = float(t0)
        """The environment's clock runs from here (a scenario's time zero)."""
        self.substeps = int(substeps)
        self._hand = environment if isinstance(environment, Operator) else None
        self._obstacles = environment if isinstance(environment, Obstacles) else None
        # the hand that feels what the device applies, if it does (a native call: no bound method kept)
        self._feeling_hand = self._hand if self._hand is not None and self._hand.reactive else None
        self._compiled = _compiled_params(self)
        self.kernel = "compiled" if self._compiled is not None else "python"
        """Which physics step runs: the C one of common/_plant.c when it was built, else Python."""
        self.truth = PlantTruth(self)  # what a simulator knows and hardware cannot (Device.truth)

    # -- lifecycle hooks ---------------------------------------------------------
    def _on_deactivate(self) -> None:
        self._tau = (0.0, 0.0, 0.0)

    def _on_shutdown(self) -> None:
        self._tau = (0.0, 0.0, 0.0)

    # -- physics -----------------------------------------------------------------
    def _integrate_compiled(self, n: int) -> Vec3:
        """``_integrate`` in C (common/model/_plant.c): same steps, same arithmetic, same clock.

        Returns the encoders' reading after the steps (``n`` may be 0: the reading only).
        """
        params = self._compiled
        if n <= 0:
            return _integrate_c(params, self.q, self.qd, 0, self.h, self._tau, _ZERO, self.t, self.quantum)[6]
        hand = self._hand
        if hand is not None:
            # the hand is sampled once per control tick, exactly as in the Python step
            substeps = self.substeps
            while True:  # normally once: n is substeps at the control rate
                chunk = n if n < substeps else substeps
                ext = hand.torque(self.t - self.t_origin, self.q, self.qd)
                out = _integrate_c(params, self.q, self.qd, chunk, self.h, self._tau, ext, self.t, self.quantum)
                self.t = out[0]
                n -= chunk
                if n <= 0:
                    break
            self.env_torque = ext
            self.at_stop = out[2] != 0
            return out[6]
        out = _integrate_c(params, self.q, self.qd, n, self.h, self._tau, _ZERO, self.t, self.quantum)
        self.t = out[0]
        self.at_stop = out[2] != 0
        obstacles = self._obstacles  # (the compiled step runs without an environment or with these)
        if obstacles is not None:
            mask: int = out[1]
            self.env_torque = (out[3], out[4], out[5])
            self.contact_mask = obstacles.contact_mask = mask
            obstacles.in_contact = mask != 0
        return out[6]

    def _integrate(self, n: int) -> None:
        # n semi-implicit Euler steps: M and C q' + N from dynamics.mass_and_bias (the
        # one definition), the 3x3 solve written out with m13 = 0, and everything
        # constant over a control tick loaded once.  common/model/_plant.c has the same
        # arithmetic in the same order (a test holds the two equal).
        h = self.h
        q, qd = self.q, self.qd
        k = self._k
        k5, k6 = k[5], k[6]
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
        restitution = self.restitution
        tanh = math.tanh
        e1 = e2 = e3 = 0.0
        t = self.t
        t_origin = self.t_origin
        at_stop = False
        for _ in range(n):
            if env is not None:
                e1, e2, e3 = env.torque(t - t_origin, q, qd)
            qd1, qd2, qd3 = qd
            q1, q2, q3 = q
            m11, m12, _, _, m23, _, h1, h2, h3 = mass_and_bias(k, q2, q3, qd1, qd2, qd3, printed)
            r1 = tau1 + e1 - h1 - v1 * qd1 - f1 * tanh(qd1 * inv_vb)
            r2 = tau2 + e2 - h2 - v2 * qd2 - f2 * tanh(qd2 * inv_vb)
            r3 = tau3 + e3 - h3 - v3 * qd3 - f3 * tanh(qd3 * inv_vb)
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
                at_stop = lim.project(q, qd, k, restitution)
            else:
                at_stop = False
            t += h
        self.t = t
        self.at_stop = at_stop
        if env is not None:
            self.env_torque = (e1, e2, e3)
            self.contact_mask = env.contact_mask

    # -- hot path ----------------------------------------------------------------
    def read(self, now: float) -> JointReading:
        status = _OK if self.state is _ACTIVE else _NOT_ACTIVE
        n = int((now - self.t) / self.h + 1e-6)
        if self._compiled is not None:
            return JointReading(now, self._integrate_compiled(n), status)
        if n > 0:
            self._integrate(n)
        qz = self.quantum
        q = self.q
        if qz > 0.0:
            meas = (round(q[0] / qz) * qz, round(q[1] / qz) * qz, round(q[2] / qz) * qz)
        else:
            meas = (q[0], q[1], q[2])
        return JointReading(now, meas, status)

    def write(self, tau: Vec3, now: float) -> Status:
        if self.state is not _ACTIVE:
            self._tau = (0.0, 0.0, 0.0)
            self.applied = self._tau
            return Status.FAULT if self.state is Lifecycle.FAULT else Status.NOT_ACTIVE
        clipped, status = self.saturate(tau)
        self._tau = clipped
        self.applied = clipped
        hand = self._feeling_hand
        if hand is not None and now >= self.t_origin:
            hand.feel(clipped, now - self.t_origin, self.q)  # the hand feels what the device applies
        return status

    def scene(self) -> list[dict]:
        from .environment import Obstacles, describe
        env = self.environment
        return describe(env.items) if isinstance(env, Obstacles) else []

    def true_position(self) -> Vec3:
        return (self.q[0], self.q[1], self.q[2])

    def operator_audit(self) -> tuple[float, float, float, float, float]:
        hand = self._hand
        if hand is None:
            return NO_OPERATOR
        return hand.audit(self.applied, self.q)

    def sync_clock(self, now: float) -> None:
        self.t = float(now)

    def start_scenario(self, now: float) -> None:
        self.t_origin = float(now)


class PlantTruth(GroundTruth):
    """A simulated device's ground truth (``Device.truth``), read off its plant."""

    def __init__(self, plant: SimulatedOmni) -> None:
        self.plant = plant

    def true_position(self) -> Vec3:
        return self.plant.true_position()

    def contact_mask(self) -> int:
        return self.plant.contact_mask

    def env_torque(self) -> Vec3:
        return self.plant.env_torque

    def operator_audit(self) -> tuple[float, float, float, float, float]:
        return self.plant.operator_audit()

    def scene(self) -> list[dict]:
        return self.plant.scene()
