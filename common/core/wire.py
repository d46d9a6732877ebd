"""The datagram format, version 3 (docs/protocol.md): the body, its integrity trailer, and
the strict decoder.

A datagram is a msgpack array (the body) followed by a trailer: HMAC-SHA256(key, body)
truncated to 16 bytes when a key is set, else CRC-32 (IEEE 802.3, the polynomial of
zlib.crc32) of the body, 4 bytes big-endian.  So every datagram carries an integrity
check, with or without a key.

``decode(body, bounds)`` returns the fields as a tuple ``(type, session, peer_session, seq,
t_send, answers, *payload)`` or, for a body it refuses, the name of the reason.  Integers
must be msgpack integers and every float a msgpack float64 (``0xcb``): a float32 would
carry a clock or an angle at a precision nobody asked for.  The Python code here is the
reference; ``common.model._wire`` is the same decoder in C (tests hold the two equal over
mutated datagrams), used where it was built.  It returns None for a body outside the plain
grammar (anything but an array of integers and floats), which the reference then names.

Where each field is, its kind and its bounds are declared once, in ``datagram``; the
constants here, the reference decoder, ``plausibility`` and the compiled decoder's table
(handed to it at import, ``configure``) are derived from that declaration.

``encode(...)`` makes a body (and its CRC trailer when asked): ``encode_reference`` with
msgpack, or the C encoder of ``common.model._wire``, which writes the same bytes (tests hold
the two equal over random values) in a fraction of the time: one datagram each way every
tick, in the daemons and the virtual runner alike.
"""

from __future__ import annotations

import math
import zlib
from typing import Final

import msgpack

from ..model import kernels
from . import datagram
from .messages import MasterState, SlaveErrors, Vec3

# the layout's numbers, derived from its one declaration (common.core.datagram)
VERSION: Final = datagram.VERSION
HELLO: Final = datagram.HELLO.code
STATE: Final = datagram.STATE.code
ERRORS: Final = datagram.ERRORS.code
BYE: Final = datagram.BYE.code
HEADER: Final = datagram.HEADER_LEN
LENGTHS: Final = {c: m.length for c, m in datagram.MESSAGES.items()}
# per type: the places in the array of its float64 elements, and of its int elements (the payload's)
FLOATS: Final = {c: tuple(i for i, f in enumerate(m.elements) if f.kind == datagram.F64 and i >= HEADER)
                 for c, m in datagram.MESSAGES.items()}
INTS: Final = {c: tuple(i for i, f in enumerate(m.elements) if f.kind == datagram.INT and i >= HEADER)
               for c, m in datagram.MESSAGES.items()}
# per type: the header's (place, least value) of each id and counter, and places of its floats
_HEAD_INTS: Final = {c: tuple((i, f.lo) for i, f in enumerate(m.elements[:HEADER]) if f.kind == datagram.U63 and i >= 2)
                     for c, m in datagram.MESSAGES.items()}  # (version and type: checked first, by their own reasons)
_HEAD_FLOATS: Final = tuple(i for i, f in enumerate(datagram.HEADER) if f.kind == datagram.F64)
MAX_DATAGRAM: Final = 512             # bytes on the wire, trailer included
MAC_LEN: Final = 16
CRC_LEN: Final = 4
U63: Final = (1 << 63) - 1
# every valid body starts with a msgpack array header: a fixarray up to 15 elements, else an array16
FIRST_BYTES: Final = frozenset(0x90 | n if n <= 15 else 0xDC for n in LENGTHS.values())

if kernels.wire is not None:
    # the compiled decoder holds no layout of its own: it is handed the declaration's
    kernels.wire.configure(datagram.table(), datagram.REASONS)
_compiled: Final = kernels.wire.decode if kernels.wire is not None else None
_compiled_sealed: Final = kernels.wire.decode_sealed if kernels.wire is not None else None
_PACKER: Final = msgpack.Packer(use_bin_type=True, use_single_float=False)


def crc(body: bytes) -> bytes:
    return zlib.crc32(body).to_bytes(4, "big")


def version_of(data: bytes) -> int | None:
    """The version field read from its byte, before any check (to name an old peer's datagrams)."""
    i = 1 if 0x90 <= data[0] <= 0x9F else 3
    if len(data) > i and data[i] < 0x80:
        return data[i]
    return None


# the size of each msgpack integer / float element by its first byte (the plain grammar)
_INT_SIZES: Final = {0xCC: 2, 0xCD: 3, 0xCE: 5, 0xCF: 9, 0xD0: 2, 0xD1: 3, 0xD2: 5, 0xD3: 9}


def _float_widths(body: bytes, n: int) -> list[int] | None:
    """For an array of n ints and floats: 0 for an int element, 4 or 8 for a float one."""
    b0 = body[0]
    pos = 1 if 0x90 <= b0 <= 0x9F else (3 if b0 == 0xDC else 5)
    out = []
    for _ in range(n):
        m = body[pos]
        if m < 0x80 or m >= 0xE0:
            out.append(0)
            pos += 1
        elif m in _INT_SIZES:
            out.append(0)
            pos += _INT_SIZES[m]
        elif m == 0xCA:
            out.append(4)
            pos += 5
        elif m == 0xCB:
            out.append(8)
            pos += 9
        else:
            return None
    return out


def decode_reference(body: bytes, bounds=None) -> tuple | str:
    try:
        d = msgpack.unpackb(body, raw=True, use_list=True, strict_map_key=False, max_str_len=MAX_DATAGRAM,
                            max_bin_len=MAX_DATAGRAM, max_array_len=MAX_DATAGRAM, max_map_len=MAX_DATAGRAM,
                            max_ext_len=MAX_DATAGRAM)
    except Exception:  # msgpack raises several types on junk: all mean the same here
        return "not_msgpack"
    if type(d) is not list or len(d) < HEADER:
        return "shape"
    version, mtype = d[0], d[1]
    if type(version) is not int or version != VERSION:
        return "version"
    if type(mtype) is not int or mtype not in LENGTHS:
        return "type"
    if len(d) != LENGTHS[mtype]:
        return "length"
    for i, lo in _HEAD_INTS[mtype]:
        v = d[i]
        if type(v) is not int or not lo <= v <= U63:
            return "header_field"
    for i in _HEAD_FLOATS:
        if type(d[i]) is not float or not math.isfinite(d[i]):
            return "header_field"
    floats, ints = FLOATS[mtype], INTS[mtype]
    for i in floats:
        v = d[i]
        if type(v) is not float or not math.isfinite(v):
            return "payload"
    for i in ints:
        if type(d[i]) is not int:
            return "payload"
    widths = _float_widths(body, len(d))
    if widths is None or any(widths[i] != 8 for i in _HEAD_FLOATS):
        return "header_field"
    if any(widths[i] != 8 for i in floats):
        return "payload"
    out = tuple(d[1:])
    if bounds is not None:
        why = bounds.refusal(mtype, out)
        if why is not None:
            return why
    return out


def encode_reference(mtype: int, session: int, echo: int, seq: int, t_send: float, answers: int, seal: bool,
                     *groups) -> bytes:
    """The body of the list [VERSION, mtype, session, echo, seq, t_send, answers, *groups
    flattened], a group being an int or a tuple of numbers sent as float64; with ``seal``
    its CRC-32 trailer follows."""
    items: list = [VERSION, mtype, session, echo, seq, float(t_send), answers]  # (datagram.HEADER, by name)
    for g in groups:
        if isinstance(g, int):
            items.append(g)
        else:
            items.extend([float(v) for v in g])
    body = _PACKER.pack(items)
    return body + crc(body) if seal else body


encode: Final = kernels.wire.encode if kernels.wire is not None else encode_reference
"""``encode(mtype, session, echo, seq, t_send, answers, seal, *groups)``: the C encoder where
it was built, else ``encode_reference``; the same bytes."""


def decode_sealed(data: bytes, bounds=None) -> tuple | str:
    """``decode`` of a datagram that ends in a CRC-32 trailer (no key), which is checked
    first: ``"integrity"`` when it does not match the body."""
    if _compiled_sealed is not None:
        out = _compiled_sealed(data, bounds.packed if bounds is not None else None)
        if out is not None:
            return out
        return decode_reference(data[:-CRC_LEN], bounds)
    body = data[:-CRC_LEN]
    if data[-CRC_LEN:] != crc(body):
        return "integrity"
    return decode(body, bounds)


def decode(body: bytes, bounds=None) -> tuple | str:
    """The fields of a body, or the reason it is refused; with ``bounds``
    (``plausibility.Bounds``) a STATE or ERRORS must also be believable."""
    if _compiled is not None:
        out = _compiled(body, bounds.packed if bounds is not None else None)
        if out is not None:
            return out
    return decode_reference(body, bounds)


# where each field of a decoded STATE and ERRORS is (decode's tuple), from the declaration
_SEQ: Final = datagram.STATE.at("seq")
_T_SEND: Final = datagram.STATE.at("t_send")
_ANSWERS: Final = datagram.STATE.at("answers")
_S_Q: Final = datagram.STATE.at("q")
_S_QD: Final = datagram.STATE.at("qd")
_S_QDD: Final = datagram.STATE.at("qdd")
_S_ENERGY: Final = datagram.STATE.at("energy")
_S_WAVE: Final = datagram.STATE.at("wave")
_E_E: Final = datagram.ERRORS.at("e")
_E_ED: Final = datagram.ERRORS.at("ed")
_E_EDD: Final = datagram.ERRORS.at("edd")
_E_STATUS: Final = datagram.ERRORS.at("status")
_E_ENERGY: Final = datagram.ERRORS.at("energy")
_E_WAVE: Final = datagram.ERRORS.at("wave")


def _vec(d: tuple, at: int) -> Vec3:
    """The three elements of a decoded field from ``at``."""
    return (d[at], d[at + 1], d[at + 2])


def state_of(d: tuple) -> MasterState:
    """The message a decoded STATE carries, each field read where the declaration puts it."""
    return MasterState(d[_SEQ], d[_T_SEND], q=_vec(d, _S_Q), qd=_vec(d, _S_QD), qdd=_vec(d, _S_QDD),
                       energy=_vec(d, _S_ENERGY), wave=_vec(d, _S_WAVE))


def errors_of(d: tuple) -> SlaveErrors:
    """The message a decoded ERRORS carries."""
    return SlaveErrors(d[_SEQ], d[_T_SEND], d[_ANSWERS], e=_vec(d, _E_E), ed=_vec(d, _E_ED), edd=_vec(d, _E_EDD),
                       status=d[_E_STATUS], energy=_vec(d, _E_ENERGY), wave=_vec(d, _E_WAVE))
