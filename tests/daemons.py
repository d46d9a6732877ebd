"""Helpers to run the real daemons as processes on loopback."""

from __future__ import annotations

import csv
import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import msgpack

from common.core.datagram import HEADER

ROOT = Path(__file__).resolve().parent.parent


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(role: str, out: Path, mport: int, sport: int, *args: str, prefix: list[str] | None = None,
          host_listen: str = "127.0.0.1", host_peer: str = "127.0.0.1", **popen) -> subprocess.Popen:
    listen, peer = (mport, sport) if role == "master" else (sport, mport)
    cmd = (prefix or []) + [sys.executable, "-m", role, "--listen", f"{host_listen}:{listen}",
                            "--peer", f"{host_peer}:{peer}", "--record", str(out / f"{role}.csv"),
                            "--summary-json", str(out / f"{role}.json"), *args]
    log = open(out / f"{role}.log", "w")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, env=env, **popen)


def wait(p: subprocess.Popen, timeout: float) -> int:
    return p.wait(timeout=timeout)


def read_csv(path: Path) -> tuple[list[str], list[list[float]]]:
    with open(path) as f:
        rows = list(csv.reader(f))
    return rows[0], [[float(x) for x in r] for r in rows[1:]]


def column(path: Path, name: str) -> list[float]:
    header, rows = read_csv(path)
    i = header.index(name)
    return [r[i] for r in rows]


def summary(out: Path, role: str) -> dict:
    return json.loads((out / f"{role}.json").read_text())


def wait_for_file(path: Path, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        if time.monotonic() > deadline:
            raise TimeoutError(path)
        time.sleep(0.05)


def wait_for_log(path: Path, text: str, timeout: float = 60.0) -> None:
    """Until ``text`` is in the file at ``path`` (a daemon's log)."""
    deadline = time.monotonic() + timeout
    while not (path.exists() and text in path.read_text()):
        if time.monotonic() > deadline:
            raise TimeoutError(f"{text!r} never in {path}")
        time.sleep(0.1)


def wait_for_status(path: Path, pred, timeout: float = 60.0) -> dict:
    """The daemon's status file once ``pred(record)`` holds for it (a TimeoutError if never)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):  # not written yet (it is replaced whole: never half)
            record = None
        if record is not None and pred(record):
            return record
        time.sleep(0.05)
    raise TimeoutError(f"{path}: never as waited for")


def wait_for_ticks_from_now(path: Path, rate_hz: float = 1600.0) -> None:
    """Until the daemon whose status file is ``path`` has ticked a second after this call: what
    was queued for it now has been read.  The file is rewritten every second, so up to a
    second old: it must show two seconds of ticks more than it shows now."""
    ticks = wait_for_status(path, lambda st: True)["ticks"]
    wait_for_status(path, lambda st: st["ticks"] >= ticks + 2 * rate_hz)


class Relay:
    """A UDP relay between the two daemons on loopback: the master's peer is ``to_slave_port``,
    the slave's peer is ``to_master_port``.  ``tap(direction, data)`` ("m2s" or "s2m") sees
    every datagram and returns what to forward (None: drop), so a test can copy, rewrite or
    corrupt the traffic of a real session."""

    def __init__(self, mport: int, sport: int, tap=None) -> None:
        import threading
        self.mport, self.sport = mport, sport
        self.tap = tap or (lambda direction, data: data)
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # faces the master
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # faces the slave
        for s in (self.a, self.b):
            s.bind(("127.0.0.1", 0))
            s.settimeout(0.1)
        self.to_slave_port = self.a.getsockname()[1]
        self.to_master_port = self.b.getsockname()[1]
        self.stopped = False
        # when each datagram was forwarded (time.monotonic, the daemons' clock): a test can
        # tell a silence of the relay (this process descheduled) from one of a daemon
        self.forwarded: dict[str, list[float]] = {"m2s": [], "s2m": []}
        # and how old each was then (its t_send, the sender's CLOCK_MONOTONIC: one host): a relay
        # that falls behind forwards without a silence, but late
        self.ages: dict[str, list[float]] = {"m2s": [], "s2m": []}
        self.threads = [threading.Thread(target=self._run, args=(self.a, self.b, sport, "m2s"), daemon=True),
                        threading.Thread(target=self._run, args=(self.b, self.a, mport, "s2m"), daemon=True)]
        for t in self.threads:
            t.start()

    def _run(self, rx: socket.socket, tx: socket.socket, port: int, direction: str) -> None:
        stamps, ages = self.forwarded[direction], self.ages[direction]
        while not self.stopped:
            try:
                data = rx.recvfrom(4096)[0]
            except (socket.timeout, OSError):
                continue
            out = self.tap(direction, data)
            if out is not None:
                try:
                    tx.sendto(out, ("127.0.0.1", port))
                    now = time.monotonic()
                    stamps.append(now)
                    ages.append(now - _t_send(data))  # (the sender's datagram: a tap may corrupt its copy)
                except OSError:
                    pass

    def close(self) -> None:
        self.stopped = True
        for t in self.threads:
            t.join(timeout=2)
        self.a.close()
        self.b.close()


_T_SEND = [f.name for f in HEADER].index("t_send")  # its place in the array (common.core.datagram)


def _t_send(data: bytes) -> float:
    """The datagram's t_send, NaN where it is not a readable datagram."""
    try:
        u = msgpack.Unpacker()
        u.feed(data)  # (the CRC or MAC after the array is left unread)
        return float(u.unpack()[_T_SEND])
    except Exception:
        return math.nan


def start_pair_through(relay: Relay, out: Path, *args: str, master_args=(), slave_args=()):
    """Both daemons, each aimed at the relay instead of at the other."""
    s = start("slave", out, relay.to_master_port, relay.sport, *args, *slave_args)
    m = start("master", out, relay.mport, relay.to_slave_port, *args, *master_args)
    return m, s


def run_on_a_terminal(cmd, timeout: float = 60) -> tuple[int, str]:
    """Run ``cmd`` with a pseudo-terminal as its stdout and stderr: (exit code, what it printed)."""
    import pty
    master, slave = pty.openpty()
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=slave, stderr=slave, stdin=subprocess.DEVNULL)
    os.close(slave)
    out = b""
    try:
        while True:
            chunk = os.read(master, 65536)
            if not chunk:
                break
            out += chunk
    except OSError:  # the terminal closed with the process
        pass
    return p.wait(timeout=timeout), out.decode(errors="replace")
