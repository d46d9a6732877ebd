"""Missed ticks and jitter of the two daemons on the host and in containers, with and
without a real-time budget for the containers, one after the other in the same minutes.

usage: python bench/container_rt.py [--seconds 15] [--runs 1]
Needs a container engine with compose (docker compose or docker-compose) and, for the
real-time case, a dockerd started with --cpu-rt-runtime on a cgroup v1 host.  JSON out.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def compose_cmd() -> list[str]:
    if subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        return ["docker", "compose"]
    return [shutil.which("docker-compose") or "docker-compose"]


def figures(out: Path) -> dict:
    res = {}
    for role in ("master", "slave"):
        s = json.loads((out / f"{role}.json").read_text())
        res[role] = {"missed_pct": round(100 * s["missed_ticks"] / max(1, s["ticks"] + s["missed_ticks"]), 3),
                     "jitter_p99_us": s["period_jitter_us"]["p99"], "jitter_max_us": s["period_jitter_us"]["max"],
                     "rt_priority": s["rt_priority"], "link_downs": s["link_downs"]}
    return res


def host(seconds: float, out: Path) -> dict:
    out.mkdir(parents=True)
    procs = []
    for role, listen, peer in (("slave", 47402, 47401), ("master", 47401, 47402)):
        procs.append(subprocess.Popen(
            [sys.executable, "-m", role, "--scenario", "config/scenarios/free.yaml", "--delay-ms", "500",
             "--listen", f"127.0.0.1:{listen}", "--peer", f"127.0.0.1:{peer}", "--duration", str(seconds),
             "--record", str(out / f"{role}.csv"), "--summary-json", str(out / f"{role}.json")],
            cwd=ROOT, stderr=subprocess.DEVNULL))
    for p in procs:
        p.wait()
    return figures(out)


def containers(seconds: float, out: Path, rt: str) -> dict:
    out.mkdir(parents=True)
    env = {**os.environ, "DELAY_MS": "500", "DURATION_S": str(seconds), "OUT_DIR": str(out),
           "SCENARIO": "config/scenarios/free.yaml", "CPU_RT_RUNTIME": rt}
    base = compose_cmd() + ["-p", f"rtbench{os.getpid()}"]
    subprocess.run(base + ["up", "--build"], cwd=ROOT, env=env, capture_output=True, check=True)
    subprocess.run(base + ["down"], cwd=ROOT, env=env, capture_output=True)
    return figures(out)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seconds", type=float, default=15.0)
    p.add_argument("--runs", type=int, default=1)
    a = p.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="container_rt_"))
    rows = []
    for i in range(a.runs):
        rows.append({"host": host(a.seconds, tmp / f"host{i}"),
                     "containers_no_rt": containers(a.seconds, tmp / f"c{i}", "0ms"),
                     "containers_rt_400ms": containers(a.seconds, tmp / f"r{i}", "400ms")})
    print(json.dumps({"seconds": a.seconds, "delay_ms": 500, "runs": rows}, indent=2))


if __name__ == "__main__":
    main()
