"""The couplings of the schemes other than the paper's, at each side, and the master port's
passivity controller (docs/schemes.md; the observers are ``schemes.PortObserver``).

Functions of a core (``cores.SlaveCore`` / ``cores.MasterCore``), called from its ``step``
in TRACKING; they read and update the core's scheme state.
"""

from __future__ import annotations

import math
from typing import Final

from ..model.dynamics import gravity3, mass_and_bias
from .control import SlaveOutput
from .messages import MasterState, SlaveErrors
from .schemes import limit_wave, wave_alpha

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)
HISTORY: Final = 1 << 14  # master states remembered for matching answers: > 10 s at 1600 Hz


def clip3(tau: Vec3, limit: Vec3 | None) -> Vec3:
    if limit is None:
        return tau
    t0, t1, t2 = tau
    l0, l1, l2 = limit
    if -l0 <= t0 <= l0 and -l1 <= t1 <= l1 and -l2 <= t2 <= l2:  # the usual case, one test per joint
        return tau
    return (-l0 if t0 < -l0 else (l0 if t0 > l0 else t0), -l1 if t1 < -l1 else (l1 if t1 > l1 else t1),
            -l2 if t2 < -l2 else (l2 if t2 > l2 else t2))


def slave_errors_against(m: MasterState, qs: Vec3, qsd: Vec3, qsdd: Vec3, tau: Vec3) -> SlaveOutput:
    """The errors sent back are always against the master's state (eqs 21-23), whatever
    the slave tracks: the master reconstructs theta_s from them."""
    return SlaveOutput(tau, (m.q[0] - qs[0], m.q[1] - qs[1], m.q[2] - qs[2]),
                       (m.qd[0] - qsd[0], m.qd[1] - qsd[1], m.qd[2] - qsd[2]),
                       (m.qdd[0] - qsdd[0], m.qdd[1] - qsdd[1], m.qdd[2] - qsdd[2]))


def slave_tdpa(core, dt: float, m: MasterState, qs: Vec3, qsd: Vec3, qsdd: Vec3):
    """Admittance passivity controller on the reference velocity (Artigas et al. 2010):
    v = theta_m' (+ drift compensation), v' = beta v with beta the most that keeps the
    slave port's observer >= 0, r integrated from v', eq 24 tracking (r, v', beta theta_m'')."""
    st = core.scheme.tdpa
    if core._r is None:
        core._r = list(core._ref) if core._ref is not None else list(qs)
    r, f, obs = core._r, core._f_prev, core.observer
    vp = [0.0, 0.0, 0.0]
    beta = [1.0, 1.0, 1.0]
    for i in range(3):
        v = m.qd[i]
        if st.drift_compensation:
            dc = st.drift_gain * (m.q[i] - r[i])
            lim = st.drift_max_speed
            v += lim if dc > lim else (-lim if dc < -lim else dc)
        b = obs.scale(i, f[i] * v, dt) if st.passivity_control else 1.0
        beta[i] = b
        vp[i] = b * v
        obs.account(i, f[i] * vp[i], dt)
        r[i] += vp[i] * dt
    core.beta = (beta[0], beta[1], beta[2])
    acc = (beta[0] * m.qdd[0], beta[1] * m.qdd[1], beta[2] * m.qdd[2])
    tau = clip3(core.law.compute((r[0], r[1], r[2]), (vp[0], vp[1], vp[2]), acc, qs, qsd, qsdd).tau,
                core.torque_limit)
    g = gravity3(core.model.params.k, qs[1], qs[2])
    f[0], f[1], f[2] = tau[0] - g[0], tau[1] - g[1], tau[2] - g[2]
    return tau, slave_errors_against(m, qs, qsd, qsdd, tau)


def slave_wave(core, dt: float, m: MasterState, qs: Vec3, qsd: Vec3, qsdd: Vec3):
    """Wave variables at the slave (Niemeyer & Slotine 2004), per joint: the incoming wave
    u low-pass filtered, corrected towards the master's position without ever gaining
    energy (|u'| <= |u|), then x_sd' = (sqrt(2b) u' - F)/b with F the joint PD of the
    slave on (x_sd, x_sd'), solved together; v = (F - b x_sd')/sqrt(2b) goes back."""
    st = core.scheme.wave
    k = core.model.params.k
    if core._r is None:
        core._r = list(core._ref) if core._ref is not None else list(qs)
        core._u_f = [0.0, 0.0, 0.0]  # a filter at rest: it can only take energy out
    x, uf, obs = core._r, core._u_f, core.observer
    mb = mass_and_bias(k, qs[1], qs[2], 0.0, 0.0, 0.0, core.model.coriolis_form == "printed")
    mdiag = (mb[0], mb[3], mb[5])
    g = (mb[6], mb[7], mb[8])  # at zero velocity, the bias is gravity
    a = wave_alpha(st.filter_hz, dt)
    kp, kd = core.gains.kp, core.gains.kd
    tau = [0.0, 0.0, 0.0]
    v_out = [0.0, 0.0, 0.0]
    lim = core.torque_limit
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
        obs.account(i, f * xd, dt)
        x[i] += xd * dt
    core._v_out = (v_out[0], v_out[1], v_out[2])
    out = (tau[0], tau[1], tau[2])
    return out, slave_errors_against(m, qs, qsd, qsdd, out)


def master_coupling(core, qm: Vec3, qmd: Vec3, err: SlaveErrors, dt: float) -> tuple[Vec3, Vec3]:
    """The torque of a scheme other than the paper's beyond gravity, and e_m."""
    k = core.law.model.params.k
    if core.scheme.name == "tdpa":
        # position-position: a PD on the slave's position as it was, theta_s = theta_m[answered] - e_s
        qa = core._q_hist[err.answers % HISTORY] or qm
        qda = core._qd_hist[err.answers % HISTORY] or qmd
        em = tuple(qa[i] - err.e[i] - qm[i] for i in range(3))
        emd = tuple(qda[i] - err.ed[i] - qmd[i] for i in range(3))
        kp, kd = core.law.gains.kp, core.law.gains.kd
        u = [kp[i] * em[i] + kd[i] * emd[i] for i in range(3)]
        m11, m12, m13, m22, m23, m33 = mass_and_bias(k, qm[1], qm[2], 0.0, 0.0, 0.0, False)[:6]
        return ((m11 * u[0] + m12 * u[1] + m13 * u[2], m12 * u[0] + m22 * u[1] + m23 * u[2],
                 m13 * u[0] + m23 * u[1] + m33 * u[2]), em)  # type: ignore[return-value]
    # wave: F_m = b theta_m' + sqrt(2b) v, the feedback -F_m
    st = core.scheme.wave
    a = wave_alpha(st.filter_hz, dt)
    vf = core._v_f
    out = [0.0, 0.0, 0.0]
    for i in range(3):
        vf[i] += a * (err.wave[i] - vf[i])
        b = st.impedance[i]
        out[i] = -(b * qmd[i] + math.sqrt(2.0 * b) * vf[i])
    qa = core._q_hist[err.answers % HISTORY] or qm
    return (out[0], out[1], out[2]), (qa[0] - err.e[0] - qm[0], qa[1] - err.e[1] - qm[1], qa[2] - err.e[2] - qm[2])


def master_passivity(core, tau: Vec3, g_part: Vec3, qmd: Vec3, dt: float) -> tuple[Vec3, Vec3]:
    """The master port's observer on the torque beyond gravity; for tdpa the impedance
    passivity controller scales that torque by F'/F in [0, 1] first.  For wave, the
    forward wave u_m = (F_m + b theta_m')/sqrt(2b) of the effort F_m actually applied."""
    obs = core.observer
    name = core.scheme.name
    net = [tau[0] - g_part[0], tau[1] - g_part[1], tau[2] - g_part[2]]
    beta = [1.0, 1.0, 1.0]
    for i in range(3):
        if name == "tdpa" and core.scheme.tdpa.passivity_control:
            beta[i] = b = obs.scale(i, net[i] * qmd[i], dt)
            net[i] *= b
        obs.account(i, net[i] * qmd[i], dt)
    core.beta = (beta[0], beta[1], beta[2])
    wave = ZERO3
    if name == "wave":
        imp = core.scheme.wave.impedance
        wave = tuple((-net[i] + imp[i] * qmd[i]) / math.sqrt(2.0 * imp[i]) for i in range(3))  # type: ignore
    if name != "tdpa":
        return tau, wave
    return (g_part[0] + net[0], g_part[1] + net[1], g_part[2] + net[2]), wave
