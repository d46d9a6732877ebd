"""RSS of each daemon over a run (default 60 s), sampled once a second from /proc (JSON out).

usage: python bench/memory.py [--seconds 60] [--rate 1600]
Growth is measured from the sample at 10 s (after start-up allocations) to the last one.
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def rss_kb(pid: int) -> int | None:
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(x) for x in f.read().split()]
    except OSError:
        return []


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--rate", type=float, default=1600.0)
    p.add_argument("--scenario", default="config/scenarios/paper.yaml")
    a = p.parse_args()
    out = Path(tempfile.mkdtemp(prefix="memory_"))
    procs = {}
    for role, listen, peer in (("slave", 47202, 47201), ("master", 47201, 47202)):
        procs[role] = subprocess.Popen(
            [sys.executable, "-m", role, "--scenario", a.scenario, "--rate-hz", str(a.rate),
             "--duration", str(a.seconds + 2), "--listen", f"127.0.0.1:{listen}", "--peer", f"127.0.0.1:{peer}",
             "--record", str(out / f"{role}.csv"), "--summary-json", str(out / f"{role}.json")],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    samples = {r: [] for r in procs}
    writer = {r: [] for r in procs}  # the trace-writer child of each daemon (common/recorder.py)
    t0 = time.monotonic()
    while time.monotonic() - t0 < a.seconds:
        time.sleep(1.0)
        for r, pr in procs.items():
            v = rss_kb(pr.pid)
            if v is not None:
                samples[r].append((round(time.monotonic() - t0, 1), v))
            w = [rss_kb(c) for c in children(pr.pid)]
            w = [x for x in w if x is not None]
            if w:
                writer[r].append((round(time.monotonic() - t0, 1), sum(w)))
    for pr in procs.values():
        pr.wait()
    res = {}
    for r, s in samples.items():
        ref = next((v for t, v in s if t >= 10.0), s[0][1])
        res[r] = {"rss_kb_at_10s": ref, "rss_kb_last": s[-1][1], "rss_kb_max": max(v for _, v in s),
                  "growth_pct_10s_to_end": round(100.0 * (s[-1][1] - ref) / ref, 3), "samples": len(s)}
        w = writer[r]
        if w:
            wref = next((v for t, v in w if t >= 10.0), w[0][1])
            res[r]["trace_writer"] = {"rss_kb_at_10s": wref, "rss_kb_last": w[-1][1],
                                      "growth_pct_10s_to_end": round(100.0 * (w[-1][1] - wref) / wref, 3)}
    print(json.dumps({"seconds": a.seconds, "rate_hz": a.rate, "scenario": a.scenario, "daemons": res}, indent=2))


if __name__ == "__main__":
    main()
