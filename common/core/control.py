"""Computed-torque control laws (paper eqs 13, 16, 24, 25).

Every law works on the controller's own model (the "hats" of the paper), a
``PhantomOmni`` separate from whatever plant it drives, so that a simulation can
carry model error.  Inputs and outputs are plain 3-tuples of floats in SI
units; the laws hold no clock and no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from ..model.dynamics import PhantomOmni, gravity3, mass_and_bias

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)


def _vec3(name: str, values: Sequence[float]) -> Vec3:
    if len(values) != 3:
        raise ValueError(f"{name} needs 3 values, got {len(values)}")
    out = tuple(float(v) for v in values)
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name} must be finite, got {values}")
    return out  # type: ignore[return-value]


@dataclass(frozen=True)
class Gains:
    """Per-joint PD gains of u = q''_d + Kd e' + Kp e (eq 16): Kp in 1/s^2, Kd in 1/s."""

    # three floats, checked here (the compiled build refuses anything but a tuple of three
    # floats at the door, with a TypeError, before this check)
    kp: Vec3
    kd: Vec3

    def __post_init__(self) -> None:
        kp = _vec3("kp", self.kp)
        kd = _vec3("kd", self.kd)
        if min(kp) <= 0.0:
            raise ValueError(f"kp must be positive on every joint, got {kp}")
        if min(kd) <= 0.0:
            raise ValueError(f"kd must be positive on every joint, got {kd}")
        object.__setattr__(self, "kp", kp)
        object.__setattr__(self, "kd", kd)


@dataclass(frozen=True)
class Thresholds:
    """Per-joint error thresholds epsilon of eq 25, rad."""

    eps: Vec3

    def __post_init__(self) -> None:
        eps = _vec3("threshold", self.eps)
        if min(eps) < 0.0:
            raise ValueError(f"threshold must be non-negative on every joint, got {eps}")
        object.__setattr__(self, "eps", eps)

    @classmethod
    def degrees(cls, d1: float, d2: float, d3: float) -> "Thresholds":
        return cls((math.radians(d1), math.radians(d2), math.radians(d3)))


def _torque(k: tuple[float, ...], printed: bool, q: Vec3, qd: Vec3, u: Vec3) -> Vec3:
    m11, m12, m13, m22, m23, m33, h1, h2, h3 = mass_and_bias(k, q[1], q[2], qd[0], qd[1], qd[2], printed)
    u1, u2, u3 = u
    return (m11 * u1 + m12 * u2 + m13 * u3 + h1,
            m12 * u1 + m22 * u2 + m23 * u3 + h2,
            m13 * u1 + m23 * u2 + m33 * u3 + h3)


def _pd(kp: Vec3, kd: Vec3, qdd_ff: Vec3, e: Vec3, ed: Vec3) -> Vec3:
    return (qdd_ff[0] + kd[0] * ed[0] + kp[0] * e[0],
            qdd_ff[1] + kd[1] * ed[1] + kp[1] * e[1],
            qdd_ff[2] + kd[2] * ed[2] + kp[2] * e[2])


def computed_torque(model: PhantomOmni, q: Vec3, qd: Vec3, u: Vec3) -> Vec3:
    """tau = M(q) u + C(q, q') q' + N(q), eq 13, with ``model`` as the hats."""
    return _torque(model.params.k, model.coriolis_form == "printed", q, qd, u)


def pd_acceleration(gains: Gains, qdd_ff: Vec3, e: Vec3, ed: Vec3) -> Vec3:
    """u = q''_ff + Kd e' + Kp e, eq 16."""
    return _pd(gains.kp, gains.kd, qdd_ff, e, ed)


def computed_torque_pd(k: tuple[float, ...], printed: bool, kp: Vec3, kd: Vec3,
                       q: Vec3, qd: Vec3, qdd_ff: Vec3, e: Vec3, ed: Vec3) -> Vec3:
    """Eq 13 with the u of eq 16: M(q) (q''_ff + Kd e' + Kp e) + C(q, q') q' + N(q).

    Compiled with mypyc (this module is of the loop's group) the laws call it natively and
    it builds no tuple at all; the C twin it once had (common/model/_control.c) was bypassed
    there and is gone (docs/performance.md).
    """
    return _torque(k, printed, q, qd, _pd(kp, kd, qdd_ff, e, ed))


class CTCController:
    """Position controller of Section 3: track (q_d, q_d', q_d'') on one robot."""

    def __init__(self, model: PhantomOmni, gains: Gains) -> None:
        self.model = model
        self.gains = gains

    def torque(self, q: Vec3, qd: Vec3, q_ref: Vec3, qd_ref: Vec3, qdd_ref: Vec3) -> Vec3:
        e = (q_ref[0] - q[0], q_ref[1] - q[1], q_ref[2] - q[2])
        ed = (qd_ref[0] - qd[0], qd_ref[1] - qd[1], qd_ref[2] - qd[2])
        return computed_torque(self.model, q, qd, pd_acceleration(self.gains, qdd_ref, e, ed))


class SlaveOutput:
    """What eq 24 gives: a plain class rather than a named tuple, so that compiled (mypyc)
    its four vectors stay unboxed floats from the law to the core."""

    def __init__(self, tau: Vec3, e: Vec3, ed: Vec3, edd: Vec3) -> None:
        self.tau = tau
        """tau_s commanded to the slave, N*m (eq 24)."""
        self.e = e
        """e_s = theta_m - theta_s, rad (eq 21)."""
        self.ed = ed
        """e_s', rad/s (eq 22)."""
        self.edd = edd
        """e_s'', rad/s^2 (eq 23)."""

    def __repr__(self) -> str:
        return f"SlaveOutput(tau={self.tau}, e={self.e}, ed={self.ed}, edd={self.edd})"


class SlaveLaw:
    """Slave torque, eq 24: tau_s = M(q_s)(q_m'' + Kd e_s' + Kp e_s) + C(q_s, q_s') q_s' + N(q_s)."""

    def __init__(self, model: PhantomOmni, gains: Gains) -> None:
        self.model = model
        self.gains = gains
        self._k = model.params.k
        self._printed = model.coriolis_form == "printed"
        self._kp, self._kd = gains.kp, gains.kd

    def compute(self, qm: Vec3, qmd: Vec3, qmdd: Vec3, qs: Vec3, qsd: Vec3, qsdd: Vec3) -> SlaveOutput:
        e = (qm[0] - qs[0], qm[1] - qs[1], qm[2] - qs[2])
        ed = (qmd[0] - qsd[0], qmd[1] - qsd[1], qmd[2] - qsd[2])
        edd = (qmdd[0] - qsdd[0], qmdd[1] - qsdd[1], qmdd[2] - qsdd[2])
        tau = computed_torque_pd(self._k, self._printed, self._kp, self._kd, qs, qsd, qmdd, e, ed)
        return SlaveOutput(tau, e, ed, edd)


class MasterOutput:
    """What eq 25 gives (a plain class, as ``SlaveOutput``)."""

    def __init__(self, tau: Vec3, e: Vec3, active: tuple[bool, bool, bool]) -> None:
        self.tau = tau
        """tau_h commanded to the master, N*m (eq 25); exactly 0.0 on joints under threshold."""
        self.e = e
        """e_m = theta_s - theta_m = -e_s, rad (eq 18): the error eq 25 thresholds."""
        self.active = active
        """Which joints passed their threshold."""

    def __repr__(self) -> str:
        return f"MasterOutput(tau={self.tau}, e={self.e}, active={self.active})"


class MasterLaw:
    """Master feedback torque, eq 25, joint by joint.

    The master never sees theta_s itself: it receives e_s, e_s', e_s'' and uses
    e_m = -e_s, e_m' = -e_s' (eqs 18-23).  theta_s'' is not known at the master;
    ``slave_accel`` chooses it (docs/control.md has the measurements):
    "zero" (default): the slave is at rest against the obstacle whenever this
    torque is on, and the reconstructed signal closes a unit-gain acceleration
    loop that destabilises the hand-master coupling; "reconstructed":
    theta_m''[k] - e_s'' with theta_m''[k] the master acceleration sent in the
    state the slave answered.
    For joint i, tau_h,i = 0 while |e_m,i| < eps_i, else the i-th component of
    M(q_m)(theta_s'' + Kd e_m' + Kp e_m) + C(q_m, q_m') q_m' + N(q_m).
    """

    SLAVE_ACCEL_FORMS = ("zero", "reconstructed")

    GRAVITY_FORMS = ("thresholded", "always")

    def __init__(self, model: PhantomOmni, gains: Gains, thresholds: Thresholds,
                 slave_accel: str = "zero", gravity_compensation: str = "thresholded") -> None:
        if gravity_compensation not in self.GRAVITY_FORMS:
            raise ValueError(f"gravity_compensation must be one of {self.GRAVITY_FORMS}, got {gravity_compensation!r}")
        self.gravity_compensation = gravity_compensation
        self._always_n = gravity_compensation == "always"
        if slave_accel not in self.SLAVE_ACCEL_FORMS:
            raise ValueError(f"slave_accel must be one of {self.SLAVE_ACCEL_FORMS}, got {slave_accel!r}")
        self.model = model
        self.gains = gains
        self.thresholds = thresholds
        self.slave_accel = slave_accel
        self._reconstruct = slave_accel == "reconstructed"
        self._k = model.params.k
        self._printed = model.coriolis_form == "printed"
        self._kp, self._kd = gains.kp, gains.kd

    def compute(self, qm: Vec3, qmd: Vec3, qmdd_answered: Vec3,
                es: Vec3, esd: Vec3, esdd: Vec3) -> MasterOutput:
        em = (-es[0], -es[1], -es[2])
        eps = self.thresholds.eps
        active = (abs(em[0]) >= eps[0], abs(em[1]) >= eps[1], abs(em[2]) >= eps[2])
        if not (active[0] or active[1] or active[2]):
            if self._always_n:
                return MasterOutput(gravity3(self._k, qm[1], qm[2]), em, active)
            return MasterOutput(ZERO3, em, active)
        emd = (-esd[0], -esd[1], -esd[2])
        if self._reconstruct:
            qsdd = (qmdd_answered[0] - esdd[0], qmdd_answered[1] - esdd[1], qmdd_answered[2] - esdd[2])
        else:
            qsdd = ZERO3
        full = computed_torque_pd(self._k, self._printed, self._kp, self._kd, qm, qmd, qsdd, em, emd)
        if self._always_n:
            # N̂(θm) at every tick, plus eq 25's remainder on the joints past their threshold
            n = gravity3(self._k, qm[1], qm[2])
            tau = (full[0] if active[0] else n[0], full[1] if active[1] else n[1], full[2] if active[2] else n[2])
        else:
            tau = (full[0] if active[0] else 0.0,
                   full[1] if active[1] else 0.0,
                   full[2] if active[2] else 0.0)
        return MasterOutput(tau, em, active)
