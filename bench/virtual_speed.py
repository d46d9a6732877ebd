"""Virtual-time speed of paper.yaml as a multiple of real time (median of N runs, JSON out).

Also times a fixed pure-Python workload before every run (``reference_ms``): this machine's
speed drifts by 10-20 % within minutes, and the reference says how fast it was meanwhile, so
two runs of this script can be compared.  Speeds are wall-clock (``cpu_speed`` divides by
the process's CPU time instead).
"""

import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common.experiments.virtual import run_virtual  # noqa: E402
from common.settings import load_scenario, load_side_config  # noqa: E402


def reference_workload() -> float:
    """ms for a fixed loop of float arithmetic and calls, the kind of work a tick does."""
    def f(a, b, c):
        return (a * b + c, a - b * c, c * 0.5 + a)
    t0 = time.perf_counter()
    x = (0.1, 0.2, 0.3)
    for _ in range(100000):
        x = f(*x)
        x = (x[0] % 1.0, x[1] % 1.0, x[2] % 1.0)
    return (time.perf_counter() - t0) * 1e3


def main(runs: int = 5) -> None:
    sc = load_scenario(ROOT / "config/scenarios/paper.yaml")
    m = load_side_config(ROOT / "config/master.yaml", "master")
    s = load_side_config(ROOT / "config/slave.yaml", "slave")
    result = {}
    for delay in (0.0, 500.0):
        speeds, cpu, refs = [], [], []
        for _ in range(runs):
            refs.append(reference_workload())
            t0, c0 = time.perf_counter(), time.process_time()
            run_virtual(sc, m, s, delay_ms=delay)
            speeds.append(sc.duration_s / (time.perf_counter() - t0))
            cpu.append(sc.duration_s / (time.process_time() - c0))
        result[f"delay_{int(delay)}ms"] = {"runs": runs, "speed_x_realtime_median": round(statistics.median(speeds), 2),
                                           "min": round(min(speeds), 2), "max": round(max(speeds), 2),
                                           "cpu_speed_median": round(statistics.median(cpu), 2),
                                           "reference_ms_median": round(statistics.median(refs), 2)}
    import os
    result["physics_and_control_kernels"] = "python" if os.environ.get("TELEOP_PURE_PYTHON") else "compiled where built"
    print(json.dumps({"scenario": "paper.yaml", "duration_s": sc.duration_s, **result}, indent=2))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
