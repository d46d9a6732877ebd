"""The highest rate at which both daemons at once stay within one percentage point of two bare
timerfd loops' missed ticks, measured at each rate in the same run (JSON out).

usage: python bench/max_rate.py [--rates 1600,2400,3200,4000,5000] [--seconds 10]
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--rates", default="1600,2400,3200,4000,5000")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--rt-priority", type=int, default=50, help="daemons' and bare loops' SCHED_FIFO priority (0: off)")
    a = p.parse_args()
    rows = []
    best = None
    for rate in (float(r) for r in a.rates.split(",")):
        out = subprocess.run([sys.executable, str(ROOT / "bench/loop_timing.py"), "--rate", str(rate),
                              "--seconds", str(a.seconds), "--record",
                              "--rt-priority", str(a.rt_priority)], capture_output=True, text=True, check=True)
        r = json.loads(out.stdout)
        worst_above = max(d["missed_pct_above_bare"] for d in r["daemons"].values())
        worst_clock = max(abs(d["clock_error_pct"]) for d in r["daemons"].values())
        ok = worst_above <= 1.0 and worst_clock <= 1.0
        rows.append({"rate_hz": rate, "missed_pct_above_bare_worst": worst_above, "clock_error_pct_worst": worst_clock,
                     "bare_missed_pct": [b["missed_pct"] for b in r["bare"]],
                     "daemon_missed_pct": {k: d["missed_pct"] for k, d in r["daemons"].items()},
                     "tick_busy_us": {k: d["tick_busy_us"] for k, d in r["daemons"].items()}, "holds": ok})
        if ok:
            best = rate
    print(json.dumps({"highest_rate_held_hz": best, "runs": rows}, indent=2))


if __name__ == "__main__":
    main()
