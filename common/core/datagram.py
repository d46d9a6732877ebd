"""The datagram's layout, declared once (docs/protocol.md, *Encoding*).

Every field of every message type, in its order on the wire, with its kind, its count and
the bound it is checked against.  Everything else that knows where a field is derives it
from here: the encoder and the reference decoder (``wire``), the message classes' fields
(``messages``), where ``protocol`` reads a decoded field, the plausibility bounds
(``plausibility``) and the compiled decoder's table (``wire`` hands ``table()`` to
``common/model/_wire.c`` at import, which then holds no field position of its own).

A body is the msgpack array [version, type, session, peer_session, seq, t_send, answers,
*payload]; the decoder returns it without the version, so a field's place in a decoded
tuple is its place in the array less one (``Message.at``).  Changing anything here changes
the wire: bump ``VERSION`` with it.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import cached_property
from typing import Final

VERSION: Final = 3

F64: Final = "f64"
"""A msgpack float64 (0xcb), finite."""
INT: Final = "int"
"""A msgpack integer of any width."""
U63: Final = "u63"
"""A msgpack integer in lo .. 2**63-1 (the header's ids and counters)."""
KIND_CODES: Final = {U63: 0, F64: 1, INT: 2}
"""The kinds as the compiled decoder's table numbers them (common/model/_wire.c, enum field_kind)."""


@dataclass(frozen=True)
class Field:
    name: str
    kind: str
    count: int = 1
    lo: int = 0
    """U63 only: the least value allowed."""
    check: str = ""
    """The bound a plausible value lies within, by name (``plausibility.Bounds`` holds the
    values of each name); empty: not checked."""
    reason: str = ""
    """A value outside ``check`` is refused as ``implausible_<reason>``."""
    carried: bool = True
    """A field of the message object (messages.py); False: the endpoint's own (the scheme's code)."""


@dataclass(frozen=True)
class Message:
    name: str
    code: int
    payload: tuple[Field, ...] = ()
    header: tuple[str, ...] = ()
    """The header fields the message object carries (beside the carried payload fields)."""
    data: bool = False
    """Data (STATE, ERRORS): its seq counts from 1."""

    # (derived once per message: a layout is constant, and every endpoint's start reads it)
    @cached_property
    def fields(self) -> tuple[Field, ...]:
        """Header and payload, in their order on the wire; seq at least 1 in data."""
        head = tuple(Field(f.name, f.kind, f.count, 1 if self.data and f.name == "seq" else f.lo) for f in HEADER)
        return head + self.payload

    @cached_property
    def length(self) -> int:
        """Elements of its array."""
        return sum(f.count for f in self.fields)

    @cached_property
    def elements(self) -> tuple[Field, ...]:
        """One entry per element of the array (a field of count 3 three times)."""
        return tuple(f for f in self.fields for _ in range(f.count))

    @cached_property
    def _places(self) -> dict[str, int]:
        out: dict[str, int] = {}
        i = 0
        for f in self.fields:
            out.setdefault(f.name, i - 1)
            i += f.count
        return out

    def at(self, name: str) -> int:
        """Where the field's first element is in ``wire.decode``'s tuple (the array less its version)."""
        try:
            return self._places[name]
        except KeyError:
            raise KeyError(f"{self.name} has no field {name!r}") from None

    @cached_property
    def checked(self) -> tuple[tuple[int, Field], ...]:
        """(place in the decoded tuple, field) of each checked element, in their order on the wire:
        the order the checks run in, so the first refusal is that of the first implausible field."""
        out: list[tuple[int, Field]] = []
        for f in self.payload:
            if f.check:
                out += [(self.at(f.name) + j, f) for j in range(f.count)]
        return tuple(out)

    @property
    def message_fields(self) -> tuple[str, ...]:
        """The message object's fields (messages.py), in the constructor's order."""
        return self.header + tuple(f.name for f in self.payload if f.carried)


HEADER: Final = (
    Field("version", U63),         # VERSION (read before the type: an old peer's datagram is named "version")
    Field("type", U63),            # a Message.code
    Field("session", U63, lo=1),   # the sender's random id, drawn at every start
    Field("peer_session", U63),    # the receiver's session as the sender last heard it (0: not yet)
    Field("seq", U63),             # data: the sender's tick counter from 1; HELLO, BYE: the last sent
    Field("t_send", F64),          # the sender's monotonic clock, s
    Field("answers", U63),         # ERRORS: the seq of the STATE it answers; else 0
)
HEADER_LEN: Final = len(HEADER)


def _extension() -> tuple[Field, ...]:
    """What every scheme sends after its message's own fields (common.core.schemes)."""
    return (Field("energy", F64, 3, check="energy", reason="energy"),
            Field("wave", F64, 3, check="wave", reason="wave"),
            Field("scheme", INT, check="scheme", reason="scheme", carried=False))


HELLO: Final = Message("HELLO", 1)
STATE: Final = Message("STATE", 2, (
    Field("q", F64, 3, check="joint_range", reason="position"),          # theta_m, rad
    Field("qd", F64, 3, check="speed", reason="velocity"),               # rad/s
    Field("qdd", F64, 3, check="accel", reason="acceleration"),          # rad/s^2
    *_extension()), header=("seq", "t_send"), data=True)
ERRORS: Final = Message("ERRORS", 3, (
    Field("e", F64, 3, check="error_span", reason="position"),           # theta_m - theta_s, rad
    Field("ed", F64, 3, check="error_speed", reason="velocity"),
    Field("edd", F64, 3, check="error_accel", reason="acceleration"),
    Field("status", INT, check="status", reason="status"),               # safety.SlaveMode
    *_extension()), header=("seq", "t_send", "answers"), data=True)
BYE: Final = Message("BYE", 4)
MESSAGES: Final = {m.code: m for m in (HELLO, STATE, ERRORS, BYE)}

REASONS: Final = tuple(sorted({"implausible_" + f.reason for m in MESSAGES.values() for f in m.payload if f.check}))
"""The plausibility refusals, as the compiled decoder's table numbers them (from 1)."""


def table(messages: dict[int, Message] = MESSAGES) -> bytes:
    """The layout for the compiled decoder: a header of [version, header length, number of
    types], then per type [code, length, data] and one [kind, lo, reason] per element (reason
    0: unchecked, else 1 + its index in ``REASONS``).  The bounds of its checked elements,
    in this order, are ``plausibility.Bounds.packed``."""
    out = bytearray(struct.pack("<3H", VERSION, HEADER_LEN, len(messages)))
    for code, m in messages.items():
        if any(f.kind == U63 for f in m.payload):
            raise ValueError(f"{m.name}: a payload field is a float64 or an int (U63 is the header's)")
        out += struct.pack("<3H", code, m.length, int(m.data))
        for f in m.elements:
            out += struct.pack("<3H", KIND_CODES[f.kind], f.lo,
                               1 + REASONS.index("implausible_" + f.reason) if f.check else 0)
    return bytes(out)
