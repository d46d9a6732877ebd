"""Wire protocol between the master and slave, without I/O (docs/protocol.md).

``Endpoint`` is the whole protocol for one side, as aioquic's connection is: bytes and
time in (``receive_datagram(data, now)``), events and bytes out (``encode_*``,
``hello_due(now)``, ``poll(now)``).  The hello schedule and the peer-restart policy are
inside it; the daemons and the virtual runner only carry its bytes.  Following h11, the
link states and every transition are in one table (``LINK_TRANSITIONS``), and what the
peer does wrong becomes a counted ``Rejected`` event, never an exception.

The link is UP only while bound data (STATE or ERRORS) arrives: a HELLO binds the two
sessions but raises nothing, so under a long delay the link comes up when the first data
arrives, a delay later, and the watchdog never sees a HELLO followed by silence.

Datagram: one msgpack array, self-contained, followed by a MAC when a key is set::

    [version, type, session, peer_session, seq, t_send, answers, *payload] || HMAC-SHA256(key, body)[:16]

``version`` = 1; ``type`` 1 HELLO, 2 STATE, 3 ERRORS, 4 BYE; ``session`` a random
63-bit id drawn at every start of the sender; ``peer_session`` the receiver's session
as the sender last heard it (0 before it has): STATE and ERRORS are accepted only when
it is the receiver's current session, so nothing recorded in an earlier session of the
receiver can be replayed into this one; ``seq`` the sequence number of the STATE or ERRORS
(the control core's counter, 1, 2, ... per session; HELLO and BYE repeat the last
one sent and are exempt from the sequence check); ``t_send`` the sender's monotonic clock, s;
``answers`` the seq of the STATE an ERRORS was computed from (0 otherwise).
STATE payload: q1..3, qd1..3, qdd1..3 (9 float64); ERRORS payload: e1..3,
ed1..3, edd1..3 (9 float64) and the slave status (int).
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import math
import secrets
from dataclasses import dataclass, field
from typing import NamedTuple, Union

import msgpack

from .messages import MasterState, SlaveErrors

VERSION = 1
HELLO, STATE, ERRORS, BYE = 1, 2, 3, 4
MAX_DATAGRAM = 512
_HEADER = 7
MAC_LEN = 16
WINDOW = 64  # anti-replay window on sequence numbers, as IPsec and DTLS
_LENGTHS = {HELLO: _HEADER, BYE: _HEADER, STATE: _HEADER + 9, ERRORS: _HEADER + 10}
_U63 = (1 << 63) - 1
_FIRST_BYTES = frozenset((0x90 | _HEADER, 0xDC))


def new_session_id() -> int:
    return secrets.randbits(63) or 1


# -- events -------------------------------------------------------------------------

class StateReceived(NamedTuple):
    msg: MasterState
    delay: float  # now - t_send, s (one-way delay when both clocks are one host's)


class ErrorsReceived(NamedTuple):
    msg: SlaveErrors
    delay: float


class PeerHello(NamedTuple):
    session: int
    knows_us: bool = True  # False: the peer has not heard our current session yet (answered with a HELLO)


class PeerSession(NamedTuple):
    """The peer's session changed: its first one, or a restart (``restarted``)."""

    session: int
    restarted: bool


class PeerBye(NamedTuple):
    session: int


class Rejected(NamedTuple):
    reason: str


class LinkUp(NamedTuple):
    session: int


class LinkDown(NamedTuple):
    reason: str


Event = Union[StateReceived, ErrorsReceived, PeerHello, PeerSession, PeerBye, Rejected, LinkUp, LinkDown]


# -- link state machine -------------------------------------------------------------

class Link(enum.Enum):
    WAITING = "waiting"    # no bound data from a peer yet
    UP = "up"              # bound data within the timeout
    DOWN = "down"          # the peer went silent past the timeout
    CLOSED = "closed"      # the peer said bye


LINK_TRANSITIONS: dict[tuple[Link, str], Link] = {
    (Link.WAITING, "valid"): Link.UP,
    (Link.UP, "valid"): Link.UP,
    (Link.DOWN, "valid"): Link.UP,
    (Link.CLOSED, "valid"): Link.UP,
    (Link.UP, "timeout"): Link.DOWN,
    (Link.UP, "bye"): Link.CLOSED,
    (Link.DOWN, "bye"): Link.CLOSED,
    (Link.WAITING, "bye"): Link.CLOSED,
    (Link.CLOSED, "bye"): Link.CLOSED,
    (Link.WAITING, "timeout"): Link.WAITING,
    (Link.DOWN, "timeout"): Link.DOWN,
    (Link.CLOSED, "timeout"): Link.CLOSED,
}


@dataclass
class Counters:
    tx: int = 0
    rx: int = 0
    rx_accepted: int = 0
    rx_rejected: int = 0
    rx_stale: int = 0
    rx_duplicate: int = 0
    peer_restarts: int = 0
    rejected_by_reason: dict[str, int] = field(default_factory=dict)


def _unpack(data: bytes):
    return msgpack.unpackb(data, raw=False, use_list=True, strict_map_key=True,
                           max_str_len=0, max_bin_len=0, max_array_len=32, max_map_len=0, max_ext_len=0)


def _finite_floats(values) -> bool:
    for v in values:
        if type(v) is not float or not math.isfinite(v):
            return False
    return True


class Endpoint:
    """One side of the link.  ``role`` is "master" (sends STATE, takes ERRORS) or "slave"."""

    def __init__(self, role: str, session: int | None = None, link_timeout_s: float = 0.025,
                 key: bytes | None = None, max_age_s: float | None = None,
                 hello_interval_s: float = 0.1) -> None:
        if role not in ("master", "slave"):
            raise ValueError(role)
        if key is not None and len(key) < 16:
            raise ValueError("a key needs at least 16 bytes")
        self.role = role
        self.session = session if session is not None else new_session_id()
        self.link_timeout = float(link_timeout_s)
        self.key = key
        self.max_age = max_age_s
        self._window = 0  # bit i set: seq (peer_seq - i) was accepted
        self.expect = ERRORS if role == "master" else STATE
        self.seq = 0
        self.peer_session: int | None = None
        self.peer_seq = 0
        self.last_rx: float | None = None
        self.link = Link.WAITING
        self.counters = Counters()
        self.hello_interval = float(hello_interval_s)
        self._next_hello = -math.inf
        self._next_hello_reply = -math.inf
        self._packer = msgpack.Packer(use_bin_type=True, use_single_float=False)

    # -- state machine -------------------------------------------------------------
    def _transition(self, event: str) -> tuple[Link, Link]:
        before = self.link
        self.link = LINK_TRANSITIONS[(before, event)]
        return before, self.link

    def link_ok(self, now: float) -> bool:
        return self.link is Link.UP and self.last_rx is not None and now - self.last_rx <= self.link_timeout

    def poll(self, now: float) -> list[Event] | tuple[()]:
        """Timer: the link goes down when nothing valid arrived for ``link_timeout``."""
        if self.link is Link.UP and self.last_rx is not None and now - self.last_rx > self.link_timeout:
            self._transition("timeout")
            return [LinkDown(f"no valid datagram for {self.link_timeout * 1000:.0f} ms")]
        return ()

    def _reject(self, reason: str) -> Rejected:
        c = self.counters
        c.rx_rejected += 1
        c.rejected_by_reason[reason] = c.rejected_by_reason.get(reason, 0) + 1
        return Rejected(reason)

    # -- receiving -----------------------------------------------------------------
    def quick_reject(self, data: bytes) -> bool:
        """The one-byte test of ``receive_datagram``, alone: True (and counted) for junk.

        The asyncio endpoint calls it first, before reading the clock, so that a flood
        costs as little per datagram as the event loop allows.
        """
        if data and len(data) <= MAX_DATAGRAM and data[0] in _FIRST_BYTES:
            return False
        c = self.counters
        c.rx += 1
        reason = "shape" if data and len(data) <= MAX_DATAGRAM else "size"
        c.rx_rejected += 1
        c.rejected_by_reason[reason] = c.rejected_by_reason.get(reason, 0) + 1
        return True

    def receive_datagram(self, data: bytes, now: float) -> list[Event]:
        """Parse and check one datagram; every outcome is counted, nothing raises."""
        self.counters.rx += 1
        if not isinstance(data, (bytes, bytearray, memoryview)) or len(data) > MAX_DATAGRAM or len(data) == 0:
            return [self._reject("size")]
        data = bytes(data)
        # every valid body starts with a msgpack array header of 7 (fixarray) or 16-17
        # (array16) elements: refusing anything else here costs a byte compare, which keeps
        # a flood of junk from delaying the real datagrams queued behind it
        if data[0] not in _FIRST_BYTES:
            return [self._reject("shape")]
        if self.key is not None:
            if len(data) <= MAC_LEN:
                return [self._reject("mac")]
            body, mac = data[:-MAC_LEN], data[-MAC_LEN:]
            if not hmac.compare_digest(mac, hmac.new(self.key, body, hashlib.sha256).digest()[:MAC_LEN]):
                return [self._reject("mac")]
            data = body
        try:
            d = _unpack(data)
        except Exception:  # msgpack raises several types on junk: all mean the same here
            return [self._reject("not_msgpack")]
        if type(d) is not list or len(d) < _HEADER:
            return [self._reject("shape")]
        version, mtype, session, echo, seq, t_send, answers = d[:_HEADER]
        if type(version) is not int or version != VERSION:
            return [self._reject("version")]
        if type(mtype) is not int or mtype not in _LENGTHS:
            return [self._reject("type")]
        if len(d) != _LENGTHS[mtype]:
            return [self._reject("length")]
        if (type(session) is not int or not 0 < session <= _U63 or type(echo) is not int or not 0 <= echo <= _U63
                or type(seq) is not int or not 0 <= seq <= _U63
                or type(answers) is not int or not 0 <= answers <= _U63 or (seq == 0 and mtype in (STATE, ERRORS))):
            return [self._reject("header_field")]
        if type(t_send) is not float or not math.isfinite(t_send):
            return [self._reject("header_field")]
        if mtype in (STATE, ERRORS) and mtype != self.expect:
            return [self._reject("wrong_direction")]
        payload = d[_HEADER:]
        if mtype == STATE and not _finite_floats(payload):
            return [self._reject("payload")]
        if mtype == ERRORS and (not _finite_floats(payload[:9]) or type(payload[9]) is not int):
            return [self._reject("payload")]
        events: list[Event] = []
        bound = echo == self.session  # the sender has heard this very session of ours
        if mtype == BYE:
            if session != self.peer_session or not bound:
                return [self._reject("unbound")]
            self._transition("bye")
            self.last_rx = None
            self.counters.rx_accepted += 1
            return [PeerBye(session)]
        if mtype == HELLO:
            # a HELLO names a (possibly new) peer session and binds it; it never raises the
            # link: only bound data does
            if session != self.peer_session and (bound or echo == 0 or self.peer_session is None):
                events.append(self._new_peer_session(session))
            self.counters.rx_accepted += 1
            events.append(PeerHello(session, bound))
            if not bound and now >= self._next_hello_reply:
                # answer at once, so that the handshake takes one round trip, not a hello period
                self._next_hello = now
                self._next_hello_reply = now + 0.01
            return events
        if not bound:
            return [self._reject("unbound")]
        if session != self.peer_session:
            events.append(self._new_peer_session(session))  # it knows our session: our peer, restarted
        verdict = self._window_check(seq)
        if verdict is not None:
            events.append(Rejected(verdict))
            return events
        if self.max_age is not None and now - t_send > self.max_age:
            self.counters.rx_stale += 1
            events.append(Rejected("too_old"))
            return events
        self.last_rx = now
        self.counters.rx_accepted += 1
        before, after = self._transition("valid")
        if before is not Link.UP:
            events.append(LinkUp(session))
        p = payload
        if mtype == STATE:
            events.append(StateReceived(MasterState(seq, t_send, (p[0], p[1], p[2]), (p[3], p[4], p[5]),
                                                    (p[6], p[7], p[8])), now - t_send))
        else:
            events.append(ErrorsReceived(SlaveErrors(seq, t_send, answers, (p[0], p[1], p[2]), (p[3], p[4], p[5]),
                                                     (p[6], p[7], p[8]), p[9]), now - t_send))
        return events

    def _new_peer_session(self, session: int) -> PeerSession:
        restarted = self.peer_session is not None
        if restarted:
            self.counters.peer_restarts += 1
        self.peer_session = session
        self.peer_seq = 0
        self._window = 0
        return PeerSession(session, restarted)

    @property
    def bound(self) -> bool:
        """The peer's session is known: data sent now carries it and will be accepted."""
        return self.peer_session is not None

    def hello_due(self, now: float) -> bytes | None:
        """A HELLO when one is due: at the start, every ``hello_interval`` while the link is
        not up, and at once (at most every 10 ms) after a HELLO from a peer that does not
        know our session yet.  None otherwise."""
        if now < self._next_hello:
            return None
        started = self._next_hello > -math.inf
        self._next_hello = now + self.hello_interval
        if started and self.link_ok(now):
            return None  # the link carries data: look again in a hello interval
        return self.encode_hello(now)

    def _window_check(self, seq: int) -> str | None:
        """Sliding anti-replay window: newest accepted; inside the window once; older refused."""
        top = self.peer_seq
        if seq > top:
            shift = seq - top
            self._window = ((self._window << shift) | 1) & ((1 << WINDOW) - 1) if shift < WINDOW else 1
            self.peer_seq = seq
            return None
        off = top - seq
        if off >= WINDOW:
            self.counters.rx_stale += 1
            return "stale"
        bit = 1 << off
        if self._window & bit:
            self.counters.rx_duplicate += 1
            return "duplicate"
        self._window |= bit
        self.counters.rx_stale += 1  # late but genuine: counted, never used for control
        return "stale"

    # -- sending -------------------------------------------------------------------
    def _data_seq(self, seq: int) -> int:
        if seq <= self.seq:
            raise ValueError(f"sequence numbers must increase: {seq} after {self.seq}")  # local misuse
        self.seq = seq
        self.counters.tx += 1
        return seq

    def _seal(self, body: bytes) -> bytes:
        if self.key is None:
            return body
        return body + hmac.new(self.key, body, hashlib.sha256).digest()[:MAC_LEN]

    @property
    def _echo(self) -> int:
        return self.peer_session or 0

    def encode_hello(self, now: float) -> bytes:
        self.counters.tx += 1
        return self._seal(self._packer.pack([VERSION, HELLO, self.session, self._echo, self.seq, float(now), 0]))

    def encode_bye(self, now: float) -> bytes:
        self.counters.tx += 1
        return self._seal(self._packer.pack([VERSION, BYE, self.session, self._echo, self.seq, float(now), 0]))

    def encode_state(self, m: MasterState, now: float) -> bytes:
        q, qd, qdd = m.q, m.qd, m.qdd
        return self._seal(self._packer.pack([
            VERSION, STATE, self.session, self._echo, self._data_seq(m.seq), float(now), 0,
            float(q[0]), float(q[1]), float(q[2]), float(qd[0]), float(qd[1]), float(qd[2]),
            float(qdd[0]), float(qdd[1]), float(qdd[2])]))

    def encode_errors(self, m: SlaveErrors, now: float) -> bytes:
        e, ed, edd = m.e, m.ed, m.edd
        return self._seal(self._packer.pack([
            VERSION, ERRORS, self.session, self._echo, self._data_seq(m.seq), float(now), int(m.answers),
            float(e[0]), float(e[1]), float(e[2]), float(ed[0]), float(ed[1]), float(ed[2]),
            float(edd[0]), float(edd[1]), float(edd[2]), int(m.status)]))
