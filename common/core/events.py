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


class StateReceived(_Fields):
    FIELDS: ClassVar[tuple[str, ...]] = ("msg", "delay")

    def __init__(self, msg: MasterState, delay: float) -> None:
        self.msg = msg
        self.delay = delay
        """now - t_send, s (one-way delay when both clocks are one host's)."""


class ErrorsReceived(_Fields):
    FIELDS: ClassVar[tuple[str, ...]] = ("msg", "delay")

    def __init__(self, msg: SlaveErrors, delay: float) -> None:
        self.msg = msg
        self.delay = delay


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


class PeerBye(_Fields):
    FIELDS: ClassVar[tuple[str, ...]] = ("session",)

    def __init__(self, session: int) -> None:
        self.session = session


class Rejected(_Fields):
    FIELDS: ClassVar[tuple[str, ...]] = ("reason",)

    def __init__(self, reason: str) -> None:
        self.reason = reason


class LinkUp(_Fields):
    FIELDS: ClassVar[tuple[str, ...]] = ("session",)

    def __init__(self, session: int) -> None:
        self.session = session


class LinkDown(_Fields):
    FIELDS: ClassVar[tuple[str, ...]] = ("reason",)

    def __init__(self, reason: str) -> None:
        self.reason = reason


Event = Union[StateReceived, ErrorsReceived, PeerHello, PeerSession, PeerBye, Rejected, LinkUp, LinkDown]
