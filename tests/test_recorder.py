"""Trace recording off the control loop: the writer process, its failure modes, crash survival."""

import math
import os
import signal
import time

import pytest

from common.runtime.recorder import TraceRecorder
from daemons import free_udp_port, read_csv, start

COLUMNS = ("t", "x", "n", "flag")
FORMATS = ("%.6f", "%.7g", "%d", "%d")


def _rows(n):
    return [(i / 1600.0, math.sin(i) * 1e-3 if i % 97 else math.nan, i - 500, i % 2) for i in range(n)]


def test_offloaded_trace_is_byte_identical_to_formatting_in_the_loop(tmp_path):
    for offload in (True, False):
        r = TraceRecorder(str(tmp_path / f"{offload}.csv"), COLUMNS, FORMATS, offload=offload)
        assert r.offloaded is offload
        for row in _rows(5000):
            r.add(row, row[0])
        r.close()
    a, b = (tmp_path / "True.csv").read_bytes(), (tmp_path / "False.csv").read_bytes()
    assert a == b
    lines = a.decode().splitlines()
    assert lines[0] == "t,x,n,flag" and len(lines) == 5001
    assert lines[1] == "0.000000,nan,-500,0" and lines[-1].endswith(",4499,1")


@pytest.mark.integration
def test_a_dead_writer_is_counted_and_the_loop_goes_on(tmp_path):
    r = TraceRecorder(str(tmp_path / "t.csv"), COLUMNS, FORMATS, batch_s=0.01)
    rows = _rows(4000)
    for row in rows[:1000]:
        r.add(row, row[0])
    time.sleep(1.0)  # the writer drains what was flushed so far
    r._writer.kill()
    r._writer.wait()
    for row in rows[1000:]:
        r.add(row, row[0])  # must not raise
    assert r.dropped > 0
    r.close()
    header, got = read_csv(tmp_path / "t.csv")
    assert header == list(COLUMNS)
    assert 0 < len(got) < 4000 and all(len(g) == 4 for g in got)


@pytest.mark.integration
def test_a_stalled_writer_costs_rows_not_time_and_the_stream_stays_aligned(tmp_path):
    r = TraceRecorder(str(tmp_path / "t.csv"), COLUMNS, FORMATS, batch_s=0.0, max_pending=64 << 10)
    os.kill(r._writer.pid, signal.SIGSTOP)
    try:
        worst = 0.0
        for i in range(60000):  # ~2 MB of rows into a 1 MB pipe and a 64 kB allowance
            t0 = time.perf_counter()
            r.add((i / 1600.0, 0.5, i, 1), i / 1600.0)
            worst = max(worst, time.perf_counter() - t0)
    finally:
        os.kill(r._writer.pid, signal.SIGCONT)
    assert r.dropped > 0
    assert worst < 0.5  # never blocked on the pipe (a blocked write would wait for SIGCONT forever)
    r.close()
    _, got = read_csv(tmp_path / "t.csv")
    assert len(got) == 60000 - r.dropped
    n = [g[2] for g in got]
    assert all(b > a for a, b in zip(n, n[1:]))  # whole rows only, in order: no row torn by the drops
    assert all(g[1] == 0.5 and g[3] == 1 and g[0] == pytest.approx(g[2] / 1600.0, abs=1e-6) for g in got)


@pytest.mark.integration
def test_the_trace_survives_sigkill_of_the_daemon(tmp_path):
    mport, sport = free_udp_port(), free_udp_port()
    s = start("slave", tmp_path, mport, sport, "--scenario", "config/scenarios/free.yaml")
    time.sleep(2.5)
    t_kill = time.monotonic()
    s.send_signal(signal.SIGKILL)
    s.wait(5)
    # the writer, orphaned, reads EOF, writes what it has and exits
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        text = (tmp_path / "slave.csv").read_text()
        if text.endswith("\n") and len(text.splitlines()) > 100:
            break
        time.sleep(0.1)
    time.sleep(0.3)
    header, rows = read_csv(tmp_path / "slave.csv")
    assert all(len(r) == len(header) for r in rows)
    t = [r[0] for r in rows]
    assert len(rows) > 1000
    # the slave's clock is this host's CLOCK_MONOTONIC: at most one batch (0.2 s) plus the
    # kill's own latency is missing at the end
    assert t_kill - 0.6 < t[-1] <= t_kill
    assert all(b > a for a, b in zip(t, t[1:]))


def test_add_row_writes_what_add_writes(tmp_path):
    a = TraceRecorder(str(tmp_path / "a.csv"), COLUMNS, FORMATS, offload=False)
    b = TraceRecorder(str(tmp_path / "b.csv"), COLUMNS, FORMATS, offload=False)
    for row in _rows(300):
        a.add(row, row[0])
        b.add_row(row[0], row[1:3], row[3])
    a.close()
    b.close()
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()


@pytest.mark.parametrize("poison", [None, math.nan, math.inf], ids=["finite", "nan-in-int", "inf-in-int"])
def test_the_daemons_rows_are_formatted_as_fmt_percent_row_by_either_path(poison):
    # the C formatter where it is built, row by row where it is not or where an integer column
    # holds what "%d" refuses (that row then as repr): the same text either way
    import struct

    from common.model import kernels
    from common.runtime import recorder
    rows = [(i / 1600.0, math.sin(i) * 10.0 ** (i % 13 - 6), i - 500, i % 2) for i in range(3000)]
    if poison is not None:
        rows[1234] = (rows[1234][0], 1.0, poison, 0)
    fmt = ",".join(FORMATS) + "\n"
    row = struct.Struct("=4d")
    data = b"".join(row.pack(*r) for r in rows)
    want = "".join(",".join(repr(float(v)) for v in r) + "\n" if not all(map(math.isfinite, r[2:])) else fmt % r
                   for r in rows)
    assert recorder.format_rows(fmt, row, data) == want
    saved, kernels.tracefmt = kernels.tracefmt, None
    try:
        assert recorder.format_rows(fmt, row, data) == want
    finally:
        kernels.tracefmt = saved
