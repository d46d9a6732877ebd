"""Per-tick CSV traces, formatted off the control loop, that survive a crash of the daemon.

Formatting a row of 19 numbers as text costs 3 us on a warm CPU and 8-10 us inside
a 1600 Hz loop whose caches go cold between ticks (docs/performance.md); packing
the same row as float64 costs 0.4 us.  So the loop only packs, and hands the
packed rows to a writer process (``python -m common.runtime.recorder``) through a pipe
every ``batch_s``; the writer formats the CSV and writes and flushes the file,
on whichever CPU is free, at ordinary priority.  ``batch_s`` = 0.2 s: the tick that hands
a batch over costs some 10-30 us more, and at 50 ms those ticks (1.25 % of them at 1600 Hz)
set the loop's p99; at 0.2 s they are 0.3 %.

Crash behaviour: the daemon opens the file (so a bad path fails at start, in the
daemon) and the writer inherits it.  If the daemon dies, even by SIGKILL, the
writer reads EOF, writes everything it was given, fsyncs and exits: at most
``batch_s`` of rows are lost, the ones still in the daemon's memory.  Nothing here
blocks the loop: when the pipe is full the rows wait in memory (up to
``max_pending`` bytes) and beyond that are dropped and counted (``dropped``).
Without a writer process (it could not be started) rows are formatted in the
loop instead, the slower way.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import signal
import struct
import subprocess
import sys
from typing import Sequence

from ..model import kernels

log = logging.getLogger("teleop.recorder")

F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)


def format_rows(fmt: str, row_struct: struct.Struct, data: bytes | bytearray | memoryview) -> str:
    """CSV text of packed float64 rows (``data`` holds a whole number of rows): the trace's C
    formatter where it is built (the bytes of ``fmt % row``, some ten times faster), else, and
    for a batch with a number an integer column cannot hold, row by row below."""
    if kernels.tracefmt is not None and row_struct.format.lstrip("=<") == "%dd" % len(fmt.split(",")):
        try:
            return kernels.tracefmt.format_rows(data, tuple(fmt.rstrip("\n").split(","))).decode("ascii")
        except (ValueError, OverflowError):  # a non-finite number in an integer column: the rows below
            pass
    out = []
    for row in row_struct.iter_unpack(data):
        try:
            out.append(fmt % row)
        except (ValueError, OverflowError):  # a non-finite number in an integer column
            out.append(",".join(repr(v) for v in row) + "\n")
    return "".join(out)


class CsvSink:
    """Rows as CSV text (the default trace), whole rows only.

    Written straight to the file descriptor, each batch with ``os.write`` (into the kernel: a
    crash of this process loses nothing written).  A write the disk cannot take (ENOSPC) may
    have put part of the batch there; the file is cut back to its last whole row before the
    error goes up, so a reader never meets half a row."""

    def __init__(self, f, fmt: str, row: struct.Struct) -> None:
        self.f, self.fmt, self.row = f, fmt, row
        self.f.flush()
        self.fd = f.fileno()
        self.whole = os.lseek(self.fd, 0, os.SEEK_END)  # bytes of whole rows (and the header)

    def write(self, data: bytes) -> None:
        text = memoryview(format_rows(self.fmt, self.row, data).encode())
        try:
            while text:
                text = text[os.write(self.fd, text):]
        except OSError:
            os.ftruncate(self.fd, self.whole)
            os.lseek(self.fd, self.whole, os.SEEK_SET)
            raise
        self.whole = os.lseek(self.fd, 0, os.SEEK_CUR)

    def close(self) -> None:
        pass


class McapRowSink:
    """Rows as MCAP messages (``--record x.mcap``): JointState and SideStatus per row."""

    def __init__(self, f, spec: dict, row: struct.Struct) -> None:
        from .mcap_trace import McapSink
        self.sink = McapSink(f, (spec["role"],), metadata=spec.get("metadata"), scene=spec.get("scene"))
        self.spec, self.row = spec, row
        self.columns = ("t", *spec["columns"], "link_ok")

    def write(self, data: bytes) -> None:
        from .mcap_trace import add_side_row
        role, cols, thr = self.spec["role"], self.columns, self.spec.get("thresholds", (0.0, 0.0, 0.0))
        for r in self.row.iter_unpack(data):
            add_side_row(self.sink, role, cols, r, thr)
        self.sink.stream.flush()

    def close(self) -> None:
        self.sink.close()


class LiveSink:
    """The rows served live (``spec["foxglove_port"]``, mcap_trace.FoxgloveSink) beside the file, if any."""

    def __init__(self, file_sink, spec: dict, row: struct.Struct) -> None:
        from .mcap_trace import FoxgloveSink
        self.file_sink, self.row = file_sink, row
        self.columns = ("t", *spec["columns"], "link_ok")
        self.spec = spec
        self.live = FoxgloveSink(int(spec["foxglove_port"]), spec["role"], self.columns,
                                 spec.get("thresholds", (0.0, 0.0, 0.0)), scene=spec.get("scene"))

    def write(self, data: bytes) -> None:
        from .mcap_trace import add_side_row
        if self.file_sink is not None:
            self.file_sink.write(data)
        for r in self.row.iter_unpack(data):
            add_side_row(self.live, self.spec["role"], self.columns, r, self.spec.get("thresholds", (0.0, 0.0, 0.0)))

    def close(self) -> None:
        if self.file_sink is not None:
            self.file_sink.close()
        self.live.close()


def make_sink(spec: dict, f, fmt: str, row: struct.Struct):
    sink = None
    if f is not None:
        sink = McapRowSink(f, spec, row) if spec.get("kind") == "mcap" else CsvSink(f, fmt, row)
    if spec.get("foxglove_port"):
        sink = LiveSink(sink, spec, row)
    return sink


class TraceRecorder:
    def __init__(self, path: str, columns: Sequence[str], formats: Sequence[str], batch_s: float = 0.2,
                 max_pending: int = 8 << 20, offload: bool = True, spec: dict | None = None) -> None:
        """``spec``: {"kind": "csv"} (default) or {"kind": "mcap", "role", "columns",
        "thresholds", "metadata"} (``mcap_trace``); the writer process formats either."""
        if len(columns) != len(formats):
            raise ValueError("one format per column")
        self.path = path
        self.spec = dict(spec or {"kind": "csv"})
        self._fmt = ",".join(formats) + "\n"
        self._row = struct.Struct("=%dd" % len(columns))
        self._pack = self._row.pack
        self.batch_s = batch_s
        self.max_pending = max_pending
        if path is None:  # no file: the rows only served live (spec["foxglove_port"])
            self._f = open(os.devnull, "w")
        elif self.spec["kind"] == "mcap":
            self._f = open(path, "wb", buffering=1 << 16)  # OSError here: the caller reports the path
        else:
            self._f = open(path, "w", buffering=1 << 16)
            self._f.write(",".join(columns) + "\n")
            self._f.flush()
        self._sink = None  # the in-loop sink, only without a writer process
        self._buf = bytearray()
        self._next_flush: float | None = None
        self.rows = 0
        self.dropped = 0
        self.lost_on_disk = 0
        """Rows the writer could not write (a full disk, an I/O error): counted, never silent."""
        self.write_error: str | None = None
        self._sent = 0
        self._lost = False
        self._writer: subprocess.Popen | None = None
        self._pipe: int | None = None
        if offload:
            self._start_writer()

    def _start_writer(self) -> None:
        try:
            self._writer = subprocess.Popen(
                [sys.executable, "-m", "common.runtime.recorder", str(self._f.fileno()), self._fmt,
                 json.dumps(self.spec)],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, pass_fds=(self._f.fileno(),), start_new_session=True,
                cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        except OSError as exc:
            log.warning("trace writer process not started (%s); formatting rows in the loop", exc)
            return
        self._pipe = self._writer.stdin.fileno()
        os.set_blocking(self._pipe, False)
        try:  # room for a few seconds of rows if the writer is slow to be scheduled
            fcntl.fcntl(self._pipe, F_SETPIPE_SZ, 1 << 20)
        except OSError:
            pass

    @property
    def offloaded(self) -> bool:
        return self._pipe is not None

    @property
    def failed(self) -> bool:
        """Rows asked for were lost: the writer is gone, or the disk refused them."""
        return self._lost or bool(self.lost_on_disk) or self.write_error is not None

    @property
    def failure(self) -> str:
        if self._lost:
            return "the trace writer process ended early; its reason is the line it printed"
        return f"{self.lost_on_disk} rows not written: {self.write_error}"

    def add(self, row: tuple, now: float) -> None:
        self._append(self._pack(*row), now)

    def add_row(self, now: float, row: tuple, last: float) -> None:
        """``add((now, *row, last), now)`` without building the joined tuple (the daemons' per-tick call)."""
        self._append(self._pack(now, *row, last), now)

    def _append(self, packed: bytes, now: float) -> None:
        self._buf += packed
        self.rows += 1
        if self._next_flush is None:
            self._next_flush = now + self.batch_s
        elif now >= self._next_flush:
            self.flush()
            self._next_flush = now + self.batch_s

    def flush(self) -> None:
        buf = self._buf
        if not buf:
            return
        if self._pipe is None:
            if self._lost:
                self.dropped += len(buf) // self._row.size
                buf.clear()
                return
            if self._sink is None:
                self._sink = make_sink(self.spec, self._f, self._fmt, self._row)
            self._sink.write(bytes(buf))
            buf.clear()
            return
        try:
            n = os.write(self._pipe, buf)
        except BlockingIOError:
            n = 0
        except OSError as exc:  # the writer died: keep the loop running, say it once
            log.error("trace writer gone (%s); %s is incomplete from here", exc.strerror, self.path)
            self._lost = True
            self.dropped += len(buf) // self._row.size
            buf.clear()
            self._close_pipe()
            return
        del buf[:n]
        self._sent += n
        if len(buf) > self.max_pending:
            size = self._row.size
            head = -self._sent % size  # the rest of a row whose start the writer already has
            rows = (len(buf) - self.max_pending) // size + 1
            if not self.dropped:
                log.warning("trace writer is not keeping up: dropping rows of %s", self.path)
            del buf[head:head + rows * size]
            self.dropped += rows

    def _close_pipe(self) -> None:
        try:
            self._writer.stdin.close()
        except OSError:
            pass
        self._pipe = None

    def close(self) -> None:
        if self._f.closed:
            return
        if self._pipe is not None:
            os.set_blocking(self._pipe, True)
            try:
                if self._buf:
                    os.write(self._pipe, self._buf)  # blocking now: the writer drains it
                self._buf.clear()
            except OSError:
                pass
            self._close_pipe()
            try:
                report = self._writer.stdout.read().decode(errors="replace")
                self._writer.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                log.error("trace writer did not finish; %s may be incomplete", self.path)
                self._writer.kill()
                report = ""
            self._take_report(report)
            self._f.close()
            return
        if self._writer is not None:  # the writer died earlier: nothing more to write
            self._take_report(self._writer.stdout.read().decode(errors="replace"))
            self._writer.wait()
            self._f.close()
            return
        try:
            self.flush()
            if self._sink is not None:
                self._sink.close()
            os.fsync(self._f.fileno())
        except OSError as exc:
            self.write_error = exc.strerror
        try:
            self._f.close()
        except OSError as exc:
            self.write_error = exc.strerror

    def _take_report(self, text: str) -> None:
        """The writer's last line: ``lost N error TEXT`` (rows it could not write)."""
        for line in text.splitlines():
            parts = line.split(" ", 3)
            if len(parts) >= 2 and parts[0] == "lost":
                self.lost_on_disk = int(parts[1])
                if len(parts) == 4 and parts[3] != "-":
                    self.write_error = parts[3]
        if self.lost_on_disk:
            log.error("%d trace rows of %s were not written (%s)", self.lost_on_disk, self.path, self.write_error)

    def summary(self) -> dict:
        return {"path": self.path, "rows": self.rows, "dropped_in_loop": self.dropped,
                "lost_on_disk": self.lost_on_disk, "write_error": self.write_error}


def _writer_main(fd: int, fmt: str, spec: dict) -> int:
    """The writer process: packed rows on stdin, CSV or MCAP on ``fd``, until EOF."""
    # The daemon decides when recording ends (it closes the pipe, or dies): a Ctrl-C
    # or a SIGTERM meant for it must not cut the trace short.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    row = struct.Struct("=%dd" % (fmt.count("%")))
    size = row.size
    src = sys.stdin.buffer.raw
    out = os.fdopen(fd, "wb" if spec.get("kind") == "mcap" else "w", buffering=1 << 16)
    try:
        sink = make_sink(spec, None if spec.get("no_file") else out, fmt, row)
    except Exception as exc:  # a live view that cannot be served (its port taken since the daemon's check)
        sys.stderr.write(f"trace writer: cannot start: {exc}\n")
        return 1
    pending = bytearray()
    lost = 0
    error: str | None = None
    while True:
        chunk = src.read(1 << 20)
        if not chunk:
            break
        pending += chunk
        whole = len(pending) // size * size
        if whole:
            if error is None:
                try:
                    sink.write(bytes(pending[:whole]))
                except OSError as exc:  # a full disk: say it once, count what is lost, keep draining
                    error = exc.strerror or str(exc)
                    lost += whole // size
                    sys.stderr.write(f"trace writer: cannot write the trace ({error}); rows from here on "
                                     "are counted as lost\n")
                    sys.stderr.flush()
            else:
                lost += whole // size
            del pending[:whole]
    try:
        if error is None:
            sink.close()  # MCAP: the summary and footer, so that readers open the file
        out.flush()
        os.fsync(out.fileno())
    except OSError as exc:
        error = error or exc.strerror
    try:
        out.close()
    except OSError as exc:
        error = error or exc.strerror
    # the rows the failed flush held are among those lost; a row's worth is the unit here
    try:
        sys.stdout.write(f"lost {lost} error {error or '-'}\n")
        sys.stdout.flush()
    except BrokenPipeError:  # the daemon is gone (killed): nobody to tell, the file is whole
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


if __name__ == "__main__":
    sys.exit(_writer_main(int(sys.argv[1]), sys.argv[2], json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}))
