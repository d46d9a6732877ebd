"""The trace's CSV text: the C formatter (common/model/_tracefmt.c) against np.savetxt.

Runs the scenario once (virtual) for its real trace, then formats every row with each,
alternating, ``--repeat`` times: medians and the ratio (np.savetxt is the baseline, timed
in the same minutes), and whether the bytes are the same.  JSON out.

    .venv/bin/python bench/trace_format.py
    .venv/bin/python bench/trace_format.py --scenario tests/scenarios/contact_short.yaml --repeat 3
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common.experiments.trace import format_rows, format_rows_reference  # noqa: E402
from common.experiments.virtual import run_virtual  # noqa: E402
from common.model import kernels  # noqa: E402
from common.settings import load_scenario, load_side_config  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="config/scenarios/paper.yaml")
    p.add_argument("--repeat", type=int, default=7, help="rounds (each: both formatters once)")
    args = p.parse_args()
    if kernels.tracefmt is None:
        raise SystemExit("trace_format: the C formatter is not built here (or TELEOP_PURE_PYTHON is set)")
    res = run_virtual(load_scenario(ROOT / args.scenario), load_side_config(ROOT / "config/master.yaml", "master"),
                      load_side_config(ROOT / "config/slave.yaml", "slave"))
    rows = res.trace
    c_s, ref_s = [], []
    same = True
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        a = format_rows(rows)
        t1 = time.perf_counter()
        b = format_rows_reference(rows)
        t2 = time.perf_counter()
        c_s.append(t1 - t0)
        ref_s.append(t2 - t1)
        same = same and a == b
    out = {"scenario": args.scenario, "rows": int(rows.shape[0]), "columns": int(rows.shape[1]),
           "repeat": args.repeat, "bytes": len(a), "identical": same,
           "c_ms_median": round(1e3 * statistics.median(c_s), 2),
           "savetxt_ms_median": round(1e3 * statistics.median(ref_s), 2),
           "ns_per_number_c": round(1e9 * statistics.median(c_s) / rows.size, 1),
           "speedup_median": round(statistics.median(ref_s) / statistics.median(c_s), 2)}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
