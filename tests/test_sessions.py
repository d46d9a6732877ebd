"""Sessions over start orders, restarts, uptimes, loss, reordering, duplicates and replays.

In memory: two ``Endpoint``s, a simulated clock ticking at 1 kHz and a simulated network
(delay, jitter that reorders, loss, duplicates).  Each simulated daemon behaves as the real
sides do (common/core/side.py): its seq counts its ticks from its own start, possibly hours
before; the master sends a STATE every tick once bound, the slave an ERRORS every tick
while it holds a master state (lost with the link or a peer restart); HELLOs when the
endpoint says so.  What is measured is outside the endpoints: what each receiver refused,
for which datagram, and when each side first accepted data of the new pair.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

import msgpack
from hypothesis import given, settings, strategies as st

from common.core.messages import MasterState, SlaveErrors
from common.core.protocol import HELLO, DataReceived, Endpoint, LinkDown, PeerSession, Rejected

Z = (0.0, 0.0, 0.0)
RATE = 1000.0
DT = 1.0 / RATE
HELLO_S = 0.1
NOT_REFUSALS = ("stale", "duplicate")  # no refusal: late or repeated datagrams, counted in rx_stale
KEY = bytes(range(32))


@dataclass
class Daemon:
    """One simulated daemon: an endpoint, its address and its tick counter's origin."""

    role: str
    start: float        # when its tick counter started (its uptime may be hours before the run)
    key: bytes | None
    addr: tuple = ()
    ep: Endpoint = None  # type: ignore[assignment]
    alive: bool = True
    has_state: bool = False  # slave: a master state held (sends ERRORS)
    answers: int = 0
    first_data: float | None = None
    n_data: int = 0  # data accepted
    ticks: int = 0  # its seq: ticks counted since its start
    refused: list = field(default_factory=list)   # (reason, genuine)

    def __post_init__(self):
        self.addr = (self.role, 1)
        self.ep = Endpoint(self.role, key=self.key, hello_interval_s=HELLO_S, link_timeout_s=0.025)

    def tick(self, now: float) -> list[bytes]:
        ep = self.ep
        if self.ticks == 0:  # its first tick here: the ticks it counted before (its uptime)
            self.ticks = int(round((now - self.start) * RATE))
        self.ticks += 1
        for ev in ep.poll(now):
            if isinstance(ev, LinkDown):
                self.has_state = False
        out = []
        if ep.bound:
            if self.role == "master":
                out.append(ep.encode_state(MasterState(self.ticks, now, (0.1, 0.2, 0.3), Z, Z), now))
            elif self.has_state:
                out.append(ep.encode_errors(SlaveErrors(self.ticks, now, self.answers, Z, Z, Z, 0), now))
        h = ep.hello_due(now)
        if h is not None:
            out.append(h)
        return out

    def receive(self, data: bytes, now: float, addr) -> None:
        echo = msgpack.unpackb(data[:-(16 if self.key else 4)])[3]
        genuine = msgpack.unpackb(data[:-(16 if self.key else 4)])[1] == HELLO or echo == self.ep.session
        for ev in self.ep.receive_datagram(data, now, addr):
            if isinstance(ev, Rejected) and ev.reason not in NOT_REFUSALS:
                self.refused.append((ev.reason, genuine))
            elif isinstance(ev, PeerSession) and ev.restarted:
                self.has_state = False
            elif isinstance(ev, DataReceived):
                self.n_data += 1
                if self.first_data is None:
                    self.first_data = now
                if self.role == "slave":
                    self.has_state = True
                    self.answers = ev.msg.seq


class Network:
    """Datagrams in flight: each with its own delay (jitter reorders), lost or duplicated at random."""

    def __init__(self, rng: random.Random, delay: float, jitter: float, loss: float, dup: float) -> None:
        self.rng, self.delay, self.jitter, self.loss, self.dup = rng, delay, jitter, loss, dup
        self.flight: list[tuple[float, int, bytes, tuple, str]] = []
        self.lost_hellos: list[float] = []
        self._n = 0

    def send(self, data: bytes, now: float, src: tuple, dst_role: str) -> None:
        copies = 2 if self.rng.random() < self.dup else 1
        for _ in range(copies):
            if self.rng.random() < self.loss:
                if data[2] == HELLO:  # (fixarray header, version, type: a HELLO's third byte)
                    self.lost_hellos.append(now)
                continue
            self._n += 1
            self.flight.append((now + self.delay + self.rng.uniform(0.0, self.jitter), self._n, data, src, dst_role))

    def due(self, now: float) -> list[tuple[float, int, bytes, tuple, str]]:
        out = sorted(f for f in self.flight if f[0] <= now)
        self.flight = [f for f in self.flight if f[0] > now]
        return out


def run(daemons: dict, net: Network, t0: float, t1: float, events: list) -> None:
    """Tick from t0 to t1; ``events``: (time, callable) applied at that tick (a start, a kill)."""
    events = sorted(events, key=lambda e: e[0])
    now = t0
    while now < t1:
        while events and events[0][0] <= now:
            events.pop(0)[1](now)
        for f in net.due(now):
            d = daemons.get(f[4])
            if d is not None and d.alive:  # (before its start, what is sent to a daemon is lost)
                d.receive(f[2], now, f[3])
        for role, d in daemons.items():
            if d.alive:
                for data in d.tick(now):
                    net.send(data, now, d.addr, "slave" if role == "master" else "master")
        now = round(now + DT, 9)


def genuine_refusals(*ds: Daemon) -> list:
    return [r for d in ds for r in d.refused if r[1]]


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32), st.sampled_from(["master", "slave"]), st.booleans(),
       st.floats(0.0, 4 * 3600.0), st.floats(0.0, 3.0), st.floats(0.0, 0.02), st.floats(0.0, 0.005),
       st.sampled_from([0.0, 0.05]), st.sampled_from([0.0, 0.05]))
def test_either_start_order_pairs_within_a_round_trip_and_a_hello_interval(seed, first, keyed, uptime, gap, delay,
                                                                            jitter, loss, dup):
    """The first daemon up for hours (its seq far from 1), the second started up to 3 s later."""
    rng = random.Random(seed)
    t0 = 10000.0
    key = KEY if keyed else None
    second = "slave" if first == "master" else "master"
    daemons = {first: Daemon(first, t0 - uptime, key)}
    net = Network(rng, delay, jitter, loss, dup)
    t2 = round(t0 + gap, 3)

    def start_second(now):
        daemons[second] = Daemon(second, now, key)
    run(daemons, net, t0, t2 + 0.6, [(t2, start_second)])
    m, s = daemons["master"], daemons["slave"]
    assert genuine_refusals(m, s) == []
    rtt = 2 * (delay + jitter)
    lost = sum(1 for t in net.lost_hellos if t >= t2)  # each lost handshake HELLO costs one more interval
    bound = rtt + HELLO_S + lost * HELLO_S + 3 * DT
    assert m.first_data is not None and s.first_data is not None
    assert max(m.first_data, s.first_data) - t2 <= bound


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32), st.sampled_from(["master", "slave"]), st.booleans(),
       st.floats(0.0, 4 * 3600.0), st.floats(0.2, 1.0), st.floats(0.0, 2.0), st.floats(0.0, 0.02),
       st.floats(0.0, 0.005), st.sampled_from([0.0, 0.05]), st.sampled_from([0.0, 0.05]))
def test_a_restart_of_either_side_at_any_uptime_pairs_again_and_refuses_nothing_genuine(
        seed, restarted, keyed, uptime, run_s, down_s, delay, jitter, loss, dup):
    """Both up for hours, paired; one killed after ``run_s`` and restarted ``down_s`` later
    (at least one delay later, as a process restart takes: its last datagrams have landed)."""
    rng = random.Random(seed)
    t0 = 10000.0
    key = KEY if keyed else None
    daemons = {"master": Daemon("master", t0 - uptime, key), "slave": Daemon("slave", t0 - uptime * 0.7, key)}
    net = Network(rng, delay, jitter, loss, dup)
    t_kill = round(t0 + run_s, 3)
    t2 = round(t_kill + max(down_s, delay + jitter + DT), 3)

    def kill(now):
        daemons[restarted].alive = False

    def restart(now):
        daemons[restarted] = Daemon(restarted, now, key)
    run(daemons, net, t0, t_kill, [])
    survivor = daemons["slave" if restarted == "master" else "master"]
    assert survivor.first_data is not None  # paired before the kill
    survivor.first_data = None
    run(daemons, net, t_kill, t2 + 0.6, [(t_kill, kill), (t2, restart)])
    new = daemons[restarted]
    assert genuine_refusals(survivor, new) == []
    lost = sum(1 for t in net.lost_hellos if t >= t2)
    bound = 2 * (delay + jitter) + HELLO_S + lost * HELLO_S + 4 * DT
    assert new.first_data is not None and survivor.first_data is not None
    assert max(new.first_data, survivor.first_data) - t2 <= bound
    assert survivor.ep.peer_session == new.ep.session and new.ep.peer_session == survivor.ep.session


def paired(key, t0=10000.0, run_s=0.3):
    daemons = {"master": Daemon("master", t0 - 50.0, key), "slave": Daemon("slave", t0 - 80.0, key)}
    net = Network(random.Random(1), 0.001, 0.0, 0.0, 0.0)
    run(daemons, net, t0, t0 + run_s, [])
    return daemons, net


def inject(net: Network, data: bytes, src: tuple, every: float, t0: float, t1: float) -> list:
    """A third party sending ``data`` to the slave from ``src`` every ``every`` s."""
    return [(t0 + i * every, lambda now: net.flight.append((now, 0, data, src, "slave")))
            for i in range(int((t1 - t0) / every))]


def slave_outcome(daemons, net, events, t0, t1):
    s = daemons["slave"]
    restarts = s.ep.counters.peer_restarts
    accepted = s.ep.counters.rx_accepted
    run(daemons, net, t0, t1, events)
    return s.ep.counters.peer_restarts - restarts, s.ep.counters.rx_accepted - accepted


def test_a_hello_recorded_from_an_earlier_keyed_session_is_refused_and_changes_nothing():
    old, _ = paired(KEY)
    recorded = [old["master"].ep.encode_hello(10000.3), Endpoint("master", key=KEY).encode_hello(10000.3)]  # echo S_old, 0
    daemons, net = paired(KEY, t0=20000.0)
    s = daemons["slave"]
    for t, hello, reason in zip((20000.3, 20001.3), recorded, ("stale_hello", None)):
        before = dict(s.ep.counters.rejected_by_reason)
        restarts, accepted = slave_outcome(daemons, net, inject(net, hello, ("master", 1), 0.1, t, t + 1.0), t, t + 1.0)
        assert restarts == 0 and accepted > 900  # tracking throughout: about one datagram a tick
        got = {k: v - before.get(k, 0) for k, v in s.ep.counters.rejected_by_reason.items() if v != before.get(k, 0)}
        # echo 0: a peer that has not heard us, answered with a challenge, the binding kept
        assert got == ({reason: 10} if reason else {})
        assert s.ep.peer_session == daemons["master"].ep.session
    # a HELLO of the master's previous incarnation that echoes this very slave session: older
    # than the bound master's data, refused while that data flows
    m1 = daemons["master"]
    echoing = m1.ep.encode_hello(20002.3)
    daemons["master"] = Daemon("master", 20002.4, KEY)
    run(daemons, net, 20002.4, 20002.8, [])
    assert s.ep.peer_session == daemons["master"].ep.session
    restarts, accepted = slave_outcome(daemons, net, inject(net, echoing, ("master", 1), 0.1, 20002.8, 20003.8),
                                       20002.8, 20003.8)
    assert restarts == 0 and accepted > 900 and s.ep.counters.rejected_by_reason["stale_session"] == 10


def test_without_a_key_forged_hellos_from_another_port_or_the_same_one_do_not_unbind():
    daemons, net = paired(None)
    s, m = daemons["slave"], daemons["master"]
    forged = Endpoint("master").encode_hello(10000.3)  # a third process: new session, echo 0
    events = inject(net, forged, ("master", 2), 0.001, 10000.3, 10001.3)
    restarts, accepted = slave_outcome(daemons, net, events, 10000.3, 10001.3)
    assert restarts == 0 and accepted > 900 and s.ep.counters.rejected_by_reason == {"address": 1000}
    # from the master's own address (spoofed) while its data flows: a challenge, no reset
    restarts, accepted = slave_outcome(daemons, net, inject(net, forged, ("master", 1), 0.01, 10001.3, 10002.3),
                                       10001.3, 10002.3)
    assert restarts == 0 and accepted > 900 and s.ep.peer_session == m.ep.session
    # data of the bound session from another address is refused as well: the address is pinned
    data = m.ep.encode_state(MasterState(10**9, 10002.3, (0.1, 0.2, 0.3), Z, Z), 10002.3)
    assert s.ep.receive_datagram(data, 10002.3, ("master", 2)) == [Rejected("address")]


def test_a_timestamp_from_the_future_is_refused():
    m, s = Endpoint("master", max_age_s=0.05), Endpoint("slave", max_age_s=0.05)
    s.receive_datagram(m.encode_hello(0.0), 0.0)
    m.receive_datagram(s.encode_hello(0.0), 0.0)
    assert s.receive_datagram(m.encode_state(MasterState(1, 100.0, Z, Z, Z), 100.0), 0.0) == [Rejected("future")]
    evs = s.receive_datagram(m.encode_state(MasterState(2, 0.001, Z, Z, Z), 0.001), 0.0)  # within the tolerance
    assert any(isinstance(e, DataReceived) for e in evs)


def test_a_flood_of_forged_hellos_before_the_master_starts_does_not_keep_the_pair_apart():
    """Without a key, from a third port, a new session in every HELLO at 2 kHz, from before
    the master's start: the slave's binding by a HELLO alone is taken by them, but the
    master's first data (it echoes the slave) binds for good; no flip after."""
    t0 = 10000.0
    daemons = {"slave": Daemon("slave", t0 - 100.0, None)}
    net = Network(random.Random(2), 0.001, 0.0, 0.0, 0.0)
    flood = [(t0 + i * 0.0005, lambda now: net.flight.append(
        (now, 0, Endpoint("master").encode_hello(now), ("forger", 9), "slave"))) for i in range(4000)]

    def start_master(now):
        daemons["master"] = Daemon("master", now, None)
    run(daemons, net, t0, t0 + 2.0, flood + [(t0 + 0.5, start_master)])
    s, m = daemons["slave"], daemons["master"]
    assert s.first_data is not None and s.first_data - (t0 + 0.5) <= 2 * 0.001 + HELLO_S + 4 * DT
    assert s.ep.peer_session == m.ep.session and s.ep.counters.peer_restarts == 0
    assert genuine_refusals(m) == [] and {r for r, _ in s.refused} == {"address"}
    assert s.n_data > 0.95 * (2.0 - (s.first_data - t0)) * RATE  # every tick's, from the first on
