"""What the operating system is asked for on behalf of the control loop, each optional.

Each function tries, logs what it got, and returns it; none raises for a refusal (an
unprivileged user, a container without the capability): the loop then runs as an
ordinary process, and the summary says so.  docs/performance.md has what each bought.
"""

from __future__ import annotations

import logging
import os
import socket
import sys
import time


def hold_cpu_latency(log: logging.Logger) -> int | None:
    """Ask the kernel (PM QoS) to keep the CPUs out of deep idle states while we run.

    Measured on this project's 2-core VM: a bare 1600 Hz timerfd loop's p99 of
    |period - 625 us| went from 135-150 us to 30-36 us with /dev/cpu_dma_latency held
    at 0 (cyclictest does the same).  Needs write access (root).  Returns the file
    descriptor to keep open for as long as the request should hold, or None.
    """
    try:
        fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
        os.write(fd, (0).to_bytes(4, sys.byteorder))
    except OSError as exc:
        log.info("CPU latency request not available (%s); idle states unchanged", exc.strerror)
        return None
    log.info("holding /dev/cpu_dma_latency at 0 us while running")
    return fd


def realtime_scheduling(priority: int, log: logging.Logger) -> int:
    """Run the loop under SCHED_FIFO, as real-time control loops do (ros2_control, cyclictest).

    A ready real-time task preempts every ordinary one, so another process on the
    same CPU no longer delays a tick.  The kernel's RT throttling (sched_rt_runtime_us)
    keeps 5 % of each CPU for ordinary tasks whatever happens.  SCHED_RESET_ON_FORK:
    children (the trace writer) are ordinary processes.  Needs CAP_SYS_NICE (root) and,
    in a container on cgroup v1, a real-time budget for its cgroup (docs/performance.md).
    Returns the priority held, 0 for ordinary scheduling.
    """
    policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
    try:
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        log.info("real-time scheduling not available (%s); ordinary scheduling",
                 getattr(exc, "strerror", None) or exc)
        return 0
    log.info("control loop under SCHED_FIFO, priority %d", priority)
    return priority


def ordinary_scheduling() -> None:
    """The calling thread back to SCHED_OTHER (Linux applies sched_setscheduler(0) to the
    calling thread only).  For the loop's helper threads, which would otherwise inherit
    SCHED_FIFO from it and spend the cgroup's real-time budget (``RealtimeBudget``)."""
    try:
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass


def rt_budget(proc_cgroup: str = "/proc/self/cgroup", root: str = "/sys/fs/cgroup") -> tuple[float, float] | None:
    """(runtime s, period s): the real-time budget of this process's cgroup on cgroup v1
    (``cpu.rt_runtime_us`` of each ``cpu.rt_period_us``, RT group scheduling, as docker's
    --cpu-rt-runtime sets it), or None where there is none to keep to: cgroup v2, no such
    files, unlimited, or the root group, whose budget is the kernel's own reserve for
    ordinary tasks (sched_rt_runtime_us, 95 %: a loop that spends it has a CPU to itself and
    more, and waits at most 50 ms).  Inside a container the cpu hierarchy is mounted at its
    own group, so the path /proc/self/cgroup names may not exist there: the mount's top is
    tried after it."""
    rel = None
    try:
        for line in open(proc_cgroup, encoding="ascii", errors="replace"):
            _, controllers, path = line.rstrip("\n").split(":", 2)
            if "cpu" in controllers.split(","):
                rel = path.strip("/")
                break
    except (OSError, ValueError):
        return None
    if not rel:
        return None
    for mount in ("cpu", "cpu,cpuacct", "cpuacct,cpu"):
        for d in (os.path.join(root, mount, rel), os.path.join(root, mount)):
            try:
                with open(os.path.join(d, "cpu.rt_runtime_us")) as f:
                    runtime = int(f.read())
                with open(os.path.join(d, "cpu.rt_period_us")) as f:
                    period = int(f.read())
            except (OSError, ValueError):
                continue
            if runtime < 0 or period <= 0:
                return None  # -1: unlimited
            return runtime / 1e6, period / 1e6
    return None


class RealtimeBudget:
    """Whether a SCHED_FIFO loop is about to spend its cgroup's real-time budget.

    On cgroup v1 a group's real-time tasks get ``runtime`` of CPU in each ``period``
    (docker's --cpu-rt-runtime: 400 ms of each 1 s in docker-compose.yml).  A loop that
    spends it is throttled: not run at all until the period ends.  That is a stall of up to
    period - runtime (600 ms there), far worse than ordinary scheduling, whose waits
    are milliseconds (measured in containers on this 2-core VM: loaded by two busy
    processes, the slave's loop stopped for 125 ms once a second, every stop ending at the
    same phase of the period; docs/performance.md).  So the loop's own CPU time is
    compared, every ``step_s``, with the budget over the last ``period``; at ``margin`` of
    it (two steps short of it) the caller returns the loop to ordinary scheduling.

    No I/O: the caller reads its clock and its thread's CPU time and calls ``observe``.
    Other real-time tasks in the same cgroup are not seen; in the compose setup the loop is
    its container's only one (its helper threads run at ordinary priority).
    """

    def __init__(self, runtime_s: float, period_s: float) -> None:
        self.runtime_s, self.period_s = runtime_s, period_s
        # checked every step_s; the loop goes back at two steps short of the budget, so that
        # the budget cannot be spent between two checks (400 ms: at 300 ms; 10 ms: at 7.5 ms)
        self.step_s = min(0.05, runtime_s / 8)
        self.margin = 1.0 - 2 * self.step_s / runtime_s if runtime_s > 0 else 0.0
        self._samples: list[tuple[float, float]] = []  # (now, cpu) every step_s, the last period
        self.used_s = 0.0  # CPU time over the last period (or since the start), at the last check
        self.span_s = 0.0  # the time that covers
        self.next_check = -1e300

    def observe(self, now: float, cpu_s: float) -> bool:
        """True when the loop's CPU time over the last period has reached ``margin`` of the budget."""
        self.next_check = now + self.step_s
        samples = self._samples
        samples.append((now, cpu_s))
        while len(samples) > 2 and samples[1][0] <= now - self.period_s:
            del samples[0]
        t0, c0 = samples[0]
        span = now - t0
        # over less than a period (the start), the use so far; the budget is per period
        self.used_s = (cpu_s - c0) * (self.period_s / span if span > self.period_s else 1.0)
        self.span_s = min(span, self.period_s)
        return self.used_s >= self.margin * self.runtime_s


def realtime_loop(priority: int, log: logging.Logger) -> tuple[int, RealtimeBudget | None]:
    """``realtime_scheduling`` for the calling thread (the loop's), and where its cgroup gives it
    a real-time budget, the ``RealtimeBudget`` to check it against (None elsewhere)."""
    budget = rt_budget()
    held = realtime_scheduling(priority, log)
    if not held or budget is None:
        return held, None
    guard = RealtimeBudget(*budget)
    guard.observe(time.monotonic(), time.thread_time())  # from the moment it is held
    log.info("real-time budget of this cgroup: %.0f ms of CPU per %.0f ms; at %.0f ms of it the loop returns to "
             "ordinary scheduling (a loop past it stops until the period ends)",
             guard.runtime_s * 1e3, guard.period_s * 1e3, guard.margin * guard.runtime_s * 1e3)
    return held, guard


def leave_realtime(guard: RealtimeBudget, since_start_s: float, log: logging.Logger) -> dict:
    """The calling thread (the loop) back to ordinary scheduling, said at WARNING; the record
    for the summary (``rt_demoted``)."""
    ordinary_scheduling()
    log.warning("the loop used %.0f ms of CPU in %.0f ms, %.0f %% of this cgroup's real-time budget (%.0f ms: "
                "cpu.rt_runtime_us); past it a SCHED_FIFO loop is stopped until the period ends, for up to %.0f ms: "
                "ordinary scheduling from now on (a slow or loaded machine; docs/performance.md)",
                guard.used_s * 1e3, guard.span_s * 1e3, 100 * guard.used_s / guard.runtime_s,
                guard.runtime_s * 1e3, (guard.period_s - guard.runtime_s) * 1e3)
    return {"at_s": round(since_start_s, 3), "cpu_ms_per_period": round(guard.used_s * 1e3, 1),
            "budget_ms": round(guard.runtime_s * 1e3, 1), "period_ms": round(guard.period_s * 1e3, 1)}


def pin_cpu(cpu: int, log: logging.Logger) -> None:
    """Pin this process to one CPU; the settings checked that it is available."""
    os.sched_setaffinity(0, {cpu})
    log.info("pinned to CPU %d", cpu)


def bind_udp(listen: tuple[str, int], family: int) -> tuple[socket.socket, int, int]:
    """A bound, non-blocking UDP socket with a deep receive queue: (socket, SO_RCVBUF, inode).

    A burst (or a flood) waits for the loop instead of being dropped by the kernel
    uncounted; SO_RCVBUFFORCE passes rmem_max where allowed (root), else SO_RCVBUF is capped
    by net.core.rmem_max.  Raises OSError when the address cannot be bound.
    """
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.bind(listen)
    except OSError:
        sock.close()
        raise
    force = getattr(socket, "SO_RCVBUFFORCE", 33 if sys.platform.startswith("linux") else None)
    for opt in (force, socket.SO_RCVBUF):
        if opt is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, 64 << 20)
            break
        except OSError:
            continue
    sock.setblocking(False)
    return sock, sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF), os.fstat(sock.fileno()).st_ino


def kernel_drops(inode: int | None) -> int | None:
    """Datagrams the kernel dropped for the socket with this inode (its receive queue was
    full), from /proc/net/udp*; None where that cannot be read."""
    if inode is None:
        return None
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(table) as f:
                next(f)
                for line in f:
                    parts = line.split()
                    if len(parts) >= 13 and parts[9] == str(inode):
                        return int(parts[12])
        except OSError:
            continue
    return None
