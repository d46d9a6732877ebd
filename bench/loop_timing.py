"""Loop timing of both daemons at once against two bare timerfd loops, all four in the same run.

usage: python bench/loop_timing.py [--rate 1600] [--seconds 10] [--delay-ms 0] [--record]
Prints JSON: per process p99 of |period - nominal| (us), missed ticks, the clock check
(ticks + missed per second) and the ratio of each daemon's p99 to the bare loops' mean.
"""

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--rate", type=float, default=1600.0)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--delay-ms", type=float, default=0.0)
    p.add_argument("--record", action="store_true")
    p.add_argument("--ports", default="47101,47102")
    p.add_argument("--pin", action="store_true", help="pin the master to CPU 0 and the slave to CPU 1")
    p.add_argument("--rt-priority", type=int, default=50,
                   help="SCHED_FIFO priority of the daemons and, for a fair floor, of the bare loops (0: ordinary)")
    a = p.parse_args()
    mport, sport = a.ports.split(",")
    out = Path(tempfile.mkdtemp(prefix="loop_timing_"))
    procs = {}
    for role, listen, peer in (("slave", sport, mport), ("master", mport, sport)):
        cmd = [sys.executable, "-m", role, "--scenario", "config/scenarios/free.yaml", "--rate-hz", str(a.rate),
               "--duration", str(a.seconds), "--delay-ms", str(a.delay_ms), "--listen", f"127.0.0.1:{listen}",
               "--peer", f"127.0.0.1:{peer}", "--summary-json", str(out / f"{role}.json")]
        if a.record:
            cmd += ["--record", str(out / f"{role}.csv")]
        if a.pin:
            cmd += ["--cpu", "0" if role == "master" else "1"]
        cmd += ["--rt-priority", str(a.rt_priority)]
        procs[role] = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # one bare loop at each daemon's tick phase (0 and 0.5 of the period grid, the daemons'
    # defaults): disturbances of this machine that recur at a fixed time in the grid (a
    # 10 ms one was seen here) then fall on a bare loop exactly as on the daemon beside it
    bare = [subprocess.Popen([sys.executable, str(ROOT / "bench/timer_floor.py"), "--rate", str(a.rate),
                              "--seconds", str(a.seconds), "--phase", phase,
                              "--rt-priority", str(a.rt_priority)], stdout=subprocess.PIPE, text=True) for phase in ("0.0", "0.5")]
    floors = [json.loads(b.communicate()[0]) for b in bare]
    for pr in procs.values():
        pr.wait()
    result = {"rate_hz": a.rate, "seconds": a.seconds, "delay_ms": a.delay_ms, "record": a.record, "pinned": a.pin,
              "rt_priority": a.rt_priority,
              "bare": [], "daemons": {}}
    for f in floors:
        result["bare"].append({"abs_period_error_p99_us": f["abs_period_error_us"]["p99"], "missed_pct": f["missed_pct"],
                               "period_p50_us": f["period_us"]["p50"]})
    floor_p99 = sum(b["abs_period_error_p99_us"] for b in result["bare"]) / 2
    floor_missed = sum(b["missed_pct"] for b in result["bare"]) / 2
    # bare loop 0 ticks at the master's phase, bare loop 1 at the slave's
    same = {"master": result["bare"][0]["abs_period_error_p99_us"], "slave": result["bare"][1]["abs_period_error_p99_us"]}
    for role in procs:
        s = json.loads((out / f"{role}.json").read_text())
        total = s["ticks"] + s["missed_ticks"]
        result["daemons"][role] = {
            "abs_period_error_p99_us": s["period_jitter_us"]["p99"],
            "ratio_to_bare_p99": round(s["period_jitter_us"]["p99"] / floor_p99, 3) if floor_p99 else None,
            "ratio_to_same_phase_bare_p99": round(s["period_jitter_us"]["p99"] / same[role], 3) if same[role] else None,
            "missed_pct": round(100.0 * s["missed_ticks"] / max(1, total), 3),
            "missed_pct_above_bare": round(100.0 * s["missed_ticks"] / max(1, total) - floor_missed, 3),
            "clock_rate_hz": round(total / s["elapsed_s"], 2),
            "clock_error_pct": round(100.0 * (total / s["elapsed_s"] - a.rate) / a.rate, 3),
            "period_p50_us": s["period_us"]["p50"],
            "tick_busy_us": {"p50": s["tick_busy_us"]["p50"], "p99": s["tick_busy_us"]["p99"]},
            "one_way_delay_ms": s["one_way_delay_ms"],
        }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
