"""The virtual runner: both sides in one process, on a simulated link, in virtual time.

It drives the same ``Side`` objects as the daemons (``common.core.side``), through
``common.core.lockstep`` (the loop, compiled with them): every tick, the master side's
tick, its datagrams into the master->slave delay line, the datagrams that line releases
into the slave side, the slave side's tick, and the same back.  Every
message therefore goes through the endpoints' encoder and decoder, the bytes of the wire
(about two datagrams a tick).  Deterministic: fixed sessions, a seeded link, time
``i / rate``; the same inputs give the same trace byte for byte.

The delay is applied each way (the paper's 500 ms case is 500 ms master->slave and
500 ms slave->master).  The handshake (one HELLO each way) happens before t = 0 with no
delay, so data flows from the first tick as in the paper's runs; the operator starts its
script at t = 0.
"""

from __future__ import annotations

import gc
import logging
import math
import struct
import time
from dataclasses import dataclass

import numpy as np

from ..core.delay import DelayLine
from ..core.lockstep import Lockstep
from ..model import compiled, kernels
from ..core.protocol import Endpoint
from ..core import datagram
from ..core.wire import CRC_LEN, MAC_LEN, decode
from ..core.side import MasterSide
from ..settings.build import build_device, build_side
from ..settings.network import read_net
from ..settings.reader import ConfigError
from ..settings.scenario import Scenario
from ..settings.side import SideConfig
from .metrics import contact_quality, scheme_metrics, summarize
from .trace import COL, EXTRA_COLUMNS, TRACE_COLUMNS, joint_cols

# fixed sessions: a virtual run is reproducible to the byte, datagrams included
MASTER_SESSION, SLAVE_SESSION = 0x6D61737465720001, 0x736C617665720001


@dataclass
class RunResult:
    trace: np.ndarray
    summary: dict
    wall_s: float
    extra: np.ndarray | None = None


def _check_by_name(row: np.ndarray, lock: Lockstep, i: int) -> None:
    """The last row against the objects its tick ``i`` read, column by column by name: a value
    appended under another column than TRACE_COLUMNS names shows here, where a length cannot."""
    mcore, score = lock.master.mcore, lock.slave.score
    live = {"t": i * lock.period, "energy_m": mcore.observer.total(), "energy_s": score.observer.total()}
    for prefix, v in (("q_m", lock.mdev.true_position()), ("q_s", lock.sdev.true_position()), ("e_m", mcore.e),
                      ("e_s", score.e), ("tau_s", lock.sdev.applied), ("tau_h", lock.mdev.applied)):
        live.update(zip(TRACE_COLUMNS[joint_cols(prefix)], v))
    wrong = [c for c, v in live.items() if not (row[COL[c]] == v or (v != v and row[COL[c]] != row[COL[c]]))]
    if wrong:
        raise AssertionError(f"the lockstep's rows do not hold {', '.join(wrong)} where TRACE_COLUMNS names them")


def _endpoint(cfg: SideConfig, delay_s: float, key: bytes | None = None, incarnation: int = 0) -> Endpoint:
    net = read_net(cfg.extra.get("network"), cfg.role, cfg.path)
    return Endpoint(cfg.role, session=(MASTER_SESSION if cfg.role == "master" else SLAVE_SESSION) + incarnation,
                    link_timeout_s=net.link_timeout_ms / 1000.0, max_age_s=delay_s + 0.05,
                    hello_interval_s=net.hello_interval_ms / 1000.0, scheme=cfg.scheme.code, key=key)


def _append_struct(rows: bytearray, *values: float) -> None:
    """``append_row`` where its C kernel was not built: the same bytes, by ``struct``."""
    rows += struct.pack("%dd" % len(values), *values)


# a tick's trace row, appended in the loop (common/model/_tracefmt.c, else struct)
append_row = kernels.tracefmt.append_row if kernels.tracefmt is not None else _append_struct


def _gone_between(role: str, t_kill: float, t_back: float, old: Endpoint, tamper):
    """``tamper`` with the ``role`` side gone from ``t_kill`` to ``t_back``: nothing is delivered
    to it meanwhile, and nothing it sent from ``t_kill`` on (its session and send time, read
    from the datagram) is ever delivered, although it still ticks until it is replaced."""
    from_gone = "master->slave" if role == "master" else "slave->master"
    trailer = MAC_LEN if old.key is not None else CRC_LEN
    session, t_send = datagram.HELLO.at("session"), datagram.HELLO.at("t_send")  # (the header's, every type's)

    def gone(way: str, data: bytes, t: float):
        if way == from_gone:
            d = decode(data[:-trailer])
            if not isinstance(d, str) and d[session] == old.session and d[t_send] >= t_kill:
                return None
        elif t_kill <= t < t_back:
            return None
        return data if tamper is None else tamper(way, data, t)
    return gone


def _hand_on(on_rows, rows: bytearray, start: int) -> None:
    """``on_rows`` given the rows from byte ``start`` as a view, not a copy (the slice and
    ``bytes`` of it copied each 0.9 MB chunk twice: 30 MB of copies in a 45 s run).  The
    view is released on return (``rows`` cannot grow while one is held): ``on_rows`` must
    not keep it."""
    with memoryview(rows) as view:
        on_rows(view[start:])


def run_virtual(scenario: Scenario, master_cfg: SideConfig, slave_cfg: SideConfig,
                delay_ms: float | None = None, progress: bool = False, extra: bool = False,
                jitter_ms: float = 0.0, loss: float = 0.0, seed: int = 0, probe=None, on_rows=None,
                tamper=None, on_end=None, stop=None, keys=None, restart=None) -> RunResult:
    """``extra``: also keep, per tick, what an MCAP recording needs beyond the trace
    (``RunResult.extra``, ``EXTRA_COLUMNS``).  ``jitter_ms``, ``loss``, ``seed``: the delay
    lines' jitter (uniform 0..J, without reordering) and independent loss, each way.
    ``probe(t, master, slave)``: called after every tick (tests read the cores there).
    ``on_rows(chunk)``: called every 4096 ticks and at the end with the trace rows made since
    the last call (float64, ``TRACE_COLUMNS`` per row), as a memoryview valid during the
    call: the CLI's trace writer formats them while the loop goes on (``trace_writer``).
    ``on_end()``: called after the last rows, before the summary is computed: the writer's
    figures are finished meanwhile.
    ``tamper(way, datagram, t)``: a man in the middle at each receiver, ``way`` being
    ``"master->slave"`` or ``"slave->master"``: it sees every datagram the link delivers, as
    bytes, and returns what is handed to the receiving side (changed or not), or None to drop it.
    ``stop()``: asked after every span of ticks (4096, 2.6 s simulated at 1600 Hz); True ends
    the run there, cut short (a Ctrl-C): the result is that of the ticks made, its summary
    saying ``interrupted: true`` with the simulated and wall time reached.
    ``keys``: ``(master_key, slave_key)``, each bytes or None: the endpoints seal with an
    HMAC under their key instead of a CRC (the fault tests give the two sides different keys).
    ``restart``: ``(role, t_kill, t_back)``, the fault tests' restarted daemon: from ``t_kill``
    nothing reaches that side or comes from it, as if its process were gone (it still ticks
    its device: to the peer, only the silence shows), and at the first tick at or after
    ``t_back`` a new side of that role takes its device, with a new session, a new core and
    no handshake before (it says HELLO as a daemon just started does).  The summary's
    counters are then the new side's."""
    if master_cfg.rate_hz != slave_cfg.rate_hz:
        raise ConfigError(slave_cfg.path, "rate_hz",
                          f"virtual mode runs both sides on one clock; master has {master_cfg.rate_hz}")
    rate = master_cfg.rate_hz
    dt = 1.0 / rate
    delay_s = (scenario.delay_ms if delay_ms is None else delay_ms) / 1000.0
    n = int(round(scenario.duration_s * rate))
    quiet = logging.getLogger("teleop.virtual")
    quiet.setLevel(logging.WARNING)  # the sides' transitions are in the trace; faults still show
    max_age_s = delay_s + jitter_ms / 1000.0
    mkey, skey = keys if keys is not None else (None, None)
    master = build_side(master_cfg, _endpoint(master_cfg, max_age_s, mkey), build_device(master_cfg, scenario),
                        quiet.getChild("master"), script_start="first_tick")
    slave = build_side(slave_cfg, _endpoint(slave_cfg, max_age_s, skey), build_device(slave_cfg, scenario),
                       quiet.getChild("slave"))
    mdev, sdev = master.device, slave.device
    for dev in (mdev, sdev):
        dev.configure()
        dev.activate()
    # the handshake, before t = 0 and without delay
    slave.receive_datagram(master.endpoint.encode_hello(-dt), -dt)
    master.receive_datagram(slave.endpoint.encode_hello(-dt), -dt)
    m2s = DelayLine(delay_s, jitter_ms / 1000.0, loss, seed=seed)
    s2m = DelayLine(delay_s, jitter_ms / 1000.0, loss, seed=seed + 1)

    rows = bytearray()
    sent = 0  # bytes of rows handed to on_rows
    xrows = bytearray() if extra else None
    wall0 = time.perf_counter()
    bar = None
    if progress:  # on a terminal only (the caller decides): simulated seconds, with the rate
        from .progress import terminal_bar
        bar = terminal_bar(round(n * dt, 3), unit="s", unit_scale=False, desc=f"virtual {scenario.name}", leave=True,
                           bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s simulated "
                                      "[{elapsed}<{remaining}]")
    # the trace's ground truth is the simulated device's: behind a clutch layer (a feedback gain
    # or a clutch schedule), the device the layer drives
    from ..hal.clutch import ClutchLayer
    mtruth = mdev.inner if isinstance(mdev, ClutchLayer) else mdev
    back = n  # the tick of a restart (none: past the end)
    if restart is not None:
        role, t_kill, t_back = restart
        back = max(0, math.ceil(t_back * rate - 1e-9))
        tamper = _gone_between(role, t_kill, back * dt, (master if role == "master" else slave).endpoint, tamper)
    lock = Lockstep(master, slave, mtruth, sdev, m2s, s2m, dt, tamper)
    # the loop makes no reference cycles: its garbage goes by reference counting, and the
    # cyclic collector, run every 2000 allocations or so, would only walk the live objects.
    # Off for the loop (the cycles of the set-up wait for the next collection); on again after.
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        # in spans of 4096 ticks (the compiled loop's), with the rows handed on after each;
        # one tick at a time when a probe reads the cores after every tick
        span = 1 if probe is not None else 4096
        planned = n
        for i0 in range(0, n, span):
            i1 = min(n, i0 + span)
            if i0 < back < i1:  # the restart's tick starts a span: the loop reads the sides at a span's start
                lock.run(i0, back, rows, append_row, xrows)
                i0 = back
            if i0 == back:
                key = mkey if role == "master" else skey
                cfg = master_cfg if role == "master" else slave_cfg
                new = build_side(cfg, _endpoint(cfg, max_age_s, key, incarnation=1), mdev if role == "master" else sdev,
                                 quiet.getChild(role), script_start="first_tick")
                if isinstance(new, MasterSide):  # (for mypy: role says which)
                    master = lock.master = new
                else:
                    slave = lock.slave = new
            lock.run(i0, i1, rows, append_row, xrows)
            if probe is not None:
                probe(i0 * dt, master, slave)
            if stop is not None and i1 < n and (i1 & 4095) == 0 and stop():
                n = i1  # cut short here: the run is the ticks made
                break
            if (i1 & 4095) == 0 and i1 < n:
                if on_rows is not None:
                    _hand_on(on_rows, rows, sent)
                    sent = len(rows)
                if bar is not None:
                    bar.update(4096 * dt)
    finally:
        if gc_was_enabled:
            gc.enable()
    if on_rows is not None and sent < len(rows):
        _hand_on(on_rows, rows, sent)
    if on_end is not None:
        on_end()
    if bar is not None:
        bar.n = round(n * dt, 3)
        bar.refresh()
        bar.close()
    wall = time.perf_counter() - wall0
    # (append_row takes any number of values: a row of another length is caught here)
    if len(rows) != 8 * n * len(TRACE_COLUMNS) or (xrows is not None and len(xrows) != 8 * n * len(EXTRA_COLUMNS)):
        raise AssertionError(f"the lockstep's rows do not match TRACE_COLUMNS/EXTRA_COLUMNS: {len(rows)} bytes")
    rec = np.frombuffer(rows, dtype=float).reshape(-1, len(TRACE_COLUMNS))  # (rows is not changed again)
    if n:
        _check_by_name(rec[-1], lock, n - 1)
    summary = summarize(rec[:, COL["t"]], rec[:, joint_cols("e_m")], rec[:, joint_cols("tau_h")],
                        rec[:, COL["contact"]], master_cfg.thresholds.eps, back_delay_s=delay_s,
                        startup_s=scenario.startup_s)
    mc, sc = master.endpoint.counters, slave.endpoint.counters
    summary.update({
        "scenario": scenario.name, "mode": "virtual", "delay_ms_each_way": delay_s * 1000.0,
        "rate_hz": rate, "ticks": n, "duration_s": scenario.duration_s if n == planned else round(n * dt, 6),
        "interrupted": n < planned, "planned_duration_s": scenario.duration_s, "simulated_s": round(n * dt, 6),
        "wall_s": round(wall, 3), "speed_x_realtime": round(n * dt / wall, 2) if wall > 0 else None,
        "faults": master.fault_log + slave.fault_log, "startup_s": scenario.startup_s,
        "contact_quality": contact_quality(rec, scenario.obstacles, max(slave_cfg.simulated.torque_limit)),
        "scheme": {"name": master_cfg.scheme.name, "jitter_ms": jitter_ms, "loss": loss,
                   **scheme_metrics(rec, master_cfg.model.build().params.k, delay_s, scenario.startup_s)},
        "master_stale": master.core.stale, "slave_stale": slave.core.stale, "physics_step": sdev.kernel,
        "loop_modules": compiled.status(),
        "wire": {"master_tx": mc.tx, "master_rx_accepted": mc.rx_accepted, "master_rx_rejected": mc.rx_rejected,
                 "slave_tx": sc.tx, "slave_rx_accepted": sc.rx_accepted, "slave_rx_rejected": sc.rx_rejected,
                 "master_rejected_by_reason": dict(mc.rejected_by_reason),
                 "slave_rejected_by_reason": dict(sc.rejected_by_reason),
                 "master_peer_restarts": mc.peer_restarts, "slave_peer_restarts": sc.peer_restarts,
                 "master_link_downs": master.link_downs, "slave_link_downs": slave.link_downs,
                 "datagrams_per_tick": round((mc.rx + sc.rx) / n, 4) if n else 0.0},
    })
    for dev in (mdev, sdev):
        dev.shutdown()
    ext = np.frombuffer(xrows, dtype=float).reshape(-1, len(EXTRA_COLUMNS)) if xrows is not None else None
    return RunResult(rec, summary, wall, ext)
