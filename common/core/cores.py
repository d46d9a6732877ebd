"""The master and slave control cores: estimation + law + message bookkeeping, no I/O.

Both daemons and the virtual-time runner drive exactly these objects:
``step(now, q_measured)`` once per tick and ``on_*`` for each message that
arrived.  They return torques and messages; the caller owns the device and the
link.
"""

from __future__ import annotations

import math
from typing import Final

from ..hal.device import Device
from .control import Gains, MasterLaw, SlaveLaw, Thresholds, ZERO3
from ..model.dynamics import PhantomOmni, gravity3
from .estimation import JointStateEstimator
from .messages import MasterState, SlaveErrors
from .safety import MASTER_TRANSITIONS, SLAVE_TRANSITIONS, MasterMode, SafetySettings, SlaveMode
from .native_scheme import CompiledScheme, make_scheme
from .schemes import PortObserver, SchemeSettings, clip3

Vec3 = tuple[float, float, float]
HISTORY: Final = 1 << 14  # master states remembered for matching answers: > 10 s at 1600 Hz


# read every tick: C statics (compiled, SlaveMode.TRACKING is a lookup in the class's dict)
_TRACKING: Final = SlaveMode.TRACKING
_TRACKING_CODE: Final = int(SlaveMode.TRACKING)  # as the slave's errors carry it


def finite3(v: Vec3) -> bool:
    # a NaN or an infinity anywhere makes the sum non-finite (inf - inf is NaN), and x - x
    # is 0.0 only for a finite x (math.isfinite is a Python call from compiled code)
    x = v[0] + v[1] + v[2]
    return x - x == 0.0


def command(device: Device, tau: Vec3, now: float) -> bool:
    """Write ``tau`` to ``device``; a non-finite torque never reaches it.

    Such a torque is replaced by zero and the device is disabled (the loop's answer to
    a fault it cannot explain).  Returns False when that happened.
    """
    if finite3(tau):
        device.write(tau, now)
        return True
    device.write((0.0, 0.0, 0.0), now)
    if device.enabled:
        device.deactivate()
    return False


class SlaveCore:
    """Slave: eq 24 on the latest master state, inside the safety states of ``common.safety``.
    ``hold_damping`` has no default here: the settings' schema holds it (``common.settings.side``)."""

    def __init__(self, model: PhantomOmni, gains: Gains, bandwidth_hz: float,
                 hold_damping: Vec3, safety: SafetySettings | None = None,
                 scheme: SchemeSettings | None = None, torque_limit: Vec3 | None = None) -> None:
        self.model = model
        self.gains = gains
        settings = scheme or SchemeSettings()
        self.torque_limit = torque_limit
        # the scheme (a plug-in, common.core.schemes): its hooks, its state, its port's observer
        self.scheme: CompiledScheme = make_scheme(settings, model, torque_limit)
        self.observer: PortObserver = self.scheme.observer
        self.law = SlaveLaw(model, gains)
        self.estimator = JointStateEstimator(bandwidth_hz)
        self.hold_damping = hold_damping
        self.safety = safety or SafetySettings()
        self.latest: MasterState | None = None
        self.seq = 0
        self.mode = SlaveMode.WAITING
        self.stale = 0
        self.last: tuple[Vec3, Vec3, Vec3] = (ZERO3, ZERO3, ZERO3)
        self.e: Vec3 = ZERO3
        self.transitions: list[tuple[float, str, str, str]] = []  # (t, from, event, to), for logs and tests
        self._ref: list[float] | None = None
        self._t_resume = 0.0
        self._t_prev: float | None = None
        self._tripped_until = -math.inf
        self.limit_reason: str | None = None
        self._tau: Vec3 | None = None     # the torque of the last tick (None before the first)
        self._resume_offset: Vec3 = ZERO3  # last torque minus hold torque when RESUMING began
        self._soft_from: Vec3 | None = None  # the torque held when the link was lost, faded out into the hold
        self._t_soft = 0.0
        # the joint ranges widened by the safety margin, computed once: checked every tick
        lim, mg = model.limits, self.safety.range_margin
        self._range = (lim.lower[0] - mg, lim.lower[1] - mg, lim.lower[2] - mg,
                       lim.upper[0] + mg, lim.upper[1] + mg, lim.upper[2] + mg,
                       lim.elbow_lower - mg, lim.elbow_upper + mg)

    def _event(self, event: str, now: float) -> None:
        new = SLAVE_TRANSITIONS[(self.mode, event)]
        if new is not self.mode:
            self.transitions.append((now, self.mode.name, event, new.name))
            if new is SlaveMode.RESUMING:
                self._ref = list(self.last[0])
                self._t_resume = now
                # the blend into eq 24 starts from the torque actually commanded last tick
                h = self.hold_torque_now()
                t = self._tau if self._tau is not None else h
                self._resume_offset = (t[0] - h[0], t[1] - h[1], t[2] - h[2])
            self.mode = new

    def energy_observer(self) -> float:
        return self.observer.total()

    def on_state(self, msg: MasterState, now: float) -> bool:
        """Take a master state; older than the one held means stale: dropped, counted."""
        if self.latest is not None and msg.seq <= self.latest.seq:
            self.stale += 1
            return False
        self.latest = msg
        self.scheme.on_peer(msg.energy, msg.wave)
        return True

    def link_lost(self, now: float) -> None:
        """The link went down (or the peer left or restarted): hold, forget the master's state.

        Out of TRACKING or RESUMING the hold is entered smoothly: the last torque fades into
        the hold torque over ``ramp_s`` (a bounded torque rate), so a burst of loss is no
        torque step.  A limit or fault trip (``trip``) holds at once."""
        self.latest = None
        self.scheme.on_link_lost()
        if self.mode in (SlaveMode.TRACKING, SlaveMode.RESUMING) and self._tau is not None:
            self._soft_from = self._tau
            self._t_soft = now
        self._event("link_lost", now)

    def trip(self, reason: str, now: float) -> None:
        """A fault the side found (a non-finite torque): hold at once, latched for ``quiet_s``."""
        if self.limit_reason is None:
            self.limit_reason = reason
        self._soft_from = None
        self._tripped_until = now + self.safety.quiet_s
        self._event("limit", now)

    def hold_torque_now(self) -> Vec3:
        """The hold torque at the last estimate: the safe command when a tick's torque is unusable."""
        qs, qsd, _ = self.last
        return self._hold_torque(qs, qsd)

    def _hold_torque(self, qs: Vec3, qsd: Vec3) -> Vec3:
        g = gravity3(self.model.params.k, qs[1], qs[2])
        d = self.hold_damping
        return (g[0] - d[0] * qsd[0], g[1] - d[1] * qsd[1], g[2] - d[2] * qsd[2])

    def _limits_ok(self, qs: Vec3, qsd: Vec3) -> str | None:
        v = self.safety.max_speed
        if not (-v <= qsd[0] <= v and -v <= qsd[1] <= v and -v <= qsd[2] <= v):
            return f"joint speed over {v} rad/s"
        lo1, lo2, lo3, hi1, hi2, hi3, elo, ehi = self._range
        if not (lo1 <= qs[0] <= hi1 and lo2 <= qs[1] <= hi2 and lo3 <= qs[2] <= hi3 and elo <= qs[2] - qs[1] <= ehi):
            return "outside the joint range"
        return None

    def step(self, now: float, q: Vec3) -> tuple[Vec3, SlaveErrors | None]:
        self.last = est = self.estimator.update(q, now)
        qs, qsd, qsdd = est
        dt = now - self._t_prev if self._t_prev is not None else 0.0
        self._t_prev = now
        self.seq += 1  # counts ticks, as the master's (docs/protocol.md): errors sent carry this tick's
        self.observer.observe(q)  # the energy the slave received over the tick that ended
        reason = self._limits_ok(qs, qsd)
        if reason is not None:
            self.trip(reason, now)
        m = self.latest
        scheme = self.scheme
        if m is None or now < self._tripped_until:
            hold = self._hold_torque(qs, qsd)
            if self._soft_from is not None:
                a = (now - self._t_soft) / self.safety.ramp_s
                if a >= 1.0 or m is not None:
                    self._soft_from = None
                else:
                    f = self._soft_from
                    hold = (hold[0] + (1.0 - a) * (f[0] - hold[0]), hold[1] + (1.0 - a) * (f[1] - hold[1]),
                            hold[2] + (1.0 - a) * (f[2] - hold[2]))
            self._tau = hold
            self._book(hold, qs)
            if m is None:
                return hold, None
            out = self.law.compute(m.q, m.qd, m.qdd, qs, qsd, qsdd)
            self.e = out.e
            scheme.slave_idle()
            return hold, SlaveErrors(self.seq, now, m.seq, out.e, out.ed, out.edd, int(self.mode),
                                     self.observer.energy(), ZERO3)
        self.limit_reason = None
        self._event("state", now)
        if self.mode is _TRACKING:
            tau, out = scheme.slave_torque(self.law, dt, m, qs, qsd, qsdd, self._ref)
        else:
            scheme.slave_idle()
            tau, out = self._resume(now, dt, m, qs, qsd, qsdd)
        self._tau = tau
        self._book(tau, qs)
        self.e = out.e
        return tau, SlaveErrors(self.seq, now, m.seq, out.e, out.ed, out.edd, int(self.mode),
                                self.observer.energy(), scheme.slave_extension())

    def _book(self, tau: Vec3, qs: Vec3) -> None:
        """The port's force from now to the next reading: what the device applies (its
        limits) beyond the gravity compensation, in every mode (the books are the device's)."""
        g = gravity3(self.model.params.k, qs[1], qs[2])
        tc = clip3(tau, self.torque_limit)
        self.observer.hold(tc[0] - g[0], tc[1] - g[1], tc[2] - g[2])

    def _resume(self, now: float, dt: float, m: MasterState, qs: Vec3, qsd: Vec3, qsdd: Vec3):
        """Walk a reference from the slave's pose to the master's; blend the torque in.

        r' = q_m' + sat(lambda (q_m - r), v): the reference moves with the master plus a
        correction towards it of at most ``resume_speed``, so it converges exponentially
        (1/lambda = 0.25 s) without ever closing in faster than v, and hands over to eq 24
        with matching position and velocity.
        """
        sf = self.safety
        ref = self._ref if self._ref is not None else list(qs)
        v, lam = sf.resume_speed, 4.0
        rd = [0.0, 0.0, 0.0]
        far = False
        for i in range(3):
            corr = lam * (m.q[i] - ref[i])
            if corr > v:
                corr = v
            elif corr < -v:
                corr = -v
            rd[i] = m.qd[i] + corr
            ref[i] += rd[i] * dt
            if abs(m.q[i] - ref[i]) > sf.caught_up:
                far = True
        self._ref = ref
        alpha = min(1.0, (now - self._t_resume) / sf.ramp_s)
        if not far and alpha >= 1.0:
            self._event("caught_up", now)
            out = self.law.compute(m.q, m.qd, m.qdd, qs, qsd, qsdd)
            return out.tau, out
        target = self.law.compute((ref[0], ref[1], ref[2]), (rd[0], rd[1], rd[2]), m.qdd, qs, qsd, qsdd)
        hold = self._hold_torque(qs, qsd)
        off = self._resume_offset
        base = tuple(h + (1.0 - alpha) * o for h, o in zip(hold, off))
        tau = tuple(b + alpha * (t - b) for b, t in zip(base, target.tau))
        # the errors sent are against the master's state, flagged RESUMING: the master gives no feedback on them
        out = self.law.compute(m.q, m.qd, m.qdd, qs, qsd, qsdd)
        return tau, out


class MasterCore:
    """Master: eq 25 from the slave's errors; zero without the link, ramped back in after it.
    ``gravity_compensation`` has no default here: the settings' schema holds it (``common.settings.side``)."""

    def __init__(self, model: PhantomOmni, gains: Gains, thresholds: Thresholds, bandwidth_hz: float,
                 slave_accel: str = "zero", safety: SafetySettings | None = None, *,
                 gravity_compensation: str, scheme: SchemeSettings | None = None,
                 torque_limit: Vec3 | None = None) -> None:
        self.law = MasterLaw(model, gains, thresholds, slave_accel, gravity_compensation)
        settings = scheme or SchemeSettings()
        self.torque_limit = torque_limit
        # the scheme (a plug-in, common.core.schemes): its hooks, its state, its port's observer
        self.scheme: CompiledScheme = make_scheme(settings, model, torque_limit)
        self.observer: PortObserver = self.scheme.observer
        # N̂(θm) at every tick, or (paper, thresholded) only on the joints that feed back
        self._gravity_always = self.scheme.master_gravity_always(gravity_compensation)
        # the master's own (q, qd, qdd) by seq: what the slave's answers are matched against
        self._hist: list[tuple[Vec3, Vec3, Vec3] | None] = [None] * HISTORY
        self._t_prev: float | None = None
        self.estimator = JointStateEstimator(bandwidth_hz)
        self.safety = safety or SafetySettings()
        self.seq = 0
        self.latest: SlaveErrors | None = None
        self.stale = 0
        self.unmatched = 0
        self.limit_reason: str | None = None  # (the master has no limit trips: for the side's logs)
        self.e: Vec3 = ZERO3
        self.active = (False, False, False)
        self.last: tuple[Vec3, Vec3, Vec3] = (ZERO3, ZERO3, ZERO3)
        self.mode = MasterMode.WAITING
        self.transitions: list[tuple[float, str, str, str]] = []
        self._t_link_up = math.inf  # when the slave last began to report TRACKING
        self._tau: Vec3 = ZERO3
        self._fade_from: Vec3 | None = None
        self._ramp_from: Vec3 = ZERO3  # the feedback when the link was lost, faded out over ramp_s
        self._t_fade = 0.0

    def _event(self, event: str, now: float) -> None:
        new = MASTER_TRANSITIONS[(self.mode, event)]
        if new is not self.mode:
            self.transitions.append((now, self.mode.name, event, new.name))
            self.mode = new

    def link_lost(self, now: float) -> None:
        """No feedback without the link; what the operator felt fades out over ``ramp_s``."""
        self.latest = None
        if self._tau != ZERO3:
            self._fade_from = self._tau  # (toward zero, or toward N̂ with gravity_compensation "always")
            self._t_fade = now
        self._event("link_lost", now)

    def on_errors(self, msg: SlaveErrors, now: float) -> bool:
        """Take the slave's errors; stale ones and answers to unknown states are dropped."""
        if self.latest is not None and msg.answers <= self.latest.answers:
            self.stale += 1
            return False
        if msg.answers > self.seq or msg.answers <= self.seq - HISTORY or msg.answers < 1:
            self.unmatched += 1
            return False
        self.latest = msg
        self.scheme.on_peer(msg.energy, msg.wave)
        self._event("link_up", now)
        return True

    def energy_observer(self) -> float:
        return self.observer.total()

    def step(self, now: float, q: Vec3) -> tuple[Vec3, MasterState]:
        self.last = est = self.estimator.update(q, now)
        qm, qmd, qmdd = est
        dt = now - self._t_prev if self._t_prev is not None else 0.0
        self._t_prev = now
        err = self.latest
        scheme = self.scheme
        self.observer.observe(q)  # the energy the master received over the tick that ended
        # N̂(θm): what the torque carries beyond the scheme's coupling (paper, thresholded:
        # none until a joint passes its threshold, so it is not even computed then)
        g = gravity3(self.law.model.params.k, qm[1], qm[2]) if self._gravity_always else ZERO3
        g_part = g
        if err is None or err.status != _TRACKING_CODE:
            # no feedback; with gravity_compensation "always" the stylus's weight stays carried
            tau = g_part
            self.e = (-err.e[0], -err.e[1], -err.e[2]) if err is not None else ZERO3
            self.active = (False, False, False)
            self._t_link_up = math.inf  # the ramp starts when the slave tracks again, not at link-up
            if self._fade_from is not None:
                a = (now - self._t_fade) / self.safety.ramp_s
                if a >= 1.0:
                    self._fade_from = None
                else:
                    f, k = self._fade_from, 1.0 - a
                    tau = (tau[0] + k * (f[0] - tau[0]), tau[1] + k * (f[1] - tau[1]), tau[2] + k * (f[2] - tau[2]))
        else:
            self._fade_from = None
            if self._t_link_up == math.inf:
                self._t_link_up = now
                self._ramp_from = self._tau  # zero, or what a fade-out had left: no step either way
            then = self._hist[err.answers % HISTORY] or est
            cmd = scheme.master_torque(self.law, dt, qm, qmd, g, then, err)
            tau, g_part, self.e, self.active = cmd.tau, cmd.gravity, cmd.e, cmd.active
            alpha = (now - self._t_link_up) / self.safety.ramp_s
            if alpha < 1.0:
                a = max(0.0, alpha)
                f = self._ramp_from
                tau = (f[0] + a * (tau[0] - f[0]), f[1] + a * (tau[1] - f[1]), f[2] + a * (tau[2] - f[2]))
        tau = scheme.master_passivity(tau, g_part, qmd, dt)
        # the books count what the device applies (its torque limits) beyond the weight carried
        tc = clip3(tau, self.torque_limit)
        self.observer.hold(tc[0] - g_part[0], tc[1] - g_part[1], tc[2] - g_part[2])
        self._tau = tau
        self.seq += 1
        self._hist[self.seq % HISTORY] = est
        return tau, MasterState(self.seq, now, qm, qmd, qmdd, self.observer.energy(),
                                scheme.master_extension(tc, g_part, qmd))
