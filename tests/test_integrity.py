"""Nothing corrupt or implausible reaches a device, with or without a key; no silent fault.

The daemons run as real processes through a relay (tests/daemons.py) that rewrites or
corrupts what crosses, as a peer written from docs/protocol.md, a buggy one, or a noisy
link would.  Without a key: the CRC catches corruption, the plausibility bounds catch what
a rewriting relay re-checksums.  One real run shows it on real sockets and clocks; the
properties themselves, exact and one fault at a time, are tests/test_faults_virtual.py's.
"""

import math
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
CONTACT = "tests/scenarios/contact_short.yaml"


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
    (tmp_path / "relay_m2s_age.txt").write_text("\n".join(map(repr, relay.ages["m2s"])))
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
    showing a gap), or the relay behind without a silence: forwarding steadily, but datagrams
    already 50 ms old, which the slave refuses too_old (seen once, in a clean-clone CI run on a
    slow day, 222 of them in a second).  A link down with none of the three silent for 15 ms
    in the 50 ms before it (the slave's ticks, the master's ticks and the datagrams the relay
    forwarded to the slave), and nothing the relay forwarded then already 15 ms old, is what a
    test here is about."""
    t_m = column(out / "master.csv", "t")
    t_s, link = column(out / "slave.csv", "t"), column(out / "slave.csv", "link_ok")
    relayed = [float(x) for x in (out / "relay_m2s.txt").read_text().split()]
    ages = [float(x) for x in (out / "relay_m2s_age.txt").read_text().split()]
    last_up = max(i for i, k in enumerate(link) if k == 1.0)  # after it: the master's BYE, the end
    downs = [t_s[i] for i in range(1, last_up) if link[i - 1] == 1.0 and link[i] == 0.0]
    unexplained = []
    for d in downs:
        silences = {"master": _longest_silence(t_m, d), "slave": _longest_silence(t_s, d),
                    "relay": _longest_silence(relayed, d),
                    # the relay behind: what it forwarded then was already this old
                    "relay lag": max((a for t, a in zip(relayed, ages) if d - 0.05 < t < d and math.isfinite(a)),
                                     default=0.0)}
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


class Noisy:
    """1 % of the datagrams both ways with 1 to 3 bytes replaced at random (a noisy link), and
    two STATEs rewritten and re-checksummed (a relay or a buggy peer): one with an absurd
    position, one with its seq pushed 65000 ahead."""

    def __init__(self) -> None:
        self.rng = random.Random(4)
        self.corrupted = 0
        self.absurd = Rewrite(1600, lambda f: f.__setitem__(7, 1e306))  # 1 s of states in
        self.jump = Rewrite(3200, lambda f: f.__setitem__(4, f[4] + 65000))

    def __call__(self, direction, data):
        rewritten = self.jump(direction, self.absurd(direction, data))
        if rewritten is not data:
            return rewritten
        rng = self.rng
        if rng.random() < 0.01:
            b = bytearray(data)
            for _ in range(rng.randint(1, 3)):
                b[rng.randrange(len(b))] = rng.randrange(256)
            self.corrupted += 1
            return bytes(b)
        return data


def test_corruption_and_rewritten_states_on_a_real_link_are_refused_counted_and_move_nothing(tmp_path):
    # the real daemons' smoke test of what tests/test_faults_virtual.py shows exactly in
    # virtual time: the same checks on real sockets and clocks, with margins for this machine
    tap = Noisy()
    ms, ss = _run_through(tmp_path, tap, seconds="5", scenario=CONTACT)
    assert tap.absurd.done and tap.jump.done and tap.corrupted > 80
    reasons = dict(ss["rejected_by_reason"])
    for k, v in ms["rejected_by_reason"].items():
        reasons[k] = reasons.get(k, 0) + v
    assert reasons.pop("implausible_position") == 1 and reasons.pop("seq_jump") == 1
    # what corruption gives, and what a stall of this machine gives a genuine datagram (too_old)
    assert set(reasons) <= {"integrity", "shape", "size", "version", "too_old"}, reasons
    assert sum(v for k, v in reasons.items() if k != "too_old") >= 0.95 * tap.corrupted  # the rest: a byte replaced by itself
    assert ss["faults"] == 0 and ms["faults"] == 0
    log = (tmp_path / "slave.log").read_text()
    assert "WARNING refused 1 datagram(s): implausible_position" in log
    assert not _link_downs_without_a_stall(tmp_path), ss["link_downs"]  # the seq jump stalled nothing
    tau = [abs(x) for j in (1, 2, 3) for x in column(tmp_path / "slave.csv", f"tau_s{j}")]
    assert max(tau) < 0.30
    assert set(column(tmp_path / "slave.csv", "faults")) == {0.0}
    assert min(column(tmp_path / "master.csv", "tau_h1")) < -0.02  # the wall was felt through the noise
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
        r = subprocess.run([sys.executable, "-m", "slave", "--duration", "2.5", "--record", str(mnt / "slave.csv"),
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
