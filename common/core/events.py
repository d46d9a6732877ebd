"""What a protocol endpoint reports (``common.core.protocol``): a datagram's outcome and the
link's changes, as events in the manner of h11: a peer's fault is an event and a counter,
never an exception; and the link's states with their one transition table, and the counters.

Plain classes with their fields set once, as the messages (``messages._Fields``: equal
when every field is): compiled, a side tests an event's class and reads its fields
natively, where a named tuple's were a type check and an attribute lookup by name in
Python (3 % of a virtual run).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import ClassVar, Final, Union

from .messages import MasterState, SlaveErrors, _Fields


class DataReceived(_Fields):
    """A peer's message, accepted: ``StateReceived`` at a slave, ``ErrorsReceived`` at a master."""

    FIELDS: ClassVar[tuple[str, ...]] = ("msg", "delay")

    def __init__(self, msg: MasterState | SlaveErrors, delay: float) -> None:
        self.msg = msg
        self.delay = delay
        """now - t_send, s (one-way delay when both clocks are one host's)."""


class StateReceived(DataReceived):
    """``msg``: a ``MasterState``."""


class ErrorsReceived(DataReceived):
    """``msg``: a ``SlaveErrors``."""


class PeerHello(_Fields):
    FIELDS: ClassVar[tuple[str, ...]] = ("session", "knows_us")

    def __init__(self, session: int, knows_us: bool = True) -> None:
        self.session = session
        self.knows_us = knows_us
        """False: the peer has not heard our current session yet (answered with a HELLO)."""


class PeerSession(_Fields):
    """The peer's session changed: its first one, or a restart (``restarted``)."""

    FIELDS: ClassVar[tuple[str, ...]] = ("session", "restarted")

    def __init__(self, session: int, restarted: bool) -> None:
        self.session = session
        self.restarted = restarted


class _OfSession(_Fields):
    FIELDS: ClassVar[tuple[str, ...]] = ("session",)

    def __init__(self, session: int) -> None:
        self.session = session


class PeerBye(_OfSession):
    """The peer closed its session ``session``."""


class LinkUp(_OfSession):
    """Bound data from the peer's session ``session``: the link is up."""


class _WithReason(_Fields):
    FIELDS: ClassVar[tuple[str, ...]] = ("reason",)

    def __init__(self, reason: str) -> None:
        self.reason = reason


class Rejected(_WithReason):
    """A datagram refused, under the named ``reason`` (docs/protocol.md)."""


class LinkDown(_WithReason):
    """The watchdog tripped; ``reason`` says after how long."""


# -- link state machine -------------------------------------------------------------

class Link(enum.Enum):
    WAITING = "waiting"    # no bound data from a peer yet
    UP = "up"              # bound data within the timeout
    DOWN = "down"          # the peer went silent past the timeout
    CLOSED = "closed"      # the peer said bye


LINK_TRANSITIONS: Final[dict[tuple[Link, str], Link]] = {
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
    prefiltered: int = 0  # of rx_rejected, those refused by ``quick_reject`` (size, shape) before the clock is read


Event = Union[StateReceived, ErrorsReceived, PeerHello, PeerSession, PeerBye, Rejected, LinkUp, LinkDown]
