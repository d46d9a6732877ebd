"""Sweep throughput: points per minute of a grid of virtual runs on 2 workers, on the local
backend and on a Dask LocalCluster, with the reference workload of virtual_speed.py timed
before each (this machine's speed drifts within minutes).  JSON out.

    .venv/bin/python bench/sweep_throughput.py [POINTS_PER_SCHEME]
"""

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from virtual_speed import reference_workload  # noqa: E402


def main(n: int = 4) -> None:
    delays = ", ".join(str(100 * i) for i in range(n))
    grid = (f"base: config/scenarios/paper.yaml\nduration_s: 10\ngrid:\n  scheme: [paper, tdpa]\n"
            f"  delay_ms: [{delays}]\n")
    out = {"points": 2 * n, "duration_s_each": 10.0, "workers": 2}
    with tempfile.TemporaryDirectory() as tmp:
        g = Path(tmp) / "g.yaml"
        g.write_text(grid)
        for backend in ("local", "dask", "local", "dask"):
            ref = reference_workload()
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "common.experiments.sweep", "--grid", str(g), "--out",
                                str(Path(tmp) / backend), "--backend", backend, "--workers", "2", "--quiet",
                                "--no-figures"], cwd=ROOT, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if r.returncode != 0:
                raise SystemExit(r.stderr)
            out.setdefault(backend, []).append({"wall_s": round(wall, 2), "points_per_min": round(60 * 2 * n / wall, 1),
                                                "reference_ms": round(ref, 1)})
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 4)
