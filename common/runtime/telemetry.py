"""What a daemon tells about itself: the status line each second, the status file for
healthchecks (written by a thread of its own, ``StatusWriter``), and the summary at exit; the
histograms behind them.

Files are written atomically (a temporary file in the same directory, then rename), so a
reader, a healthcheck or a crash never sees half a file.
"""

from __future__ import annotations

import gc
import json
import logging
import os
import time
from pathlib import Path

from ..settings.scenario import MAX_DELAY_MS
from .histogram import Histogram
from .ostune import ordinary_scheduling


def write_json_atomic(path: str | Path, data: dict) -> None:
    """Write ``data`` as JSON through a temporary file and a rename; never over a path that
    is not a regular file (as root, replacing /dev/null would replace the system's)."""
    path = Path(path)
    if path.is_symlink() or (path.exists() and not path.is_file()):
        raise OSError(f"{path} is not a regular file; not replaced")
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)  # readers never see half a file


def _fmt(v, scale: float, digits: int = 0) -> str:
    return "-" if v is None else f"{v * scale:.{digits}f}"


class Telemetry:
    """Timing and delay statistics of one daemon's run, in constant memory."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.ticks = 0
        self.missed = 0
        self.slow_ticks = 0
        self.t_last_tick: float | None = None
        self.period_hist = Histogram(1e-6, 0.1)            # s, 1 us bins to 100 ms
        self.jitter_hist = Histogram(1e-6, 0.1)            # |period - nominal|
        self.busy_hist = Histogram(1e-6, 0.1)
        self.delay_hist = Histogram(1e-5, MAX_DELAY_MS / 1000.0 + 1.0)  # one-way delay, 10 us bins
        # the status line reads these per-second windows (one sort of ~1600 values a
        # second); percentiles of the run-long histograms would cost a cumsum over 10^5 bins
        self._win_periods: list[float] = []
        self._win_delays: list[float] = []
        self._base = (0, 0, 0, 0)

    def tick(self, now: float) -> None:
        if self.t_last_tick is not None:
            p = now - self.t_last_tick
            self.period_hist.add(p)
            self._win_periods.append(p)
            self.jitter_hist.add(abs(p - self.period))
        self.t_last_tick = now
        self.ticks += 1

    def delay(self, d: float) -> None:
        self.delay_hist.add(d)
        if len(self._win_delays) < 100000:
            self._win_delays.append(d)

    def status_line(self, log: logging.Logger, counters, dropped: int, sent: int, link: str) -> None:
        """One INFO line: the last second's rate, period p99, misses, traffic, delay, loss, link."""
        ticks0, missed0, rx0, tx0 = self._base
        self._base = (self.ticks, self.missed, counters.rx, counters.tx)
        per = sorted(self._win_periods)
        dl = sorted(self._win_delays)
        p99 = per[min(len(per) - 1, int(0.99 * len(per)))] if per else None
        d50 = dl[len(dl) // 2] if dl else None
        log.info("rate %d Hz, period p99 %s us, missed %d, rx %d tx %d (rejected %d, stale %d), "
                 "delay p50 %s ms, loss %.1f%%, link %s",
                 self.ticks - ticks0, _fmt(p99, 1e6), self.missed - missed0,
                 counters.rx - rx0, counters.tx - tx0, counters.rx_rejected, counters.rx_stale + counters.rx_duplicate,
                 _fmt(d50, 1e3, 2), 100.0 * dropped / max(1, sent), link)
        self._win_periods.clear()
        self._win_delays.clear()

    def timing(self) -> dict:
        return {"ticks": self.ticks, "period_us": self.period_hist.summary(1e6),
                "period_jitter_us": self.jitter_hist.summary(1e6), "missed_ticks": self.missed,
                "slow_ticks": self.slow_ticks, "tick_busy_us": self.busy_hist.summary(1e6),
                "one_way_delay_ms": self.delay_hist.summary(1e3, 3, ps=(50, 99)),
                "gc_frozen_objects": gc.get_freeze_count()}


def status_record(role: str, state: str, ticks: int, link: str, mode: str, exit_reason: str) -> dict:
    """The status file's content: ``python -m common.runtime.health`` reads ``wall_time``."""
    return {"role": role, "state": state, "wall_time": time.time(), "ticks": ticks, "link": link,
            "mode": mode, "exit_reason": exit_reason, "pid": os.getpid()}


def clutch_status(dev) -> dict:
    """A master's clutch and feedback gain for its status file (``common.hal.clutch``)."""
    return {"clutch": bool(dev.clutched), "feedback_gain": round(dev.feedback_gain, 4),
            "feedback_gain_set": getattr(dev, "gain_set", dev.feedback_gain),
            "clutch_offset": [round(v, 6) for v in dev.clutch_offset]}


def daemon_summary(d, now: float) -> dict:
    """The summary a daemon (``common.runtime.daemon.Daemon``) writes at exit."""
    c = d.side.endpoint.counters
    net = d.net
    return {
        "role": d.name, "exit_reason": d.exit_reason, "rate_hz": d.cfg.rate_hz,
        "elapsed_s": round(now - d.t_start, 6), **d.telemetry.timing(),
        "tx": c.tx, "rx": c.rx, "rx_accepted": c.rx_accepted, "rx_rejected": c.rx_rejected,
        "rx_stale": c.rx_stale + c.rx_duplicate, "authenticated": d.side.endpoint.key is not None,
        "rx_duplicate": c.rx_duplicate, "rejected_by_reason": dict(c.rejected_by_reason),
        "peer_restarts": c.peer_restarts,
        "injected": {**net.faults.as_dict(), "dropped": d.delay_line.dropped,
                     "duplicated": d.delay_line.duplicated, "sent_into_line": d.delay_line.sent},
        "link_timeout_ms": net.link_timeout_ms,
        "max_age_ms": None if net.max_age_s is None else round(net.max_age_s * 1000, 3),
        "socket_errors": d.socket_errors, "send_errors": d.send_errors,
        "socket_rcvbuf_bytes": d.rcvbuf, "rx_dropped_by_kernel": d.kernel_drops,
        "cpu_latency_qos": d.qos_held, "rt_priority": d.rt_held, "rt_demoted": d.rt_demoted,
        "listen": f"{net.listen[0]}:{net.listen[1]}", "peer": f"{net.peer[0]}:{net.peer[1]}",
        "pid": os.getpid(), "exception": d.exception, **d.side.summary(),
        "trace": d.recorder.summary() if d.recorder is not None else None,
        "device_state": d.side.device.state.value, "device_diagnostics": d.side.device.diagnostics(),
    }


class StatusWriter:
    """Writes the latest status record in a thread (only the newest waiting record is kept:
    a status file says what is true now)."""

    def __init__(self, path: str, log) -> None:
        import threading
        self.path, self.log = path, log
        self._cond = threading.Condition()
        self._pending: dict | None = None
        self._closing = False
        self._warned = False
        self._thread = threading.Thread(target=self._run, name="status-writer", daemon=True)
        self._thread.start()

    def put(self, record: dict) -> None:
        with self._cond:
            self._pending = record
            self._cond.notify()

    def close(self, timeout: float = 5.0) -> None:
        with self._cond:
            self._closing = True
            self._cond.notify()
        self._thread.join(timeout)

    def _run(self) -> None:
        ordinary_scheduling()  # (started after the loop took SCHED_FIFO: not on its real-time budget)
        while True:
            with self._cond:
                while self._pending is None and not self._closing:
                    self._cond.wait()
                record, self._pending = self._pending, None
                closing = self._closing
            if record is not None:
                try:
                    write_json_atomic(self.path, record)
                except OSError as exc:
                    if not self._warned:  # said once: the run goes on without it
                        self._warned = True
                        self.log.warning("cannot write the status file %s: %s", self.path, exc.strerror or exc)
            if closing and self._pending is None:
                return
