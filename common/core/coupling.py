"""This package's own bilateral schemes, ``Scheme`` plug-ins (``schemes``), registered by
its metadata (pyproject.toml, entry-point group ``omni_teleop.schemes``; docs/schemes.md):

* ``PaperScheme`` (code 0): eqs 24 and 25 as printed; its observers only watch.
* ``TdpaScheme`` (code 1): time-domain passivity for a position-position architecture
  (Hannaford & Ryu 2002; Ryu, Artigas & Preusche, ICRA 2007 and Mechatronics 20, 2010): a
  PD at the master on the slave's position as it was, the slave tracking a reference
  integrated from the master's velocity, and at each port a passivity controller on the
  force the device applies, fed by the observer of the energy the device really receives
  (``schemes.PortObserver``) and moving the force by at most ``max_step_nm`` a tick.
* ``WaveScheme`` (code 2): wave variables (Niemeyer & Slotine, IJRR 23(9), 2004), per joint,
  the incoming waves low-pass filtered and a drift correction that never adds wave energy.
"""

from __future__ import annotations

import math
from typing import ClassVar

from ..model.dynamics import PhantomOmni, gravity3, mass_and_bias
from .control import MasterLaw, SlaveLaw, SlaveOutput
from .messages import MasterState, SlaveErrors
from .native_scheme import CompiledScheme
from .schemes import (MasterCommand, SchemeSettings, clip3, limit_wave, passivity_factor,
                      wave_alpha)

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)
ALL: tuple[bool, bool, bool] = (True, True, True)


def slave_errors_against(m: MasterState, qs: Vec3, qsd: Vec3, qsdd: Vec3, tau: Vec3) -> SlaveOutput:
    """The errors sent back are always against the master's state (eqs 21-23), whatever
    the slave tracks: the master reconstructs theta_s from them."""
    return SlaveOutput(tau, (m.q[0] - qs[0], m.q[1] - qs[1], m.q[2] - qs[2]),
                       (m.qd[0] - qsd[0], m.qd[1] - qsd[1], m.qd[2] - qsd[2]),
                       (m.qdd[0] - qsdd[0], m.qdd[1] - qsdd[1], m.qdd[2] - qsdd[2]))


def slave_position(then: tuple[Vec3, Vec3, Vec3], err: SlaveErrors, qm: Vec3) -> Vec3:
    """e_m = theta_s - theta_m with theta_s = theta_m[answered] - e_s (position-position)."""
    qa = then[0]
    return (qa[0] - err.e[0] - qm[0], qa[1] - err.e[1] - qm[1], qa[2] - err.e[2] - qm[2])


class PaperScheme(CompiledScheme):
    """Eqs 24 and 25 as printed (docs/control.md)."""

    name: ClassVar[str] = "paper"
    code: ClassVar[int] = 0
    max_extension: ClassVar[float] = 0.0

    def master_gravity_always(self, gravity_compensation: str) -> bool:
        return gravity_compensation == "always"

    def master_torque(self, law: MasterLaw, dt: float, qm: Vec3, qmd: Vec3, g: Vec3,
                      then: tuple[Vec3, Vec3, Vec3], err: SlaveErrors) -> MasterCommand:
        out = law.compute(qm, qmd, then[2], err.e, err.ed, err.edd)
        act = out.active
        if law.gravity_compensation != "always" and (act[0] or act[1] or act[2]):
            n = gravity3(self.k, qm[1], qm[2])  # N̂ only on the joints eq 25 switches on
            g = (n[0] if act[0] else 0.0, n[1] if act[1] else 0.0, n[2] if act[2] else 0.0)
        return MasterCommand(out.tau, g, out.e, act)

    def slave_torque(self, law: SlaveLaw, dt: float, m: MasterState, qs: Vec3, qsd: Vec3, qsdd: Vec3,
                     start: list[float] | None) -> tuple[Vec3, SlaveOutput]:
        out = law.compute(m.q, m.qd, m.qdd, qs, qsd, qsdd)
        return out.tau, out


class TdpaScheme(CompiledScheme):
    """Position-position with a passivity controller at each port (the module's docstring)."""

    name: ClassVar[str] = "tdpa"
    code: ClassVar[int] = 1
    max_extension: ClassVar[float] = 0.0

    def __init__(self, settings: SchemeSettings, model: PhantomOmni, torque_limit: Vec3 | None) -> None:
        super().__init__(settings, model, torque_limit)
        self.r: list[float] | None = None  # the slave's reference, integrated from beta * v

    def slave_idle(self) -> None:
        self.r = None

    def _controlled(self, tau: Vec3, gravity: Vec3, velocity: Vec3, dt: float) -> Vec3:
        """The port's force tau - gravity scaled joint by joint by ``passivity_factor``, its
        power predicted with the estimated velocity, its change bounded per tick."""
        st = self.settings.tdpa
        if not st.passivity_control:
            return tau
        obs, beta, out = self.observer, self.beta, [0.0, 0.0, 0.0]
        rise = dt / st.rise_s if st.rise_s > 0.0 else 1.0
        for i in range(3):
            f = tau[i] - gravity[i]
            step = st.max_step_nm / abs(f) if abs(f) > st.max_step_nm else 1.0
            b = passivity_factor(obs.w(i), st.reserve_j, f, velocity[i], st.sure_speed, beta[i], step, rise)
            beta[i] = b
            out[i] = gravity[i] + b * f
        return (out[0], out[1], out[2])

    def master_torque(self, law: MasterLaw, dt: float, qm: Vec3, qmd: Vec3, g: Vec3,
                      then: tuple[Vec3, Vec3, Vec3], err: SlaveErrors) -> MasterCommand:
        em = slave_position(then, err, qm)
        qda = then[1]
        emd = (qda[0] - err.ed[0] - qmd[0], qda[1] - err.ed[1] - qmd[1], qda[2] - err.ed[2] - qmd[2])
        kp, kd = law.gains.kp, law.gains.kd
        u0, u1, u2 = (kp[0] * em[0] + kd[0] * emd[0], kp[1] * em[1] + kd[1] * emd[1], kp[2] * em[2] + kd[2] * emd[2])
        m11, m12, m13, m22, m23, m33 = mass_and_bias(self.k, qm[1], qm[2], 0.0, 0.0, 0.0, False)[:6]
        return MasterCommand((g[0] + m11 * u0 + m12 * u1 + m13 * u2, g[1] + m12 * u0 + m22 * u1 + m23 * u2,
                              g[2] + m13 * u0 + m23 * u1 + m33 * u2), g, em, ALL)

    def master_passivity(self, tau: Vec3, gravity: Vec3, qmd: Vec3, dt: float) -> Vec3:
        return self._controlled(clip3(tau, self.torque_limit), gravity, qmd, dt)

    def slave_torque(self, law: SlaveLaw, dt: float, m: MasterState, qs: Vec3, qsd: Vec3, qsdd: Vec3,
                     start: list[float] | None) -> tuple[Vec3, SlaveOutput]:
        """v = theta_m' (+ drift compensation) scaled by the port's factor of the last tick,
        so the reference waits while the force is held back; r integrated from it; eq 24 on
        (r, v', beta theta_m''); then the port's controller on the force."""
        st = self.settings.tdpa
        if self.r is None:
            self.r = list(start) if start is not None else list(qs)
        r, beta = self.r, self.beta
        vp = [0.0, 0.0, 0.0]
        for i in range(3):
            v = m.qd[i]
            if st.drift_compensation:
                dc = st.drift_gain * (m.q[i] - r[i])
                lim = st.drift_max_speed
                v += lim if dc > lim else (-lim if dc < -lim else dc)
            vp[i] = beta[i] * v
            r[i] += vp[i] * dt
        acc = (beta[0] * m.qdd[0], beta[1] * m.qdd[1], beta[2] * m.qdd[2])
        tau = clip3(law.compute((r[0], r[1], r[2]), (vp[0], vp[1], vp[2]), acc, qs, qsd, qsdd).tau,
                    self.torque_limit)
        tau = self._controlled(tau, gravity3(self.k, qs[1], qs[2]), qsd, dt)
        return tau, slave_errors_against(m, qs, qsd, qsdd, tau)


class WaveScheme(CompiledScheme):
    """Wave variables: u = (F + b v)/sqrt(2b) forward, v = (F - b v)/sqrt(2b) back."""

    name: ClassVar[str] = "wave"
    code: ClassVar[int] = 2
    max_extension: ClassVar[float] = 1.0e3  # sqrt(W): far above any b, F, v of a Phantom Omni

    def __init__(self, settings: SchemeSettings, model: PhantomOmni, torque_limit: Vec3 | None) -> None:
        super().__init__(settings, model, torque_limit)
        self.x: list[float] | None = None   # the slave's x_sd
        self.u_f = [0.0, 0.0, 0.0]          # the slave's filtered incoming wave
        self.v_f = [0.0, 0.0, 0.0]          # the master's filtered returning wave
        self.v_out: Vec3 = ZERO3            # the wave the slave sends back

    def slave_idle(self) -> None:
        self.x = None
        self.v_out = ZERO3

    def master_torque(self, law: MasterLaw, dt: float, qm: Vec3, qmd: Vec3, g: Vec3,
                      then: tuple[Vec3, Vec3, Vec3], err: SlaveErrors) -> MasterCommand:
        """F_m = b theta_m' + sqrt(2b) v, the feedback -F_m."""
        st = self.settings.wave
        a = wave_alpha(st.filter_hz, dt)
        vf = self.v_f
        out = [0.0, 0.0, 0.0]
        for i in range(3):
            vf[i] += a * (err.wave[i] - vf[i])
            b = st.impedance[i]
            out[i] = g[i] - (b * qmd[i] + math.sqrt(2.0 * b) * vf[i])
        return MasterCommand((out[0], out[1], out[2]), g, slave_position(then, err, qm), ALL)

    def master_passivity(self, tau: Vec3, gravity: Vec3, qmd: Vec3, dt: float) -> Vec3:
        return clip3(tau, self.torque_limit)  # (the wave sent is that of the effort applied)

    def master_extension(self, tau: Vec3, gravity: Vec3, qmd: Vec3) -> Vec3:
        """u_m = (F_m + b theta_m')/sqrt(2b) of the effort F_m actually applied."""
        imp = self.settings.wave.impedance
        return ((-(tau[0] - gravity[0]) + imp[0] * qmd[0]) / math.sqrt(2.0 * imp[0]),
                (-(tau[1] - gravity[1]) + imp[1] * qmd[1]) / math.sqrt(2.0 * imp[1]),
                (-(tau[2] - gravity[2]) + imp[2] * qmd[2]) / math.sqrt(2.0 * imp[2]))

    def slave_torque(self, law: SlaveLaw, dt: float, m: MasterState, qs: Vec3, qsd: Vec3, qsdd: Vec3,
                     start: list[float] | None) -> tuple[Vec3, SlaveOutput]:
        """The incoming wave u low-pass filtered, corrected towards the master's position
        without ever gaining energy (|u'| <= |u|), then x_sd' = (sqrt(2b) u' - F)/b with F
        the joint PD of the slave on (x_sd, x_sd'), solved together; v = (F - b x_sd')/sqrt(2b)
        goes back."""
        st = self.settings.wave
        if self.x is None:
            self.x = list(start) if start is not None else list(qs)
            self.u_f = [0.0, 0.0, 0.0]  # a filter at rest: it can only take energy out
        x, uf = self.x, self.u_f
        mb = mass_and_bias(self.k, qs[1], qs[2], 0.0, 0.0, 0.0, self.model.coriolis_form == "printed")
        mdiag = (mb[0], mb[3], mb[5])
        g = (mb[6], mb[7], mb[8])  # at zero velocity, the bias is gravity
        a = wave_alpha(st.filter_hz, dt)
        kp, kd = law.gains.kp, law.gains.kd
        tau = [0.0, 0.0, 0.0]
        v_out = [0.0, 0.0, 0.0]
        lim = self.torque_limit
        for i in range(3):
            b = st.impedance[i]
            rb = math.sqrt(2.0 * b)
            uf[i] += a * (m.wave[i] - uf[i])
            u = uf[i]
            if st.drift_correction:
                u = limit_wave(u + st.drift_gain * (m.q[i] - x[i]) * math.sqrt(b / 2.0), uf[i])
            ks, bs = mdiag[i] * kp[i], mdiag[i] * kd[i]
            ep = x[i] - qs[i]
            xd = (rb * u - ks * ep + bs * qsd[i]) / (b + bs)
            f = ks * ep + bs * (xd - qsd[i])
            t = g[i] + f
            if lim is not None and abs(t) > lim[i]:
                t = lim[i] if t > 0 else -lim[i]
                f = t - g[i]
                xd = (rb * u - f) / b
            tau[i] = t
            v_out[i] = (f - b * xd) / rb
            x[i] += xd * dt
        self.v_out = (v_out[0], v_out[1], v_out[2])
        out = (tau[0], tau[1], tau[2])
        return out, slave_errors_against(m, qs, qsd, qsdd, out)

    def slave_extension(self) -> Vec3:
        return self.v_out
