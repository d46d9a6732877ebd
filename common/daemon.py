"""The asyncio runtime shared by the master and slave daemons: a thin adapter around the cores.

One process per side, on uvloop.  Per tick of a kernel periodic timer (timerfd,
read by the event loop): read the device, run the role's core, write the
device, hand the outgoing datagram to the injected-delay line, send what is due.
Datagrams from the peer arrive between ticks and go straight into the protocol
``Endpoint`` and the core.  Nothing here decides control: that is in
``common.teleop`` and the role classes in ``master/`` and ``slave/``.
"""

from __future__ import annotations

import argparse
import asyncio
import errno
import gc
import ipaddress
import json
import logging
import math
import os
import signal
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .config import EXIT_CONFIG, ConfigError, Section
from .hal import DeviceError
from .histogram import Histogram
from .link import DelayLine
from .protocol import Endpoint, ErrorsReceived, LinkDown, LinkUp, PeerBye, PeerHello, StateReceived
from .recorder import TraceRecorder
from .settings import MAX_DELAY_MS, Scenario, SideConfig, load_scenario, load_side_config
from .teleop import command

DEFAULT_PORTS = {"master": 47001, "slave": 47002}
# On one host the two loops tick half a period apart: neither ever waits for the other's
# tick, each peer's datagram is handled between our ticks, and a state the master sends
# is used by the slave half a period later (its errors reach the master a period after).
DEFAULT_PHASE = {"master": 0.0, "slave": 0.5}


class DaemonError(Exception):
    """A condition that stops the daemon at start with one clear line and exit code 2."""


@dataclass(frozen=True)
class NetSettings:
    listen: tuple[str, int]
    peer: tuple[str, int]
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0
    seed: int = 0
    link_timeout_ms: float = 25.0
    hello_interval_ms: float = 100.0
    timer: str = "timerfd"
    key_file: str | None = None
    max_age_ms: float | None = None        # None: own delay + jitter + 50 ms (symmetric injection assumed)
    duplicate: float = 0.0
    reorder: bool = False
    burst_enter: float = 0.0
    burst_exit: float = 1.0
    outages: tuple = ()
    insecure: bool = False
    pm_qos: bool = True
    cpu: int | None = None
    rt_priority: int = 50                  # SCHED_FIFO priority of the loop where allowed; 0: ordinary scheduling
    tick_phase: float = 0.0                # where in the period grid of CLOCK_MONOTONIC the ticks fall, 0..1


def is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def read_key(path: str, source: str) -> bytes:
    """A pre-shared key: hex in a file nobody else can read.  The key itself is never logged."""
    try:
        st = os.stat(path)
    except OSError as exc:
        raise ConfigError(source, "key_file", f"{path}: {exc.strerror}") from None
    if st.st_mode & 0o077:
        raise ConfigError(source, "key_file", f"{path} is readable by others (mode {st.st_mode & 0o777:o}); "
                                              f"chmod 600 {path}")
    try:
        text = open(path).read().strip()
        key = bytes.fromhex(text)
    except (OSError, ValueError):
        raise ConfigError(source, "key_file", f"{path} must hold the key in hex") from None
    if len(key) < 16:
        raise ConfigError(source, "key_file", f"{path}: the key must have at least 16 bytes (32 hex digits)")
    return key


def parse_hostport(text: Any, path: str, field: str) -> tuple[str, int]:
    if not isinstance(text, str) or ":" not in text:
        raise ConfigError(path, field, f"must be HOST:PORT, got {text!r}")
    host, _, port = text.rpartition(":")
    host = host.strip("[]")
    try:
        p = int(port)
    except ValueError:
        raise ConfigError(path, field, f"port must be an integer, got {port!r}") from None
    if not 0 < p < 65536:
        raise ConfigError(path, field, f"port must be 1..65535, got {p}")
    if not host:
        raise ConfigError(path, field, "host is empty")
    return host, p


def read_net(sec: Section | None, role: str, path: str) -> NetSettings:
    other = "slave" if role == "master" else "master"
    if sec is None:
        sec = Section({}, path, "network")
    listen = parse_hostport(sec.string("listen", f"127.0.0.1:{DEFAULT_PORTS[role]}"), path, "network.listen")
    peer = parse_hostport(sec.string("peer", f"127.0.0.1:{DEFAULT_PORTS[other]}"), path, "network.peer")
    net = NetSettings(
        listen=listen, peer=peer,
        delay_ms=sec.number("delay_ms", 0.0, nonneg=True, maximum=MAX_DELAY_MS),
        jitter_ms=sec.number("jitter_ms", 0.0, nonneg=True, maximum=MAX_DELAY_MS),
        loss=sec.number("loss", 0.0, nonneg=True, maximum=0.99),
        seed=int(sec.number("seed", 0, integer=True)),
        link_timeout_ms=sec.number("link_timeout_ms", 25.0, positive=True, maximum=10000.0),
        hello_interval_ms=sec.number("hello_interval_ms", 100.0, positive=True),
        timer=sec.string("timer", "timerfd", choices=("timerfd", "sleep")),
        key_file=sec.string("key_file", None),
        max_age_ms=sec.number("max_age_ms", None, nonneg=True, maximum=60000.0),
        duplicate=sec.number("duplicate", 0.0, nonneg=True, maximum=0.99),
        reorder=sec.boolean("reorder", False),
        burst_enter=sec.number("burst_enter", 0.0, nonneg=True, maximum=0.99),
        burst_exit=sec.number("burst_exit", 1.0, positive=True, maximum=1.0),
        outages=tuple(_outage(o, path, f"network.outages[{i}]") for i, o in enumerate(sec.raw_list("outages", []))),
        insecure=sec.boolean("insecure", False),
        pm_qos=sec.boolean("pm_qos", True),
        cpu=sec.number("cpu", None, integer=True, minimum=0, maximum=4095),
        rt_priority=int(sec.number("rt_priority", 50, integer=True, minimum=0, maximum=99)),
        tick_phase=sec.number("tick_phase", DEFAULT_PHASE[role], nonneg=True, maximum=0.999),
    )
    sec.done()
    return net


def _outage(v: Any, path: str, field: str) -> tuple[float, float]:
    if isinstance(v, str) and ":" in v:
        a, _, b = v.partition(":")
        try:
            v = [float(a), float(b)]
        except ValueError:
            pass
    if (not isinstance(v, (list, tuple)) or len(v) != 2
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x >= 0 for x in v)):
        raise ConfigError(path, field, f"must be [start_s, duration_s] or START:DURATION, got {v!r}")
    return float(v[0]), float(v[1])


class Role:
    """What a daemon runs: a core, a device, the message it takes, its trace columns.

    Subclasses (master/daemon.py, slave/daemon.py) set ``inbound`` (the event type that
    carries the peer's message), ``take`` (the core's method for it), ``columns`` and
    ``formats``, and implement ``step`` and ``encode``.
    """

    inbound: type = type(None)
    columns: tuple[str, ...] = ()
    formats: tuple[str, ...] = ()

    def __init__(self, cfg: SideConfig, scenario: Scenario | None) -> None:
        from .assembly import build_core, build_device
        self.core = build_core(cfg)
        self.device = build_device(cfg, scenario)
        self.simulated = hasattr(self.device, "t_origin")
        self.faults = 0

    def take(self, msg: Any, now: float) -> None:
        raise NotImplementedError

    def peer_changed(self, now: float) -> None:
        self.core.link_lost(now)

    def handle(self, ev: Any, now: float) -> None:
        t = type(ev)
        if t is self.inbound:
            self.take(ev.msg, now)
        elif t is LinkDown or t is PeerBye:
            self.core.link_lost(now)

    def guard_link(self, link_ok: bool, now: float) -> None:
        if not link_ok and self.core.latest is not None:
            self.core.link_lost(now)

    def command(self, tau, now: float):
        """Write the torque through the shared guard; returns what the device applies."""
        if not command(self.device, tau, now):
            self.faults += 1
        return getattr(self.device, "applied", tau)

    def step(self, now: float, link_ok: bool) -> tuple[Any, tuple]:
        raise NotImplementedError

    def encode(self, endpoint: Endpoint, msg: Any, now: float) -> bytes:
        raise NotImplementedError

    def extra_summary(self) -> dict:
        return {"core_stale": self.core.stale, "faults": self.faults,
                "device": getattr(self.device, "name", None), "physics_step": getattr(self.device, "kernel", None)}


def build_parser(role: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"teleop-{role}", description=f"The {role} daemon of the bilateral teleoperation stack.")
    p.add_argument("--config", default=f"config/{role}.yaml", help=f"YAML config (default config/{role}.yaml)")
    p.add_argument("--scenario", help="scenario YAML: the simulated " + ("operator" if role == "master" else "obstacles"))
    p.add_argument("--listen", help="HOST:PORT to bind (default from config, 127.0.0.1)")
    p.add_argument("--peer", help="HOST:PORT of the other daemon")
    p.add_argument("--rate-hz", type=float, help="control rate, Hz (default 1600)")
    p.add_argument("--delay-ms", type=float, help="injected delay on what this side sends, ms (0-5000)")
    p.add_argument("--jitter-ms", type=float, help="extra uniform delay 0..J ms per datagram")
    p.add_argument("--loss", type=float, help="probability of dropping a datagram this side sends")
    p.add_argument("--seed", type=int, help="seed of the jitter and loss draws")
    p.add_argument("--duplicate", type=float, help="probability of sending a datagram twice")
    p.add_argument("--reorder", action="store_true", default=None, help="let jitter reorder datagrams")
    p.add_argument("--burst-loss", help="ENTER:EXIT Gilbert burst loss: per-datagram probability of entering / leaving a burst")
    p.add_argument("--outage", action="append", help="START:DURATION s from the first datagram: send nothing (repeatable)")
    p.add_argument("--link-timeout-ms", type=float, help="watchdog: link down after this long without a valid datagram")
    p.add_argument("--max-age-ms", type=float, help="drop data older than this (0: no age check)")
    p.add_argument("--key-file", help="pre-shared key, hex, in a file only its owner can read (chmod 600)")
    p.add_argument("--cpu", type=int, help="pin this daemon to one CPU (e.g. master 0, slave 1)")
    p.add_argument("--rt-priority", type=int,
                   help="SCHED_FIFO priority 1-99 of the control loop where allowed (default 50); 0: ordinary scheduling")
    p.add_argument("--insecure", action="store_true", default=None,
                   help="allow a non-loopback address without a key (datagrams unauthenticated)")
    p.add_argument("--duration", type=float, help="stop cleanly after S seconds")
    p.add_argument("--record", help="per-tick CSV trace")
    p.add_argument("--summary-json", help="summary written at exit")
    p.add_argument("--status-file", help="JSON status rewritten once a second (for healthchecks)")
    p.add_argument("--log-level", default="INFO")
    return p


def load(args: argparse.Namespace, role: str) -> tuple[SideConfig, NetSettings, Scenario | None]:
    cfg = load_side_config(args.config, role, extra_sections=("network",))
    net = read_net(cfg.extra.get("network"), role, args.config)
    changes: dict[str, Any] = {}
    if args.listen is not None:
        changes["listen"] = parse_hostport(args.listen, "command line", "--listen")
    if args.peer is not None:
        changes["peer"] = parse_hostport(args.peer, "command line", "--peer")
    for flag, key, lo, hi in (("delay_ms", "delay_ms", 0.0, MAX_DELAY_MS), ("jitter_ms", "jitter_ms", 0.0, MAX_DELAY_MS),
                              ("loss", "loss", 0.0, 0.99)):
        v = getattr(args, flag)
        if v is not None:
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ConfigError("command line", "--" + flag.replace("_", "-"), f"must be within {lo:g}..{hi:g}, got {v}")
            changes[key] = float(v)
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.duplicate is not None:
        if not (math.isfinite(args.duplicate) and 0.0 <= args.duplicate <= 0.99):
            raise ConfigError("command line", "--duplicate", f"must be within 0..0.99, got {args.duplicate}")
        changes["duplicate"] = args.duplicate
    if args.reorder:
        changes["reorder"] = True
    if args.burst_loss is not None:
        try:
            a, b = (float(x) for x in args.burst_loss.split(":"))
            assert 0.0 <= a < 1.0 and 0.0 < b <= 1.0
        except (ValueError, AssertionError):
            raise ConfigError("command line", "--burst-loss", f"must be ENTER:EXIT with 0<=ENTER<1, 0<EXIT<=1, "
                                                             f"got {args.burst_loss!r}") from None
        changes["burst_enter"], changes["burst_exit"] = a, b
    if args.outage:
        changes["outages"] = tuple(_outage(o, "command line", "--outage") for o in args.outage)
    if args.link_timeout_ms is not None:
        if not (math.isfinite(args.link_timeout_ms) and args.link_timeout_ms > 0):
            raise ConfigError("command line", "--link-timeout-ms", f"must be positive, got {args.link_timeout_ms}")
        changes["link_timeout_ms"] = args.link_timeout_ms
    if args.max_age_ms is not None:
        if not (math.isfinite(args.max_age_ms) and args.max_age_ms >= 0):
            raise ConfigError("command line", "--max-age-ms", f"must not be negative, got {args.max_age_ms}")
        changes["max_age_ms"] = args.max_age_ms
    if args.key_file is not None:
        changes["key_file"] = args.key_file
    if args.insecure:
        changes["insecure"] = True
    if args.cpu is not None:
        if args.cpu < 0 or args.cpu not in os.sched_getaffinity(0):
            raise ConfigError("command line", "--cpu", f"CPU {args.cpu} is not available to this process")
        changes["cpu"] = args.cpu
    if args.rt_priority is not None:
        if not 0 <= args.rt_priority <= 99:
            raise ConfigError("command line", "--rt-priority", f"must be within 0..99, got {args.rt_priority}")
        changes["rt_priority"] = args.rt_priority
    if changes:
        net = NetSettings(**{**net.__dict__, **changes})
    if args.rate_hz is not None:
        if not (math.isfinite(args.rate_hz) and 10.0 <= args.rate_hz <= 20000.0):
            raise ConfigError("command line", "--rate-hz", f"must be within 10..20000, got {args.rate_hz}")
        cfg = SideConfig(**{**cfg.__dict__, "rate_hz": float(args.rate_hz)})
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError("command line", "--duration", f"must be positive, got {args.duration}")
    scenario = load_scenario(args.scenario) if args.scenario else None
    if net.key_file is None and not net.insecure and not is_loopback(net.listen[0]):
        raise DaemonError(f"refusing to listen on {net.listen[0]} without a key: give --key-file "
                          "(or network.key_file), or --insecure to accept unauthenticated datagrams")
    return cfg, net, scenario


class _DatagramAdapter(asyncio.DatagramProtocol):
    def __init__(self, daemon: "Daemon") -> None:
        self.daemon = daemon
        self.quick_reject = daemon.endpoint.quick_reject

    def datagram_received(self, data: bytes, addr) -> None:
        if self.quick_reject(data):  # junk: counted, nothing else done
            return
        self.daemon.on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable while the peer is not up
        self.daemon.socket_errors += 1


class Daemon:
    def __init__(self, role_name: str, role: Role, cfg: SideConfig, net: NetSettings,
                 duration: float | None, record: str | None, summary_path: str | None,
                 status_path: str | None = None) -> None:
        self.name = role_name
        self.role = role
        self.cfg = cfg
        self.net = net
        self.duration = duration
        self.summary_path = summary_path
        self.status_path = status_path
        self.log = logging.getLogger(f"teleop.{role_name}")
        key = read_key(net.key_file, cfg.path) if net.key_file else None
        if net.max_age_ms is None:
            max_age = (net.delay_ms + net.jitter_ms + 50.0) / 1000.0
        else:
            max_age = net.max_age_ms / 1000.0 if net.max_age_ms > 0 else None
        self.endpoint = Endpoint(role_name, link_timeout_s=net.link_timeout_ms / 1000.0, key=key, max_age_s=max_age)
        self.authenticated = key is not None
        del key
        self.delay_line = DelayLine(net.delay_ms / 1000.0, net.jitter_ms / 1000.0, net.loss, net.seed,
                                    reorder=net.reorder, duplicate=net.duplicate, burst_enter=net.burst_enter,
                                    burst_exit=net.burst_exit, outages=net.outages)
        self.period = 1.0 / cfg.rate_hz
        self.recorder = None
        if record:
            try:
                self.recorder = TraceRecorder(record, ("t",) + role.columns + ("link_ok",),
                                              ("%.6f",) + role.formats + ("%d",))
            except OSError as exc:
                raise DaemonError(f"cannot write the trace {record}: {exc.strerror}") from None
        self.transport: asyncio.DatagramTransport | None = None
        self.peer_addr = None
        self._family = socket.AF_INET6 if ":" in net.listen[0] else socket.AF_INET
        self._next_resolve = 0.0
        self._next_resolve_log = 0.0
        self.timer = None
        self.stop_event: asyncio.Event | None = None
        self.exit_reason = "running"
        self.ticks = 0
        self.missed = 0
        self.socket_errors = 0
        self.send_errors = 0
        self.t_start = 0.0
        self.t_last_tick: float | None = None
        self.period_hist = Histogram(1e-6, 0.1)            # s, 1 us bins to 100 ms
        self.jitter_hist = Histogram(1e-6, 0.1)            # |period - nominal|
        self.busy_hist = Histogram(1e-6, 0.1)
        self.delay_hist = Histogram(1e-5, MAX_DELAY_MS / 1000.0 + 1.0)  # one-way delay, 10 us bins
        self._next_status = 0.0
        self._next_hello = 0.0
        self._next_hello_reply = 0.0
        self._status_base = (0, 0, 0, 0)
        # the status line reads these per-second windows (one sort of ~1600 values a
        # second); percentiles of the run-long histograms would cost a cumsum over 10^5 bins
        self._win_periods: list[float] = []
        self._win_delays: list[float] = []
        self._link_was_ok = False
        self._peer_session: int | None = None
        self.slow_ticks = 0
        self._logged_transitions = 0
        self._qos_fd: int | None = None
        self.qos_held = False
        self.rt_held = 0
        self._kernel_drops: int | None = None
        self.link_ups = 0
        self.link_downs = 0
        self.exception: str | None = None

    # -- network ---------------------------------------------------------------
    def on_datagram(self, data: bytes, addr) -> None:
        now = time.monotonic()
        try:
            events = self.endpoint.receive_datagram(data, now)
            for ev in events:
                self._dispatch(ev, now)
        except Exception as exc:  # nothing a peer sends may stop the loop; count and say it once
            self.endpoint.counters.rx_rejected += 1
            if self.exception is None:
                self.exception = repr(exc)
                self.log.exception("error handling a datagram (dropped)")

    def _dispatch(self, ev, now: float) -> None:
        t = type(ev)
        if t is StateReceived or t is ErrorsReceived:
            self.delay_hist.add(ev.delay)
            if len(self._win_delays) < 100000:
                self._win_delays.append(ev.delay)
            if self.endpoint.peer_session != self._peer_session:
                self._peer_changed(now)
            self.role.handle(ev, now)
        elif t is LinkUp or t is PeerHello:
            if self.endpoint.peer_session != self._peer_session:
                self._peer_changed(now)
            if t is PeerHello and not ev.knows_us and now >= self._next_hello_reply:
                # answer at the next tick so the handshake takes one round trip, not a hello period
                self._next_hello = 0.0
                self._next_hello_reply = now + 0.01
        elif t is PeerBye:
            self.log.info("peer said bye: link closed, device to its safe state")
            self.role.handle(ev, now)

    def _peer_changed(self, now: float) -> None:
        if self._peer_session is not None:
            self.log.warning("peer restarted (new session %x): tracking resets", self.endpoint.peer_session)
        else:
            self.log.info("peer session %x", self.endpoint.peer_session)
        self._peer_session = self.endpoint.peer_session
        self.role.peer_changed(now)

    def _send(self, data: bytes, now: float) -> None:
        self.delay_line.send(data, now)

    def _resolve_peer(self, now: float) -> None:
        host, port = self.net.peer
        try:
            infos = socket.getaddrinfo(host, port, self._family, socket.SOCK_DGRAM)
        except OSError as exc:
            if now >= self._next_resolve_log:
                self.log.warning("cannot resolve the peer %s: %s (retrying)", host, exc)
                self._next_resolve_log = now + 5.0
            self._next_resolve = now + 0.5
            return
        self.peer_addr = infos[0][4]
        if self.peer_addr[0] != host:
            self.log.info("peer %s is %s", host, self.peer_addr[0])

    def _flush_delay_line(self, now: float) -> None:
        tr = self.transport
        if tr is None:
            return
        if self.peer_addr is None:
            if now >= self._next_resolve:
                self._resolve_peer(now)
            if self.peer_addr is None:
                self.delay_line.receive(now, self.period)  # nowhere to send yet: due datagrams are dropped
                return
        for d in self.delay_line.receive(now, self.period):
            try:
                tr.sendto(d, self.peer_addr)
            except OSError:
                self.send_errors += 1

    # -- the tick ----------------------------------------------------------------
    def on_timer(self) -> None:
        # the tick's time is taken at wake-up, before the timerfd read (a syscall whose
        # duration varies): it is the time of the sample the control acts on
        now = time.monotonic()
        n = self.timer.read() if self.timer is not None else 1
        if n == 0:
            return
        self.missed += n - 1
        t_enter = time.perf_counter()  # tick_busy_us: the loop body, from here
        self.tick(now)
        busy = time.perf_counter() - t_enter
        self.busy_hist.add(busy)
        if busy > 0.005:
            self._slow_tick(busy)

    def tick(self, now: float) -> None:
        if self.t_last_tick is not None:
            p = now - self.t_last_tick
            self.period_hist.add(p)
            self._win_periods.append(p)
            self.jitter_hist.add(abs(p - self.period))
        self.t_last_tick = now
        self.ticks += 1
        try:
            for ev in self.endpoint.poll(now):
                if type(ev) is LinkDown:
                    self.log.warning("link down: %s; device to its safe state", ev.reason)
                    self.role.handle(ev, now)
            link_ok = self.endpoint.link_ok(now)
            if link_ok != self._link_was_ok:
                if link_ok:
                    self.link_ups += 1
                    self.log.info("link up with %s:%d", *self.net.peer)
                else:
                    self.link_downs += 1
                self._link_was_ok = link_ok
            msg, row = self.role.step(now, link_ok)
            tr = self.role.core.transitions
            if len(tr) > self._logged_transitions:
                for (t_, a, ev, b) in tr[self._logged_transitions:]:
                    why = getattr(self.role.core, "limit_reason", None) if ev == "limit" else None
                    self.log.info("%s: %s -> %s on %s%s", self.name, a, b, ev, f" ({why})" if why else "")
                self._logged_transitions = len(tr)
                if len(tr) > 1000:  # keep memory flat on a flapping link
                    del tr[:500]
                    self._logged_transitions = len(tr)
            if msg is not None:
                self._send(self.role.encode(self.endpoint, msg, now), now)
            if now >= self._next_hello and (not link_ok or self._next_hello == 0.0):
                self._send(self.endpoint.encode_hello(now), now)
                self._next_hello = now + self.net.hello_interval_ms / 1000.0
            self._flush_delay_line(now)
            if self.recorder is not None:
                self.recorder.add_row(now, row, link_ok)
        except Exception as exc:  # a bug must not leave torque on: safe the device and stop
            self.log.exception("error in the control loop; zero torque, stopping")
            self.exception = repr(exc)
            self.stop("loop_error")
            return
        if now >= self._next_status:
            self._status(now)
        if self.duration is not None and now - self.t_start >= self.duration:
            self.stop("duration")

    def _slow_tick(self, busy: float) -> None:
        self.slow_ticks += 1
        if self.slow_ticks <= 5 or self.slow_ticks % 100 == 0:
            self.log.warning("tick %d took %.1f ms (slow ticks so far: %d)", self.ticks, busy * 1e3, self.slow_ticks)

    def _status(self, now: float) -> None:
        c = self.endpoint.counters
        ticks0, missed0, rx0, tx0 = self._status_base
        self._status_base = (self.ticks, self.missed, c.rx, c.tx)
        per = sorted(self._win_periods)
        dl = sorted(self._win_delays)
        p99 = per[min(len(per) - 1, int(0.99 * len(per)))] if per else None
        d50 = dl[len(dl) // 2] if dl else None
        self.log.info("rate %d Hz, period p99 %s us, missed %d, rx %d tx %d (rejected %d, stale %d), "
                      "delay p50 %s ms, loss %.1f%%, link %s",
                      self.ticks - ticks0, _fmt(p99, 1e6), self.missed - missed0,
                      c.rx - rx0, c.tx - tx0, c.rx_rejected, c.rx_stale + c.rx_duplicate,
                      _fmt(d50, 1e3, 2), 100.0 * self.delay_line.dropped / max(1, self.delay_line.sent),
                      "up" if self._link_was_ok else self.endpoint.link.value)
        self._win_periods.clear()
        self._win_delays.clear()
        self._next_status = now + 1.0

    # -- lifecycle -----------------------------------------------------------------
    def stop(self, reason: str) -> None:
        if self.exit_reason == "running":
            self.exit_reason = reason
        if self.stop_event is not None:
            self.stop_event.set()

    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        self.stop_event = asyncio.Event()
        host, port = self.net.listen
        sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((host, port))
        except OSError as exc:
            sock.close()
            hint = " (the port is in use: is another daemon running?)" if exc.errno == errno.EADDRINUSE else ""
            raise DaemonError(f"cannot bind UDP {host}:{port}: {exc.strerror or exc}{hint}") from None
        # a deep receive queue: a burst (or a flood) waits for the loop instead of being
        # dropped by the kernel uncounted; SO_RCVBUFFORCE passes rmem_max where allowed (root)
        force = getattr(socket, "SO_RCVBUFFORCE", 33 if sys.platform.startswith("linux") else None)
        for opt in (force, socket.SO_RCVBUF):
            if opt is None:
                continue
            try:
                sock.setsockopt(socket.SOL_SOCKET, opt, 64 << 20)
                break
            except OSError:
                continue
        self.rcvbuf = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self._sock_inode = os.fstat(sock.fileno()).st_ino
        sock.setblocking(False)
        self.transport, _ = await loop.create_datagram_endpoint(lambda: _DatagramAdapter(self), sock=sock)
        dev = self.role.device
        try:
            dev.configure()
            dev.activate()
        except DeviceError as exc:
            self.transport.close()
            raise DaemonError(str(exc)) from None
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self.stop, "signal_" + signal.Signals(sig).name)
        if self.net.pm_qos:
            self._hold_cpu_latency()
        if self.net.rt_priority:
            self._realtime_scheduling(self.net.rt_priority)
        if self.net.cpu is not None:
            try:
                os.sched_setaffinity(0, {self.net.cpu})
                self.log.info("pinned to CPU %d", self.net.cpu)
            except OSError as exc:
                raise DaemonError(f"cannot pin to CPU {self.net.cpu}: {exc.strerror}") from None
        self.t_start = time.monotonic()
        self._next_status = self.t_start + 1.0
        self.log.info("%s up: listening on %s:%d, peer %s:%d, %.0f Hz, delay %.0f ms, timer %s",
                      self.name, host, port, *self.net.peer, self.cfg.rate_hz, self.net.delay_ms, self.net.timer)
        # Everything built so far (config, model, the simulated operator's script table:
        # some 10^5 objects) lives as long as the process.  A full collection of the cyclic
        # GC walks all of it: 15-17 ms measured, 25 missed ticks.  Frozen, it is never walked.
        gc.collect()
        gc.freeze()
        ticker = None
        if self.net.timer == "timerfd":
            from .timerfd import PeriodicTimer
            self.timer = PeriodicTimer(self.period, self.net.tick_phase)
            loop.add_reader(self.timer.fd, self.on_timer)
        else:
            ticker = asyncio.ensure_future(self._sleep_loop())
        try:
            await self.stop_event.wait()
        finally:
            if self.timer is not None:
                loop.remove_reader(self.timer.fd)
                self.timer.close()
            if ticker is not None:
                ticker.cancel()
            self._shutdown()
        return 0

    def _hold_cpu_latency(self) -> None:
        """Ask the kernel (PM QoS) to keep the CPUs out of deep idle states while we run.

        Measured on this project's 2-core VM: a bare 1600 Hz timerfd loop's p99 of
        |period - 625 us| went from 135-150 us to 30-36 us with /dev/cpu_dma_latency held
        at 0 (cyclictest does the same).  Needs write access (root); otherwise a no-op.
        """
        try:
            fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
            os.write(fd, (0).to_bytes(4, sys.byteorder))
        except OSError as exc:
            self.log.info("CPU latency request not available (%s); idle states unchanged", exc.strerror)
            return
        self._qos_fd = fd
        self.qos_held = True
        self.log.info("holding /dev/cpu_dma_latency at 0 us while running")

    def _realtime_scheduling(self, priority: int) -> None:
        """Run the loop under SCHED_FIFO, as real-time control loops do (ros2_control, cyclictest).

        A ready real-time task preempts every ordinary one, so another process on the
        same CPU no longer delays a tick (docs/performance.md has the measurement).  The
        kernel's RT throttling (sched_rt_runtime_us) keeps 5 % of each CPU for ordinary
        tasks whatever happens.  SCHED_RESET_ON_FORK: children (the trace writer) are
        ordinary processes.  Needs CAP_SYS_NICE (root); otherwise ordinary scheduling.
        """
        policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
        try:
            os.sched_setscheduler(0, policy, os.sched_param(priority))
        except (OSError, AttributeError) as exc:
            self.log.info("real-time scheduling not available (%s); ordinary scheduling",
                          getattr(exc, "strerror", None) or exc)
            return
        self.rt_held = priority
        self.log.info("control loop under SCHED_FIFO, priority %d", priority)

    async def _sleep_loop(self) -> None:
        nxt = time.monotonic()
        while True:
            nxt += self.period
            delay = nxt - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            else:
                behind = int(-delay / self.period)
                self.missed += behind
                nxt += behind * self.period
            t0 = time.perf_counter()
            self.tick(time.monotonic())
            self.busy_hist.add(time.perf_counter() - t0)

    def _shutdown(self) -> None:
        now = time.monotonic()
        dev = self.role.device
        try:
            dev.write((0.0, 0.0, 0.0), now)
        except Exception:
            pass
        for step in (dev.deactivate, dev.shutdown):
            try:
                step()
            except DeviceError as exc:
                self.log.error("device: %s", exc)
        self._kernel_drops = self.kernel_drops()
        if self.transport is not None:
            if self.peer_addr is not None:
                try:
                    self.transport.sendto(self.endpoint.encode_bye(now), self.peer_addr)
                except OSError:
                    pass
            self.transport.close()
        if self.recorder is not None:
            self.recorder.close()
        if self._qos_fd is not None:
            os.close(self._qos_fd)
            self._qos_fd = None
        if self.summary_path:
            self.write_summary(now)
        if self.status_path:
            self._write_status()
        self.log.info("%s stopped: %s after %d ticks", self.name, self.exit_reason, self.ticks)

    def kernel_drops(self) -> int | None:
        """Datagrams the kernel dropped for this socket (its receive queue was full): /proc/net/udp*."""
        inode = getattr(self, "_sock_inode", None)
        if inode is None:
            return None
        for table in ("/proc/net/udp", "/proc/net/udp6"):
            try:
                with open(table) as f:
                    next(f)
                    for line in f:
                        parts = line.split()
                        if len(parts) >= 13 and parts[9] == str(inode):
                            return int(parts[12])
            except OSError:
                continue
        return None

    def summary(self, now: float) -> dict:
        c = self.endpoint.counters
        return {
            "role": self.name,
            "exit_reason": self.exit_reason,
            "ticks": self.ticks,
            "rate_hz": self.cfg.rate_hz,
            "elapsed_s": round(now - self.t_start, 6),
            "period_us": self.period_hist.summary(1e6),
            "period_jitter_us": self.jitter_hist.summary(1e6),
            "missed_ticks": self.missed,
            "tick_busy_us": self.busy_hist.summary(1e6),
            "tx": c.tx, "rx": c.rx, "rx_accepted": c.rx_accepted, "rx_rejected": c.rx_rejected,
            "rx_stale": c.rx_stale + c.rx_duplicate, "authenticated": self.authenticated,
            "rx_duplicate": c.rx_duplicate, "rejected_by_reason": dict(c.rejected_by_reason),
            "peer_restarts": c.peer_restarts,
            "one_way_delay_ms": self.delay_hist.summary(1e3, 3, ps=(50, 99)),
            "injected": {"delay_ms": self.net.delay_ms, "jitter_ms": self.net.jitter_ms, "loss": self.net.loss,
                         "duplicate": self.net.duplicate, "reorder": self.net.reorder,
                         "burst": [self.net.burst_enter, self.net.burst_exit], "outages": list(self.net.outages),
                         "dropped": self.delay_line.dropped, "duplicated": self.delay_line.duplicated,
                         "sent_into_line": self.delay_line.sent},
            "link_timeout_ms": self.net.link_timeout_ms,
            "max_age_ms": None if self.endpoint.max_age is None else round(self.endpoint.max_age * 1000, 3),
            "link_ups": self.link_ups, "link_downs": self.link_downs,
            "socket_errors": self.socket_errors, "send_errors": self.send_errors,
            "socket_rcvbuf_bytes": getattr(self, "rcvbuf", None),
            "rx_dropped_by_kernel": self._kernel_drops,
            "cpu_latency_qos": self.qos_held,
            "rt_priority": self.rt_held,
            "gc_frozen_objects": gc.get_freeze_count(),
            "listen": f"{self.net.listen[0]}:{self.net.listen[1]}", "peer": f"{self.net.peer[0]}:{self.net.peer[1]}",
            "pid": os.getpid(), "exception": self.exception,
            **getattr(self.role, "extra_summary", lambda: {})(),
        }

    def write_summary(self, now: float) -> None:
        path = Path(self.summary_path)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(self.summary(now), indent=2, sort_keys=True) + "\n")
        os.replace(tmp, path)  # readers never see half a file


def _fmt(v, scale: float, digits: int = 0) -> str:
    return "-" if v is None else f"{v * scale:.{digits}f}"


def run_daemon(role_name: str, make_role, argv: list[str] | None = None) -> int:
    """Entry point of ``python -m master`` / ``python -m slave``: parse, load, run, exit code."""
    args = build_parser(role_name).parse_args(argv)
    logging.basicConfig(level=getattr(logging, str(args.log_level).upper(), logging.INFO),
                        format=f"%(asctime)s {role_name} %(levelname)s %(message)s", stream=sys.stderr)
    prog = f"teleop-{role_name}"
    try:
        cfg, net, scenario = load(args, role_name)
        role = make_role(cfg, scenario)
        daemon = Daemon(role_name, role, cfg, net, args.duration, args.record, args.summary_json, args.status_file)
    except (ConfigError, DaemonError, DeviceError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    try:
        import uvloop
        runner = uvloop.run
    except ImportError:  # documented fallback: the standard loop
        logging.getLogger(f"teleop.{role_name}").warning("uvloop not installed; using the standard asyncio loop")
        runner = asyncio.run
    try:
        return runner(daemon.run())
    except DaemonError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        return 0
