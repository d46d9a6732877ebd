"""teleop-experiment's trace writer (common.experiments.trace_writer): the process that formats
trace.csv while the virtual loop runs and draws the figures after it."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from common.experiments.plot import envelope
from common.experiments.trace import write_trace
from common.experiments.virtual import run_virtual
from common.settings import load_scenario, load_side_config

ROOT = Path(__file__).resolve().parent.parent
SHORT = "tests/scenarios/contact_short.yaml"
pytestmark = pytest.mark.integration


def _cli(out: Path, *extra: str, scenario: str = SHORT, wait: bool = True):
    cmd = [sys.executable, "-m", "common.experiments.cli", "--scenario", scenario, "--mode", "virtual",
           "--out", str(out), "--quiet", *extra]
    if not wait:
        return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_the_streamed_trace_is_byte_for_byte_the_one_write_trace_makes(tmp_path):
    r = _cli(tmp_path / "cli", "--delay-ms", "100", "--no-figures")
    assert r.returncode == 0, r.stderr
    m = load_side_config("config/master.yaml", "master")
    s = load_side_config("config/slave.yaml", "slave")
    res = run_virtual(load_scenario(SHORT), m, s, delay_ms=100.0)
    write_trace(tmp_path / "direct.csv", res.trace)
    assert (tmp_path / "cli" / "trace.csv").read_bytes() == (tmp_path / "direct.csv").read_bytes()
    assert not (tmp_path / "cli" / "trace.csv.partial").exists()
    assert sorted(p.name for p in (tmp_path / "cli").iterdir()) == ["summary.json", "trace.csv"]


# teleop-experiment whose loop, once it has handed its first rows to the writer, holds there
# (as if descheduled): a kill then lands mid-run whatever the machine's speed (a scenario made
# long enough raced it: a run ended before its kill)
HELD_AFTER_THE_FIRST_ROWS = """
import sys, time
from common.experiments import cli, virtual
run = virtual.run_virtual
def held(*args, on_rows, **kw):
    def rows_then_hold(chunk):
        on_rows(chunk)
        time.sleep(3600)
    return run(*args, on_rows=rows_then_hold, **kw)
virtual.run_virtual = held
sys.exit(cli.main(sys.argv[1:]))
"""


def test_a_run_killed_midway_leaves_its_rows_in_a_partial_file_and_no_trace_csv(tmp_path):
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-c", HELD_AFTER_THE_FIRST_ROWS, "--scenario", SHORT, "--mode", "virtual",
                          "--out", str(out), "--quiet", "--no-figures"], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    partial = out / "trace.csv.partial"
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120 and (not partial.exists() or partial.stat().st_size < 200_000):
        assert p.poll() is None, f"the run ended before the kill: {p.communicate()[1][-2000:]!r}"
        time.sleep(0.02)
    assert partial.exists() and partial.stat().st_size >= 200_000, "the writer never showed progress"
    os.kill(p.pid, signal.SIGKILL)
    assert p.wait(timeout=30) == -signal.SIGKILL  # killed, not finished
    deadline = time.monotonic() + 30  # the writer sees the pipe close and stops
    while time.monotonic() < deadline and _writer_alive(out):
        time.sleep(0.05)
    assert not _writer_alive(out)
    assert not (out / "trace.csv").exists()
    lines = partial.read_text().splitlines()
    assert lines[0].startswith("t,q_m1,") and len(lines) > 1000
    width = len(lines[0].split(","))
    assert all(len(ln.split(",")) == width for ln in lines[1:])  # whole rows only
    t = np.array([float(ln.split(",")[0]) for ln in lines[1:]])
    assert np.allclose(np.diff(t), 1 / 1600, atol=1e-6)


def _writer_alive(out: Path) -> bool:
    r = subprocess.run(["pgrep", "-f", f"common.experiments.trace_writer {out}"], capture_output=True)
    return r.returncode == 0


def test_a_figure_that_cannot_be_written_is_one_clear_error_and_exit_1(tmp_path):
    out = tmp_path / "run"
    (out / "joint2.png").mkdir(parents=True)  # a directory where the figure goes
    r = _cli(out)
    assert r.returncode == 1
    lines = [ln for ln in r.stderr.splitlines() if "teleop-experiment:" in ln]
    assert len(lines) == 1 and "joint2.png" in lines[0] and "IsADirectoryError" in lines[0], r.stderr
    assert (out / "trace.csv").exists() and (out / "summary.json").exists()  # the rest is there
    assert (out / "joint1.png").exists() and (out / "joint3.png").exists()


def test_the_envelope_keeps_every_extreme_and_the_ends():
    rng = np.random.default_rng(7)
    for n in (10, 2401, 72000, 72001, 100003):
        t = np.arange(n) / 1600.0
        y = np.cumsum(rng.normal(size=n))
        y[rng.integers(n)] += 50.0  # a one-sample spike
        tt, yy = envelope(t, y)
        assert len(tt) <= 2400 + 4 or n <= 2400 * 2
        assert yy.max() == y.max() and yy.min() == y.min()
        assert tt[0] == t[0] and tt[-1] == t[-1] and np.all(np.diff(tt) >= 0)
        # every kept sample is a real one, at its own time
        idx = np.searchsorted(t, tt)
        assert np.array_equal(y[idx], yy)


def test_a_full_disk_is_one_clear_error_and_exit_1(tmp_path):
    # a 512 kB tmpfs in a mount namespace of the test's own: trace.csv does not fit
    small = tmp_path / "small"
    small.mkdir()
    script = (f"mount -t tmpfs -o size=512k tmpfs {small} || exit 99; "
              f"{sys.executable} -m common.experiments.cli --scenario {SHORT} --mode virtual --out {small}/run "
              f"--quiet; echo rc=$?; ls {small}/run")
    r = subprocess.run(["unshare", "-m", "sh", "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120)
    if r.returncode == 99 or "unshare failed" in r.stderr or "Operation not permitted" in r.stderr:
        pytest.skip(f"cannot mount a small tmpfs in a mount namespace here (needs root): {r.stderr.strip()[:200]}")
    assert "rc=1" in r.stdout, r.stdout + r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("teleop-experiment:")]
    assert len(lines) == 1 and "No space left on device" in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    listing = r.stdout.split()
    assert "trace.csv" not in listing and "trace.csv.partial" in listing  # never a trace.csv that looks whole


def test_a_trace_whose_last_line_was_cut_is_read_without_it_and_said(tmp_path, caplog):
    from common.experiments.trace import COL, TRACE_COLUMNS, read_csv
    rng = np.random.default_rng(3)
    a = rng.normal(size=(50, len(TRACE_COLUMNS)))
    a[:, COL["t"]] = np.arange(50) / 1600.0
    path = tmp_path / "t.csv"
    write_trace(path, a)
    whole = path.read_text()
    path.write_text(whole + whole.splitlines()[5][:17])  # half a row, no newline: a write cut short
    with caplog.at_level("WARNING"):
        got = read_csv(path)
    assert len(got["t"]) == 50 and np.allclose(got["t"], a[:, COL["t"]])
    assert any("incomplete" in r.message for r in caplog.records)
    lines = whole.splitlines()
    lines[10] = lines[10][:12]  # a short line in the middle is not a cut write: an error
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError):
        read_csv(path)


@pytest.mark.parametrize("text,says", [("", "empty (no header)"), ("t,q_m1\n1,2\n3,x\n", "could not convert"),
                                       ("t,q_m1\n1,2\n3,4\n", "no column q_s1")],
                         ids=["empty", "not-a-number", "not-a-trace"])
def test_teleop_plot_on_a_bad_trace_is_one_line_and_exit_2(tmp_path, text, says):
    (tmp_path / "trace.csv").write_text(text)
    r = subprocess.run([sys.executable, "-m", "common.experiments.plot", str(tmp_path)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and says in lines[0] and "trace.csv" in lines[0], r.stderr


def test_the_rows_go_by_shared_memory_and_a_writer_that_stands_still_never_holds_up_the_loop(tmp_path):
    # a chunk of rows is 0.9 MB and a pipe holds 64 KiB: rows sent on the pipe made the loop
    # wait for the writer.  Here the writer is stopped outright while 14 MB of rows are handed
    # over; with the rows on the pipe the first call would never return until it went on.
    import threading

    from common.experiments.trace import COL, TRACE_COLUMNS, format_rows_reference
    from common.experiments.trace_writer import TraceWriter
    rng = np.random.default_rng(11)
    chunks = [rng.normal(size=(16384, len(TRACE_COLUMNS))) for _ in range(4)]
    for c in chunks:
        c[:, COL["contact"]:COL["contact_mask"] + 1] = rng.integers(0, 3, (len(c), 3))  # the integer columns
    out = tmp_path / "run"
    out.mkdir()
    w = TraceWriter(out, figures=False)
    os.kill(w.proc.pid, signal.SIGSTOP)
    handed = threading.Event()
    try:
        w.begin({"scenario": "still"})

        def hand_over():
            for c in chunks:
                w.rows(c.tobytes())
            w.end()
            handed.set()
        threading.Thread(target=hand_over, daemon=True).start()
        assert handed.wait(60), "rows() waited for a writer that was stopped"
        assert w.error is None
    finally:
        os.kill(w.proc.pid, signal.SIGCONT)
    assert w.finish() == [out / "trace.csv"]
    want = (",".join(TRACE_COLUMNS) + "\n").encode() + b"".join(format_rows_reference(c) for c in chunks)
    assert (out / "trace.csv").read_bytes() == want


def test_the_figures_are_drawn_by_the_writer_beside_the_loop_as_a_process_of_their_own_draws_them(tmp_path):
    # the writer forks a process per figure after its warm-up; matplotlib's font objects cannot
    # be used across a fork (its font_manager says so), and figures that did use the warm-up's
    # failed with FT_Load_Glyph errors.  The figures must be, byte for byte, what a fresh
    # process draws from the same run.
    r = _cli(tmp_path / "run", "--delay-ms", "100")
    assert r.returncode == 0, r.stderr
    fresh = tmp_path / "fresh"
    code = f"""
import sys
from pathlib import Path
from common.experiments.plot import contact_intervals, draw_joint, figure_header, figure_labels
from common.experiments.trace import TRACE_COLUMNS
from common.experiments.virtual import run_virtual
from common.settings import load_scenario, load_side_config
sc = load_scenario({SHORT!r})
m, s = load_side_config("config/master.yaml", "master"), load_side_config("config/slave.yaml", "slave")
res = run_virtual(sc, m, s, delay_ms=100.0)
tr = {{c: res.trace[:, i] for i, c in enumerate(TRACE_COLUMNS)}}
eps, title = figure_labels(figure_header(sc.name, 100.0, m.thresholds.eps), "run")
out = Path({str(fresh)!r}); out.mkdir()
for j in (1, 2, 3):
    draw_joint(out / f"joint{{j}}.png", j, tr, contact_intervals(tr), eps[j - 1], title)
"""
    f = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert f.returncode == 0, f.stderr
    for j in (1, 2, 3):
        png = (tmp_path / "run" / f"joint{j}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000  # drawn by the writer, a figure of a run
        assert png == (fresh / f"joint{j}.png").read_bytes(), j


@pytest.mark.parametrize("bad", [["--scenario", "nowhere.yaml"], ["--delay-ms", "-5"],
                                 ["--master-config", "tests/scenarios/contact_short.yaml"]],
                         ids=["scenario", "delay", "config"])
def test_a_run_refused_at_its_start_leaves_no_writer_and_no_directory(tmp_path, bad):
    # the writer starts before the files are read: a refusal must stop it, and it must not
    # have made the output directory or anything in it
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "common.experiments.cli", "--scenario", SHORT, "--mode", "virtual",
           "--out", str(out), "--quiet", *bad]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()
    assert not _writer_alive(out)


def test_the_writer_and_its_figures_run_below_the_loops_priority(tmp_path):
    # background work: on two vCPUs the loop must keep a CPU while the figures are laid out
    from common.experiments.trace_writer import WRITER_NICENESS, TraceWriter
    out = tmp_path / "run"
    out.mkdir()
    w = TraceWriter(out, figures=True)
    try:
        w.begin({"scenario": "nice", "delay_ms_each_way": 0.0})
        deadline = time.monotonic() + 60
        kids: list[int] = []
        while time.monotonic() < deadline and len(kids) < 3:  # the figures' processes, forked at the header
            kids = [int(p) for p in (Path(f"/proc/{w.proc.pid}/task/{w.proc.pid}/children").read_text().split())]
            time.sleep(0.05)
        assert len(kids) == 3, "the writer did not fork its three figures"
        want = min(19, os.getpriority(os.PRIO_PROCESS, 0) + WRITER_NICENESS)  # niceness adds to the caller's
        for pid in [w.proc.pid] + kids:
            assert os.getpriority(os.PRIO_PROCESS, pid) == want
    finally:
        w.abort()
