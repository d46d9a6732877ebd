"""Ctrl-C and SIGTERM in the experiment commands, as a user gives them: a real signal to a
real process started with the default handlers (to its process group, as a terminal's Ctrl-C
reaches the command and every worker it started, or to the process alone, as ``kill`` does).
Each test waits until the run has demonstrably made progress (a row in results.csv, a trace
file growing) and makes the run too long to end first: the signal always lands mid-run."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from daemons import ROOT, free_udp_port

pytestmark = pytest.mark.integration
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def start(*args: str) -> subprocess.Popen:
    # a session of its own: killpg reaches it and its workers as a terminal's Ctrl-C does
    return subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def wait_until(cond, p: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if p.poll() is not None:
            raise AssertionError(f"ended before making progress: {p.returncode}\n{p.stderr.read()}")
        if time.monotonic() > deadline:
            p.kill()
            raise TimeoutError("no progress")
        time.sleep(0.02)


def rows_of(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# two short points and two of 3000 s (a minute each): two rows come first, and the long
# points are still running when the signal lands
SLOW_GRID = """base: config/scenarios/paper.yaml
grid:
  delay_ms: [0, 100]
  duration_s: [1, 3000]
"""


@pytest.mark.parametrize("backend, to_group, sig", [("local", True, signal.SIGINT), ("dask", False, signal.SIGTERM)])
def test_a_signal_mid_sweep_keeps_the_finished_rows_without_a_traceback(tmp_path, backend, to_group, sig):
    (tmp_path / "g.yaml").write_text(SLOW_GRID)
    out = tmp_path / "sweep"
    p = start("common.experiments.sweep", "--grid", str(tmp_path / "g.yaml"), "--out", str(out), "--workers", "2",
              "--backend", backend, "--no-figures")
    wait_until(lambda: len(rows_of(out / "results.csv")) >= 2, p)
    os.killpg(p.pid, sig) if to_group else p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 128 + sig, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    rows = rows_of(out / "results.csv")
    assert sorted((r["delay_ms"], r["duration_s"]) for r in rows) == [("0", "1"), ("100", "1")]
    assert all(r["error"] == "" and r["energy_generated_j"] and r["wall_s"] for r in rows)
    assert f"--resume {out}" in err.splitlines()[-1]


GRID = """base: config/scenarios/paper.yaml
duration_s: 1
grid:
  scheme: [paper, tdpa]
  delay_ms: [0, 250]
"""


def test_resume_runs_only_the_points_results_csv_lacks(tmp_path):
    """A whole sweep, then its results.csv as an interrupted sweep leaves it (the rows of the
    points that finished, in the order they did): --resume runs the others only, and ends
    with the whole sweep's file."""
    (tmp_path / "g.yaml").write_text(GRID)
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "common.experiments.sweep", "--workers", "2", "--no-figures"]
    r = subprocess.run(cmd + ["--grid", str(tmp_path / "g.yaml"), "--out", str(out)], cwd=ROOT, env=ENV,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    whole = (out / "results.csv").read_text().splitlines()
    kept = [whole[0], whole[3], whole[1]]  # two points finished, the third first
    (out / "results.csv").write_text("\r\n".join(kept) + "\r\n")
    (out / "report.md").unlink()
    r = subprocess.run(cmd + ["--resume", str(out)], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "2 of 4 points done, 2 to run" in r.stderr
    assert sum(1 for ln in r.stderr.splitlines() if ln.startswith("[")) == 2  # one line per point run
    again = (out / "results.csv").read_text().splitlines()

    def cut(line):  # wall_s aside
        return line.rsplit(",", 1)[0]
    assert [cut(x) for x in again] == [cut(x) for x in whole]
    assert again[1] == whole[1] and again[3] == whole[3]  # the kept rows as they were, wall_s too
    assert (out / "report.md").exists()


def long_scenario(tmp_path: Path) -> Path:
    text = (ROOT / "config/scenarios/paper.yaml").read_text()
    assert "duration_s: 45" in text
    path = tmp_path / "long.yaml"
    path.write_text(text.replace("duration_s: 45", "duration_s: 3000"))  # about a minute of loop
    return path


def test_ctrl_c_mid_virtual_run_leaves_a_summary_that_says_interrupted(tmp_path):
    out = tmp_path / "run"
    p = start("common.experiments.cli", "--mode", "virtual", "--scenario", str(long_scenario(tmp_path)),
              "--out", str(out))
    partial = out / "trace.csv.partial"
    wait_until(lambda: partial.exists() and partial.stat().st_size > 100_000, p)  # rows are being made (a first span)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "Traceback" not in err, err
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True and s["planned_duration_s"] == 3000
    assert 0 < s["simulated_s"] < 3000 and s["duration_s"] == s["simulated_s"] and s["wall_s"] > 0
    with open(out / "trace.csv") as f:
        n = sum(1 for _ in f) - 1
    assert n == s["ticks"] == round(s["simulated_s"] * s["rate_hz"])  # the trace kept whole
    assert all((out / f"joint{j}.png").stat().st_size > 0 for j in (1, 2, 3))
    assert not partial.exists()
    assert "interrupted (SIGINT)" in err


def test_ctrl_c_mid_realtime_run_says_interrupted_with_the_duration_reached(tmp_path):
    out = tmp_path / "run"
    m = free_udp_port()
    s_port = free_udp_port()
    p = start("common.experiments.cli", "--mode", "realtime", "--scenario", "config/scenarios/paper.yaml",
              "--out", str(out), "--ports", f"{m},{s_port}", "--no-figures")
    trace = out / "master.csv"
    wait_until(lambda: trace.exists() and trace.stat().st_size > 200_000, p)  # the link is up, rows recorded
    t_signal = time.monotonic()
    os.killpg(p.pid, signal.SIGINT)  # the runner and both daemons, as a terminal's Ctrl-C
    _, err = p.communicate(timeout=90)
    assert p.returncode == 130, err
    assert "Traceback" not in err, err
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True and s["planned_duration_s"] == 45
    assert 0 < s["duration_s"] < 45 and s["ticks"] > 0
    assert time.monotonic() - t_signal < 60
    for role in ("master", "slave"):
        assert "Traceback" not in (out / f"{role}.log").read_text()


def test_sigkill_of_a_recording_daemon_leaves_its_writer_without_a_traceback(tmp_path):
    """The writer, orphaned, writes what it was given and leaves; it has nobody to report to,
    and says nothing (it printed a BrokenPipeError traceback)."""
    log = open(tmp_path / "master.log", "w")
    rec = tmp_path / "master.csv"
    p = subprocess.Popen([sys.executable, "-m", "master", "--record", str(rec), "--duration", "600",
                          "--listen", f"127.0.0.1:{free_udp_port()}", "--peer", f"127.0.0.1:{free_udp_port()}"],
                         cwd=ROOT, env=ENV, stdout=log, stderr=subprocess.STDOUT)
    wait_until(lambda: rec.exists() and rec.stat().st_size > 50_000, p)  # rows recorded: the writer runs
    children = [int(c) for t in os.listdir(f"/proc/{p.pid}/task")
                for c in open(f"/proc/{p.pid}/task/{t}/children").read().split()]
    writers = [c for c in children if b"common.runtime.recorder" in open(f"/proc/{c}/cmdline", "rb").read()]
    assert len(writers) == 1
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=10)
    deadline = time.monotonic() + 30
    while os.path.exists(f"/proc/{writers[0]}") and open(f"/proc/{writers[0]}/stat").read().split()[2] != "Z":
        assert time.monotonic() < deadline, "the writer did not finish"
        time.sleep(0.05)
    log.close()
    text = (tmp_path / "master.log").read_text()
    assert "Traceback" not in text and "BrokenPipe" not in text, text
    assert rec.read_text().endswith("\n")  # whole rows


def test_ctrl_c_mid_study_ends_its_run_whole_and_the_study_with_130(tmp_path):
    out = tmp_path / "study"
    p = start("common.experiments.study", "--scenario", str(long_scenario(tmp_path)), "--mode", "virtual",
              "--out", str(out), "--delays", "0,500")
    partial = out / "delay_0ms" / "trace.csv.partial"
    wait_until(lambda: partial.exists() and partial.stat().st_size > 100_000, p)
    os.killpg(p.pid, signal.SIGINT)  # the study and its run, as a terminal's Ctrl-C
    _, err = p.communicate(timeout=90)
    assert p.returncode == 130, err
    assert "Traceback" not in err, err
    s = json.loads((out / "delay_0ms" / "summary.json").read_text())
    assert s["interrupted"] is True
    assert not (out / "delay_500ms").exists()  # the study stopped there
