"""How much of each CPU this machine takes away from a busy real-time thread (JSON out).

usage: python bench/interruptions.py [--seconds 0.5] [--threshold-us 5]
Spins on each CPU in turn (pinned, SCHED_FIFO where allowed) reading the clock, and counts
the gaps between two reads longer than the threshold: timer interrupts, VM exits, whatever
the host does.  A control tick of 30-40 us that meets one of them takes that much longer,
so this is the floor under the daemons' ``tick_busy_us`` p99 (docs/performance.md).
"""

import argparse
import json
import os
import time


def probe(cpu: int, seconds: float, threshold: float) -> dict:
    os.sched_setaffinity(0, {cpu})
    pc = time.perf_counter
    gaps = []
    end = pc() + seconds
    prev = pc()
    while True:
        t = pc()
        if t - prev > threshold:
            gaps.append(t - prev)
            if t > end:
                break
        elif t > end:
            break
        prev = t
    gaps.sort()
    us = [g * 1e6 for g in gaps]
    return {"cpu": cpu, "gaps_per_s": round(len(us) / seconds), "lost_pct": round(100.0 * sum(gaps) / seconds, 2),
            "gap_us_p50": round(us[len(us) // 2], 1) if us else None,
            "gap_us_p99": round(us[int(len(us) * 0.99)], 1) if us else None,
            "gap_us_max": round(us[-1], 1) if us else None,
            "gaps_over_20us_per_s": round(sum(1 for g in us if g > 20) / seconds)}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seconds", type=float, default=0.5,
                   help="per CPU; under 0.95 s, or the kernel's RT throttling (sched_rt_runtime_us) shows as a gap")
    p.add_argument("--threshold-us", type=float, default=5.0)
    a = p.parse_args()
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(60))
        fifo = True
    except (OSError, AttributeError):
        fifo = False
    cpus = sorted(os.sched_getaffinity(0))
    out = [probe(c, a.seconds, a.threshold_us * 1e-6) for c in cpus]
    print(json.dumps({"sched_fifo": fifo, "threshold_us": a.threshold_us, "cpus": out}, indent=2))


if __name__ == "__main__":
    main()
