"""The asyncio daemon around one side: a UDP socket, a kernel periodic timer, signals.

One process per role, on uvloop.  At every tick of a timerfd (read by the event loop)
the daemon calls ``side.tick(now)`` and hands the datagrams it returns to the injected
delay line, then sends what the line releases.  Datagrams from the peer go to
``side.receive_datagram(data, now)`` as they arrive.  Nothing here decides control or
protocol: that is the side's (``common.core.side``); this module is I/O and bookkeeping.
"""

from __future__ import annotations

import asyncio
import errno
import gc
import logging
import os
import signal
import socket
import time

from ..model import compiled
from ..hal.device import DeviceError
from ..settings.cli import RunOptions, StartError
from ..settings.network import NetSettings
from ..settings.side import SideConfig
from . import ostune
from .ports import FOXGLOVE_HOST, claim_tcp_port
from .record_spec import daemon_spec
from .recorder import TraceRecorder
from .telemetry import StatusWriter, Telemetry, clutch_status, daemon_summary, status_record, write_json_atomic


# datagrams read per wake-up at most: a flood cannot hold the loop, the rest waits in the queue
READ_BATCH = 256

class Daemon:
    def __init__(self, side, cfg: SideConfig, net: NetSettings, run: RunOptions) -> None:
        self.side = side
        self.name = side.role
        self.cfg = cfg
        self.net = net
        self.run_options = run
        self.log = logging.getLogger(f"teleop.{self.name}")
        self.period = 1.0 / cfg.rate_hz
        self.telemetry = Telemetry(self.period)
        side.observe_delay = self.telemetry.delay
        self.delay_line = net.faults.delay_line()
        self.recorder = None
        self._status_writer = None
        self.sock: socket.socket | None = None
        self._family = socket.AF_INET6 if ":" in net.listen[0] else socket.AF_INET
        self.rcvbuf: int | None = None
        self._sock_inode: int | None = None
        # every port claimed before any work (the trace writer, the device): a busy one is the
        # one line of a refused start, exit 2
        self.sock = self._bind()
        try:
            if run.foxglove_port:
                claim_tcp_port(FOXGLOVE_HOST, run.foxglove_port, "--foxglove-port")
            self._start_recorder(side, cfg, net, run)
        except BaseException:
            self.sock.close()
            raise
        self.peer_addr = None
        self._next_resolve = self._next_resolve_log = 0.0
        self.timer = None
        self.stop_event: asyncio.Event | None = None
        self.exit_reason = "running"
        self.socket_errors = self.send_errors = 0
        self._errors_said = (0, 0)  # (send, socket) errors already logged
        self.t_start = 0.0
        self._next_status = 0.0
        self._qos_fd: int | None = None
        self.qos_held = False
        self.rt_held = 0
        self.rt_guard: ostune.RealtimeBudget | None = None  # while SCHED_FIFO under a cgroup's budget
        self.rt_demoted: dict | None = None  # when and why the loop went back to ordinary scheduling
        self.kernel_drops: int | None = None
        self.exception: str | None = None
        self.exit_code = 0
        self._next_wait_warning = 0.0
        self.browser = None  # the browser page's server (--http, master)
        self.page_scene: list[dict] = []  # the scenario's obstacles for the page, where known

    def _start_recorder(self, side, cfg: SideConfig, net: NetSettings, run: RunOptions) -> None:
        if run.record or run.foxglove_port:
            spec = daemon_spec(side, cfg, net, run)
            try:
                self.recorder = TraceRecorder(run.record, ("t",) + side.COLUMNS + ("link_ok",),
                                              ("%.6f",) + side.FORMATS + ("%d",), spec=spec)
            except OSError as exc:
                raise StartError(f"cannot write the trace {run.record}: {exc.strerror}") from None

    # -- network ---------------------------------------------------------------
    def on_datagram(self, data: bytes, addr) -> None:
        try:
            self.side.receive_datagram(data, time.monotonic(), addr)
        except Exception as exc:  # nothing a peer sends may stop the loop; count and say it once
            self.side.endpoint.counters.rx_rejected += 1
            if self.exception is None:
                self.exception = repr(exc)
                self.log.exception("error handling a datagram (dropped)")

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
        due = self.delay_line.receive(now, self.period)
        if self.peer_addr is None and now >= self._next_resolve:
            self._resolve_peer(now)
        if self.peer_addr is None or self.sock is None:
            return  # nowhere to send yet: due datagrams are dropped
        sendto = self.sock.sendto
        for d in due:
            try:
                sendto(d, self.peer_addr)
            except OSError:  # a full send buffer, or the peer's ICMP port unreachable
                self.send_errors += 1

    def on_readable(self) -> None:
        """Read what the socket holds (at most READ_BATCH), each datagram into the side."""
        sock = self.sock
        quick_reject = self.side.endpoint.quick_reject
        for _ in range(READ_BATCH):
            try:
                data, addr = sock.recvfrom(4096)  # (the source: once bound, only the peer's is heard)
            except BlockingIOError:
                return
            except OSError:  # ICMP port unreachable while the peer is not up
                self.socket_errors += 1
                continue
            if not quick_reject(data):  # junk: counted, nothing else done
                self.on_datagram(data, addr)

    # -- the tick ----------------------------------------------------------------
    def on_timer(self) -> None:
        # the tick's time is taken at wake-up, before the timerfd read (a syscall whose
        # duration varies): it is the time of the sample the control acts on
        now = time.monotonic()
        n = self.timer.read()
        if n == 0:
            return
        self.telemetry.missed += n - 1
        # what arrived while this loop was not running (a stall, a busy neighbour) is read
        # before the watchdog looks: the silence it judges is the peer's, not ours
        self.on_readable()
        t_enter = time.perf_counter()  # tick_busy_us: the loop body, from here
        self.tick(now)
        busy = time.perf_counter() - t_enter
        self.telemetry.busy_hist.add(busy)
        if busy > 0.005:
            tm = self.telemetry
            tm.slow_ticks += 1
            if tm.slow_ticks <= 5 or tm.slow_ticks % 100 == 0:
                self.log.warning("tick %d took %.1f ms (slow ticks so far: %d)", tm.ticks, busy * 1e3, tm.slow_ticks)

    def tick(self, now: float) -> None:
        self.telemetry.tick(now)
        side = self.side
        try:
            send = self.delay_line.send
            for d in side.tick(now):
                send(d, now)
            self._flush_delay_line(now)
            if self.recorder is not None:
                self.recorder.add_row(now, side.row(), side.link_ok)
        except Exception as exc:  # a bug must not leave torque on: safe the device and stop
            self.log.exception("error in the control loop; zero torque, stopping")
            self.exception = repr(exc)
            self.stop("loop_error")
            return
        guard = self.rt_guard
        if guard is not None and now >= guard.next_check and guard.observe(now, time.thread_time()):
            self._leave_realtime(now, guard)
        if now >= self._next_status:
            self._status(now)
        if self.run_options.duration is not None and now - self.t_start >= self.run_options.duration:
            self.stop("duration")

    def _leave_realtime(self, now: float, guard: ostune.RealtimeBudget) -> None:
        self.rt_demoted = ostune.leave_realtime(guard, now - self.t_start, self.log)
        self.rt_guard, self.rt_held = None, 0

    def _link_word(self) -> str:
        return "up" if self.side.link_ok else self.side.endpoint.link.value

    def _say_socket_errors(self, now: float) -> None:
        """Sends and reads that failed (ICMP port unreachable while the peer is down, a full
        buffer): counted every time, said at most once a second with the count."""
        log = self.side.rate_log
        if self.send_errors != self._errors_said[0]:
            log.note("send_error", now, logging.WARNING, "%d datagram(s) could not be sent to the peer at %s:%d "
                     "(is it running?)", *self.net.peer, n=self.send_errors - self._errors_said[0])
        if self.socket_errors != self._errors_said[1]:
            log.note("socket_error", now, logging.WARNING, "%d read(s) of the socket failed (ICMP port unreachable: "
                     "the peer at %s:%d is not up)", *self.net.peer, n=self.socket_errors - self._errors_said[1])
        self._errors_said = (self.send_errors, self.socket_errors)

    def _status(self, now: float) -> None:
        if self.recorder is not None and self.recorder.failed:  # a recording asked for and not made
            self.log.error("the recording stopped (%s): stopping", self.recorder.failure)
            self.exit_code = 1
            self.stop("record_error")
        self._say_socket_errors(now)
        self.telemetry.status_line(self.log, self.side.endpoint.counters, self.delay_line.dropped,
                                   self.delay_line.sent, self._link_word())
        self._next_status = now + 1.0
        ep = self.side.endpoint
        quiet_since = ep.last_heard if ep.last_heard is not None else self.t_start
        if not self.side.link_ok and now - quiet_since >= 3.0 and now >= self._next_wait_warning:
            # a peer that never answers (or went away) is said at WARNING, at a slow rate
            heard = "nothing valid" if ep.counters.rx_accepted == 0 else "no data"
            self.log.warning("waiting for the %s at %s:%d: %s from it for %.0f s (%d datagrams refused: %s); is it "
                             "running, with --peer pointing here (%s:%d), the same key and protocol version?",
                             "slave" if self.name == "master" else "master", *self.net.peer, heard,
                             now - quiet_since, ep.counters.rx_rejected, dict(ep.counters.rejected_by_reason) or "none",
                             *self.net.listen)
            self._next_wait_warning = now + 30.0
        if self.run_options.status_file:
            self._write_status("running")

    def _write_status(self, state: str, wait: bool = False) -> None:
        """The status file, written by a thread of its own: a rename behind a disk busy with
        writeback (measured after an image build: 100-180 ms) must not stall the loop.  At
        the end (``wait``) the last record is written before returning."""
        record = status_record(self.name, state, self.telemetry.ticks, self._link_word(),
                               self.side.core.mode.name, self.exit_reason)
        if self.name == "master":  # the clutch and the gain where the operator's tools look
            record.update(clutch_status(self.side.device))
        if self._status_writer is None:
            self._status_writer = StatusWriter(self.run_options.status_file, self.log)
        self._status_writer.put(record)
        if wait:
            self._status_writer.close()

    # -- lifecycle -----------------------------------------------------------------
    def stop(self, reason: str) -> None:
        if self.exit_reason == "running":
            self.exit_reason = reason
        if self.stop_event is not None:
            self.stop_event.set()

    def _bind(self) -> socket.socket:
        try:
            sock, self.rcvbuf, self._sock_inode = ostune.bind_udp(self.net.listen, self._family)
        except OSError as exc:
            host, port = self.net.listen
            hint = " (the port is in use: is another daemon running?)" if exc.errno == errno.EADDRINUSE else ""
            raise StartError(f"cannot bind UDP {host}:{port}: {exc.strerror or exc}{hint}") from None
        return sock

    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        self.stop_event = asyncio.Event()
        if self.sock is None:
            self.sock = self._bind()
        sock = self.sock
        if self.run_options.http is not None:  # the browser page (common.runtime.browser_server)
            from .browser_server import start_page
            self.browser = await start_page(self, sock)
        loop.add_reader(sock.fileno(), self.on_readable)
        dev = self.side.device
        try:
            dev.configure()
            dev.activate()
        except DeviceError as exc:
            loop.remove_reader(sock.fileno())
            sock.close()
            self.sock = None
            try:
                dev.shutdown()  # unwind whatever configure got to
            except DeviceError:
                pass
            raise StartError(str(exc)) from None
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self.stop, "signal_" + signal.Signals(sig).name)
        # Everything built so far (config, model, the simulated operator's script table:
        # some 10^5 objects) lives as long as the process.  A full collection of the cyclic
        # GC walks all of it: 15-17 ms measured, 25 missed ticks.  Frozen, it is never walked.
        # (Before SCHED_FIFO: that collection is not charged to a real-time budget.)
        gc.collect()
        gc.freeze()
        net = self.net
        if net.pm_qos:
            self._qos_fd = ostune.hold_cpu_latency(self.log)
            self.qos_held = self._qos_fd is not None
        if net.cpu is not None:
            ostune.pin_cpu(net.cpu, self.log)
        self.t_start = time.monotonic()
        self._next_status = self.t_start + 1.0
        if self.run_options.status_file:
            self._write_status("starting")
        self.log.info("%s up: listening on %s:%d, peer %s:%d, %.0f Hz, delay %.0f ms, timer %s, loop modules %s",
                      self.name, *net.listen, *net.peer, self.cfg.rate_hz, net.delay_ms, net.timer, compiled.status())
        if stale := compiled.stale_warning():
            self.log.warning("%s", stale)
        ticker = None
        if net.timer == "timerfd":
            from .timerfd import PeriodicTimer
            self.timer = PeriodicTimer(self.period, net.tick_phase)
            loop.add_reader(self.timer.fd, self.on_timer)
        else:
            ticker = asyncio.ensure_future(self._sleep_loop())
        # SCHED_FIFO last, for the loop alone: what the start costs is not charged to a real-time
        # budget (common.runtime.ostune.RealtimeBudget), nor can it stall on one
        if net.rt_priority:
            self.rt_held, self.rt_guard = ostune.realtime_loop(net.rt_priority, self.log)
        try:
            await self.stop_event.wait()
        finally:
            if self.timer is not None:
                loop.remove_reader(self.timer.fd)
                self.timer.close()
            loop.remove_reader(sock.fileno())
            if ticker is not None:
                ticker.cancel()
            if self.browser is not None:
                await self.browser.close()
            self._shutdown()
        return self.exit_code

    async def _sleep_loop(self) -> None:
        nxt = time.monotonic()
        while True:
            nxt += self.period
            delay = nxt - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            else:
                behind = int(-delay / self.period)
                self.telemetry.missed += behind
                nxt += behind * self.period
            self.on_readable()
            t0 = time.perf_counter()
            self.tick(time.monotonic())
            self.telemetry.busy_hist.add(time.perf_counter() - t0)

    def _shutdown(self) -> None:
        now = time.monotonic()
        dev = self.side.device
        dev.write((0.0, 0.0, 0.0), now)
        for step in (dev.deactivate, dev.shutdown):
            try:
                step()
            except DeviceError as exc:
                self.log.error("device: %s", exc)
        self.kernel_drops = ostune.kernel_drops(self._sock_inode)
        if self.sock is not None:
            if self.peer_addr is not None:
                try:
                    self.sock.sendto(self.side.endpoint.encode_bye(now), self.peer_addr)
                except OSError:
                    pass
            self.sock.close()
        if self.recorder is not None:
            self.recorder.close()
            if self.recorder.failed and not self.exit_code:  # never a silent loss of the recording
                self.log.error("the recording is incomplete (%s)", self.recorder.failure)
                self.exit_code = 1
        if self._qos_fd is not None:
            os.close(self._qos_fd)
            self._qos_fd = None
        if self.run_options.summary_json:
            try:
                write_json_atomic(self.run_options.summary_json, self.summary(now))
            except OSError as exc:
                self.log.error("cannot write the summary %s: %s", self.run_options.summary_json, exc)
                self.exit_code = 1
        if self.run_options.status_file:
            self._write_status("stopped", wait=True)
        self.log.info("%s stopped: %s after %d ticks", self.name, self.exit_reason, self.telemetry.ticks)

    def summary(self, now: float) -> dict:
        out = daemon_summary(self, now)
        if self.browser is not None:
            out["browser"] = self.browser.summary()
        return out

