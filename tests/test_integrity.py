"""Nothing corrupt or implausible reaches a device, with or without a key; no silent fault.

The daemons run as real processes through a relay (tests/daemons.py) that rewrites or
corrupts what crosses, as a peer written from docs/protocol.md, a buggy one, or a noisy
link would.  Without a key: the CRC catches corruption, the plausibility bounds catch what
a rewriting relay re-checksums.
"""

import random
import subprocess
import sys
import time
import zlib

import msgpack
import pytest

from daemons import ROOT, Relay, column, free_udp_port, start, start_pair_through, summary, wait

pytestmark = pytest.mark.integration

FREE = "config/scenarios/free.yaml"
PAPER = "config/scenarios/paper.yaml"


def reseal(body: bytes) -> bytes:
    return body + zlib.crc32(body).to_bytes(4, "big")


class Rewrite:
    """Rewrites the n-th STATE master -> slave with ``change(fields)``, re-checksummed."""

    def __init__(self, nth: int, change) -> None:
        self.nth, self.change, self.seen, self.done = nth, change, 0, False

    def __call__(self, direction, data):
        if direction != "m2s" or self.done:
            return data
        fields = msgpack.unpackb(data[:-4])
        if fields[1] != 2:
            return data
        self.seen += 1
        if self.seen < self.nth:
            return data
        self.done = True
        self.change(fields)
        return reseal(msgpack.packb(fields))


def _run_through(tmp_path, tap, seconds="6", scenario=FREE):
    relay = Relay(free_udp_port(), free_udp_port(), tap)
    m, s = start_pair_through(relay, tmp_path, "--scenario", scenario, "--duration", seconds)
    try:
        assert wait(m, 60) == 0 and wait(s, 60) == 0
    finally:
        relay.close()
    (tmp_path / "relay_m2s.txt").write_text("\n".join(map(repr, relay.forwarded["m2s"])))
    return summary(tmp_path, "master"), summary(tmp_path, "slave")


STALL = 0.015  # a silence this long in the 50 ms before a link down explains it (the watchdog: 25 ms)


def _longest_silence(times: list[float], before: float, span: float = 0.05) -> float:
    """The longest interval between consecutive ``times`` that overlaps (before - span, before)."""
    return max((b - a for a, b in zip(times, times[1:]) if a < before and b > before - span), default=0.0)


def _link_downs_without_a_stall(out) -> list[str]:
    """The slave's link downs (its trace's link_ok falling) that no stall explains, each said
    with the longest silences around it.  The watchdog trips after 25 ms without a valid
    datagram, and this VM's hypervisor now and then stops a process for 20-40 ms, whatever a
    test does: the master (both daemons log a slow tick, both traces show the gap: seen once
    in some thirty runs of this file), the slave (what waited in its socket is then too old),
    or the relay in the test's own process (seen once, in CI, with neither daemon's ticks
    showing a gap).  A link down with none of the three silent for 15 ms in the 50 ms before
    it, the slave's ticks, the master's ticks and the datagrams the relay forwarded to the
    slave, is what a test here is about."""
    t_m = column(out / "master.csv", "t")
    t_s, link = column(out / "slave.csv", "t"), column(out / "slave.csv", "link_ok")
    relayed = [float(x) for x in (out / "relay_m2s.txt").read_text().split()]
    last_up = max(i for i, k in enumerate(link) if k == 1.0)  # after it: the master's BYE, the end
    downs = [t_s[i] for i in range(1, last_up) if link[i - 1] == 1.0 and link[i] == 0.0]
    unexplained = []
    for d in downs:
        silences = {"master": _longest_silence(t_m, d), "slave": _longest_silence(t_s, d),
                    "relay": _longest_silence(relayed, d)}
        if max(silences.values()) < STALL:
            unexplained.append(f"link down at t={d:.4f}, longest silences before it (ms): "
                               + ", ".join(f"{k} {v * 1e3:.1f}" for k, v in silences.items()))
    return unexplained


def _within_stops(path):
    from common.model.dynamics import JointLimits
    lim = JointLimits()
    q = [column(path, f"q_s{j}") for j in (1, 2, 3)]
    margin = 1e-3
    for q1, q2, q3 in zip(*q):
        assert lim.lower[0] + margin < q1 < lim.upper[0] - margin
        assert lim.lower[1] + margin < q2 < lim.upper[1] - margin
        assert lim.elbow_lower + margin < q3 - q2 < lim.elbow_upper - margin


def test_one_absurd_position_is_refused_logged_and_moves_nothing(tmp_path):
    tap = Rewrite(4000, lambda f: f.__setitem__(7, 1e306))  # 2.5 s of states in
    ms, ss = _run_through(tmp_path, tap)
    assert tap.done
    assert ss["rejected_by_reason"] == {"implausible_position": 1}
    assert ss["faults"] == 0 and ms["faults"] == 0
    assert not _link_downs_without_a_stall(tmp_path), ss["link_downs"]
    log = (tmp_path / "slave.log").read_text()
    assert "WARNING refused 1 datagram(s): implausible_position" in log
    _within_stops(tmp_path / "slave.csv")
    assert set(column(tmp_path / "slave.csv", "faults")) == {0.0}


def test_a_seq_pushed_65000_ahead_does_not_stall_the_link(tmp_path):
    tap = Rewrite(1600, lambda f: f.__setitem__(4, f[4] + 65000))
    ms, ss = _run_through(tmp_path, tap, seconds="10")
    # (a genuine datagram held past its age by a stall of this machine is refused too_old:
    # not what this test is about)
    assert tap.done and {k: v for k, v in ss["rejected_by_reason"].items() if k != "too_old"} == {"seq_jump": 1}
    modes = column(tmp_path / "slave.csv", "mode")
    link = column(tmp_path / "slave.csv", "link_ok")
    # the run while the master runs: up to its BYE (the slave, started first, holds after it)
    end = max(i for i, k in enumerate(link) if k == 1.0) + 1
    modes, link = modes[:end], link[:end]
    assert not _link_downs_without_a_stall(tmp_path), ss["link_downs"]
    # every link down is a stall of this machine (above): the half second of hold and resume
    # after each is the stall's, not the seq jump's, and is left out of the tracking count
    t = column(tmp_path / "slave.csv", "t")[:end]
    downs = [t[i] for i in range(1, end) if link[i - 1] == 1.0 and link[i] == 0.0]
    kept = [i for i in range(end) if not any(d <= t[i] < d + 0.5 for d in downs)]
    not_tracking = sum(1 for i in kept if modes[i] in (1.0, 2.0)) / len(kept)  # the start-up rendezvous included
    assert not_tracking < 0.10 and sum(link[i] for i in kept) > 0.8 * len(kept)


def test_one_percent_corruption_both_ways_never_reaches_a_device(tmp_path):
    rng = random.Random(4)
    corrupted = {"n": 0}

    def corrupt(direction, data):
        if rng.random() < 0.01:
            b = bytearray(data)
            for _ in range(rng.randint(1, 3)):
                b[rng.randrange(len(b))] = rng.randrange(256)
            corrupted["n"] += 1
            return bytes(b)
        return data

    ms, ss = _run_through(tmp_path, corrupt, seconds="20", scenario=PAPER)
    assert corrupted["n"] > 300
    refused = sum(ss["rejected_by_reason"].values()) + sum(ms["rejected_by_reason"].values())
    assert refused >= 0.95 * corrupted["n"]  # the rest: a byte replaced by itself
    for r in (ss, ms):  # what corruption gives, and what a stall of this machine gives a genuine datagram
        assert set(r["rejected_by_reason"]) <= {"integrity", "shape", "size", "version", "too_old"}, \
            r["rejected_by_reason"]
    tau = [abs(x) for j in (1, 2, 3) for x in column(tmp_path / "slave.csv", f"tau_s{j}")]
    assert max(tau) < 0.30
    assert ss["faults"] == 0 and ms["faults"] == 0
    _within_stops(tmp_path / "slave.csv")


def test_a_peer_that_never_answers_is_said_at_warning(tmp_path):
    s = start("slave", tmp_path, free_udp_port(), free_udp_port(), "--scenario", FREE, "--duration", "4.5")
    assert wait(s, 30) == 0
    log = (tmp_path / "slave.log").read_text()
    assert "WARNING waiting for the master at 127.0.0.1:" in log and "nothing valid from it for 3 s" in log


def test_bad_outputs_and_gains_exit_2_at_start_with_one_line(tmp_path):
    def run(*args):
        return subprocess.run([sys.executable, "-m", "slave", "--duration", "5", *args], cwd=ROOT,
                              capture_output=True, text=True, timeout=30)
    for args, needle in ((["--summary-json", "/proc/teleop.json"], "--summary-json"),
                         (["--summary-json", "/dev/null"], "not a regular file"),
                         (["--record", str(tmp_path)], "a directory"),
                         (["--status-file", str(tmp_path / "no" / "s.json")], "does not exist")):
        t0 = time.monotonic()
        r = run(*args)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and time.monotonic() - t0 < 4.0  # at start, not at the end
    cfg = tmp_path / "kp.yaml"
    cfg.write_text("control:\n  kp: [1e308, 400, 400]\n")
    r = run("--config", str(cfg))
    assert r.returncode == 2 and "control.kp[0]" in r.stderr and str(cfg) in r.stderr
    empty = tmp_path / "empty.yaml"
    empty.write_text("")  # documented: an empty file is all defaults
    r = run("--config", str(empty), "--duration", "0.3")
    assert r.returncode == 0, r.stderr


def test_a_disk_that_fills_during_the_run_shows_as_lost_rows(tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root): no disk to fill")
    try:
        r = subprocess.run([sys.executable, "-m", "slave", "--duration", "4", "--record", str(mnt / "slave.csv"),
                            "--summary-json", str(tmp_path / "slave.json")], cwd=ROOT, capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 1, r.stderr  # a recording not made whole ends the daemon non-zero, said
        assert "the recording is incomplete" in r.stderr
        s = summary(tmp_path, "slave")
        tr = s["trace"]
        # whole rows only: the write that hit the full disk was cut back to the last whole row
        text = (mnt / "slave.csv").read_text()
        lines = text.splitlines()
        assert text.endswith("\n") and len(lines) > 100
        width = len(lines[0].split(","))
        assert all(len(ln.split(",")) == width for ln in lines[1:])
        written = len(lines) - 1
        assert tr["lost_on_disk"] > 0 and tr["write_error"]
        assert written + tr["lost_on_disk"] + tr["dropped_in_loop"] >= tr["rows"] - 1300  # a batch or two
        assert "cannot write the trace" in r.stderr
        assert s["missed_ticks"] < 0.05 * s["ticks"]
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)
