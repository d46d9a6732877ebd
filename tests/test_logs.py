"""The daemons' log is written off the control loop (common/runtime/logs.py)."""

import fcntl
import io
import json
import logging
import os
import subprocess
import sys
import threading
import time

import pytest

from common.runtime.logs import LogWriter, start_logging
from daemons import ROOT, free_udp_port

F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)


class SlowStream(io.StringIO):
    """A stream whose writes wait until ``gate`` is set, as a pipe nobody reads does."""

    def __init__(self) -> None:
        super().__init__()
        self.gate = threading.Event()

    def write(self, s):
        self.gate.wait()
        return super().write(s)


@pytest.fixture
def root_logging():
    root = logging.getLogger()
    saved, level = list(root.handlers), root.level
    yield
    for h in list(root.handlers):
        root.removeHandler(h)
    for h in saved:
        root.addHandler(h)
    root.setLevel(level)


def test_a_log_call_returns_while_the_stream_waits_and_every_line_is_written_in_order_at_stop(root_logging):
    stream = SlowStream()
    writer = start_logging(stream, logging.INFO, "%(asctime)s %(levelname)s %(message)s")
    log = logging.getLogger("teleop.test")
    t0 = time.perf_counter()
    for i in range(200):
        log.info("line %d", i)
    log.debug("not at INFO")
    try:
        raise ValueError("boom")
    except ValueError:
        log.exception("with its traceback")
    took = time.perf_counter() - t0
    assert stream.getvalue() == ""  # nothing could be written yet: the calls did not wait for it
    assert took < 1.0
    stream.gate.set()
    assert writer.stop()
    lines = stream.getvalue().splitlines()
    assert [ln.split(" INFO ")[1] for ln in lines[:200]] == [f"line {i}" for i in range(200)]
    assert "ERROR with its traceback" in lines[200] and "ValueError: boom" in stream.getvalue()
    assert "not at INFO" not in stream.getvalue()


def test_the_time_in_a_line_is_when_it_was_logged_not_when_it_was_written(root_logging):
    stream = SlowStream()
    writer = start_logging(stream, logging.INFO, "%(created).3f %(message)s")
    t_log = time.time()
    logging.getLogger("teleop.test").info("now")
    time.sleep(0.3)
    stream.gate.set()
    assert writer.stop()
    created = float(stream.getvalue().split()[0])
    assert abs(created - t_log) < 0.05


def test_stop_gives_up_on_a_stream_that_never_takes_the_lines():
    stream = SlowStream()
    handler = logging.StreamHandler(stream)
    writer = LogWriter(handler)
    writer.queue.put(logging.makeLogRecord({"msg": "stuck"}))
    t0 = time.perf_counter()
    assert writer.stop(timeout=0.2) is False
    assert time.perf_counter() - t0 < 1.0
    stream.gate.set()


@pytest.mark.integration
def test_a_daemon_whose_stderr_is_a_full_pipe_runs_its_loop_and_exits(tmp_path):
    """stderr a pipe nobody reads, full before the daemon starts: every write to it would
    block.  Logged from the loop, the first line would stop the daemon before its first tick."""
    r, w = os.pipe()
    fcntl.fcntl(w, F_SETPIPE_SZ, 4096)
    os.set_blocking(w, False)
    try:
        while True:
            os.write(w, b"x" * 4096)
    except BlockingIOError:
        pass
    os.set_blocking(w, True)
    cmd = [sys.executable, "-m", "slave", "--listen", f"127.0.0.1:{free_udp_port()}",
           "--peer", f"127.0.0.1:{free_udp_port()}", "--scenario", "config/scenarios/free.yaml",
           "--duration", "3", "--summary-json", str(tmp_path / "slave.json"), "--log-level", "DEBUG"]
    t0 = time.monotonic()
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=w, stderr=w, stdin=subprocess.DEVNULL,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    os.close(w)
    try:
        code = p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
        os.close(r)
    assert code == 0
    assert time.monotonic() - t0 < 15  # its duration, start-up, and the log writer's 2 s at stop
    s = json.loads((tmp_path / "slave.json").read_text())
    assert s["exit_reason"] == "duration" and s["exception"] is None
    # its loop ran its 3 s at its rate (a stall of this VM may cost a few ticks; the old code made none)
    assert s["ticks"] >= 0.9 * 3 * 1600 and s["missed_ticks"] < 0.05 * 3 * 1600 and s["slow_ticks"] <= 5, s
