"""One live view of the pair: ``teleop-experiment --mode realtime --foxglove-port P`` (and so
``make demo FOXGLOVE_PORT=P``) serves both sides' topics, both ``robot_description`` topics,
``/tf`` of both arms and ``/scene`` on one Foxglove WebSocket port.

The runner follows the two traces the daemons write (their writer processes append whole
rows every 0.2 s; a line still being written is kept until its end comes) and publishes
them with the daemons' own live sink (``mcap_trace.FoxgloveSink``, both roles in one
server): the control loops do nothing more, and a viewer gets one connection where the
daemons' own ``--foxglove-port`` would need two.  Rows are read in the runner's poll
(every 0.2 s), so the view lags the loops by 0.2-0.4 s.
"""

from __future__ import annotations

from pathlib import Path
from typing import BinaryIO


class CsvFollower:
    """The rows appended to a CSV trace since the last ``poll``, as tuples of floats."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.f: BinaryIO | None = None
        self.columns: tuple[str, ...] | None = None
        self._tail = b""

    def poll(self) -> list[tuple]:
        if self.f is None:
            try:
                self.f = open(self.path, "rb")
            except OSError:
                return []  # not made yet
        data = self._tail + self.f.read()
        lines = data.split(b"\n")
        self._tail = lines.pop()  # b"" after a whole last line, else the part of a line
        rows = []
        for line in lines:
            if self.columns is None:
                self.columns = tuple(line.decode().strip().split(","))
                continue
            try:
                rows.append(tuple(float(x) for x in line.split(b",")))
            except ValueError:  # (not a row of numbers: skipped, the file's reader judges it)
                continue
        return rows

    def close(self) -> None:
        if self.f is not None:
            self.f.close()


class PairLiveView:
    """Both daemons' traces (``out/master.csv``, ``out/slave.csv``) served on ``port``."""

    def __init__(self, port: int, out: Path, thresholds, scene: list[dict] | None) -> None:
        from ..runtime.mcap_trace import FoxgloveSink
        self.sink = FoxgloveSink(port, ("master", "slave"), [], thresholds, scene=scene)
        self.thresholds = {"master": tuple(thresholds), "slave": (0.0, 0.0, 0.0)}
        self.followers = {r: CsvFollower(out / f"{r}.csv") for r in ("master", "slave")}

    def poll(self) -> None:
        from ..runtime.mcap_trace import add_side_row
        for role, f in self.followers.items():
            rows = f.poll()
            if not rows or f.columns is None:
                continue
            for row in rows:
                if len(row) == len(f.columns):
                    add_side_row(self.sink, role, f.columns, row, self.thresholds[role])

    def close(self) -> None:
        for f in self.followers.values():
            f.close()
        self.sink.close()
