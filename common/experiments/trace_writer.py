"""A virtual run's ``trace.csv`` and figures, written by a process of their own beside the loop.

The virtual loop keeps one core busy; formatting 72 000 CSV rows (0.4 s) and drawing three
figures (0.4 s, plus 0.3 s to import matplotlib) after it used to take longer than a third of
the loop.  The writer is started before the loop: it imports numpy and matplotlib meanwhile,
takes the trace rows in chunks as the loop makes them and formats them at once, and draws the
figures when the run's summary arrives.  The parent's share is one pipe write per chunk.

``trace.csv`` is written as ``trace.csv.partial`` and renamed when complete: a run that dies
leaves the rows it made in the ``.partial`` file, never a ``trace.csv`` that looks whole.
The bytes are those of ``trace.write_trace`` (the same formats, chunk by chunk).

The pipe carries frames of one type byte and an 8-byte length: ``R`` raw rows (float64,
``TRACE_COLUMNS`` per row), ``S`` the figures' header as JSON (the end: the run's name,
delay and thresholds, sent as soon as the last rows are, so that the figures are drawn while
the parent computes the summary).
The writer prints the paths it wrote, one per line, and exits 0; on any failure it prints
one line to stderr and exits 1.
"""

from __future__ import annotations

import json
import os
import queue
import struct
import subprocess
import sys
import threading
from pathlib import Path

HEADER = struct.Struct("<cQ")


class TraceWriter:
    """The parent's end: ``rows(chunk)`` during the run, ``end(header)`` after the last rows
    (the figures start then), ``finish()`` to wait for the files."""

    def __init__(self, out: Path, figures: bool) -> None:
        self.out = out
        self.error: str | None = None
        self.sent = 0  # row chunks handed over
        self.ended = False  # the S frame sent (end, or finish)
        self.proc = subprocess.Popen([sys.executable, "-m", __name__, str(out)] + (["--figures"] if figures else []),
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)

    def _send(self, kind: bytes, payload: bytes) -> None:
        if self.error is not None:
            return
        try:
            self.proc.stdin.write(HEADER.pack(kind, len(payload)))
            self.proc.stdin.write(payload)
        except (BrokenPipeError, OSError):
            self.error = "the trace writer stopped"  # its own message is read in finish()

    def rows(self, chunk: bytes) -> None:
        self._send(b"R", chunk)
        self.sent += 1

    def end(self, header: dict) -> None:
        """The rows are all sent: the figures can start, while the caller computes its summary.
        ``header``: what the figures take from a summary (``plot.figure_header``)."""
        self._send(b"S", json.dumps(header).encode())
        self.ended = True

    def finish(self, summary: dict | None = None) -> list[Path]:
        """Wait for the writer; its files, or RuntimeError with its one-line reason.  Without
        ``end`` before, ``summary`` ends the rows here (the figures take it as their header)."""
        if not self.ended:
            self._send(b"S", json.dumps(summary or {}).encode())
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        self.proc.stdin = None  # closed: communicate() only reads
        out, err = self.proc.communicate()
        if self.proc.returncode != 0:  # its reasons, one line each (a figure's own, then the writer's)
            lines = [ln.strip() for ln in err.decode(errors="replace").splitlines() if ln.strip()]
            raise RuntimeError("; ".join(lines[-4:]) if lines else f"the trace writer exited {self.proc.returncode}")
        return [Path(p) for p in out.decode().splitlines()]

    def abort(self) -> None:
        """The run failed: stop the writer.  Its .partial file stays if the run made rows (what
        there is of a crashed run), and goes if it made none (a run refused at its start)."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        self.proc.kill()
        self.proc.wait()
        if self.sent == 0:
            (self.out / "trace.csv.partial").unlink(missing_ok=True)


def _read_exact(stream, n: int) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        b = stream.read(n - len(buf))
        if not b:
            raise EOFError("the run ended before its summary (the parent died)")
        buf += b
    return bytes(buf)


def _frames(stream, into: queue.Queue) -> None:
    """The reader thread: every frame off the pipe at once, so the parent's writes never wait
    for this process's warm-up or formatting.  An exception is queued in the frame's place."""
    try:
        while True:
            kind, n = HEADER.unpack(_read_exact(stream, HEADER.size))
            into.put((kind, _read_exact(stream, n)))
            if kind == b"S":
                return
    except BaseException as exc:
        into.put((None, exc))


def serve(out: Path, figures: bool, stream) -> list[Path]:
    frames: queue.Queue = queue.Queue()
    reader = threading.Thread(target=_frames, args=(stream, frames), daemon=True)
    reader.start()
    import numpy as np

    from .trace import FORMATS, TRACE_COLUMNS
    if figures:  # loaded and warmed while the loop runs, not after it
        from .plot import warm_up
        warm_up()
    ncol = len(TRACE_COLUMNS)
    final = out / "trace.csv"
    partial = out / "trace.csv.partial"
    chunks = []
    with open(partial, "w", newline="") as f:
        f.write(",".join(TRACE_COLUMNS) + "\n")
        while True:
            kind, payload = frames.get()
            if kind is None:
                raise payload
            if kind == b"R":
                a = np.frombuffer(payload, dtype=float).reshape(-1, ncol)
                np.savetxt(f, a, fmt=FORMATS, delimiter=",")
                if figures:
                    chunks.append(a)
            elif kind == b"S":
                summary = json.loads(payload)
                reader.join()  # it ends after this frame; the figures fork, and a fork wants one thread
                break
            else:
                raise ValueError(f"unknown frame {kind!r}")
        f.flush()
        os.fsync(f.fileno())
    os.replace(partial, final)
    written = [final]
    if figures:
        from .plot import plot_dir
        trace = np.concatenate(chunks) if chunks else np.zeros((0, ncol))
        written += plot_dir(out, trace={c: trace[:, i] for i, c in enumerate(TRACE_COLUMNS)}, summary=summary,
                            parallel=True)
    return written


def main() -> int:
    out, figures = Path(sys.argv[1]), "--figures" in sys.argv[2:]
    try:
        for p in serve(out, figures, sys.stdin.buffer):
            print(p)
    except Exception as exc:  # one line for the parent, which reports it
        print(f"trace writer: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
