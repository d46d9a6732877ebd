"""A SCHED_FIFO loop under a cgroup's real-time budget (cgroup v1 RT group scheduling: what
docker's --cpu-rt-runtime gives each container of docker-compose.yml).  A loop that spends
the budget is not run until the period ends; the daemon returns its loop to ordinary
scheduling before that (``common.runtime.ostune.RealtimeBudget``).

The integration test measures the outcome from outside: the slave's own trace, tick by
tick, in a cgroup with a budget smaller than any 1600 Hz loop needs.  Without the return to
ordinary scheduling its loop stops for some 990 ms of every second (measured with the code
before this guard: gaps of 840-905 ms at a 50 ms budget)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from common.runtime.ostune import RealtimeBudget, rt_budget
from daemons import ROOT, free_udp_port, read_csv, start, summary, wait_for_status

CGROUP = Path("/sys/fs/cgroup")


# -- the decision, without I/O ---------------------------------------------------------
@pytest.mark.unit
@pytest.mark.parametrize("runtime_s, period_s", [(0.4, 1.0), (0.01, 1.0), (0.95, 1.0), (0.05, 0.1)])
def test_the_budget_cannot_be_spent_between_two_checks(runtime_s, period_s):
    g = RealtimeBudget(runtime_s, period_s)
    assert 0.7 <= g.margin < 1.0
    # a loop on the CPU all the time between two checks gains step_s: from under the margin,
    # it cannot pass the budget before the next check
    assert g.margin * runtime_s + g.step_s < runtime_s


@pytest.mark.unit
@pytest.mark.parametrize("share", [0.2, 0.35, 0.45, 0.9])
def test_a_steady_loop_is_returned_to_ordinary_scheduling_iff_its_share_reaches_the_margin(share):
    runtime, period = 0.4, 1.0
    g = RealtimeBudget(runtime, period)
    t = cpu = 0.0
    demoted_at = None
    for _ in range(int(5.0 / g.step_s)):  # 5 s of a loop using `share` of the CPU
        if g.observe(t, cpu):
            demoted_at = t
            break
        t += g.step_s
        cpu += share * g.step_s
    if share * period >= g.margin * runtime:
        assert demoted_at is not None
        # before the kernel would throttle it: the CPU since the start stays within the budget
        assert share * demoted_at < runtime
    else:
        assert demoted_at is None


@pytest.mark.unit
def test_the_cgroup_files_are_read_from_the_process_group_or_the_mount_top(tmp_path):
    proc = tmp_path / "cgroup"
    proc.write_text("4:memory:/x\n2:cpu,cpuacct:/docker/abc\n0::/docker/abc\n")
    top = tmp_path / "fs" / "cpu,cpuacct"
    top.mkdir(parents=True)
    (top / "cpu.rt_runtime_us").write_text("400000\n")
    (top / "cpu.rt_period_us").write_text("1000000\n")
    # inside a container: /docker/abc is not under the mount, whose top is the container's group
    assert rt_budget(str(proc), str(tmp_path / "fs")) == (0.4, 1.0)
    own = top / "docker" / "abc"
    own.mkdir(parents=True)
    (own / "cpu.rt_runtime_us").write_text("50000\n")
    (own / "cpu.rt_period_us").write_text("100000\n")
    assert rt_budget(str(proc), str(tmp_path / "fs")) == (0.05, 0.1)
    (own / "cpu.rt_runtime_us").write_text("-1\n")  # unlimited
    assert rt_budget(str(proc), str(tmp_path / "fs")) is None
    proc.write_text("2:cpu,cpuacct:/\n")  # the root group: the kernel's own reserve, not a budget to keep to
    assert rt_budget(str(proc), str(tmp_path / "fs")) is None
    proc.write_text("0::/\n")  # cgroup v2: no RT group scheduling
    assert rt_budget(str(proc), str(tmp_path / "fs")) is None


# -- a real cgroup, a real daemon -----------------------------------------------------
def _cpu_hierarchy() -> Path | None:
    for name in ("cpu", "cpu,cpuacct"):
        d = CGROUP / name
        if (d / "cpu.rt_runtime_us").is_file():
            return d
    return None


def _make_group(runtime_us: int) -> Path | None:
    """A new cgroup with ``runtime_us`` of each second, under the first group with that much to
    spare (a child's budgets may not exceed its parent's: where docker holds the root's, under
    docker's)."""
    top = _cpu_hierarchy()
    if top is None:
        return None
    parents = [top] + sorted(d for d in top.iterdir() if (d / "cpu.rt_runtime_us").is_file())
    for attempt in range(20):  # (a group just removed gives its budget back a moment later)
        for parent in parents:
            g = parent / f"teleop-test-{os.getpid()}"
            try:
                g.mkdir(exist_ok=True)
                (g / "cpu.rt_runtime_us").write_text(f"{runtime_us}\n")
                return g
            except OSError:
                _remove_group(g, wait_s=0.0)
        time.sleep(0.1)
    return None


def _remove_group(g: Path, wait_s: float = 5.0) -> None:
    """rmdir, once its last process (a daemon's trace writer, say) has left it."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            g.rmdir()
            return
        except FileNotFoundError:
            return
        except OSError:
            if time.monotonic() >= deadline:
                return
            time.sleep(0.05)


@pytest.mark.integration
@pytest.mark.skipif(os.geteuid() != 0, reason="a cgroup and SCHED_FIFO need root")
def test_a_loop_over_its_real_time_budget_goes_on_at_ordinary_priority_and_never_stops_for_a_period(tmp_path):
    group = _make_group(10_000)  # 10 ms of each second: less than any 1600 Hz loop spends
    if group is None:
        pytest.skip("no cgroup v1 cpu hierarchy with RT group scheduling and a budget to spare here")
    tasks = str(group / "tasks")

    def into_group() -> None:  # in the child, before exec: the daemon starts inside the group
        with open(tasks, "w") as f:
            f.write(str(os.getpid()))

    out = tmp_path
    mport, sport = free_udp_port(), free_udp_port()
    scenario = str(ROOT / "config/scenarios/free.yaml")
    status = out / "slave.status.json"
    s = m = None
    try:  # no --duration: the test stops them (SIGINT) once it has looked, whatever the machine's speed
        s = start("slave", out, mport, sport, "--scenario", scenario, "--insecure", "--status-file", str(status),
                  preexec_fn=into_group)
        m = start("master", out, mport, sport, "--scenario", scenario, "--insecure", "--rt-priority", "0")
        wait_for_status(status, lambda st: st["state"] == "running")
        ticks = wait_for_status(status, lambda st: True)["ticks"]
        wait_for_status(status, lambda st: st["ticks"] >= ticks + 3 * 1600)  # three seconds of ticks more
        # from outside: no thread of the slave is SCHED_FIFO now, its helper threads included
        policies = {int(tid): os.sched_getscheduler(int(tid)) for tid in os.listdir(f"/proc/{s.pid}/task")}
        for p in (s, m):
            p.send_signal(signal.SIGINT)
        assert s.wait(timeout=60) == 0 and m.wait(timeout=60) == 0
    finally:
        for p in (s, m):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
        _remove_group(group)
    header, rows = read_csv(out / "slave.csv")
    t = [r[header.index("t")] for r in rows]
    gaps = sorted((b - a for a, b in zip(t, t[1:])), reverse=True)[:3]
    # throttled, the loop would stop until the period's end: gaps of nearly a second, each second
    assert gaps[0] < 0.3, gaps
    assert set(policies.values()) == {os.SCHED_OTHER}, policies
    log = (out / "slave.log").read_text()
    assert "real-time budget of this cgroup: 10 ms of CPU per 1000 ms" in log, log[-2000:]
    assert "ordinary scheduling from now on" in log, log[-2000:]
    st = summary(out, "slave")
    assert st["rt_priority"] == 0 and st["rt_demoted"]["budget_ms"] == 10.0, st["rt_demoted"]
    assert st["rt_demoted"]["at_s"] < 1.0, st["rt_demoted"]
