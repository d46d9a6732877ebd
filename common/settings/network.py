"""Network settings of a daemon: the ``network`` section of its config, with the command
line's flags laid over it (``common.settings.cli``), checked once, here.

``FaultInjection`` is what the daemon does to the datagrams it sends (delay, jitter, loss
models, duplicates, reordering, outages): one record, read once, turned into the delay
line by ``delay_line()`` and into the summary by ``as_dict()``.
"""

from __future__ import annotations

import ipaddress
import math
import os
from dataclasses import asdict, dataclass, field
from typing import Any

from ..core.delay import DelayLine
from .reader import ConfigError, Section
from .scenario import MAX_DELAY_MS

DEFAULT_PORTS = {"master": 47001, "slave": 47002}
# On one host the two loops tick half a period apart: neither ever waits for the other's
# tick, each peer's datagram is handled between our ticks, and a state the master sends
# is used by the slave half a period later (its errors reach the master a period after).
DEFAULT_PHASE = {"master": 0.0, "slave": 0.5}


@dataclass(frozen=True)
class FaultInjection:
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0
    seed: int = 0
    duplicate: float = 0.0
    reorder: bool = False
    burst_enter: float = 0.0
    burst_exit: float = 1.0
    outages: tuple = ()

    def delay_line(self) -> DelayLine:
        return DelayLine(self.delay_ms / 1000.0, self.jitter_ms / 1000.0, self.loss, self.seed,
                         reorder=self.reorder, duplicate=self.duplicate, burst_enter=self.burst_enter,
                         burst_exit=self.burst_exit, outages=self.outages)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["burst"] = [d.pop("burst_enter"), d.pop("burst_exit")]
        d["outages"] = [list(o) for o in self.outages]
        return d


@dataclass(frozen=True)
class NetSettings:
    listen: tuple[str, int]
    peer: tuple[str, int]
    faults: FaultInjection = field(default_factory=FaultInjection)
    link_timeout_ms: float = 25.0
    hello_interval_ms: float = 100.0
    timer: str = "timerfd"
    key_file: str | None = None
    key_origin: tuple[str, str] = ("", "key_file")  # what an error about the key names: (file, field) or the flag
    max_age_ms: float | None = None        # None: own delay + jitter + 50 ms (symmetric injection assumed)
    insecure: bool = False
    pm_qos: bool = True
    cpu: int | None = None
    rt_priority: int = 50                  # SCHED_FIFO priority of the loop where allowed; 0: ordinary scheduling
    tick_phase: float = 0.0                # where in the period grid of CLOCK_MONOTONIC the ticks fall, 0..1

    @property
    def delay_ms(self) -> float:
        return self.faults.delay_ms

    @property
    def max_age_s(self) -> float | None:
        if self.max_age_ms is None:
            return (self.faults.delay_ms + self.faults.jitter_ms + 50.0) / 1000.0
        return self.max_age_ms / 1000.0 if self.max_age_ms > 0 else None


def is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def read_key(path: str, source: str, name: str = "key_file") -> bytes:
    """A pre-shared key: hex in a file nobody else can read.  The key itself is never logged.
    An error names ``source: name``: the config file and its key, or the command line's flag."""
    try:
        st = os.stat(path)
    except OSError as exc:
        raise ConfigError(source, name, f"{path}: {exc.strerror}") from None
    if st.st_mode & 0o077:
        raise ConfigError(source, name, f"{path} is readable by others (mode {st.st_mode & 0o777:o}); "
                                              f"chmod 600 {path}")
    try:
        text = open(path).read().strip()
        key = bytes.fromhex(text)
    except (OSError, ValueError):
        raise ConfigError(source, name, f"{path} must hold the key in hex") from None
    if len(key) < 16:
        raise ConfigError(source, name, f"{path}: the key must have at least 16 bytes (32 hex digits)")
    return key


def _hostport(sec: Section, key: str, default: str) -> tuple[str, int]:
    return sec.hostport(key, default)


def _outage(sec: Section, key: str, v: Any) -> tuple[float, float]:
    if isinstance(v, str) and ":" in v:
        a, _, b = v.partition(":")
        try:
            v = [float(a), float(b)]
        except ValueError:
            pass
    if (not isinstance(v, (list, tuple)) or len(v) != 2
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x >= 0 for x in v)):
        raise sec.error(key, f"must be [start_s, duration_s] or START:DURATION, got {v!r}")
    return float(v[0]), float(v[1])


def read_net(sec: Section | None, role: str, path: str) -> NetSettings:
    """The ``network`` section (``sec``, with the command line laid over it), checked."""
    other = "slave" if role == "master" else "master"
    if sec is None:
        sec = Section({}, path, "network")
    listen = _hostport(sec, "listen", f"127.0.0.1:{DEFAULT_PORTS[role]}")
    peer = _hostport(sec, "peer", f"127.0.0.1:{DEFAULT_PORTS[other]}")
    faults = FaultInjection(
        delay_ms=sec.number("delay_ms", 0.0, nonneg=True, maximum=MAX_DELAY_MS),
        jitter_ms=sec.number("jitter_ms", 0.0, nonneg=True, maximum=MAX_DELAY_MS),
        loss=sec.number("loss", 0.0, nonneg=True, maximum=0.99),
        seed=int(sec.number("seed", 0, integer=True)),
        duplicate=sec.number("duplicate", 0.0, nonneg=True, maximum=0.99),
        reorder=sec.boolean("reorder", False),
        burst_enter=sec.number("burst_enter", 0.0, nonneg=True, maximum=0.99),
        burst_exit=sec.number("burst_exit", 1.0, positive=True, maximum=1.0),
        outages=tuple(_outage(sec, f"outages[{i}]", o) for i, o in enumerate(sec.raw_list("outages", []))),
    )
    key_file = sec.string("key_file", None)
    origin = sec.error("key_file", "")  # (--key-file on the command line, or the file's network.key_file)
    cpu = sec.number("cpu", None, integer=True, minimum=0, maximum=4095)
    if cpu is not None and cpu not in os.sched_getaffinity(0):
        raise sec.error("cpu", f"CPU {cpu} is not available to this process "
                               f"(available: {', '.join(map(str, sorted(os.sched_getaffinity(0))))})")
    net = NetSettings(
        listen=listen, peer=peer, faults=faults,
        link_timeout_ms=sec.number("link_timeout_ms", 25.0, positive=True, maximum=10000.0),
        hello_interval_ms=sec.number("hello_interval_ms", 100.0, positive=True, maximum=10000.0),
        timer=sec.string("timer", "timerfd", choices=("timerfd", "sleep")),
        key_file=key_file, key_origin=(origin.path, origin.field),
        max_age_ms=sec.number("max_age_ms", None, nonneg=True, maximum=60000.0),
        insecure=sec.boolean("insecure", False),
        pm_qos=sec.boolean("pm_qos", True),
        cpu=cpu,
        rt_priority=int(sec.number("rt_priority", 50, integer=True, minimum=0, maximum=99)),
        tick_phase=sec.number("tick_phase", DEFAULT_PHASE[role], nonneg=True, maximum=0.999),
    )
    sec.done()
    return net
