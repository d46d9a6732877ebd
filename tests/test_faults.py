"""Faults against the real daemons: lossy links, outages, a killed master, floods, wrong keys, replays.

Real processes, sockets and clocks: the smoke tests, one or two per fault class, with margins
for this machine's stalls.  The properties themselves (how soon the watchdog trips, the
hold, the ramp, the new session taken, nothing of a wrong key reaching the slave) are
asserted exactly in virtual time by tests/test_faults_virtual.py."""

import math
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.integration

from daemons import (ROOT, Relay, column, free_udp_port, read_csv, start, start_pair_through, summary, wait,
                     wait_for_log, wait_for_ticks_from_now)

FREE = "config/scenarios/free.yaml"
LIMIT = 0.35 + 1e-9


def accounted(s):
    return s["rx"] == s["rx_accepted"] + s["rx_rejected"] + s["rx_stale"]


def torques_within_limits(path, names):
    header, rows = read_csv(path)
    idx = [header.index(n) for n in names]
    return all(abs(r[i]) <= LIMIT and math.isfinite(r[i]) for r in rows for i in idx)


def wait_until_tracking(out, timeout=60.0):
    """Until the slave's trace shows TRACKING: a start takes 0.5 s here, 5 s on a loaded machine."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if 0.0 in column(out / "slave.csv", "mode"):
                return
        except (OSError, ValueError, IndexError):  # not written yet, or a row being written
            pass
        time.sleep(0.2)
    raise TimeoutError("the slave never tracked")


def first_time(path, name, pred, after=-math.inf):
    header, rows = read_csv(path)
    it, ic = header.index("t"), header.index(name)
    for r in rows:
        if r[it] > after and pred(r[ic]):
            return r[it]
    return None


@pytest.mark.parametrize("faults", [
    ["--loss", "0.5", "--jitter-ms", "5", "--reorder", "--duplicate", "0.2", "--seed", "3"],
    ["--burst-loss", "0.02:0.05", "--duplicate", "0.1", "--seed", "4"],
], ids=["loss50-jitter-reorder-dup", "bursts"])
def test_lossy_links_never_crash_and_every_datagram_is_counted(tmp_path, faults):
    mport, sport = free_udp_port(), free_udp_port()
    s = start("slave", tmp_path, mport, sport, "--scenario", FREE, "--duration", "2.5", *faults)
    m = start("master", tmp_path, mport, sport, "--scenario", FREE, "--duration", "2.5", *faults)
    assert wait(m, 40) == 0 and wait(s, 40) == 0
    for role, names in (("master", ("tau_h1", "tau_h2", "tau_h3")), ("slave", ("tau_s1", "tau_s2", "tau_s3"))):
        sm = summary(tmp_path, role)
        assert sm["exception"] is None and sm["exit_reason"] == "duration"
        assert accounted(sm), sm
        assert sm["injected"]["dropped"] > 0 and sm["injected"]["duplicated"] > 0
        assert torques_within_limits(tmp_path / f"{role}.csv", names)
    assert summary(tmp_path, "slave")["rx_stale"] > 0  # duplicates and reordering were seen and dropped


def test_an_outage_puts_the_slave_in_hold_within_the_watchdog_and_it_resumes(tmp_path):
    mport, sport = free_udp_port(), free_udp_port()
    # the slave listening first, so that the link is up within the master's first ticks, its
    # outage (from its own start) comes while the link is up however slow the starts; the slave
    # runs until the master is done, whenever that is
    s = start("slave", tmp_path, mport, sport, "--scenario", FREE)
    wait_for_log(tmp_path / "slave.log", "slave up: listening")
    m = start("master", tmp_path, mport, sport, "--scenario", FREE, "--duration", "4.5", "--outage", "1:1.5")
    assert wait(m, 40) == 0
    s.send_signal(signal.SIGTERM)
    assert wait(s, 40) == 0
    header, rows = read_csv(tmp_path / "slave.csv")
    it, il, im, ia, i1 = (header.index(c) for c in ("t", "link_ok", "mode", "ref_age_ms", "tau_s1"))
    # the outage is the longest stretch without link (a loaded machine may add short ones)
    downs, k0 = [], None
    for k in range(1, len(rows)):
        if rows[k - 1][il] == 1.0 and rows[k][il] == 0.0:
            k0 = k
        elif k0 is not None and rows[k - 1][il] == 0.0 and rows[k][il] == 1.0:
            downs.append((rows[k][it] - rows[k0][it], k0, k))
            k0 = None
    assert downs, "the link never went down"
    length, k_down, k_up = max(downs)
    assert 1.0 < length < 2.1  # the 1.5 s outage
    t_down = rows[k_down][it]
    t_last_state = rows[k_down - 1][it] - rows[k_down - 1][ia] / 1000.0  # when the last state was sent
    # link down within the 25 ms watchdog; the margin is for a loaded CI machine's scheduling stalls
    assert t_down - t_last_state < 0.2
    during = rows[k_down + 80:k_up]
    assert during and all(r[im] == 1.0 for r in during)  # HOLD
    assert any(r[im] == 0.0 for r in rows[k_up:])  # tracking again after the outage
    assert "link down" in (tmp_path / "slave.log").read_text()
    assert torques_within_limits(tmp_path / "slave.csv", ("tau_s1", "tau_s2", "tau_s3"))
    # the resume ramps the torque in: no step larger than a normal tick-to-tick change
    resume = []
    for r in rows[k_up:]:
        if r[im] != 2.0 and resume:
            break
        if r[im] == 2.0:
            resume.append(r[i1])
    assert len(resume) > 100  # about 0.3 s of ramp
    assert max(abs(b - a) for a, b in zip(resume, resume[1:])) < 0.02


def test_master_killed_and_restarted_slave_holds_and_resumes_with_the_new_session(tmp_path):
    mport, sport = free_udp_port(), free_udp_port()
    s = start("slave", tmp_path, mport, sport, "--scenario", FREE, "--duration", "30")
    m = start("master", tmp_path, mport, sport, "--scenario", FREE)
    wait_until_tracking(tmp_path)
    time.sleep(1.0)  # (tracking for a while: at least this long)
    m.send_signal(signal.SIGKILL)
    t_kill = time.monotonic()
    m.wait()
    time.sleep(1.0)  # the slave holds meanwhile (at least this long)
    (tmp_path / "first_master.csv").write_bytes((tmp_path / "master.csv").read_bytes())
    m2 = start("master", tmp_path, mport, sport, "--scenario", FREE, "--duration", "2.5")
    assert wait(m2, 40) == 0
    s.send_signal(signal.SIGINT)
    assert wait(s, 40) == 0
    t_down = first_time(tmp_path / "slave.csv", "link_ok", lambda v: v == 0.0, after=t_kill - 0.2)
    assert t_down is not None and t_down - t_kill < 0.2  # watchdog 25 ms, margin for a loaded machine
    header, rows = read_csv(tmp_path / "slave.csv")
    it, im = header.index("t"), header.index("mode")
    assert all(r[im] == 1.0 for r in rows if t_down + 0.02 < r[it] < t_kill + 0.9)
    assert rows[-1][im] == 0.0 or any(r[im] == 0.0 for r in rows if r[it] > t_kill + 2.0)
    ss = summary(tmp_path, "slave")
    assert ss["peer_restarts"] >= 1 and ss["exception"] is None
    # the new master takes the slave's first ERRORS as its window's base, whatever the
    # slave's seq after its uptime: nothing refused (before, seq_jump until the bound caught up)
    ms2 = summary(tmp_path, "master")
    assert {r for r in ms2["rejected_by_reason"] if r != "too_old"} == set() and ms2["rx_accepted"] > 1000


FLOOD = r"""
import os, socket, sys, time
port, n = int(sys.argv[1]), int(sys.argv[2])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
junk = [os.urandom(k) for k in (1, 7, 40, 100, 300)]
t_end = time.monotonic() + 60
for i in range(n):
    s.sendto(junk[i % 5], ("127.0.0.1", port))  # as fast as it goes: about 0.2 s here
"""


def test_a_flood_of_junk_is_counted_while_the_loop_keeps_its_rate(tmp_path):
    mport, sport = free_udp_port(), free_udp_port()
    # no --duration: the daemons run until the flood is over and its queue read, whatever the
    # machine's speed (a fixed duration could end the slave with the flood still queued)
    status = tmp_path / "slave.status"
    s = start("slave", tmp_path, mport, sport, "--scenario", FREE, "--status-file", str(status))
    m = start("master", tmp_path, mport, sport, "--scenario", FREE)
    wait_until_tracking(tmp_path)  # (the slave's socket is open: nothing of the flood is sent into the void)
    flood = subprocess.run([sys.executable, "-c", FLOOD, str(sport), "100000"], timeout=60)
    assert flood.returncode == 0
    # what the flood left queued is read: the slave reads at least 64 datagrams a tick, a full
    # queue within some 0.1 s
    wait_for_ticks_from_now(status)
    for p in (s, m):
        p.send_signal(signal.SIGTERM)
    assert wait(m, 40) == 0 and wait(s, 40) == 0
    ss = summary(tmp_path, "slave")
    assert ss["exception"] is None and accounted(ss)
    # every junk datagram is counted: refused by the daemon, or dropped by a full kernel queue
    assert ss["rx_rejected"] + (ss["rx_dropped_by_kernel"] or 0) >= 100000
    assert sum(ss["rejected_by_reason"].values()) == ss["rx_rejected"]
    total = ss["ticks"] + ss["missed_ticks"]
    assert abs(total / ss["elapsed_s"] - 1600) < 0.03 * 1600  # the clock held
    assert ss["missed_ticks"] < 0.1 * total  # margin for a loaded CI machine (here: 0.4-1.2 %)
    modes = column(tmp_path / "slave.csv", "mode")
    assert 0.0 in modes[-1600:]  # tracking in the last second (a stall may flap the link at any tick)


def _hex_key(path, mode=0o600):
    path.write_text(os.urandom(32).hex())
    path.chmod(mode)
    return str(path)


def test_a_master_with_the_wrong_key_never_moves_the_slave(tmp_path):
    ka, kb = _hex_key(tmp_path / "a.key"), _hex_key(tmp_path / "b.key")
    mport, sport = free_udp_port(), free_udp_port()
    s = start("slave", tmp_path, mport, sport, "--scenario", FREE, "--duration", "2.5", "--key-file", ka)
    m = start("master", tmp_path, mport, sport, "--scenario", FREE, "--duration", "2.5", "--key-file", kb)
    assert wait(m, 30) == 0 and wait(s, 30) == 0
    ss, ms = summary(tmp_path, "slave"), summary(tmp_path, "master")
    # each side refuses the other's HELLOs (10 a second), so neither is ever bound and the
    # master never sends a STATE: nothing but HELLOs crosses, all refused
    assert ss["rejected_by_reason"].get("mac", 0) >= 15 and ss["rx_accepted"] == 0
    assert ms["rejected_by_reason"].get("mac", 0) >= 15 and ms["rx_accepted"] == 0
    assert set(column(tmp_path / "slave.csv", "link_ok")) == {0.0}
    assert set(column(tmp_path / "slave.csv", "mode")) == {3.0}  # waiting (a hold) throughout
    # (that its position is, to the bit, that of a slave which heard nothing: test_faults_virtual)


def test_a_replayed_session_never_moves_the_slave(tmp_path):
    key = _hex_key(tmp_path / "k.key")
    # record a real session: a master and a slave through a relay that copies what the master sends
    rec_dir = tmp_path / "recorded"
    rec_dir.mkdir()
    recorded = []
    relay = Relay(free_udp_port(), free_udp_port(),
                  tap=lambda direction, data: recorded.append(data) or data if direction == "m2s" else data)
    m0, s0 = start_pair_through(relay, rec_dir, "--scenario", FREE, "--duration", "2", "--key-file", key)
    try:
        assert wait(m0, 30) == 0 and wait(s0, 30) == 0
    finally:
        relay.close()
    assert summary(rec_dir, "slave")["rx_accepted"] > 1000  # the recorded session was a real one
    assert len(recorded) > 1000
    # replay it into a fresh slave, twice over
    mport, sport = free_udp_port(), free_udp_port()
    status = tmp_path / "slave.status"
    s = start("slave", tmp_path, mport, sport, "--scenario", FREE, "--key-file", key, "--status-file", str(status))
    wait_for_log(tmp_path / "slave.log", "slave up: listening")  # its socket is open
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for _ in range(2):
            for d in recorded:
                sock.sendto(d, ("127.0.0.1", sport))
    wait_for_ticks_from_now(status)  # all of it read before the stop (not a fixed duration: a stall)
    s.send_signal(signal.SIGTERM)
    assert wait(s, 30) == 0
    ss = summary(tmp_path, "slave")
    assert set(column(tmp_path / "slave.csv", "link_ok")) == {0.0}
    assert set(column(tmp_path / "slave.csv", "mode")) == {3.0}
    assert ss["rx_accepted"] <= 2 * 30  # at most the recorded HELLOs; no state was ever taken
    assert ss["rejected_by_reason"].get("unbound", 0) > 1000


def test_non_loopback_without_key_and_an_open_key_file_exit_2(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "slave", "--listen", "0.0.0.0:47999", "--duration", "1"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 2 and "without a key" in r.stderr
    open_key = _hex_key(tmp_path / "open.key", 0o644)
    r = subprocess.run([sys.executable, "-m", "slave", "--key-file", open_key, "--duration", "1"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 2 and "readable by others" in r.stderr
    key_text = open(open_key).read().strip()
    assert key_text not in r.stderr
