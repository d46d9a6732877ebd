"""The whole ``teleop-experiment`` command on paper.yaml, virtual, as a multiple of real time.

Times the command end to end (start-up, loop, summary, trace.csv, figures) with and without
figures, as users run it, and reads the loop's own time from its summary.  Each round also
runs the same command with ``TELEOP_PURE_PYTHON=1`` (the loop's modules from their source,
the C kernels off): the baseline, paired in the same minutes, since this machine's speed
drifts.  ``--baseline DIR`` adds a checkout of other code (another commit, its C kernels
built in place) to each round, run with this environment's Python and ``PYTHONPATH=DIR``.
A fixed pure-Python workload (``reference_ms``) says how fast the machine was.  Medians
over ``--runs`` rounds; JSON out.

    .venv/bin/python bench/experiment_speed.py --runs 5
    .venv/bin/pip install 'mypy>=1.10,<3'     # so that the in-place build below compiles with mypyc too
    git worktree add /tmp/base <commit> && (cd /tmp/base && /path/to/.venv/bin/python setup.py build_ext --inplace)
    .venv/bin/python bench/experiment_speed.py --runs 5 --baseline /tmp/base

(Without mypy in the environment the baseline builds its C kernels only and runs its loop
modules from source: its summary's ``loop_modules`` says so, and this script prints it.)
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from virtual_speed import reference_workload  # noqa: E402


def one(out: Path, figures: bool, code: str, scenario: str, baseline: Path | None) -> dict:
    """``code``: ``build`` (this checkout as built), ``source`` (TELEOP_PURE_PYTHON) or ``baseline``."""
    env = dict(os.environ)
    env.pop("TELEOP_PURE_PYTHON", None)
    if code == "source":
        env["TELEOP_PURE_PYTHON"] = "1"
    cwd = ROOT
    if code == "baseline":
        env["PYTHONPATH"] = str(baseline)
        cwd = baseline
    cmd = [sys.executable, "-m", "common.experiments.cli", "--scenario", str(ROOT / scenario), "--mode", "virtual",
           "--out", str(out), "--quiet"] + ([] if figures else ["--no-figures"])
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"experiment_speed: {' '.join(cmd)} exited {r.returncode}: {r.stderr[-500:]}")
    s = json.loads((out / "summary.json").read_text())
    return {"wall_s": wall, "loop_s": s["wall_s"], "duration_s": s["duration_s"],
            "modules": s.get("loop_modules", "(not recorded by that code)")}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=5, help="rounds (each: 4 commands)")
    p.add_argument("--scenario", default="config/scenarios/paper.yaml")
    p.add_argument("--baseline", type=Path, help="a checkout of other code to pair with (its kernels built in place)")
    args = p.parse_args()
    codes = ("build", "source") + (("baseline",) if args.baseline else ())
    cases = {(fig, code): [] for fig in (True, False) for code in codes}
    refs = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            refs.append(reference_workload())
            for (fig, code), rows in cases.items():
                rows.append(one(Path(tmp) / f"r{i}{fig}{code}", fig, code, args.scenario, args.baseline))
    out = {"scenario": args.scenario, "runs": args.runs, "reference_ms_median": round(statistics.median(refs), 2)}
    for (fig, code), rows in cases.items():
        d = rows[0]["duration_s"]
        walls, loops = [r["wall_s"] for r in rows], [r["loop_s"] for r in rows]
        out[f"{'figures' if fig else 'no_figures'}_{code}"] = {
            "loop_modules": rows[0]["modules"],
            "command_x_realtime_median": round(d / statistics.median(walls), 2),
            "command_x_realtime_min_max": [round(d / max(walls), 2), round(d / min(walls), 2)],
            "command_s_median": round(statistics.median(walls), 3),
            "loop_x_realtime_median": round(d / statistics.median(loops), 2),
            "outside_loop_s_median": round(statistics.median(w - lp for w, lp in zip(walls, loops)), 3)}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
