"""The wire protocol in memory: two endpoints passing datagrams, time passed in, no sockets, no sleeps."""

import math

import msgpack
import pytest
from hypothesis import given, settings, strategies as st

from common.core.messages import MasterState, SlaveErrors
from common.core.wire import crc
from common.core.protocol import (BYE, ERRORS, HELLO, LINK_TRANSITIONS, MAX_DATAGRAM, STATE, VERSION, Endpoint,
                             ErrorsReceived, Link, LinkDown, LinkUp, PeerBye, PeerHello, PeerSession, Rejected,
                                  StateReceived)

Z = (0.0, 0.0, 0.0)


def seal(body: bytes) -> bytes:
    """A keyless datagram from its body: what a peer (or a relay that rewrites) sends."""
    return body + crc(body)


def fields_of(datagram: bytes) -> list:
    return msgpack.unpackb(datagram[:-4])


def state(seq, q=(0.1, 0.2, 0.3)):
    return MasterState(seq, 0.0, q, (0.4, 0.5, 0.6), (0.7, 0.8, 0.9))


def errors(seq, answers):
    return SlaveErrors(seq, 0.0, answers, (0.01, 0.02, 0.03), Z, Z, 0)


def pair(**kw):
    """Two endpoints after the HELLO handshake: each has heard the other's session."""
    m, s = Endpoint("master", **kw), Endpoint("slave", **kw)
    m.receive_datagram(s.encode_hello(0.0), 0.0)
    s.receive_datagram(m.encode_hello(0.0), 0.0)
    return m, s


def test_state_and_errors_round_trip_with_answer_matching():
    m, s = pair()
    assert s.link is Link.WAITING  # HELLOs bind but never raise the link: data does
    evs = s.receive_datagram(m.encode_state(state(1), 10.0), 10.002)
    assert isinstance(evs[0], LinkUp) and evs[0].session == m.session
    got = evs[1]
    assert isinstance(got, StateReceived)
    assert got.msg == MasterState(1, 10.0, (0.1, 0.2, 0.3), (0.4, 0.5, 0.6), (0.7, 0.8, 0.9))
    assert got.delay == pytest.approx(0.002)
    evs = m.receive_datagram(s.encode_errors(errors(1, answers=1), 10.003), 10.004)
    e = [x for x in evs if isinstance(x, ErrorsReceived)][0]
    assert e.msg.answers == 1 and e.msg.e == (0.01, 0.02, 0.03)
    assert m.counters.tx == 2 and s.counters.rx == 2 and m.counters.rx == 2


def test_datagram_is_small_and_self_contained():
    m = Endpoint("master")
    d = m.encode_state(state(1), 0.0)
    assert len(d) < 200
    assert d[-4:] == crc(d[:-4])  # integrity without a key: CRC-32 of the body
    fields = fields_of(d)
    assert VERSION == 3 and fields[:2] == [VERSION, STATE] and fields[2] == m.session and fields[3] == 0 and fields[4] == 1
    assert len(fields) == 23 and fields[-1] == 0  # ... energy[3], wave[3], the scheme's code


def test_stale_and_duplicate_datagrams_are_dropped_and_counted():
    m, s = pair()
    d1 = m.encode_state(state(1), 0.0)
    d2 = m.encode_state(state(2), 0.001)
    d3 = m.encode_state(state(3), 0.002)
    assert any(isinstance(e, StateReceived) for e in s.receive_datagram(d1, 0.01))
    assert any(isinstance(e, StateReceived) for e in s.receive_datagram(d3, 0.01))
    assert s.receive_datagram(d2, 0.01) == [Rejected("stale")]
    assert s.receive_datagram(d3, 0.01) == [Rejected("duplicate")]
    assert s.counters.rx_stale == 1 and s.counters.rx_duplicate == 1 and s.counters.rx_rejected == 0


@pytest.mark.parametrize("mutate, reason", [
    (lambda f: f.__setitem__(0, 1), "version"),  # a version-1 peer
    (lambda f: f.__setitem__(0, 2), "version"),  # a version-2 peer (no energy, no scheme)
    (lambda f: f.__setitem__(1, 9), "type"),
    (lambda f: f.pop(), "length"),
    (lambda f: f.__setitem__(22, 1), "scheme_mismatch"),  # a peer running tdpa
    (lambda f: f.__setitem__(22, 7), "implausible_scheme"),
    (lambda f: f.__setitem__(16, -1.0), "implausible_energy"),
    (lambda f: f.__setitem__(19, 1e9), "implausible_wave"),
    (lambda f: f.__setitem__(22, 0.0), "payload"),
    (lambda f: f.__setitem__(1, HELLO), "length"),
    (lambda f: f.__setitem__(2, "x"), "header_field"),
    (lambda f: f.__setitem__(2, 0), "header_field"),
    (lambda f: f.__setitem__(3, -1), "header_field"),
    (lambda f: f.__setitem__(4, -1), "header_field"),
    (lambda f: f.__setitem__(4, 0), "header_field"),
    (lambda f: f.__setitem__(5, float("nan")), "header_field"),
    (lambda f: f.__setitem__(5, 1), "header_field"),
    (lambda f: f.__setitem__(8, float("inf")), "payload"),
    (lambda f: f.__setitem__(9, "a"), "payload"),
    (lambda f: f.__setitem__(9, ""), "payload"),
    (lambda f: f.__setitem__(9, {}), "payload"),
    (lambda f: f.__setitem__(9, True), "payload"),
    (lambda f: f.__setitem__(7, 1e306), "implausible_position"),
    (lambda f: f.__setitem__(12, 1e4), "implausible_velocity"),
    (lambda f: f.__setitem__(15, -1e5), "implausible_acceleration"),
    (lambda f: f.__setitem__(3, 12345), "unbound"),
    (lambda f: f.__setitem__(1, ERRORS) or f.insert(16, 0), "wrong_direction"),
])
def test_malformed_datagrams_are_rejected_with_their_reason(mutate, reason):
    m, s = pair()
    s.link = Link.WAITING
    fields = fields_of(m.encode_state(state(1), 0.0))
    mutate(fields)
    before = s.counters.rx_rejected
    assert s.receive_datagram(seal(msgpack.packb(fields)), 0.0) == [Rejected(reason)]
    assert s.counters.rx_rejected == before + 1 and s.counters.rejected_by_reason == {reason: 1}
    assert s.link is Link.WAITING


def test_junk_oversize_and_empty_are_rejected():
    s = Endpoint("slave")
    for data, reason in ((b"\xc1", "shape"), (b"", "size"), (b"\x00" * (MAX_DATAGRAM + 1), "size"),
                         (msgpack.packb({"a": 1}), "shape"), (msgpack.packb([1, 2]), "shape"),
                         (msgpack.packb("x" * 10), "shape"), (b"\x97\xc1", "integrity"),
                         (seal(b"\x97\xc1"), "not_msgpack"), (b"\xdc\x00\x10" + b"\xc1" * 16, "integrity"),
                         (seal(b"\xdc\x00\x10" + b"\xc1" * 16), "not_msgpack"),
                         (seal(msgpack.packb([3, 2, 1, 0, 1, 0.0, 0] + [0.0] * 15 + [0]) + b"\x00"), "not_msgpack")):
        assert s.receive_datagram(data, 0.0) == [Rejected(reason)], data
    assert s.counters.rx_rejected == 11 and s.counters.rx == 11


def test_every_keyless_datagram_carries_an_integrity_check_and_a_version_1_peer_is_named():
    m, s = pair()
    d = bytearray(m.encode_state(state(1), 0.0))
    d[20] ^= 0x04  # one bit of a float
    assert s.receive_datagram(bytes(d), 0.0) == [Rejected("integrity")]
    v1 = msgpack.packb([1, STATE, m.session, s.session, 2, 0.0, 0] + [0.1] * 9)  # version 1 had no trailer
    assert s.receive_datagram(v1, 0.0) == [Rejected("version")]
    assert s.counters.rejected_by_reason == {"integrity": 1, "version": 1}


def test_float32_is_refused_where_the_format_says_float64():
    m, s = pair()
    f = fields_of(m.encode_state(state(1), 0.0))
    body = msgpack.packb(f, use_single_float=True)  # every float as float32
    assert s.receive_datagram(seal(body), 0.0) == [Rejected("header_field")]
    f[5] = 1.5  # t_send float64, payload float32
    head = msgpack.packb(f[:7])[1:]
    tail = b"".join(msgpack.packb(x, use_single_float=True) for x in f[7:])
    assert s.receive_datagram(seal(b"\xdc\x00\x17" + head + tail), 0.0) == [Rejected("payload")]


def test_a_seq_far_ahead_is_refused_and_does_not_poison_the_window():
    m, s = pair()
    for i in range(1, 11):
        s.receive_datagram(m.encode_state(state(i), i / 1600), i / 1600)
    f = fields_of(m.encode_state(state(11), 11 / 1600))
    f[4] += 65000  # one flipped high byte of the seq, re-checksummed
    assert s.receive_datagram(seal(msgpack.packb(f)), 11 / 1600) == [Rejected("seq_jump")]
    evs = s.receive_datagram(m.encode_state(state(12), 12 / 1600), 12 / 1600)
    assert any(isinstance(e, StateReceived) for e in evs) and s.peer_seq == 12
    # a genuine gap (an outage of 2 s at 1600 Hz) is no jump
    evs = s.receive_datagram(m.encode_state(state(12 + 3200), 2.0), 2.0)
    assert any(isinstance(e, StateReceived) for e in evs)


def test_link_goes_down_on_silence_and_comes_back():
    m, s = pair(link_timeout_s=0.05)
    s.receive_datagram(m.encode_state(state(1), 0.0), 0.0)
    m.receive_datagram(s.encode_errors(errors(1, 1), 0.0), 0.0)
    assert m.link_ok(0.04) and not m.poll(0.04)
    assert not m.link_ok(0.06)
    assert m.poll(0.06) == [LinkDown("no valid datagram for 50 ms")] and m.link is Link.DOWN
    evs = m.receive_datagram(s.encode_errors(errors(2, 1), 0.07), 0.07)
    assert isinstance(evs[0], LinkUp) and m.link_ok(0.07)


def test_peer_restart_resets_the_sequence_window_and_bye_closes():
    m1, s = pair()
    for i in range(1, 6):
        s.receive_datagram(m1.encode_state(state(i), 0.0), 0.0)
    m2 = Endpoint("master")  # restarted: new session, seq from 1 again
    assert s.receive_datagram(m2.encode_state(state(1), 1.0), 1.0) == [Rejected("unbound")]  # not heard us yet
    m2.receive_datagram(s.encode_hello(1.0), 1.0)
    evs = s.receive_datagram(m2.encode_state(state(2), 1.0), 1.0)
    assert any(isinstance(e, StateReceived) for e in evs)
    assert s.peer_session == m2.session and s.counters.peer_restarts == 1
    assert s.receive_datagram(m2.encode_bye(2.0), 2.0) == [PeerBye(m2.session)]
    assert s.link is Link.CLOSED and not s.link_ok(2.0)


def test_hello_binds_the_sessions_and_only_data_brings_the_link_up():
    m, s = Endpoint("master"), Endpoint("slave")
    assert not m.bound
    evs = m.receive_datagram(s.encode_hello(0.0), 0.0)  # s has not heard m yet
    assert evs == [PeerSession(s.session, False), PeerHello(s.session, False)] and m.link is Link.WAITING
    assert m.bound and m.hello_due(0.0) is not None  # answered at once: one round trip, not a hello period
    s.receive_datagram(m.encode_hello(0.0), 0.0)
    evs = m.receive_datagram(s.encode_hello(0.1), 0.1)
    assert evs == [PeerHello(s.session, True)] and m.link is Link.WAITING and not m.link_ok(0.1)
    # under a long delay the link comes up with the first data, and no watchdog ran before it
    assert m.poll(0.6) == () and m.link is Link.WAITING
    evs = m.receive_datagram(s.encode_errors(errors(1, 1), 0.6), 1.1)
    assert isinstance(evs[0], LinkUp) and m.link_ok(1.1)


def test_hellos_are_sent_at_start_every_interval_until_data_flows_and_not_after():
    m, s = pair(hello_interval_s=0.1, link_timeout_s=0.3)
    assert m.hello_due(0.0) is not None
    assert m.hello_due(0.05) is None and m.hello_due(0.1) is not None
    m.receive_datagram(s.encode_errors(errors(1, 1), 0.15), 0.15)
    assert m.link_ok(0.2) and m.hello_due(0.2) is None and m.hello_due(0.35) is None
    assert m.poll(0.5) and m.hello_due(0.5) is not None  # link down: hellos again


def test_wrong_key_and_missing_mac_are_refused_before_parsing():
    m, s = pair(key=b"k" * 32)
    ok = m.encode_state(state(1), 0.0)
    assert any(isinstance(e, StateReceived) for e in s.receive_datagram(ok, 0.0))
    evil = Endpoint("master", key=b"x" * 32, session=m.session)
    evil.peer_session = s.session
    assert s.receive_datagram(evil.encode_state(state(2), 0.0), 0.0) == [Rejected("mac")]
    assert s.receive_datagram(ok[:-16], 0.0) == [Rejected("mac")]
    flipped = bytearray(m.encode_state(state(3), 0.0))
    flipped[10] ^= 1
    assert s.receive_datagram(bytes(flipped), 0.0) == [Rejected("mac")]
    assert s.counters.rejected_by_reason == {"mac": 3}


def test_a_recorded_session_cannot_be_replayed_into_a_new_one():
    m, s_old = pair(key=b"k" * 32)
    recorded = [m.encode_hello(0.0)] + [m.encode_state(state(i), i * 0.001) for i in range(1, 50)]
    s_new = Endpoint("slave", key=b"k" * 32)  # the slave restarted: fresh session
    for d in recorded:
        for ev in s_new.receive_datagram(d, 1.0):
            assert not isinstance(ev, (StateReceived, LinkUp))
    assert not s_new.link_ok(1.0) and s_new.counters.rejected_by_reason == {"unbound": 49}
    # and within one session, a replay is a duplicate
    for d in recorded[1:10]:
        s_old.receive_datagram(d, 2.0)
    assert s_old.counters.rx_duplicate == 0  # first delivery
    for d in recorded[1:10]:
        assert s_old.receive_datagram(d, 2.0)[0] in (Rejected("duplicate"), Rejected("stale"))


def test_anti_replay_window_accepts_each_seq_once():
    m, s = pair()
    d = {i: m.encode_state(state(i), 0.0) for i in range(1, 101)}
    s.receive_datagram(d[100], 0.0)
    assert s.receive_datagram(d[90], 0.0) == [Rejected("stale")]      # late, inside the window
    assert s.receive_datagram(d[90], 0.0) == [Rejected("duplicate")]  # the same again
    assert s.receive_datagram(d[10], 0.0) == [Rejected("stale")]      # outside the window
    assert s.counters.rx_duplicate == 1


def test_data_older_than_the_allowed_age_is_dropped():
    m, s = pair(max_age_s=0.55)
    assert any(isinstance(e, StateReceived) for e in s.receive_datagram(m.encode_state(state(1), 0.0), 0.5))
    assert s.receive_datagram(m.encode_state(state(2), 0.0), 0.6) == [Rejected("too_old")]


def test_sending_sequence_must_increase():
    m = Endpoint("master")
    m.encode_state(state(5), 0.0)
    with pytest.raises(ValueError):
        m.encode_state(state(5), 0.0)


def test_transition_table_is_total_over_events():
    for link in Link:
        for event in ("valid", "timeout", "bye"):
            assert (link, event) in LINK_TRANSITIONS


@settings(max_examples=2000, deadline=None)
@given(st.binary(max_size=600))
def test_fuzz_arbitrary_bytes_never_raise(data):
    s = Endpoint("slave")
    evs = s.receive_datagram(data, 0.0)
    assert s.counters.rx == 1
    assert all(isinstance(e, (Rejected, LinkUp, PeerHello, PeerBye, StateReceived)) for e in evs)


scalar = st.one_of(st.integers(-2**63, 2**64 - 1), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
                   st.none(), st.text(max_size=4), st.binary(max_size=4))


@settings(max_examples=2000, deadline=None)
@given(st.lists(scalar, max_size=20), st.sampled_from([HELLO, STATE, ERRORS, BYE, 0, 7]))
def test_fuzz_header_and_payload_fields_never_raise(fields, mtype):
    s = Endpoint("slave")
    s.peer_session = 7
    data = seal(msgpack.packb([VERSION, mtype, 7, s.session] + fields))
    for ev in s.receive_datagram(data, 0.0):
        if isinstance(ev, StateReceived):
            assert all(math.isfinite(x) for v in (ev.msg.q, ev.msg.qd, ev.msg.qdd) for x in v)


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=600))
def test_quick_reject_agrees_with_the_full_check(data):
    a, b = Endpoint("slave"), Endpoint("slave")
    if a.quick_reject(data):
        evs = b.receive_datagram(data, 0.0)
        assert len(evs) == 1 and isinstance(evs[0], Rejected) and evs[0].reason in ("shape", "size")
        assert a.counters.rejected_by_reason == b.counters.rejected_by_reason
