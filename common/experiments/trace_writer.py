"""A virtual run's ``trace.csv`` and figures, written by a process of their own beside the loop.

The virtual loop keeps one core busy; formatting its 72 000 CSV rows, importing matplotlib
and drawing three figures take about as long again.  The writer is started as soon as the
command line is read, at a lower priority than the loop, so that it imports numpy and
matplotlib while the parent imports its own modules and reads the configuration.  Once the
run is known (``begin``: its name, delay and thresholds) it forks a process per figure, which
lays its figure out and measures its text while the loop runs; the writer formats the rows
as the loop makes them; when the rows end the figures' processes draw and save, while the
parent computes the summary.

The rows go through shared memory, not the pipe: the parent writes each chunk into a memfd
(``os.memfd_create``, handed to the writer at its start) and sends on the pipe only how many
bytes of rows there now are.  A pipe holds 64 KiB; a chunk of 4096 rows is 0.9 MB, and a
writer busy importing matplotlib holds its GIL, so a reader thread of its own took each chunk
off the pipe 64 KiB at a time, with a wait for the GIL between reads: the parent's loop stood
still for 0.46 s of a 45 s run, waiting on the pipe (measured).  A frame of 9 bytes never
waits, whatever the writer is doing.

``trace.csv`` is written as ``trace.csv.partial`` and renamed when complete: a run that dies
leaves the rows it made in the ``.partial`` file, never a ``trace.csv`` that looks whole.
The bytes are those of ``trace.write_trace`` (the same formats, chunk by chunk).

The pipe carries frames of one type byte and an 8-byte length:

* ``H`` the run's header as JSON (``plot.figure_header``), first: the output directory
  exists from then on, and the writer touches it only then;
* ``R`` no payload, the length being how many bytes of rows the memfd now holds (float64,
  ``TRACE_COLUMNS`` per row);
* ``E`` no payload: the rows are complete.

The writer prints the paths it wrote, one per line, and exits 0; on any failure it prints
one line to stderr and exits 1.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
from pathlib import Path

HEADER = struct.Struct("<cQ")
WRITER_NICENESS = 10


class TraceWriter:
    """The parent's end: ``begin(header)`` once the output directory exists, ``rows(chunk)``
    during the run, ``end()`` after the last rows (the figures start then), ``finish()`` to
    wait for the files; ``abort()`` on any failure, before or after ``begin``."""

    def __init__(self, out: Path, figures: bool) -> None:
        self.out = out
        self.error: str | None = None
        self.parent_error: str | None = None  # a failure on this side (the writer's own are on its stderr)
        self.sent = 0  # row chunks handed over
        self.nbytes = 0  # bytes of rows in the shared memory
        self.begun = False  # the H frame sent: the writer may have made its .partial file
        self.ended = False  # the E frame sent (end, or finish)
        # the rows' shared memory: the writer gets its own descriptor of it at its start
        self.shared = os.memfd_create("teleop-trace-rows", os.MFD_CLOEXEC)
        try:  # bufsize 0: every frame is on the pipe when _send returns
            self.proc = subprocess.Popen([sys.executable, "-m", __name__, str(out), str(self.shared)]
                                         + (["--figures"] if figures else []), bufsize=0, pass_fds=(self.shared,),
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                         # its own session: a terminal's Ctrl-C is the parent's to
                                         # handle (it ends the run, then the writer its files)
                                         start_new_session=True)
        except BaseException:
            os.close(self.shared)
            raise

    def begin(self, header: dict) -> None:
        """The output directory exists, and the run is known: ``header`` is what the figures
        take from a summary (``plot.figure_header``)."""
        self._send(b"H", json.dumps(header).encode())
        self.begun = True

    def _send(self, kind: bytes, payload: bytes, length: int | None = None) -> None:
        if self.error is not None:
            return
        try:  # one write: a frame is whole on the pipe or not there
            self.proc.stdin.write(HEADER.pack(kind, len(payload) if length is None else length) + payload)
        except (BrokenPipeError, OSError):
            self.error = "the trace writer stopped"  # its own message is read in finish()

    def rows(self, chunk: bytes | memoryview) -> None:
        if self.error is None:
            try:
                os.pwrite(self.shared, chunk, self.nbytes)
            except OSError as exc:  # memory refused (a memory limit): reported by finish()
                self.error = self.parent_error = f"cannot hold the trace rows in memory: {exc.strerror or exc}"
                return
            self.nbytes += len(chunk)
        self._send(b"R", b"", self.nbytes)
        self.sent += 1

    def end(self) -> None:
        """The rows are all sent: the figures can be finished, while the caller computes its summary."""
        self._send(b"E", b"")
        self.ended = True

    def finish(self) -> list[Path]:
        """Wait for the writer; its files, or RuntimeError with its one-line reason."""
        if not self.ended:
            self.end()
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        self.proc.stdin = None  # closed: communicate() only reads
        out, err = self.proc.communicate()
        self._close_shared()
        if self.parent_error is not None:
            raise RuntimeError(self.parent_error)
        if self.proc.returncode != 0:  # its reasons, one line each (a figure's own, then the writer's)
            lines = [ln.strip() for ln in err.decode(errors="replace").splitlines() if ln.strip()]
            raise RuntimeError("; ".join(lines[-4:]) if lines else f"the trace writer exited {self.proc.returncode}")
        return [Path(p) for p in out.decode().splitlines()]

    def _close_shared(self) -> None:
        if self.shared >= 0:  # once: the number may be another file's after it is closed
            os.close(self.shared)
            self.shared = -1

    def abort(self) -> None:
        """The run failed: stop the writer.  Its .partial file stays if the run made rows (what
        there is of a crashed run), and goes if it made none (a run refused at its start)."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        self.proc.kill()
        self.proc.wait()
        self._close_shared()
        if self.begun and self.sent == 0:
            (self.out / "trace.csv.partial").unlink(missing_ok=True)


def _read_exact(stream, n: int) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        b = stream.read(n - len(buf))
        if not b:
            raise EOFError("the run ended before its last rows (the parent died)")
        buf += b
    return bytes(buf)


def _frame(stream) -> tuple[bytes, int]:
    return HEADER.unpack(_read_exact(stream, HEADER.size))


def serve(out: Path, shared: int, figures: bool, stream) -> list[Path]:
    """``shared``: the memfd of the rows; ``stream``: the pipe of frames."""
    import numpy as np

    from .trace import CSV_HEADER, TRACE_COLUMNS, format_rows
    if figures:  # loaded and warmed while the parent imports its modules and reads its files
        from .plot import warm_up
        warm_up()
    kind, n = _frame(stream)
    if kind != b"H":
        raise ValueError(f"the first frame is {kind!r}, not the run's header")
    header = json.loads(_read_exact(stream, n))
    ncol = len(TRACE_COLUMNS)
    final = out / "trace.csv"
    partial = out / "trace.csv.partial"
    # a process per figure, forked now: each lays its figure out while the loop runs
    workers = {j: _figure_worker(out, shared, header, j) for j in (1, 2, 3)} if figures else {}
    done = 0  # bytes of rows formatted
    try:
        with open(partial, "wb") as f:
            f.write(CSV_HEADER)
            while True:
                kind, n = _frame(stream)
                if kind == b"R":
                    if n % (8 * ncol) or n < done:
                        raise ValueError(f"rows up to byte {n} after {done}: not whole rows of {ncol} columns")
                    raw = os.pread(shared, n - done, done)
                    if len(raw) != n - done:
                        raise ValueError(f"the shared rows end at byte {done + len(raw)}, not {n}")
                    done = n
                    f.write(format_rows(np.frombuffer(raw, dtype=float).reshape(-1, ncol)))
                elif kind == b"E":
                    break
                else:
                    raise ValueError(f"unknown frame {kind!r}")
            for _, go in workers.values():  # the rows are complete: the figures are drawn now
                try:
                    os.write(go, struct.pack("<Q", done))
                except BrokenPipeError:  # a worker that failed: its reason is on stderr, its status below
                    pass
            f.flush()
            os.fsync(f.fileno())
        os.replace(partial, final)
    finally:
        for _, go in workers.values():
            os.close(go)  # (a worker not told to go sees its pipe close, and leaves)
    written = [final]
    for j, (pid, _) in workers.items():
        _, status = os.waitpid(pid, 0)
        if os.waitstatus_to_exitcode(status) != 0:
            raise RuntimeError(f"drawing joint{j}.png failed (its reason is the line before)")
        written.append(out / f"joint{j}.png")
    return written


def _figure_worker(out: Path, shared: int, header: dict, j: int) -> tuple[int, int]:
    """A forked process for joint ``j``'s figure: it lays the figure out at once and measures
    its text, waits on a pipe for the number of bytes of rows, maps them from the memfd,
    draws and saves.  Its fonts are its own (matplotlib empties its font cache in a forked
    child, and the warm-up drew at another dpi than the figures': nothing it measured is
    reused here).  Returns its pid and the pipe's write end."""
    from .plot import JointFigure, contact_intervals, cut_short_note, figure_labels
    from .trace import TRACE_COLUMNS
    eps, title = figure_labels(header, out.name)
    wait, go = os.pipe()
    pid = os.fork()
    if pid:
        os.close(wait)
        return pid, go
    code = 0
    try:  # the child
        os.close(go)
        fig = JointFigure(j, eps[j - 1], title)
        fig.measure_text()
        with os.fdopen(wait, "rb") as go_pipe:
            msg = go_pipe.read(8)  # 8 bytes, or fewer at the pipe's end
        if len(msg) == 8:
            import mmap

            import numpy as np
            n, = struct.unpack("<Q", msg)
            # the rows mapped, not copied: three figures share the pages of one trace
            view = mmap.mmap(shared, n, access=mmap.ACCESS_READ) if n else b""
            rows = np.frombuffer(view, dtype=float).reshape(-1, len(TRACE_COLUMNS))
            tr = {c: rows[:, i] for i, c in enumerate(TRACE_COLUMNS)}
            fig.finish(out / f"joint{j}.png", tr, contact_intervals(tr), cut_short_note(header, tr["t"]))
        else:  # the writer failed before the rows were complete (its reason is its own)
            code = 1
    except BaseException as exc:  # its reason, for the parent's error
        print(f"joint{j}.png: {type(exc).__name__}: {exc}", file=sys.stderr)
        code = 1
    finally:
        sys.stderr.flush()
        os._exit(code)


def main() -> int:
    out, shared, figures = Path(sys.argv[1]), int(sys.argv[2]), "--figures" in sys.argv[3:]
    # below the loop's priority (and so are the figures' processes, forked from here): on two
    # vCPUs the writer, three figures and the loop were runnable at once while the figures
    # were laid out, and the loop got its share of the CPUs, not a CPU (a 45 s run's loop
    # took 0.74-0.89 s beside a writer at the same priority, 0.62-0.83 s beside this one)
    os.nice(WRITER_NICENESS)
    try:
        for p in serve(out, shared, figures, sys.stdin.buffer):
            print(p)
    except Exception as exc:  # one line for the parent, which reports it
        print(f"trace writer: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    code = main()
    # out without the interpreter's teardown: with matplotlib loaded it took 0.13-0.16 s, the
    # parent waiting.  Nothing is left to flush but the two streams; the files are closed.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
