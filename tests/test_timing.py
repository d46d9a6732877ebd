"""The loop's timing machinery: the timerfd's phase grid, real-time scheduling, the GC freeze."""

import os
import select
import statistics
import subprocess
import sys
import time

import pytest

from common.settings.network import read_net
from common.settings.reader import ConfigError
from common.runtime.timerfd import PeriodicTimer
from daemons import ROOT, free_udp_port, read_csv, start, summary


@pytest.mark.parametrize("phase", [0.0, 0.5, 0.8])
@pytest.mark.integration
def test_timer_expirations_fall_on_the_phase_grid(phase):
    period = 1 / 1600
    armed = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
    timer = PeriodicTimer(period, phase)
    try:
        assert timer.first_ns % timer.period_ns == round(phase * timer.period_ns)
        # the first expiry lies more than a period after the timer was armed (against the
        # clock before arming, not after: a process preempted in between read a later clock)
        assert timer.first_ns > armed + timer.period_ns
        lateness = []
        for _ in range(400):
            select.select([timer.fd], [], [], 1.0)
            now = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
            assert timer.read() >= 1
            lateness.append((now - timer.first_ns) % timer.period_ns)
        # woken just after a grid point, not anywhere in the period (a loaded machine
        # wakes late now and then: the median is the test)
        assert statistics.median(lateness) < 0.4 * timer.period_ns
    finally:
        timer.close()


def test_bad_phase_and_priority_are_config_errors():
    for raw, field in (({"tick_phase": 1.0}, "tick_phase"), ({"tick_phase": -0.1}, "tick_phase"),
                       ({"rt_priority": 100}, "rt_priority"), ({"rt_priority": 1.5}, "rt_priority")):
        with pytest.raises(ConfigError, match=field):
            read_net(raw, "slave", "x.yaml")
    assert read_net(None, "master", "x.yaml").tick_phase == 0.0
    assert read_net(None, "slave", "x.yaml").tick_phase == 0.5
    r = subprocess.run([sys.executable, "-m", "slave", "--rt-priority", "120"], cwd=ROOT, capture_output=True,
                       text=True, timeout=60, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 2 and "--rt-priority" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def _fifo_allowed() -> bool:
    r = subprocess.run([sys.executable, "-c", "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"],
                       capture_output=True)
    return r.returncode == 0


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(x) for x in f.read().split()]
    except OSError:
        return []


@pytest.mark.skipif(not _fifo_allowed(), reason="SCHED_FIFO needs CAP_SYS_NICE (root)")
@pytest.mark.parametrize("priority", [50, 0])
@pytest.mark.integration
def test_the_loop_runs_under_sched_fifo_and_its_trace_writer_does_not(tmp_path, priority):
    mport, sport = free_udp_port(), free_udp_port()
    s = start("slave", tmp_path, mport, sport, "--scenario", "config/scenarios/free.yaml", "--duration", "2.5",
              "--rt-priority", str(priority))
    try:
        time.sleep(1.5)
        policy = os.sched_getscheduler(s.pid)
        prio = os.sched_getparam(s.pid).sched_priority
        kids = _children(s.pid)
        kid_policies = [os.sched_getscheduler(k) for k in kids]
    finally:
        assert s.wait(30) == 0, (tmp_path / "slave.log").read_text()[-2000:]
    if priority:
        assert policy & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO and prio == priority
    else:
        assert policy == os.SCHED_OTHER
    assert kids and all(p == os.SCHED_OTHER for p in kid_policies)  # the trace writer
    sm = summary(tmp_path, "slave")
    assert sm["rt_priority"] == priority
    assert sm["gc_frozen_objects"] > 10000  # config, model, tables: never walked by the GC


@pytest.mark.integration
def test_the_two_daemons_tick_half_a_period_apart(tmp_path):
    """The phase grid end to end: the master's ticks at k periods of CLOCK_MONOTONIC, the slave's
    half a period later (the daemons' `t` column is that clock)."""
    mport, sport = free_udp_port(), free_udp_port()
    s = start("slave", tmp_path, mport, sport, "--scenario", "config/scenarios/free.yaml", "--duration", "2")
    m = start("master", tmp_path, mport, sport, "--scenario", "config/scenarios/free.yaml", "--duration", "2")
    assert m.wait(30) == 0 and s.wait(30) == 0
    period = 1 / 1600
    for role, phase in (("master", 0.0), ("slave", 0.5)):
        t = [row[0] for row in read_csv(tmp_path / f"{role}.csv")[1]]
        # where in its period each tick started, as a fraction; woken just after the grid point
        frac = sorted(((x / period - phase) % 1.0) for x in t)
        assert statistics.median(frac) < 0.25, role
