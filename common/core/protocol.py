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

The datagram format (version 3: a msgpack array and an integrity trailer, CRC-32 or a
MAC) and its strict decoder are in ``wire``; the bounds a message must satisfy before use
in ``plausibility``.  docs/protocol.md is the specification, with the receive checks in
their order.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import secrets
from typing import Final

from . import datagram
from .events import (LINK_TRANSITIONS, Counters, DataReceived, ErrorsReceived, Event, Link, LinkDown, LinkUp,
                     PeerBye, PeerHello, PeerSession, Rejected, StateReceived)
from .messages import MasterState, SlaveErrors
from .plausibility import Bounds
from .wire import (BYE, CRC_LEN, ERRORS, FIRST_BYTES, HELLO, MAC_LEN, MAX_DATAGRAM, STATE, VERSION, crc,
                   decode, decode_sealed, encode, errors_of, state_of, version_of)

__all__ = ["BYE", "ERRORS", "HELLO", "MAX_DATAGRAM", "STATE", "VERSION", "Endpoint", "Link", "LINK_TRANSITIONS",
           # its events (common.core.events), named here too
           "DataReceived", "Event", "ErrorsReceived", "LinkDown", "LinkUp", "PeerBye", "PeerHello", "PeerSession",
           "Rejected", "StateReceived"]

WINDOW: Final = 64  # anti-replay window on sequence numbers, as IPsec and DTLS
WINDOW_MASK: Final = (1 << WINDOW) - 1
MAX_RATE_HZ: Final = 20000.0  # the fastest a peer can count its seq (the settings' maximum rate)
SEQ_SLACK: Final = 2 * WINDOW  # a seq may lead the elapsed time by this much (queued, reordered)
FUTURE_TOLERANCE_S: Final = 0.005  # a t_send ahead of our clock by more (one host's clock) is forged or corrupt
REPLY_EVERY_S: Final = 0.01  # a HELLO answered at once, but at most this often (a flood costs 100/s)


def new_session_id() -> int:
    return secrets.randbits(63) or 1


# where each field is in a decoded datagram (wire.decode's tuple), from the declaration
# (common.core.datagram): read by name, never by a number of its own
_TYPE: Final = datagram.HELLO.at("type")
_SESSION: Final = datagram.HELLO.at("session")
_ECHO: Final = datagram.HELLO.at("peer_session")
_SEQ: Final = datagram.HELLO.at("seq")
_T_SEND: Final = datagram.HELLO.at("t_send")
_S_SCHEME: Final = datagram.STATE.at("scheme")
_E_SCHEME: Final = datagram.ERRORS.at("scheme")
_UP: Final = Link.UP  # read on every datagram and tick: a C static, not a lookup in the class


class Endpoint:
    """One side of the link.  ``role`` is "master" (sends STATE, takes ERRORS) or "slave"."""

    def __init__(self, role: str, session: int | None = None, link_timeout_s: float = 0.025,
                 key: bytes | None = None, max_age_s: float | None = None,
                 hello_interval_s: float = 0.1, bounds: Bounds | None = None, scheme: int = 0) -> None:
        if role not in ("master", "slave"):
            raise ValueError(role)
        self.scheme = int(scheme)  # common.core.schemes.SCHEME_CODES: data of another scheme is refused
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
        self.peer_addr: object = None  # pinned when bound: data or HELLO from elsewhere is refused (``address``)
        self._verified = False  # the bound peer has echoed our current session: only a fresh datagram replaces it
        self._based = False  # the window has its base: the first accepted data of this peer session
        self._peer_t = -math.inf  # the newest t_send heard from the bound peer session (its host's clock)
        self.peer_seq = 0
        self.last_rx: float | None = None
        # the last valid datagram of the bound peer, data or BYE (last_rx, which the link's
        # timeout reads, is cleared by a BYE): how long the peer has been silent
        self.last_heard: float | None = None
        self.link = Link.WAITING
        self.counters = Counters()
        self.hello_interval = float(hello_interval_s)
        self.bounds = bounds or Bounds()
        self._t_seq = -math.inf  # when peer_seq was last set (or the session learnt): bounds a seq jump
        self._trailer = MAC_LEN if key is not None else CRC_LEN
        self._next_hello = -math.inf
        self._next_hello_reply = -math.inf
        self._reply_due = False  # a HELLO to send at once (an answer, or news of a new binding)

    # -- state machine -------------------------------------------------------------
    def _transition(self, event: str) -> tuple[Link, Link]:
        before = self.link
        self.link = LINK_TRANSITIONS[(before, event)]
        return before, self.link

    def link_ok(self, now: float) -> bool:
        return self.link is _UP and self.last_rx is not None and now - self.last_rx <= self.link_timeout

    def poll(self, now: float) -> list[Event] | tuple[()]:
        """Timer: the link goes down when nothing valid arrived for ``link_timeout``."""
        if self.link is _UP and self.last_rx is not None and now - self.last_rx > self.link_timeout:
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
        if data and len(data) <= MAX_DATAGRAM and data[0] in FIRST_BYTES:
            return False
        c = self.counters
        c.rx += 1
        reason = "shape" if data and len(data) <= MAX_DATAGRAM else "size"
        c.rx_rejected += 1
        c.prefiltered += 1
        c.rejected_by_reason[reason] = c.rejected_by_reason.get(reason, 0) + 1
        return True

    def receive_datagram(self, data: bytes, now: float, addr: object = None) -> list[Event]:
        """Check one datagram in the documented order; every outcome is counted, nothing raises.

        ``addr`` is where it came from (the daemons pass the socket's source address; None
        in memory, where there is one link): once bound, only the peer's address is heard."""
        self.counters.rx += 1
        if type(data) is not bytes:
            if not isinstance(data, (bytearray, memoryview)):
                return [self._reject("size")]
            data = bytes(data)
        n = len(data)
        if n == 0 or n > MAX_DATAGRAM:
            return [self._reject("size")]
        # every valid body starts with a msgpack array header of 7 (fixarray) or 23-24
        # (array16) elements: refusing anything else here costs a byte compare, which keeps
        # a flood of junk from delaying the real datagrams queued behind it
        if data[0] not in FIRST_BYTES:
            return [self._reject("shape")]
        v = version_of(data)
        if v is not None and v != VERSION:
            return [self._reject("version")]  # a peer of another version: one clear reason
        t = self._trailer
        if n <= t:
            return [self._reject("mac" if self.key is not None else "integrity")]
        if self.key is not None:
            body, check = data[:-t], data[-t:]
            if not hmac.compare_digest(check, hmac.new(self.key, body, hashlib.sha256).digest()[:MAC_LEN]):
                return [self._reject("mac")]
            d = decode(body, self.bounds)  # the format, then plausibility (wire, plausibility)
        else:
            d = decode_sealed(data, self.bounds)  # the CRC, the format, then plausibility
        if isinstance(d, str):
            return [self._reject(d)]
        # the decoder's types, declared: compiled, the checks below are native comparisons
        mtype: int = d[_TYPE]
        session: int = d[_SESSION]
        echo: int = d[_ECHO]
        seq: int = d[_SEQ]
        t_send: float = d[_T_SEND]
        if mtype != HELLO and mtype != BYE and mtype != self.expect:
            return [self._reject("wrong_direction")]
        # fresh: it echoes our current session, drawn at random at our start, so it was made
        # after that start by someone who heard us (with a key: our peer, under the MAC)
        fresh = echo == self.session
        pinned = self.peer_addr
        from_peer = pinned is None or addr == pinned
        if mtype == HELLO:
            return self._hello(session, echo, fresh, from_peer, addr, t_send, now)
        if not fresh:
            return [self._reject("unbound")]
        if not from_peer and self._verified and (session == self.peer_session or self.key is None):
            # the bound peer's data from elsewhere, or without a key anything from elsewhere
            # (with a key, a fresh datagram of a new session is the peer restarted on a new port;
            # a pin set by a HELLO alone is provisional: data that echoes us moves it)
            return [self._reject("address")]
        if mtype == BYE:
            if session != self.peer_session:
                return [self._reject("unbound")]
            self._transition("bye")
            self.last_rx = None
            self.last_heard = now
            self.counters.rx_accepted += 1
            return [PeerBye(session)]
        scheme: int = d[_S_SCHEME if mtype == STATE else _E_SCHEME]
        if scheme != self.scheme:
            # a peer running another bilateral scheme: nothing it sends can be used here
            return [self._reject("scheme_mismatch")]
        if self.max_age is not None:  # one clock (one host): the age is known, before the window is touched
            if now - t_send > self.max_age:
                return [self._reject("too_old")]
            if t_send - now > FUTURE_TOLERANCE_S:
                return [self._reject("future")]
        events: list[Event] = []
        if session != self.peer_session:
            # it knows our session: our peer, restarted; its first data is the new window's base
            if self._older_than_peer(t_send, now):
                return [self._reject("stale_session")]
            events.append(self._new_peer_session(session, now, addr, t_send))
        self._verified = True
        if not self._based:
            # the first data of this peer session: its seq is the base, whatever the peer's
            # uptime (it counts from its own start), and the jump bound runs from here
            self._based = True
            self._window = 1
            self.peer_seq = seq
            self._t_seq = now
        elif seq > self.peer_seq + SEQ_SLACK + MAX_RATE_HZ * max(0.0, now - self._t_seq):
            # further ahead than the peer can have counted since we last heard it: corrupt or
            # forged; refused without touching the window, which it would poison
            events.append(self._reject("seq_jump"))
            return events
        else:
            verdict = self._window_check(seq, now)
            if verdict is not None:
                events.append(Rejected(verdict))
                return events
        self.last_rx = self.last_heard = now
        if not from_peer:
            self.peer_addr = addr
        if t_send > self._peer_t:
            self._peer_t = t_send
        self.counters.rx_accepted += 1
        if self.link is not _UP:  # (UP stays UP on valid: the table's self-transition)
            self._transition("valid")
            events.append(LinkUp(session))
        if mtype == STATE:
            events.append(StateReceived(state_of(d), now - t_send))
        else:
            events.append(ErrorsReceived(errors_of(d), now - t_send))
        return events

    def _hello(self, session: int, echo: int, fresh: bool, from_peer: bool, addr: object, t_send: float,
               now: float) -> list[Event]:
        """A HELLO names the sender's session; it binds, never raises the link (only data does).

        Who may (re)bind: a HELLO that echoes our current session (fresh: a replay of an
        earlier session cannot, our session is new at every start); any HELLO while we are
        unbound or only bound by a HELLO that never echoed us.  A HELLO of an unknown
        session that echoes nobody (0) is a peer that has not heard us, perhaps our peer
        restarted: the binding stays and the HELLO is answered, so the peer can echo us
        and prove it.  One that echoes another session of ours was recorded earlier."""
        events: list[Event] = []
        if session == self.peer_session:
            if not from_peer and self._verified and not (fresh and self.key is not None):
                return [self._reject("address")]
            if fresh:
                self._verified = True
            if addr is not None:
                self.peer_addr = addr
            if t_send > self._peer_t:
                self._peer_t = t_send
        elif fresh:
            if not from_peer and self._verified and self.key is None:
                return [self._reject("address")]
            if self._older_than_peer(t_send, now):
                return [self._reject("stale_session")]
            events.append(self._new_peer_session(session, now, addr, t_send))
            self._verified = True
            self._reply_due = True  # tell it at once that we heard it (it may send no data before)
        elif self.peer_session is None or not self._verified:
            events.append(self._new_peer_session(session, now, addr, t_send))
        elif not from_peer:
            return [self._reject("address")]
        elif echo != 0:
            return [self._reject("stale_hello")]  # echoes a session of ours that is not the current one
        self.counters.rx_accepted += 1
        events.append(PeerHello(session, fresh))
        if not fresh:
            self._reply_due = True  # answer at once: the handshake takes a round trip, not a hello period
        return events

    def _older_than_peer(self, t_send: float, now: float) -> bool:
        """A new session made before the bound peer's latest message, while that peer's data
        still flows: the peer's earlier incarnation (a recording, or in flight), not its
        restart.  Both incarnations stamp with the peer host's one monotonic clock."""
        return self._verified and t_send <= self._peer_t and self.link_ok(now)

    def _new_peer_session(self, session: int, now: float, addr: object, t_send: float) -> PeerSession:
        restarted = self.peer_session is not None and self._verified  # (not a binding by a HELLO alone)
        if restarted:
            self.counters.peer_restarts += 1
        self.peer_session = session
        self.peer_addr = addr
        self._verified = False
        self._peer_t = t_send
        self._based = False  # the window's base: this session's first accepted data
        self.peer_seq = 0
        self._window = 0
        self._t_seq = now
        return PeerSession(session, restarted)

    @property
    def bound(self) -> bool:
        """The peer's session is known: data sent now carries it and will be accepted."""
        return self.peer_session is not None

    def hello_due(self, now: float) -> bytes | None:
        """A HELLO when one is due: at the start, every ``hello_interval`` while the link is
        not up, and at once (at most every 10 ms, whatever the link) after a HELLO from a
        peer that does not know our session yet or when a new peer session is bound.  None
        otherwise."""
        if self._reply_due and now >= self._next_hello_reply:
            self._reply_due = False
            self._next_hello_reply = now + REPLY_EVERY_S
            self._next_hello = now + self.hello_interval
            return self.encode_hello(now)
        if now < self._next_hello:
            return None
        started = self._next_hello > -math.inf
        self._next_hello = now + self.hello_interval
        if started and self.link_ok(now):
            return None  # the link carries data: look again in a hello interval
        return self.encode_hello(now)

    def _window_check(self, seq: int, now: float) -> str | None:
        """Sliding anti-replay window: newest accepted; inside the window once; older refused."""
        top = self.peer_seq
        if seq == top + 1:  # the usual case
            w = self._window
            if w != WINDOW_MASK:  # (a full window stays full: 64 bits are a Python int, not a C one)
                self._window = ((w << 1) | 1) & WINDOW_MASK
            self.peer_seq = seq
            self._t_seq = now
            return None
        if seq > top:
            shift = seq - top
            self._window = ((self._window << shift) | 1) & ((1 << WINDOW) - 1) if shift < WINDOW else 1
            self.peer_seq = seq
            self._t_seq = now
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
            return body + crc(body)
        return body + hmac.new(self.key, body, hashlib.sha256).digest()[:MAC_LEN]

    @property
    def _echo(self) -> int:
        return self.peer_session or 0

    def encode_hello(self, now: float) -> bytes:
        self.counters.tx += 1
        return self._seal(encode(HELLO, self.session, self._echo, self.seq, float(now), 0, False))

    def encode_bye(self, now: float) -> bytes:
        self.counters.tx += 1
        return self._seal(encode(BYE, self.session, self._echo, self.seq, float(now), 0, False))

    # (the groups in the declaration's order: tests decode each field by its name)
    def encode_state(self, m: MasterState, now: float) -> bytes:
        body = encode(STATE, self.session, self._echo, self._data_seq(m.seq), float(now), 0, self.key is None,
                      m.q, m.qd, m.qdd, m.energy, m.wave, self.scheme)
        return body if self.key is None else self._seal(body)

    def encode_errors(self, m: SlaveErrors, now: float) -> bytes:
        body = encode(ERRORS, self.session, self._echo, self._data_seq(m.seq), float(now), int(m.answers),
                      self.key is None, m.e, m.ed, m.edd, int(m.status), m.energy, m.wave, self.scheme)
        return body if self.key is None else self._seal(body)
