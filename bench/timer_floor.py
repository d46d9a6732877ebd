"""The floor of this machine: a bare loop at RATE Hz on uvloop, by timerfd or by asyncio.sleep (JSON out).

usage: python bench/timer_floor.py [--rate 1600] [--seconds 10] [--mode timerfd|sleep]
"""

import argparse
import asyncio
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from common.runtime.histogram import Histogram  # noqa: E402


async def run(rate: float, seconds: float, mode: str, phase: float = 0.0) -> dict:
    period = 1.0 / rate
    hist = Histogram(1e-6, 0.1)
    jit = Histogram(1e-6, 0.1)
    ticks = missed = 0
    last = None
    done = asyncio.Event()
    t_end = time.monotonic() + seconds
    loop = asyncio.get_running_loop()

    def tick(now):
        nonlocal last, ticks
        if last is not None:
            hist.add(now - last)
            jit.add(abs(now - last - period))
        last = now
        ticks += 1
        if now >= t_end:
            done.set()

    if mode == "timerfd":
        from common.runtime.timerfd import PeriodicTimer
        timer = PeriodicTimer(period, phase)

        def on_read():  # as the daemons' on_timer: the time at wake-up, then the timerfd read
            nonlocal missed
            now = time.monotonic()
            n = timer.read()
            if n:
                missed += n - 1
                tick(now)
        loop.add_reader(timer.fd, on_read)
        await done.wait()
        loop.remove_reader(timer.fd)
        timer.close()
    else:
        nxt = time.monotonic()
        while not done.is_set():
            nxt += period
            d = nxt - time.monotonic()
            if d > 0:
                await asyncio.sleep(d)
            else:
                k = int(-d / period)
                missed += k
                nxt += k * period
            tick(time.monotonic())
    return {"mode": mode, "rate_hz": rate, "seconds": seconds, "ticks": ticks, "missed_ticks": missed,
            "missed_pct": round(100.0 * missed / max(1, ticks + missed), 3),
            "period_us": hist.summary(1e6), "abs_period_error_us": jit.summary(1e6)}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--rate", type=float, default=1600.0)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--mode", choices=("timerfd", "sleep"), default="timerfd")
    p.add_argument("--pm-qos", action="store_true", help="hold /dev/cpu_dma_latency at 0 as the daemons do")
    p.add_argument("--phase", type=float, default=0.0, help="timerfd grid phase, fraction of a period")
    p.add_argument("--rt-priority", type=int, default=0, help="run under SCHED_FIFO at this priority, as the daemons do")
    a = p.parse_args()
    if a.rt_priority:
        import os
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(a.rt_priority))
    if a.pm_qos:
        import os
        fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
        os.write(fd, (0).to_bytes(4, sys.byteorder))
    import uvloop
    print(json.dumps(uvloop.run(run(a.rate, a.seconds, a.mode, a.phase))))


if __name__ == "__main__":
    main()
