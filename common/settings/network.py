"""Network settings of a daemon: the ``network`` section of its config, with the command
line's flags laid over it (``common.settings.cli``), checked once, here.

``FaultInjection`` is what the daemon does to the datagrams it sends (delay, jitter, loss
models, duplicates, reordering, outages): one record, read once, turned into the delay
line by ``delay_line()`` and into the summary by ``as_dict()``.
"""

import ipaddress
import math
import os
from dataclasses import asdict, dataclass, field
from typing import Annotated, Any, Literal, Mapping

from msgspec import Meta

from ..core.delay import DelayLine
from ..hal.backends import parse_hostport
from .reader import ConfigError
from .scenario import MAX_DELAY_MS
from .schema import Origin, Schema, convert, default_of, overlay

Probability = Annotated[float, Meta(ge=0, le=0.99)]
Millis = Annotated[float, Meta(gt=0, le=10000.0)]
Seconds = Annotated[float, Meta(ge=0)]


class Network(Schema, kw_only=True, frozen=True):
    """``network`` of a side's file; the flags of ``common.settings.cli.FLAG_KEYS`` are laid over it."""
    listen: Annotated[str, Meta(description="HOST:PORT to bind")]
    peer: Annotated[str, Meta(description="HOST:PORT of the other daemon")]
    delay_ms: Annotated[float, Meta(ge=0, le=MAX_DELAY_MS,
                                    description="injected delay on what this side sends, ms (0-5000)")] = 0.0
    jitter_ms: Annotated[float, Meta(ge=0, le=MAX_DELAY_MS,
                                     description="extra uniform delay 0..J ms per datagram")] = 0.0
    loss: Annotated[float, Meta(ge=0, le=0.99, description="probability of dropping a datagram this side sends")] = 0.0
    seed: Annotated[int, Meta(description="seed of the jitter and loss draws")] = 0
    duplicate: Annotated[float, Meta(ge=0, le=0.99, description="probability of sending a datagram twice")] = 0.0
    reorder: Annotated[bool, Meta(description="let jitter reorder datagrams")] = False
    burst_enter: Probability = 0.0
    burst_exit: Annotated[float, Meta(gt=0, le=1.0)] = 1.0
    # [start_s, duration_s], or START:DURATION (the --outage flag's form)
    outages: tuple[tuple[Seconds, Seconds] | str, ...] = ()
    link_timeout_ms: Annotated[float, Meta(gt=0, le=10000.0, description="watchdog: link down after this long "
                                           "without a valid datagram, ms")] = 25.0
    hello_interval_ms: Millis = 100.0
    timer: Literal["timerfd", "sleep"] = "timerfd"
    key_file: Annotated[str | None, Meta(description="pre-shared key, hex, in a file only its owner can read "
                                         "(chmod 600)")] = None
    # None: own delay + jitter + 50 ms (symmetric injection assumed); 0: no age check
    max_age_ms: Annotated[float, Meta(ge=0, le=60000.0)] | None = None
    insecure: Annotated[bool, Meta(description="allow a non-loopback address without a key "
                                   "(datagrams unauthenticated)")] = False
    pm_qos: bool = True
    cpu: Annotated[int, Meta(ge=0, le=4095)] | None = None
    # SCHED_FIFO priority of the loop where allowed; 0: ordinary scheduling
    rt_priority: Annotated[int, Meta(ge=0, le=99, description="SCHED_FIFO priority 1-99 of the control loop "
                                     "where allowed; 0: ordinary scheduling")] = 50
    # where in the period grid of CLOCK_MONOTONIC the ticks fall, 0..1
    tick_phase: Annotated[float, Meta(ge=0, le=0.999)] = 0.0


class MasterNetwork(Network, kw_only=True, frozen=True):
    listen: Annotated[str, Meta(description="HOST:PORT to bind")] = "127.0.0.1:47001"
    peer: Annotated[str, Meta(description="HOST:PORT of the other daemon")] = "127.0.0.1:47002"


# On one host the two loops tick half a period apart: neither ever waits for the other's
# tick, each peer's datagram is handled between our ticks, and a state the master sends
# is used by the slave half a period later (its errors reach the master a period after).
class SlaveNetwork(Network, kw_only=True, frozen=True):
    listen: Annotated[str, Meta(description="HOST:PORT to bind")] = "127.0.0.1:47002"
    peer: Annotated[str, Meta(description="HOST:PORT of the other daemon")] = "127.0.0.1:47001"
    tick_phase: Annotated[float, Meta(ge=0, le=0.999)] = 0.5


NETWORKS: dict[str, type[Network]] = {"master": MasterNetwork, "slave": SlaveNetwork}


def default_ports() -> str:
    """``MASTER,SLAVE``: the UDP ports of the two sides' default ``network.listen``."""
    return ",".join(str(parse_hostport(default_of(NETWORKS[r], "listen"))[1]) for r in ("master", "slave"))


@dataclass(frozen=True)
class FaultInjection:
    """What the daemon does to the datagrams it sends (the defaults: the schema's, ``Network``)."""
    delay_ms: float = default_of(Network, "delay_ms")
    jitter_ms: float = default_of(Network, "jitter_ms")
    loss: float = default_of(Network, "loss")
    seed: int = default_of(Network, "seed")
    duplicate: float = default_of(Network, "duplicate")
    reorder: bool = default_of(Network, "reorder")
    burst_enter: float = default_of(Network, "burst_enter")
    burst_exit: float = default_of(Network, "burst_exit")
    outages: tuple[tuple[float, float], ...] = ()

    def delay_line(self) -> DelayLine:
        return DelayLine(self.delay_ms / 1000.0, self.jitter_ms / 1000.0, self.loss, self.seed,
                         reorder=self.reorder, duplicate=self.duplicate, burst_enter=self.burst_enter,
                         burst_exit=self.burst_exit, outages=self.outages)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["burst"] = [d.pop("burst_enter"), d.pop("burst_exit")]
        d["outages"] = [list(o) for o in self.outages]
        return d


def _d(name: str) -> Any:
    return default_of(Network, name)


@dataclass(frozen=True)
class NetSettings:
    """The network settings a daemon runs with (the defaults: the schema's, ``Network``)."""
    listen: tuple[str, int]
    peer: tuple[str, int]
    faults: FaultInjection = field(default_factory=FaultInjection)
    link_timeout_ms: float = _d("link_timeout_ms")
    hello_interval_ms: float = _d("hello_interval_ms")
    timer: str = _d("timer")
    key_file: str | None = _d("key_file")
    key_origin: tuple[str, str] = ("", "key_file")  # what an error about the key names: (file, field) or the flag
    max_age_ms: float | None = _d("max_age_ms")
    insecure: bool = _d("insecure")
    pm_qos: bool = _d("pm_qos")
    cpu: int | None = _d("cpu")
    rt_priority: int = _d("rt_priority")
    tick_phase: float = _d("tick_phase")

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


def _hostport(origin: Origin, key: str, text: str) -> tuple[str, int]:
    try:
        return parse_hostport(text)
    except ValueError as exc:
        raise origin.error(key, str(exc)) from None


def _outage(origin: Origin, key: str, v: tuple[float, float] | str) -> tuple[float, float]:
    if isinstance(v, str):
        a, _, b = v.partition(":")
        try:
            start, duration = float(a), float(b)
        except ValueError:
            raise origin.error(key, f"must be [start_s, duration_s] or START:DURATION, got {v!r}") from None
        if not (math.isfinite(start) and math.isfinite(duration) and start >= 0 and duration >= 0):
            raise origin.error(key, f"must be [start_s, duration_s] or START:DURATION, got {v!r}")
        return start, duration
    return float(v[0]), float(v[1])


def read_net(data: Mapping[str, Any] | None, role: str, path: str, flags: dict[str, Any] | None = None,
             names: dict[str, str] | None = None) -> NetSettings:
    """The ``network`` section (``data``, from the file ``path``), with the command line's
    ``flags`` (keys of the section; None: not given) laid over it, checked; an error about a
    flag's value names the flag (``names``)."""
    file_origin = Origin(path, "network")
    sec = convert(data or {}, NETWORKS[role], path, "network")
    sec, flagged = overlay(sec, flags or {}, names or {})

    def origin(key: str) -> Origin:
        return flagged if flagged is not None and key in flagged.overlaid else file_origin

    listen = _hostport(origin("listen"), "listen", sec.listen)
    peer = _hostport(origin("peer"), "peer", sec.peer)
    faults = FaultInjection(
        delay_ms=sec.delay_ms, jitter_ms=sec.jitter_ms, loss=sec.loss, seed=sec.seed, duplicate=sec.duplicate,
        reorder=sec.reorder, burst_enter=sec.burst_enter, burst_exit=sec.burst_exit,
        outages=tuple(_outage(origin("outages"), f"outages[{i}]", o) for i, o in enumerate(sec.outages)))
    key_origin = origin("key_file").where(["key_file"])
    if sec.cpu is not None and sec.cpu not in os.sched_getaffinity(0):
        raise origin("cpu").error("cpu", f"CPU {sec.cpu} is not available to this process "
                                  f"(available: {', '.join(map(str, sorted(os.sched_getaffinity(0))))})")
    return NetSettings(listen=listen, peer=peer, faults=faults, link_timeout_ms=sec.link_timeout_ms,
                       hello_interval_ms=sec.hello_interval_ms, timer=sec.timer, key_file=sec.key_file,
                       key_origin=key_origin, max_age_ms=sec.max_age_ms, insecure=sec.insecure, pm_qos=sec.pm_qos,
                       cpu=sec.cpu, rt_priority=sec.rt_priority, tick_phase=sec.tick_phase)
