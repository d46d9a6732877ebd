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
