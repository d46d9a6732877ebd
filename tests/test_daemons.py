"""The master and slave daemons as real processes over real UDP on loopback."""

import math
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import time

import msgpack
import pytest

from daemons import (ROOT, column, free_udp_port, read_csv, start, summary, wait, wait_for_log, wait_for_status,
                     wait_for_ticks_from_now)

pytestmark = pytest.mark.integration

FREE = "config/scenarios/free.yaml"
CONTACT = "tests/scenarios/contact_short.yaml"
SUMMARY_KEYS = {"ticks", "rate_hz", "period_us", "missed_ticks", "tx", "rx", "rx_rejected", "rx_stale",
                "one_way_delay_ms", "tick_busy_us", "exit_reason"}


def run_pair(tmp_path, seconds, *args, scenario=FREE):
    mport, sport = free_udp_port(), free_udp_port()
    s = start("slave", tmp_path, mport, sport, "--scenario", scenario, "--duration", str(seconds), *args)
    m = start("master", tmp_path, mport, sport, "--scenario", scenario, "--duration", str(seconds), *args)
    assert wait(m, seconds + 30) == 0, (tmp_path / "master.log").read_text()[-2000:]
    assert wait(s, seconds + 30) == 0, (tmp_path / "slave.log").read_text()[-2000:]
    return summary(tmp_path, "master"), summary(tmp_path, "slave")


@pytest.mark.parametrize("delay", [0.0, 500.0])
def test_pair_runs_at_rate_and_free_motion_gives_no_feedback(tmp_path, delay):
    ms, ss = run_pair(tmp_path, 4.0, "--delay-ms", str(delay))
    for s in (ms, ss):
        assert SUMMARY_KEYS <= set(s)
        assert s["exit_reason"] == "duration"
        assert s["rate_hz"] == 1600
        # ticks plus missed ticks is the loop's clock: within 3% of 4 s at 1600 Hz on a loaded CI machine
        assert abs((s["ticks"] + s["missed_ticks"]) - 6400) < 0.03 * 6400
        assert s["rx"] > 0.5 * s["ticks"] and s["link_ups"] >= 1
        assert s["one_way_delay_ms"]["p50"] == pytest.approx(delay, abs=3.0)
        if delay:  # released at the tick nearest its due time: under a tick (0.625 ms) from the delay
            assert abs(s["one_way_delay_ms"]["p50"] - delay) < 0.45
    # the slave tracks master states that are `delay` old
    ages = [a for a in column(tmp_path / "slave.csv", "ref_age_ms") if not math.isnan(a)]
    assert statistics.median(ages) == pytest.approx(delay, abs=3.0)
    tau = [column(tmp_path / "master.csv", f"tau_h{j}") for j in (1, 2, 3)]
    assert all(x == 0.0 for col in tau for x in col)
    # up once data flows (docs/protocol.md): the sessions bind in one delay, the first STATE takes another, the
    # first ERRORS a third; then while both run (the traces' t is the host's one monotonic clock: however far
    # apart the two processes started, which a fixed allowance raced)
    t_m, link = column(tmp_path / "master.csv", "t"), column(tmp_path / "master.csv", "link_ok")
    t_s = column(tmp_path / "slave.csv", "t")
    lo, hi = max(t_m[0], t_s[0]), min(t_m[-1], t_s[-1])
    both = [k for t, k in zip(t_m, link) if lo <= t <= hi]
    expected_up_s = (hi - lo) - 3 * delay / 1000.0
    assert expected_up_s > 1.0 and sum(both) > 0.9 * expected_up_s / (hi - lo) * len(both)


def test_contact_on_the_slave_reaches_the_master(tmp_path):
    run_pair(tmp_path, 4.5, scenario=CONTACT)
    contact = column(tmp_path / "slave.csv", "contact")
    assert sum(contact) > 800  # > 0.5 s of contact
    tau_h1 = column(tmp_path / "master.csv", "tau_h1")
    assert min(tau_h1) < -0.02  # the operator is pushed back out of the wall
    assert all(x == 0.0 for x in column(tmp_path / "master.csv", "tau_h2"))


def test_either_start_order_and_the_safe_state_before_the_link(tmp_path):
    mport, sport = free_udp_port(), free_udp_port()
    # the master alone for a second of its ticks (its status file says so), then the slave; the
    # master runs until told to stop, the slave's run done (a fixed sleep and a fixed duration
    # raced a loaded machine's start-up)
    status = tmp_path / "master.status"
    m = start("master", tmp_path, mport, sport, "--scenario", FREE, "--status-file", str(status),
              host_peer="localhost")
    wait_for_status(status, lambda st: st["ticks"] >= 1600)
    s = start("slave", tmp_path, mport, sport, "--scenario", FREE, "--duration", "1.5")
    assert wait(s, 60) == 0
    m.send_signal(signal.SIGTERM)
    assert wait(m, 30) == 0
    header, rows = read_csv(tmp_path / "master.csv")
    i_link, i_tau = header.index("link_ok"), header.index("tau_h1")
    before = [r for r in rows if r[i_link] == 0.0]
    assert len(before) > 1000  # > 0.6 s waiting for the slave
    assert all(r[i_tau] == 0.0 for r in before)
    assert any(r[i_link] == 1.0 for r in rows)
    assert summary(tmp_path, "slave")["link_ups"] >= 1


def test_sigterm_stops_both_within_a_second_with_complete_files(tmp_path):
    mport, sport = free_udp_port(), free_udp_port()
    s = start("slave", tmp_path, mport, sport, "--scenario", FREE, "--status-file", str(tmp_path / "slave.status"))
    m = start("master", tmp_path, mport, sport, "--scenario", FREE, "--status-file", str(tmp_path / "master.status"))
    for role in ("master", "slave"):  # both running, linked, for some 1000 ticks (not a fixed sleep: a slow start)
        wait_for_status(tmp_path / f"{role}.status", lambda st: st["ticks"] >= 1100 and st["link"] == "up")
    t0 = time.monotonic()
    for p in (m, s):
        p.send_signal(signal.SIGTERM)
    codes = [wait(p, 5) for p in (m, s)]
    elapsed = time.monotonic() - t0
    assert codes == [0, 0]
    assert elapsed < 1.0 + 0.5  # both, sequentially waited
    for role in ("master", "slave"):
        sm = summary(tmp_path, role)
        assert sm["exit_reason"] == "signal_SIGTERM" and sm["ticks"] > 1000
        text = (tmp_path / f"{role}.csv").read_text()
        assert text.endswith("\n")
        header, rows = read_csv(tmp_path / f"{role}.csv")
        assert len(rows) == sm["ticks"] and all(len(r) == len(header) for r in rows)
    # zero torque was the last command: the device was shut down
    assert "stopped: signal_SIGTERM" in (tmp_path / "master.log").read_text()


def test_bad_datagrams_are_counted_and_change_nothing(tmp_path):
    mport, sport = free_udp_port(), free_udp_port()
    status = tmp_path / "slave.status"
    s = start("slave", tmp_path, mport, sport, "--scenario", FREE, "--status-file", str(status))
    wait_for_log(tmp_path / "slave.log", "slave up: listening")  # its socket is open
    junk = [b"", b"\xc1", b"x" * 600, msgpack.packb([2, 2, 1, 1, 0.0, 0] + [0.0] * 9),
            msgpack.packb([1, 2, 1, 1, 0.0, 0] + [float("nan")] * 9), msgpack.packb([1, 3, 1, 1, 0.0, 0] + [0.0] * 10),
            msgpack.packb([1, 2, 1, 1, 0.0, 0] + [1e308] * 8), msgpack.packb({"q": [1, 2, 3]})]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for _ in range(25):
            for d in junk:
                sock.sendto(d, ("127.0.0.1", sport))
            time.sleep(0.01)
    wait_for_ticks_from_now(status)  # every one read before the stop
    s.send_signal(signal.SIGTERM)
    assert wait(s, 30) == 0
    sm = summary(tmp_path, "slave")
    assert sm["rx_rejected"] == sm["rx"] == 25 * len(junk)  # every one arrived and every one was refused
    assert sum(sm["rejected_by_reason"].values()) == sm["rx_rejected"]
    assert sm["exception"] is None and sm["link_ups"] == 0
    modes = column(tmp_path / "slave.csv", "mode")
    assert set(modes) == {3.0}  # never left WAITING (a hold: gravity compensation with damping)


def test_broken_config_exits_2_naming_file_and_field(tmp_path):
    bad = tmp_path / "slave.yaml"
    bad.write_text("control:\n  kp: [400, -1, 400]\n")
    for cfg, expect in ((str(bad), "control.kp[1]"), (str(tmp_path / "nope.yaml"), "file not found")):
        r = subprocess.run([sys.executable, "-m", "slave", "--config", cfg], cwd=ROOT, capture_output=True,
                           text=True, timeout=60, env=dict(os.environ, PYTHONPATH=str(ROOT)))
        assert r.returncode == 2
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and cfg in lines[0] and expect in lines[0]
    r = subprocess.run([sys.executable, "-m", "master", "--peer", "localhost"], cwd=ROOT, capture_output=True,
                       text=True, timeout=60, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 2 and "--peer" in r.stderr


def test_port_in_use_exits_2(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "slave", "--listen", f"127.0.0.1:{port}", "--duration", "1"],
                           cwd=ROOT, capture_output=True, text=True, timeout=60,
                           env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 2
    assert "in use" in r.stderr and str(port) in r.stderr and "Traceback" not in r.stderr


def _netns_available():
    if os.geteuid() != 0:
        return "needs root for network namespaces"
    if shutil.which("ip") is None:
        return "needs iproute2 (ip) for network namespaces"
    probe = "teleop-probe-%d" % os.getpid()
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if r.returncode != 0:
        return f"cannot create a network namespace: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def test_two_hosts_in_network_namespaces(tmp_path):
    reason = _netns_available()
    if reason:
        pytest.skip(reason)
    tag = os.getpid() % 10000
    a, b = f"tlm{tag}", f"tls{tag}"
    va, vb = f"vtm{tag}", f"vts{tag}"
    ip_a, ip_b = "10.231.77.1", "10.231.77.2"
    cmds = [["ip", "netns", "add", a], ["ip", "netns", "add", b],
            ["ip", "link", "add", va, "type", "veth", "peer", "name", vb],
            ["ip", "link", "set", va, "netns", a], ["ip", "link", "set", vb, "netns", b],
            ["ip", "-n", a, "addr", "add", f"{ip_a}/24", "dev", va], ["ip", "-n", b, "addr", "add", f"{ip_b}/24", "dev", vb],
            ["ip", "-n", a, "link", "set", va, "up"], ["ip", "-n", b, "link", "set", vb, "up"],
            ["ip", "-n", a, "link", "set", "lo", "up"], ["ip", "-n", b, "link", "set", "lo", "up"]]
    try:
        for c in cmds:
            subprocess.run(c, check=True, capture_output=True)
        mport, sport = 47001, 47002
        key = tmp_path / "key.hex"
        key.write_text(os.urandom(32).hex())
        key.chmod(0o600)
        s = start("slave", tmp_path, mport, sport, "--scenario", FREE, "--duration", "3", "--delay-ms", "100",
                  "--key-file", str(key), prefix=["ip", "netns", "exec", b], host_listen=ip_b, host_peer=ip_a)
        m = start("master", tmp_path, mport, sport, "--scenario", FREE, "--duration", "3", "--delay-ms", "100",
                  "--key-file", str(key), prefix=["ip", "netns", "exec", a], host_listen=ip_a, host_peer=ip_b)
        assert wait(m, 40) == 0, (tmp_path / "master.log").read_text()[-1500:]
        assert wait(s, 40) == 0, (tmp_path / "slave.log").read_text()[-1500:]
        ms, ss = summary(tmp_path, "master"), summary(tmp_path, "slave")
        assert ms["listen"] == f"{ip_a}:{mport}" and ss["listen"] == f"{ip_b}:{sport}"
        assert ms["link_ups"] >= 1 and ss["link_ups"] >= 1
        assert ms["authenticated"] and ss["authenticated"]
        assert ss["rx"] > 0.5 * ss["ticks"]
        modes = column(tmp_path / "slave.csv", "mode")
        assert 0.0 in modes  # tracking the master in the other namespace
    finally:
        for ns in (a, b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def test_after_the_peer_says_bye_the_wait_is_counted_from_its_last_datagram(tmp_path):
    """The master goes on after the slave's run ends (its BYE): its warning says how long the
    slave has been silent, not how long the master has run (a BYE clears the endpoint's time
    of the last datagram; the daemon keeps its own)."""
    mport, sport = free_udp_port(), free_udp_port()
    s = start("slave", tmp_path, mport, sport, "--scenario", FREE, "--duration", "4")
    m = start("master", tmp_path, mport, sport, "--scenario", FREE)  # no duration: stopped below
    try:
        assert wait(s, 60) == 0
        log = tmp_path / "master.log"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            text = log.read_text()
            after = text.split("peer said bye", 1)[1] if "peer said bye" in text else ""
            if "waiting for the slave" in after:
                break
            time.sleep(0.1)
        m.send_signal(signal.SIGINT)
        assert wait(m, 30) == 0
    finally:
        for p in (s, m):
            if p.poll() is None:
                p.kill()
    from datetime import datetime

    def stamp(ln: str) -> float:
        return datetime.strptime(ln[:23], "%Y-%m-%d %H:%M:%S,%f").timestamp()

    bye = next(ln for ln in text.splitlines() if "peer said bye" in ln)
    line = next(ln for ln in after.splitlines() if "waiting for the slave" in ln)
    silent = int(line.split("no data from it for ")[1].split(" s")[0])
    quiet = stamp(line) - stamp(bye)
    # the warning comes at the first status line 3 s after the BYE (one a second) and counts
    # from then; counted from the master's start, it came at once, with the slave's 4 s of run
    assert quiet >= 2.9 and abs(silent - quiet) <= 1.1, (bye, line)
