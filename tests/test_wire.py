"""The datagram format: the compiled decoder equals the reference, and no mutant of a real
datagram reaches a core unless it is one a peer could have sent (with a key: none does)."""

import math
import zlib

import msgpack
import pytest
from conftest import examples
from hypothesis import given, settings, strategies as st

from common.core import datagram, wire
from common.core.messages import MasterState, SlaveErrors
from common.core.plausibility import Bounds
from common.core.protocol import Endpoint, ErrorsReceived, Rejected, StateReceived
from common.model import kernels

NAMED = {"size", "shape", "version", "integrity", "mac", "not_msgpack", "type", "length", "header_field", "payload",
         "wrong_direction", "unbound", "seq_jump", "stale", "duplicate", "too_old", "implausible_position",
         "implausible_velocity", "implausible_acceleration", "implausible_status", "implausible_energy",
         "implausible_wave", "implausible_scheme", "scheme_mismatch"}


def captured(key=None):
    """Real datagrams of a bound pair: STATEs at a slave, ERRORS at a master, HELLOs."""
    m, s = Endpoint("master", key=key), Endpoint("slave", key=key)
    s.receive_datagram(m.encode_hello(0.0), 0.0)
    m.receive_datagram(s.encode_hello(0.0), 0.0)
    states = [m.encode_state(MasterState(i, i / 1600, (0.1, 0.5 + i * 1e-3, 0.4), (0.2, -0.1, 0.3),
                                         (1.0, -2.0, 3.0)), i / 1600) for i in range(1, 40)]
    errors = [s.encode_errors(SlaveErrors(i, i / 1600, i, (0.01, -0.02, 0.03), (0.1, 0.2, 0.3),
                                          (1.0, 2.0, 3.0), 0), i / 1600) for i in range(1, 40)]
    return m, s, states, errors


M, S, STATES, ERRORS = captured()
BOUNDS = Bounds()


def mutate(data: bytes, draw_ops) -> bytes:
    b = bytearray(data)
    for kind, pos, val in draw_ops:
        if not b:
            break
        i = pos % len(b)
        if kind == "flip":
            b[i] ^= 1 << (val % 8)
        elif kind == "byte":
            b[i] = val
        elif kind == "drop":
            del b[i]
        else:
            b.insert(i, val)
    return bytes(b)


def plain(fields: tuple) -> bytes:
    """The body an encoder of this package writes for these decoded fields (floats as float64,
    ints in their shortest form): the grammar the C decoder reads."""
    return msgpack.Packer(use_bin_type=True, use_single_float=False).pack([wire.VERSION, *fields])


def outside_plain_grammar(body: bytes) -> bool:
    """Not one msgpack array of at most the longest message's elements, each an int or a
    float: the only bodies the C decoder may hand over to the reference (returning None)."""
    try:
        d = msgpack.unpackb(body, raw=True, strict_map_key=False)
    except Exception:  # (not msgpack, or bytes after it: where an invalid marker comes first, None too)
        return True
    return type(d) is not list or len(d) > max(wire.LENGTHS.values()) or any(type(x) not in (int, float) for x in d)


def assert_c_decodes_as_the_reference(body: bytes, bounds) -> None:
    """Where the C decoder answers, its answer is the reference's; where it gives up (None),
    the body is outside its plain grammar and the reference refuses it, or reads fields the C
    decoder could not because they are spelled in another msgpack form."""
    fast = kernels.wire.decode(body, bounds.packed if bounds else None)
    ref = wire.decode_reference(body, bounds)
    if fast is None:
        assert outside_plain_grammar(body), (body.hex(), ref)
        assert isinstance(ref, str) or plain(ref) != body, (body.hex(), ref)
    else:
        assert fast == ref, body.hex()


ops = st.lists(st.tuples(st.sampled_from(["flip", "byte", "drop", "insert"]), st.integers(0, 200),
                         st.integers(0, 255)), min_size=1, max_size=3)


@pytest.mark.skipif(kernels.wire is None, reason="the compiled decoder was not built here (no C compiler "
                                                 "at install) or TELEOP_PURE_PYTHON is set")
@settings(max_examples=3000, deadline=None)
@given(st.sampled_from(STATES + ERRORS), ops, st.booleans())
def test_the_compiled_decoder_equals_the_reference(datagram, mutation, keep_trailer):
    body = mutate(datagram[:-4], mutation)
    for bounds in (None, BOUNDS):
        assert_c_decodes_as_the_reference(body, bounds)


@pytest.mark.skipif(kernels.wire is None, reason="the compiled decoder was not built here")
@settings(max_examples=1000, deadline=None)
@given(st.lists(st.one_of(st.integers(-2**63, 2**64 - 1), st.floats(allow_nan=True, allow_infinity=True)),
                min_size=0, max_size=26), st.booleans())
def test_the_compiled_decoder_equals_the_reference_on_any_array_of_numbers(values, single):
    try:
        body = msgpack.packb([wire.VERSION, 2 + len(values) % 2, 1, 0, 1, 0.5, 0] + values, use_single_float=single)
    except OverflowError:  # (a float64 that float32 cannot hold)
        return
    for bounds in (None, BOUNDS):
        assert_c_decodes_as_the_reference(body, bounds)


# every value an encoder argument can carry: the ints over msgpack's whole range of forms
# (fixint, 8-64 bit, signed and unsigned), floats of every kind, NaN and -0.0 included
_ints = st.one_of(st.integers(0, 2**64 - 1), st.integers(-2**63, 2**63 - 1), st.sampled_from(
    [0, 127, 128, 255, 256, 65535, 65536, 2**32 - 1, 2**32, 2**63 - 1, 2**63, -1, -32, -33, -128, -129, -32768,
     -32769, -2**31, -2**31 - 1, -2**63]))
_group = st.one_of(_ints, st.tuples(*[st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                                                 st.integers(-2**53, 2**53))] * 3))


@pytest.mark.skipif(kernels.wire is None, reason="the compiled encoder was not built here")
@settings(max_examples=3000, deadline=None)
@given(st.tuples(_ints, _ints, _ints, _ints), st.floats(allow_nan=True, allow_infinity=True),
       _ints, st.booleans(), st.lists(_group, max_size=8))
def test_the_compiled_encoder_writes_the_bytes_of_msgpack(head, t_send, answers, seal, groups):
    """Byte for byte what msgpack.Packer makes of the same list, with zlib.crc32's trailer."""
    args = (*head, t_send, answers, seal, *groups)
    fast = kernels.wire.encode(*args)
    assert fast == wire.encode_reference(*args)
    items = [wire.VERSION, *head, float(t_send), answers]
    for g in groups:
        items += [g] if isinstance(g, int) else [float(v) for v in g]
    body = msgpack.Packer(use_bin_type=True, use_single_float=False).pack(items)
    assert fast == (body + zlib.crc32(body).to_bytes(4, "big") if seal else body)


@pytest.mark.skipif(kernels.wire is None, reason="the compiled CRC was not built here")
def test_the_datagrams_crc_is_zlibs_by_both_routines_at_every_length():
    """The carry-less multiplication (64 bytes and more, where the CPU has it) and the tables
    (the rest, and every CPU without it) each give zlib.crc32 over random bytes of every
    length to 600 and longer ones, and over the patterns that fold to zero."""
    import random
    rnd = random.Random(20261215)
    lengths = list(range(0, 601)) + [rnd.randrange(601, 1 << 16) for _ in range(200)]
    for n in lengths:
        for data in (rnd.randbytes(n), bytes(n), b"\xff" * n):
            want = zlib.crc32(data)
            assert kernels.wire.crc32(data) == want, n
            assert kernels.wire.crc32(data, False) == want, n
    # the sealed decoder and the encoder use the same routine: a datagram of either kind is longer than 64 bytes
    assert min(len(d) for d in STATES + ERRORS) > 64
    print("carry-less multiplication:", kernels.wire.crc32_simd())


def test_the_encoder_refuses_what_msgpack_refuses_or_cannot_frame():
    for enc in filter(None, (kernels.wire.encode if kernels.wire else None, wire.encode_reference)):
        with pytest.raises(OverflowError):
            enc(2, 2**64, 0, 1, 0.0, 0, True)
        with pytest.raises((TypeError, ValueError)):
            enc(2, 1, 0, 1, 0.0, 0, True, ("x", 1.0, 2.0))


@pytest.mark.skipif(kernels.wire is None, reason="the compiled decoder was not built here")
@settings(max_examples=3000, deadline=None)
@given(st.sampled_from(STATES + ERRORS), ops)
def test_the_sealed_decoder_checks_the_crc_then_decodes_as_the_reference(datagram, mutation):
    data = mutate(datagram, mutation)
    if len(data) <= 4:
        return
    body, trailer = data[:-4], data[-4:]
    want = "integrity" if trailer != wire.crc(body) else wire.decode_reference(body, BOUNDS)
    assert wire.decode_sealed(data, BOUNDS) == want
    fast = kernels.wire.decode_sealed(data, BOUNDS.packed)
    if fast is None:  # the CRC matched and the body is outside the plain grammar: the reference decides
        assert trailer == wire.crc(body) and outside_plain_grammar(body)
    else:
        assert fast == want


def _plausible(ev):
    b = Bounds()
    if isinstance(ev, StateReceived):
        m = ev.msg
        return b.state((*m.q, *m.qd, *m.qdd, *m.energy, *m.wave, 0)) is None and \
            all(math.isfinite(x) for x in (*m.q, *m.qd, *m.qdd, *m.energy, *m.wave))
    m = ev.msg
    return b.errors((*m.e, *m.ed, *m.edd, m.status, *m.energy, *m.wave, 0)) is None


@pytest.mark.slow
@settings(max_examples=3000, deadline=None)
@given(st.integers(0, 77), ops)
def test_a_mutant_is_refused_with_a_named_reason_or_is_a_believable_message(i, mutation):
    m, s, states, errors = captured()
    at, data = (s, states[i]) if i < 39 else (m, errors[i - 39])
    c = at.counters
    before = (c.rx, sum(c.rejected_by_reason.values()) + c.rx_accepted + c.rx_stale + c.rx_duplicate)
    for ev in at.receive_datagram(mutate(data, mutation), 1.0):
        if isinstance(ev, Rejected):
            assert ev.reason in NAMED
        elif isinstance(ev, (StateReceived, ErrorsReceived)):
            assert _plausible(ev)
    after = (c.rx, sum(c.rejected_by_reason.values()) + c.rx_accepted + c.rx_stale + c.rx_duplicate)
    assert after[0] == before[0] + 1 and after[1] == before[1] + 1  # counted exactly once


@pytest.mark.slow
@settings(max_examples=2000, deadline=None)
@given(st.integers(0, 77), ops)
def test_with_a_key_every_mutant_is_refused(i, mutation):
    key = b"k" * 32
    m, s, states, errors = captured(key)
    at, data = (s, states[i]) if i < 39 else (m, errors[i - 39])
    mutant = mutate(data, mutation)
    if mutant == data:
        return  # (a flip and its undoing)
    accepted = at.counters.rx_accepted
    evs = at.receive_datagram(mutant, 1.0)
    assert not any(isinstance(e, (StateReceived, ErrorsReceived)) for e in evs)
    assert at.counters.rx_accepted == accepted


def test_without_a_key_a_random_corruption_is_caught_by_the_crc():
    import random
    rng = random.Random(1)
    accepted = 0
    for n in range(examples(20000)):  # all 20 000 under TELEOP_HYPOTHESIS=thorough (CI)
        m, s, states, _ = (M, S, STATES, ERRORS) if n else captured()
        data = bytearray(rng.choice(STATES))
        for _ in range(rng.randint(1, 3)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        fresh = Endpoint("slave")
        fresh.session, fresh.peer_session = S.session, M.session
        if any(isinstance(e, StateReceived) for e in fresh.receive_datagram(bytes(data), 0.01)) \
                and bytes(data) not in STATES:
            accepted += 1
    assert accepted == 0


def test_a_message_is_equal_and_printed_by_every_field_its_constructor_takes():
    # the constructors' parameters, read from the source (compiled, the classes carry no
    # signature): a field added later cannot fall out of equality or repr
    import ast
    from pathlib import Path
    tree = ast.parse((Path(__file__).resolve().parent.parent / "common" / "core" / "messages.py").read_text())
    for cls in (MasterState, SlaveErrors):
        node = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == cls.__name__)
        init = next(n for n in node.body if isinstance(n, ast.FunctionDef) and n.name == "__init__")
        assert cls.FIELDS == tuple(a.arg for a in init.args.args[1:]), cls.__name__
    a = MasterState(1, 0.5, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), wave=(1.0, 0.0, 0.0))
    assert a == MasterState(1, 0.5, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), wave=(1.0, 0.0, 0.0))
    assert a != MasterState(1, 0.5, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # the last field counts
    e = SlaveErrors(1, 0.5, 1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), status=2)
    assert e != SlaveErrors(1, 0.5, 1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert a != e and (a == 1) is False
    assert repr(e) == ("SlaveErrors(seq=1, t_send=0.5, answers=1, e=(0.0, 0.0, 0.0), ed=(0.0, 0.0, 0.0), "
                       "edd=(0.0, 0.0, 0.0), status=2, energy=(0.0, 0.0, 0.0), wave=(0.0, 0.0, 0.0))")


# -- the layout's one declaration (common/core/datagram.py) ---------------------------

def _decoders():
    return [wire.decode_reference] + ([lambda b, bounds: kernels.wire.decode(b, bounds.packed)]
                                       if kernels.wire is not None else [])


def test_every_field_of_a_message_is_read_where_the_declaration_puts_it():
    """A message of distinct values, sent and decoded by both decoders: each field found, by
    its name, at the declaration's place; and the endpoint gives the message back whole."""
    m, s = Endpoint("master"), Endpoint("slave")
    s.receive_datagram(m.encode_hello(0.0), 0.0)
    m.receive_datagram(s.encode_hello(0.0), 0.0)
    state = MasterState(1, 0.25, (0.1, 0.2, 0.3), (1.1, 1.2, 1.3), (2.1, 2.2, 2.3), (3.1, 3.2, 3.3), (4.1, 4.2, 4.3))
    errors = SlaveErrors(1, 0.25, 1, (0.01, 0.02, 0.03), (0.11, 0.12, 0.13), (0.21, 0.22, 0.23), 2,
                         (5.1, 5.2, 5.3), (6.1, 6.2, 6.3))
    for msg, decl, data, at in ((state, datagram.STATE, m.encode_state(state, 0.25), s),
                                (errors, datagram.ERRORS, s.encode_errors(errors, 0.25), m)):
        assert type(msg).FIELDS == decl.message_fields
        for decode in _decoders():
            d = decode(data[:-wire.CRC_LEN], BOUNDS)
            assert d[decl.at("type")] == decl.code and d[decl.at("scheme")] == 0
            for name in decl.message_fields:
                value = getattr(msg, name)
                i = decl.at(name)
                assert (d[i:i + 3] if isinstance(value, tuple) else d[i]) == value, name
        got = [e for e in at.receive_datagram(data, 0.25) if isinstance(e, (StateReceived, ErrorsReceived))]
        assert got[0].msg == msg


def test_each_declared_bound_refuses_its_field_with_its_reason_in_both_decoders():
    """For every checked field of the declaration, a datagram whose field alone is out of its
    bound is refused as implausible_<reason>, by the reference and the C decoder alike."""
    for decl in (datagram.STATE, datagram.ERRORS):
        base = [wire.VERSION, decl.code, 5, 0, 1, 0.5, 1 if decl is datagram.ERRORS else 0]
        base += [0 if f.kind == datagram.INT else 0.01 for f in decl.payload for _ in range(f.count)]
        assert wire.decode_reference(plain(tuple(base[1:])), BOUNDS)[0] == decl.code  # believable as it is
        for i, f in decl.checked:
            fields = list(base)
            hi = next(r[3] for r in BOUNDS._checks[decl.code] if r[0] == i)
            fields[i + 1] = (63 if f.check == "scheme" else 4) if f.kind == datagram.INT else hi + 1.0
            body = plain(tuple(fields[1:]))
            for decode in _decoders():
                assert decode(body, BOUNDS) == "implausible_" + f.reason, (decl.name, f.name)


@pytest.mark.skipif(kernels.wire is None, reason="the compiled decoder was not built here")
def test_the_compiled_decoder_reads_the_layout_it_is_handed_and_refuses_a_table_that_is_none():
    """Its kinds come from the table: with STATE's scheme declared a float, a real STATE (an
    int there) is refused as payload; the package's own table again, it is accepted."""
    import dataclasses
    body = STATES[0][:-wire.CRC_LEN]
    scheme_as_float = tuple(dataclasses.replace(f, kind=datagram.F64) if f.name == "scheme" else f
                            for f in datagram.STATE.payload)
    other = dict(datagram.MESSAGES)
    other[datagram.STATE.code] = dataclasses.replace(datagram.STATE, payload=scheme_as_float)
    try:
        kernels.wire.configure(datagram.table(other), datagram.REASONS)
        assert kernels.wire.decode(body, None) == "payload"
    finally:
        kernels.wire.configure(datagram.table(), datagram.REASONS)
    assert kernels.wire.decode(body, BOUNDS.packed) == wire.decode_reference(body, BOUNDS)
    for bad in (b"", datagram.table()[:-1], datagram.table() + b"\0\0"):
        with pytest.raises(ValueError):
            kernels.wire.configure(bad, datagram.REASONS)
    with pytest.raises(TypeError):
        kernels.wire.decode(body, b"\0" * 16)  # bounds not of the table's checked elements


def test_docs_protocol_describes_the_declared_layout():
    """docs/protocol.md's header table names the declaration's header fields at their places,
    and its payloads' array lengths are the declaration's."""
    import re
    from pathlib import Path
    text = (Path(__file__).resolve().parent.parent / "docs" / "protocol.md").read_text()
    rows = re.findall(r"^\| (\d+) \| (\w+) \|", text, re.M)
    assert [(int(i), name) for i, name in rows] == list(enumerate(f.name for f in datagram.HEADER))
    lengths = [int(n) for n in re.findall(r"Array length (\d+)", text)]
    assert lengths == [datagram.STATE.length, datagram.ERRORS.length, datagram.HELLO.length]
    assert datagram.BYE.length == datagram.HELLO.length
