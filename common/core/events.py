"""What a protocol endpoint reports (``common.core.protocol``): a datagram's outcome and the
link's changes, as events in the manner of h11: a peer's fault is an event and a counter,
never an exception.

Plain classes with their fields set once, as the messages (``messages._Fields``: equal
when every field is): compiled, a side tests an event's class and reads its fields
natively, where a named tuple's were a type check and an attribute lookup by name in
Python (3 % of a virtual run).
"""

from __future__ import annotations

from typing import ClassVar, Union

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


Event = Union[StateReceived, ErrorsReceived, PeerHello, PeerSession, PeerBye, Rejected, LinkUp, LinkDown]
