"""The fault properties in virtual time: corruption, implausible values, seq jumps, outages,
restarts and wrong keys, each through the virtual runner's ``tamper`` (a man in the middle
at each receiver) or its ``restart`` and ``keys``, on the daemons' own side objects,
encoders and decoders.

Deterministic and in memory (a run of 5 s simulated takes some 0.1 s), so the outcomes are
exact: no margin for a stall of the machine.  What is asserted is measured from outside the
sides: the trace (positions, torques, link and mode per tick) and the summary's counters.
The strongest form, where it holds: a datagram refused is a datagram lost, so a run whose
faulty datagrams are all refused gives, bit for bit, the trace of the same run with those
datagrams dropped instead; nothing of them reached a device.

tests/test_faults.py and tests/test_integrity.py keep one or two runs of the real daemons
per fault class (real sockets, real clocks): the smoke tests that the same holds there.
"""

from __future__ import annotations

import dataclasses
import math
import random
from functools import lru_cache

import numpy as np
import pytest

from common.core import wire
from common.core.safety import MasterMode, SlaveMode
from common.experiments.trace import COL
from common.experiments.virtual import EXTRA_COLUMNS, RunResult, run_virtual
from common.settings import load_scenario, load_side_config

CONTACT = "tests/scenarios/contact_short.yaml"  # 5 s; joint 1 against a wall from about 1.5 to 3.5 s
RATE = 1600.0
DT = 1.0 / RATE
WATCHDOG_S = 0.025  # network.link_timeout_ms's default
RAMP_S = 0.3  # safety.ramp_s's default: torque faded out, and in, over it
DELAY_MS = 20.0  # each way: datagrams are in flight when a fault starts
TORQUE_LIMIT = 0.35 + 1e-9
X = {name: i for i, name in enumerate(EXTRA_COLUMNS)}
NOT_SENT = object()


@lru_cache(maxsize=None)
def _configs():
    return load_side_config("config/master.yaml", "master"), load_side_config("config/slave.yaml", "slave")


def run(tamper=None, scenario: str = CONTACT, duration_s: float | None = None, **kw) -> RunResult:
    sc = load_scenario(scenario)
    if duration_s is not None:
        sc = dataclasses.replace(sc, duration_s=duration_s)
    m, s = _configs()
    return run_virtual(sc, m, s, delay_ms=DELAY_MS, tamper=tamper, extra=True, **kw)


@lru_cache(maxsize=None)
def _baseline() -> RunResult:
    return run()


def column(res: RunResult, name: str) -> np.ndarray:
    if name in COL:
        return res.trace[:, COL[name]]
    assert res.extra is not None
    return res.extra[:, X[name]]


def reencode(datagram: bytes, change) -> bytes:
    """``datagram`` (no key: a CRC trailer) decoded, its fields changed by ``change(fields)``
    (a list: type, session, echo, seq, t_send, answers, then the payload) and encoded and
    sealed again by the project's encoder: what a relay that rewrites and re-checksums, or a
    buggy peer, sends."""
    fields = list(wire.decode(datagram[:-wire.CRC_LEN]))
    change(fields)
    mtype, session, echo, seq, t_send, answers, *payload = fields
    groups = [(v,) if isinstance(v, float) else v for v in payload]
    return wire.encode(mtype, session, echo, seq, t_send, answers, True, *groups)


class NthState:
    """The ``nth`` STATE master -> slave rewritten by ``change`` (re-sealed), or dropped
    (``change`` None)."""

    def __init__(self, nth: int, change=None) -> None:
        self.nth, self.change, self.seen, self.at = nth, change, 0, None

    def __call__(self, way: str, data: bytes, t: float):
        if way != "master->slave" or wire.decode(data[:-wire.CRC_LEN])[0] != wire.STATE:
            return data
        self.seen += 1
        if self.seen != self.nth:
            return data
        self.at = t
        return None if self.change is None else reencode(data, self.change)


def test_the_re_encoder_gives_back_the_very_bytes_of_an_unchanged_datagram():
    seen = []

    def check(way, data, t):
        assert reencode(data, lambda f: None) == data
        seen.append(way)
        return data
    run(check, duration_s=0.5)
    assert {"master->slave", "slave->master"} <= set(seen) and len(seen) > 1000


def _refused_is_lost(rewrite, reason: str) -> RunResult:
    """The run with one STATE rewritten by ``rewrite``, checked against the run with that
    STATE dropped: refused once for ``reason``, and the same trace bit for bit."""
    changed, dropped = NthState(4000, rewrite), NthState(4000)  # 2.5 s in: the wall is being pushed
    res, lost = run(changed), run(dropped)
    assert changed.at == dropped.at is not None
    assert res.summary["wire"]["slave_rejected_by_reason"] == {reason: 1}
    assert lost.summary["wire"]["slave_rejected_by_reason"] == {}
    assert res.summary["faults"] == [] and res.summary["wire"]["master_rejected_by_reason"] == {}
    assert np.array_equal(res.trace, lost.trace) and np.array_equal(res.extra, lost.extra)
    # (and the comparison can see one datagram: losing it changes the slave's torques)
    assert not np.array_equal(lost.trace, _baseline().trace)
    return res


def test_an_absurd_position_re_checksummed_is_refused_logged_and_moves_nothing(caplog):
    with caplog.at_level("WARNING"):
        res = _refused_is_lost(lambda f: f.__setitem__(6, 1e306), "implausible_position")
    assert any("refused 1 datagram(s): implausible_position" in r.getMessage() for r in caplog.records)
    assert res.summary["wire"]["slave_link_downs"] == 0


def test_a_seq_pushed_65000_ahead_is_refused_without_stalling_the_link():
    # accepted, it would move the anti-replay window 65000 ahead and every genuine datagram
    # after it would be refused as stale: the link down within the watchdog, the slave in hold
    res = _refused_is_lost(lambda f: f.__setitem__(3, f[3] + 65000), "seq_jump")
    link = column(res, "link_s")
    first_up = int(np.argmax(link == 1.0))
    assert first_up < 0.1 * RATE and np.all(link[first_up:] == 1.0)
    assert res.summary["wire"]["slave_link_downs"] == 0


class Corrupt:
    """Each datagram, with probability ``p``, has 1 to 3 of its bytes replaced at random;
    ``drop``: such a datagram is dropped instead of delivered.  The draws are the same
    either way, so two runs, one of each, fault the same datagrams while their traffic is
    the same."""

    def __init__(self, seed: int, p: float, drop: bool) -> None:
        self.rng, self.p, self.drop, self.faulted = random.Random(seed), p, drop, 0

    def __call__(self, way: str, data: bytes, t: float):
        rng = self.rng
        if rng.random() >= self.p:
            return data
        b = bytearray(data)
        for _ in range(rng.randint(1, 3)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        if bytes(b) == data:  # each byte replaced by itself
            return data
        self.faulted += 1
        return None if self.drop else bytes(b)


def test_corruption_both_ways_is_all_refused_and_reaches_no_device():
    corrupted, dropped = Corrupt(4, 0.01, drop=False), Corrupt(4, 0.01, drop=True)
    res, lost = run(corrupted), run(dropped)
    assert corrupted.faulted == dropped.faulted > 100
    w = res.summary["wire"]
    reasons = {**w["slave_rejected_by_reason"]}
    for k, v in w["master_rejected_by_reason"].items():
        reasons[k] = reasons.get(k, 0) + v
    assert sum(reasons.values()) == corrupted.faulted  # every corrupted datagram refused, none other
    assert set(reasons) <= {"integrity", "shape", "size", "version"}, reasons
    assert res.summary["faults"] == []
    assert np.array_equal(res.trace, lost.trace) and np.array_equal(res.extra, lost.extra)
    tau = np.abs(res.trace[:, [COL[f"tau_s{j}"] for j in (1, 2, 3)] + [COL[f"tau_h{j}"] for j in (1, 2, 3)]])
    assert np.all(np.isfinite(tau)) and tau.max() <= TORQUE_LIMIT


def _cut(t_from: float, t_to: float):
    def tamper(way, data, t):
        return None if t_from <= t < t_to else data
    return tamper


def _first(mask: np.ndarray, start: int = 0) -> int:
    """The first index from ``start`` where ``mask`` holds (an assertion if none)."""
    hits = np.flatnonzero(mask[start:])
    assert hits.size, "never"
    return start + int(hits[0])


def test_an_outage_puts_the_slave_in_hold_within_the_watchdog_and_it_resumes_ramped():
    t_out, t_back = 2.0, 3.0  # while joint 1 pushes the wall: the master feels it before the outage
    res = run(_cut(t_out, t_back))
    t = column(res, "t")
    link_s, mode_s, mode_m = column(res, "link_s"), column(res, "mode_s"), column(res, "mode_m")
    tau_h1, tau_s1 = column(res, "tau_h1"), column(res, "tau_s1")
    k_out, k_back = _first(t >= t_out), _first(t >= t_back)
    assert np.all(link_s[k_out - 800:k_out] == 1.0) and np.any(tau_h1[k_out - 800:k_out] != 0.0)
    # down within the watchdog of the last datagram delivered (the tick before the outage)
    k_down = _first(link_s == 0.0, k_out)
    assert WATCHDOG_S - DT <= t[k_down] - t[k_out - 1] <= WATCHDOG_S + 2 * DT
    # the master too: no feedback from its own watchdog on, what the operator felt faded out
    # over the ramp (no step), then zero torque
    k_m = _first(mode_m == MasterMode.NO_FEEDBACK, k_out)
    assert t[k_m] - t[k_out - 1] <= WATCHDOG_S + 2 * DT
    k_zero = k_m + int(RAMP_S * RATE) + 1
    assert np.all(tau_h1[k_zero:k_back] == 0.0) and np.all(mode_m[k_m:k_back] == MasterMode.NO_FEEDBACK)
    assert np.max(np.abs(np.diff(tau_h1[k_out - 1:k_zero + 1]))) < 0.02
    assert np.all(mode_s[k_down:k_back] == SlaveMode.HOLD)
    # the first datagram after the outage brings the link back, the slave resumes, ramped
    k_up = _first(link_s == 1.0, k_back)
    assert t[k_up] - t_back <= 2 * DT
    k_track = _first(mode_s == SlaveMode.TRACKING, k_up)
    assert np.all(mode_s[k_up:k_track] == SlaveMode.RESUMING) and k_track - k_up > 100  # some 0.1 s of ramp and more
    assert t[k_track] - t_back < 1.0
    assert np.max(np.abs(np.diff(tau_s1[k_up - 1:k_track + 1]))) < 0.02  # no step beyond a tick's change
    assert np.all(mode_m[_first(mode_m == MasterMode.FEEDBACK, k_back):] == MasterMode.FEEDBACK)
    w = res.summary["wire"]
    assert w["slave_link_downs"] == 1 and w["master_link_downs"] == 1
    assert w["slave_rejected_by_reason"] == {} and w["master_rejected_by_reason"] == {}
    tau = np.abs(res.trace[:, [COL[f"tau_s{j}"] for j in (1, 2, 3)]])
    assert np.all(np.isfinite(tau)) and tau.max() <= TORQUE_LIMIT


@pytest.mark.parametrize("restarted", ["master", "slave"])
def test_a_side_restarted_is_taken_with_its_new_session_and_the_feedback_returns_within_a_handshake(restarted):
    t_kill, t_back = 2.0, 3.0
    res = run(restart=(restarted, t_kill, t_back))
    survivor = "slave" if restarted == "master" else "master"
    t = column(res, "t")
    k_kill, k_back = _first(t >= t_kill), _first(t >= t_back)
    w = res.summary["wire"]
    # the new side says HELLO at its first tick, the survivor answers with a challenge (its
    # binding kept), the new side binds and answers, the survivor takes that as its peer
    # restarted; then data: the first STATE, the first ERRORS.  Five one-way trips (four when
    # the master restarted: its first STATE is its answer), each up to a tick late
    trips = 4 if restarted == "master" else 5
    handshake = trips * (DELAY_MS / 1000.0 + DT)
    # the survivor saw one restart and refused nothing; the new side refused only what was
    # meant for its previous incarnation (the master sends a STATE every tick while bound,
    # echoing the slave's session), during the handshake
    assert w[f"{survivor}_peer_restarts"] == 1 and w[f"{restarted}_peer_restarts"] == 0
    assert w[f"{survivor}_rejected_by_reason"] == {}
    if restarted == "slave":
        assert set(w["slave_rejected_by_reason"]) == {"unbound"}
        assert w["slave_rejected_by_reason"]["unbound"] <= handshake * RATE
    else:  # (the slave sends ERRORS only while it holds a master state: none since its watchdog)
        assert w["master_rejected_by_reason"] == {}
    assert res.summary["faults"] == []
    # the survivor's watchdog after the last datagram sent before the kill has landed, then
    # its safe state until the new side's data
    link = column(res, "link_s") if survivor == "slave" else column(res, "link_ok")
    k_down = _first(link == 0.0, k_kill)
    assert WATCHDOG_S - DT <= t[k_down] - (t[k_kill - 1] + DELAY_MS / 1000.0) <= WATCHDOG_S + 2 * DT
    k_up = _first(link == 1.0, k_back)
    if survivor == "slave":
        assert np.all(column(res, "mode_s")[k_down:k_up] == SlaveMode.HOLD)
    else:
        assert np.all(column(res, "tau_h1")[k_down + int(RAMP_S * RATE) + 1:k_up] == 0.0)
    assert t[k_up] - t_back <= handshake
    # data flows both ways again: the master feels the slave, the slave tracks (after its ramp)
    fed = column(res, "link_ok")
    k_fed = _first(fed == 1.0, k_back)
    assert t[k_fed] - t_back <= handshake and np.all(fed[k_fed:] == 1.0)
    k_track = _first(column(res, "mode_s") == SlaveMode.TRACKING, k_back)
    assert t[k_track] - t_back < 1.0
    assert np.all(column(res, "link_s")[k_track:] == 1.0)


KEY_A, KEY_B = bytes(range(32)), bytes(range(100, 132))


def test_a_master_with_the_wrong_key_never_moves_the_slave():
    right = run(keys=(KEY_A, KEY_A))
    assert right.summary["wire"]["slave_rejected_by_reason"] == {}  # the keyed run works: tracking
    assert right.summary["wire"]["slave_rx_accepted"] > 0.9 * right.summary["ticks"]
    wrong = run(keys=(KEY_B, KEY_A))
    # nothing but HELLOs crosses (neither side is ever bound), each refused by its MAC
    w = wrong.summary["wire"]
    assert w["slave_rx_accepted"] == 0 and w["master_rx_accepted"] == 0
    assert set(w["slave_rejected_by_reason"]) == {"mac"} and w["slave_rejected_by_reason"]["mac"] >= 40
    assert set(w["master_rejected_by_reason"]) == {"mac"} and w["master_rejected_by_reason"]["mac"] >= 40
    assert set(column(wrong, "link_s")) == {0.0} and set(column(wrong, "mode_s")) == {SlaveMode.WAITING}
    # the slave is where a slave that heard nothing at all is, to the bit
    alone = run(lambda way, data, t: None, keys=(KEY_A, KEY_A))
    q_s = [COL[f"q_s{j}"] for j in (1, 2, 3)] + [COL[f"tau_s{j}"] for j in (1, 2, 3)]
    assert np.array_equal(wrong.trace[:, q_s], alone.trace[:, q_s])
    assert not math.isclose(float(np.ptp(right.trace[:, COL["q_s1"]])), float(np.ptp(alone.trace[:, COL["q_s1"]])))
