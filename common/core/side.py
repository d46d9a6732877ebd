"""The side: one object per role that runs one tick of that role, the same everywhere.

A side owns a control core (``cores``), a protocol endpoint (``protocol``) and a device
(any backend of ``common.hal``).  It opens no socket and reads no clock: the caller
passes ``now`` and carries bytes.  Two calls make up its whole life:

* ``receive_datagram(data, now)``: one datagram from the peer, through the endpoint's
  checks into the core (the daemons call it when a datagram arrives, the virtual runner
  when its delay line releases one);
* ``tick(now)``: the per-tick sequence, written once for both roles, in this order:
  link watchdog (link loss reaches the core there, once), device read, a non-finite
  reading refused, core step,
  guarded write (a non-finite torque never reaches the device), datagrams out (data
  only once the endpoint is bound, hellos when the endpoint says so), trace row.
  It returns the datagrams to send; ``row()`` is the tick's trace row (``COLUMNS``),
  built only when asked for, and ``link_ok`` says whether the link was up.

The daemons (``common.runtime.daemon``) and the virtual runner
(``common.experiments.virtual``) drive exactly these objects, so a virtual run passes
every message through the same encoder and decoder as the wire.
"""

from __future__ import annotations

import logging
from typing import Any, Callable, ClassVar, Final

from ..hal.device import NO_OPERATOR, Device
from ..model import compiled
from .cores import MasterCore, SlaveCore, command, finite3
from .events import DataReceived, LinkDown, PeerBye, PeerHello, PeerSession, Rejected
from .protocol import Endpoint
from .ratelog import RateLimitedLog

# refusals that say the peer (or the network) sent something wrong: a WARNING, at most one
# line a second per reason with its count.  too_old and unbound are what delay and restarts
# do: INFO, rate-limited alike.  stale and duplicate are no refusals (rx_stale counts them).
BENIGN_REASONS: Final = frozenset(("too_old", "unbound"))
NOT_REFUSALS: Final = frozenset(("stale", "duplicate"))
LOG_EVERY_S: Final = 1.0

ZERO = (0.0, 0.0, 0.0)


def _hand_columns(dev: Device) -> tuple[tuple[float, float, float], tuple[float, float, float, float, float]]:
    """A master row's ground truth: the simulated operator's hand torque and what it felt
    (``Device.truth``); zero and NaN on a device that knows none (hardware)."""
    truth = dev.truth
    if truth is None:
        return ZERO, NO_OPERATOR
    return truth.env_torque(), truth.operator_audit()
NAN: Final = float("nan")

NOT_STARTED: Final = 1e12  # a scenario time origin far in the future: the script stays at its first waypoint


class Side:
    """What both roles share; ``MasterSide`` and ``SlaveSide`` fill in the role."""

    role: ClassVar[str] = ""
    COLUMNS: ClassVar[tuple[str, ...]] = ()
    FORMATS: ClassVar[tuple[str, ...]] = ()

    def __init__(self, core: MasterCore | SlaveCore, endpoint: Endpoint, device: Device,
                 log: logging.Logger | None = None) -> None:
        self.core: Any = core  # a MasterCore or a SlaveCore: the role's subclass keeps it typed too
        self.endpoint = endpoint
        self.device = device
        self.log = log or logging.getLogger(f"teleop.{self.role}")
        self.link_ok = False
        # the last tick, for row(): its reading, message, time and whether the reading was usable
        self._last_q: tuple[float, float, float] = (NAN, NAN, NAN)
        self._last_msg: Any = None
        self._last_now = 0.0
        self._last_readable = False
        self.link_ups = 0
        self.link_downs = 0
        """Watchdog trips: the peer silent past the timeout (a BYE closes the link, no trip)."""
        self.faults = 0
        self.fault_log: list[str] = []
        """The first faults, one line each, for summaries."""
        self.observe_delay: Callable[[float], None] | None = None
        """Called with each accepted message's one-way delay (the daemon's telemetry)."""
        self._first_tick = True
        self._logged_transitions = 0
        self.rate_log = RateLimitedLog(self.log, LOG_EVERY_S)  # what a peer can make happen often
        self._prefiltered_said = 0

    # -- datagrams in ------------------------------------------------------------------
    def receive_datagram(self, data: bytes, now: float, addr: object = None) -> None:
        for ev in self.endpoint.receive_datagram(data, now, addr):
            if isinstance(ev, DataReceived):  # (StateReceived or ErrorsReceived: a native test when compiled)
                if self.observe_delay is not None:
                    self.observe_delay(ev.delay)
                self._take(ev.msg, now)
            elif isinstance(ev, PeerSession):
                if ev.restarted:
                    self.rate_log.note("peer_restart", now, logging.WARNING,
                                       "peer restarted %d time(s), latest new session %x: tracking resets", ev.session)
                    self._link_lost(now)
                else:  # (a flood of HELLOs before the binding is verified: many, so rate-limited too)
                    self.rate_log.note("peer_session", now, logging.INFO, "%d peer session(s) heard, latest %x",
                                       ev.session)
            elif isinstance(ev, PeerBye):
                self.log.info("peer said bye: link closed, device to its safe state")
                self._link_lost(now)
            elif isinstance(ev, Rejected) and ev.reason not in NOT_REFUSALS:
                self._rejected(ev.reason, now)
            elif isinstance(ev, PeerHello) and ev.session != self.endpoint.peer_session:
                # a peer restarted, or a recording: it binds nothing until it echoes our challenge
                self.rate_log.note("challenge", now, logging.INFO, "%d HELLO(s) of session %x, which has not heard "
                                   "this one: answered with a challenge, the bound peer kept", ev.session)

    def _rejected(self, reason: str, now: float) -> None:
        """No silent fault: a refused datagram is logged at once, then at most once a second per reason."""
        self.rate_log.note(reason, now, logging.INFO if reason in BENIGN_REASONS else logging.WARNING,
                           "refused %d datagram(s): %s (counted in the summary's rejected_by_reason; nothing of "
                           "them reached the %s)", reason, self.role)

    def _say_prefiltered(self, now: float) -> None:
        n = self.endpoint.counters.prefiltered
        self.rate_log.note("prefilter", now, logging.WARNING,
                           "refused %d datagram(s) by their first byte or size (not this protocol: counted in "
                           "rejected_by_reason as shape or size)", n=n - self._prefiltered_said)
        self._prefiltered_said = n

    def _take(self, msg, now: float) -> None:
        raise NotImplementedError

    # the core's per-tick calls, made by the role's subclass on its typed core (a native
    # call when compiled, where a call on ``self.core`` would go through Python)
    def _step(self, now: float, q: tuple[float, float, float]) -> tuple[tuple[float, float, float], Any]:
        raise NotImplementedError

    def _link_lost(self, now: float) -> None:
        raise NotImplementedError

    def _transitions_made(self) -> int:
        raise NotImplementedError

    # -- the tick ------------------------------------------------------------------------
    def tick(self, now: float) -> list[bytes]:
        ep = self.endpoint
        if ep.counters.prefiltered != self._prefiltered_said:
            self._say_prefiltered(now)
        self.rate_log.flush(now)
        for ev in ep.poll(now):
            if type(ev) is LinkDown:
                self.link_downs += 1
                self.log.warning("link down: %s; device to its safe state", ev.reason)
                self._link_lost(now)
        link_ok = ep.link_ok(now)
        if link_ok is not self.link_ok:
            self._link_changed(link_ok)
        dev = self.device
        if self._first_tick:
            self._first_tick = False
            dev.sync_clock(now)
            self._started(now)
        if self._waiting_for_link and link_ok:
            self._link_first_up(now)
        q = dev.read(now).q
        out: list[bytes] = []
        if not finite3(q):  # a NaN or an infinity anywhere
            dev.write(ZERO, now)
            self._last_q, self._last_msg, self._last_now, self._last_readable = q, None, now, False
            msg = None
        else:
            # (link loss reaches the core once: the watchdog's LinkDown above, or a BYE or a
            # restart in receive_datagram; the link is never down while the core holds a peer message)
            tau, msg = self._step(now, q)
            if not finite3(tau):
                self._fault(tau, now)
                tau = self._safe_torque(now)
            command(dev, tau, now)  # the safe torque too non-finite: zero, device disabled
            if self._transitions_made() > self._logged_transitions:
                self._log_transitions()
            self._last_q, self._last_msg, self._last_now, self._last_readable = q, msg, now, True
            if msg is not None and ep.peer_session is not None:  # bound: the peer will accept it
                out.append(self._encode(msg, now))
        hello = ep.hello_due(now)
        if hello is not None:
            out.append(hello)
        return out

    def _link_changed(self, link_ok: bool) -> None:
        if link_ok:
            self.link_ups += 1
            self.log.info("link up")
        self.link_ok = link_ok

    def _fault(self, tau, now: float) -> None:
        """No silent fault: logged at once (ERROR), counted, in the trace and the summary."""
        self.faults += 1
        what = self.SAFE_STATE
        if len(self.fault_log) < 100:
            self.fault_log.append(f"t={now:.4f}: {self.role} non-finite torque; {what}")
        if self.faults == 1 or self.faults % 1000 == 0:
            self.log.error("non-finite torque %s: %s (faults so far: %d)", tau, what, self.faults)

    SAFE_STATE: ClassVar[str] = ""

    def _safe_torque(self, now: float):
        raise NotImplementedError

    def row(self) -> tuple:
        """The trace row of the last tick (``COLUMNS``)."""
        q = self._last_q
        return self._row(q, self._last_msg, self._last_now) if self._last_readable else self._row_unreadable(q)

    def _log_transitions(self) -> None:
        tr = self.core.transitions
        for (_, a, ev, b) in tr[self._logged_transitions:]:
            why = self.core.limit_reason if ev == "limit" else None
            self.log.info("%s: %s -> %s on %s%s", self.role, a, b, ev, f" ({why})" if why else "")
        self._logged_transitions = len(tr)
        if len(tr) > 1000:  # keep memory flat on a flapping link
            del tr[:500]
            self._logged_transitions = len(tr)

    # -- role hooks ----------------------------------------------------------------------
    _waiting_for_link = False
    """True while the role waits for the link's first coming up (``_link_first_up``)."""

    def _started(self, now: float) -> None:
        pass

    def _link_first_up(self, now: float) -> None:
        pass

    def _encode(self, msg, now: float) -> bytes:
        raise NotImplementedError

    def _row(self, q, msg, now: float) -> tuple:
        raise NotImplementedError

    def _row_unreadable(self, q) -> tuple:
        raise NotImplementedError

    def summary(self) -> dict:
        dev = self.device
        return {"core_stale": self.core.stale, "faults": self.faults, "fault_log": self.fault_log, "device": dev.name,
                "physics_step": dev.kernel, "loop_modules": compiled.status(), "link_ups": self.link_ups, "link_downs": self.link_downs}


class MasterSide(Side):
    """Master: read the operator's device, send its state, feed back eq 25 from the slave's errors.

    Safe state until the link is up, and whenever it is down: zero torque.  A simulated
    operator starts its script when the link first comes up (``script_start="link_up"``,
    the daemons: a person starts once the slave follows) or at the first tick
    (``"first_tick"``, the virtual runner, whose traces count time from there).
    """

    role: ClassVar[str] = "master"
    COLUMNS: ClassVar[tuple[str, ...]] = ("q_m1", "q_m2", "q_m3", "e_m1", "e_m2", "e_m3", "tau_h1", "tau_h2", "tau_h3",
               "script_t", "seq", "answers", "mode", "faults", "qd_m1", "qd_m2", "qd_m3", "energy_m",
               "tau_op1", "tau_op2", "tau_op3", "felt_op1", "felt_op2", "felt_op3", "op_state", "op_clock",
               "clutch", "feedback_gain", "clutch_offset1", "clutch_offset2", "clutch_offset3")
    FORMATS: ClassVar[tuple[str, ...]] = (("%.7g",) * 9 + ("%.6f", "%d", "%d", "%d", "%d") + ("%.7g",) * 3 + ("%.9g",)
                                          + ("%.7g",) * 7 + ("%.6f",) + ("%d", "%.4g") + ("%.7g",) * 3)

    def __init__(self, core: MasterCore, endpoint: Endpoint, device: Device, log: logging.Logger | None = None,
                 script_start: str = "link_up") -> None:
        if script_start not in ("link_up", "first_tick"):
            raise ValueError(f"script_start must be link_up or first_tick, got {script_start!r}")
        super().__init__(core, endpoint, device, log)
        self.mcore = core
        self.script_start = script_start
        self.script_started: float | None = None
        # the simulated operator holds its start pose until its script starts
        device.start_scenario(NOT_STARTED)

    SAFE_STATE: ClassVar[str] = "zero torque (the operator holds the master)"

    def _safe_torque(self, now: float):
        return ZERO

    def _take(self, msg, now: float) -> None:
        self.mcore.on_errors(msg, now)

    def _step(self, now: float, q: tuple[float, float, float]) -> tuple[tuple[float, float, float], Any]:
        return self.mcore.step(now, q)

    def _link_lost(self, now: float) -> None:
        self.mcore.link_lost(now)

    def _transitions_made(self) -> int:
        return len(self.mcore.transitions)

    def _started(self, now: float) -> None:
        if self.script_start == "first_tick":
            self._link_first_up(now)
        else:
            self._waiting_for_link = True

    def _link_first_up(self, now: float) -> None:
        self._waiting_for_link = False
        self.script_started = now
        self.device.start_scenario(now)

    def _encode(self, msg, now: float) -> bytes:
        return self.endpoint.encode_state(msg, now)

    def _row(self, q, state, now: float) -> tuple:
        core = self.mcore
        e = core.e
        applied = self.device.applied
        latest = core.latest
        script_t = now - self.script_started if self.script_started is not None else -1.0
        qd = core.last[1]
        dev = self.device
        hand, op = _hand_columns(dev)
        off = dev.clutch_offset
        return (q[0], q[1], q[2], e[0], e[1], e[2], applied[0], applied[1], applied[2], script_t,
                state.seq, latest.answers if latest is not None else 0, int(core.mode), self.faults,
                qd[0], qd[1], qd[2], core.observer.total(), hand[0], hand[1], hand[2], op[0], op[1], op[2], op[3], op[4],
                dev.clutched, dev.feedback_gain, off[0], off[1], off[2])

    def _row_unreadable(self, q) -> tuple:
        dev = self.device
        hand, op = _hand_columns(dev)
        off = dev.clutch_offset
        return (q[0], q[1], q[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, self.core.seq, 0, int(self.core.mode),
                self.faults, NAN, NAN, NAN, self.core.observer.total(), hand[0], hand[1], hand[2],
                op[0], op[1], op[2], op[3], op[4], dev.clutched, dev.feedback_gain, off[0], off[1], off[2])

    def summary(self) -> dict:
        return {**super().summary(), "core_unmatched": self.core.unmatched, "script_started": self.script_started}


class SlaveSide(Side):
    """Slave: track the master's state with eq 24 and send back the errors.

    Safe state until the link is up and whenever it is down: hold (gravity compensation
    with damping).  ``q_ref*`` in the row is the master position tracked this tick and
    ``ref_age_ms`` how old it is on this host's clock, so the delay is visible per tick.
    """

    role: ClassVar[str] = "slave"
    COLUMNS: ClassVar[tuple[str, ...]] = ("q_s1", "q_s2", "q_s3", "tau_s1", "tau_s2", "tau_s3", "contact", "e_s1", "e_s2", "e_s3",
               "contact_mask", "mode", "answers", "q_ref1", "q_ref2", "q_ref3", "ref_age_ms", "faults",
               "qd_s1", "qd_s2", "qd_s3", "energy_s", "tau_env1", "tau_env2", "tau_env3")
    FORMATS: ClassVar[tuple[str, ...]] = ("%.7g",) * 6 + ("%d",) + ("%.7g",) * 3 + ("%d", "%d", "%d") + ("%.7g",) * 3 + ("%.3f", "%d") \
        + ("%.7g",) * 3 + ("%.9g",) + ("%.7g",) * 3

    SAFE_STATE: ClassVar[str] = "the slave holds (gravity compensation with damping), never zero torque while a joint can fall"

    def _safe_torque(self, now: float):
        self.core.trip("non-finite torque", now)
        return self.core.hold_torque_now()

    def __init__(self, core: SlaveCore, endpoint: Endpoint, device: Device, log: logging.Logger | None = None) -> None:
        super().__init__(core, endpoint, device, log)
        self.score = core

    def _take(self, msg, now: float) -> None:
        self.score.on_state(msg, now)

    def _step(self, now: float, q: tuple[float, float, float]) -> tuple[tuple[float, float, float], Any]:
        return self.score.step(now, q)

    def _link_lost(self, now: float) -> None:
        self.score.link_lost(now)

    def _transitions_made(self) -> int:
        return len(self.score.transitions)

    def _started(self, now: float) -> None:
        self.device.start_scenario(now)  # the obstacles' clock

    def _encode(self, msg, now: float) -> bytes:
        return self.endpoint.encode_errors(msg, now)

    def _row(self, q, errors, now: float) -> tuple:
        core = self.score
        dev = self.device
        applied = dev.applied
        e = core.e if errors is not None else ZERO
        ref = core.latest
        if ref is not None:
            r1, r2, r3 = ref.q
            age = (now - ref.t_send) * 1000.0
        else:
            r1 = r2 = r3 = age = NAN
        truth = dev.truth
        mask = truth.contact_mask() if truth is not None else 0
        env = truth.env_torque() if truth is not None else ZERO
        return (q[0], q[1], q[2], applied[0], applied[1], applied[2], int(mask != 0),
                e[0], e[1], e[2], mask, int(core.mode),
                errors.answers if errors is not None else 0, r1, r2, r3, age, self.faults,
                core.last[1][0], core.last[1][1], core.last[1][2], core.observer.total(), env[0], env[1], env[2])

    def _row_unreadable(self, q) -> tuple:
        truth = self.device.truth
        env = truth.env_torque() if truth is not None else ZERO
        return (q[0], q[1], q[2], 0.0, 0.0, 0.0, 0, 0.0, 0.0, 0.0, 0, int(self.core.mode), 0, NAN, NAN, NAN, NAN,
                self.faults, NAN, NAN, NAN, self.core.observer.total(), env[0], env[1], env[2])
