"""The benchmark scripts run, with every flag docs/performance.md names, and say what they measure.

Short runs (``--seconds 1`` and the like): this checks that each script works and writes the
JSON it documents, not the numbers, which are measured by hand on a quiet machine
(docs/performance.md) and never asserted in a test.  A script that rots (tick_cost.py once
packed a trace row of an old width) fails here, not on the next person who needs it.
"""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.bench  # out of `make test`: `make test-bench`

# script, arguments, keys its JSON must have
RUNS = [
    ("loop_timing.py", ["--record", "--seconds", "1"], ["bare", "daemons"]),
    ("loop_timing.py", ["--record", "--rate", "4000", "--seconds", "1", "--rt-priority", "0"], ["bare", "daemons"]),
    ("max_rate.py", ["--rates", "1600,3200", "--seconds", "1"], ["highest_rate_held_hz", "runs"]),
    ("tick_cost.py", [], ["parts"]),
    ("browser_tick.py", [], ["master_tick", "page_state"]),
    ("memory.py", ["--seconds", "2"], ["daemons"]),
    ("virtual_speed.py", ["1"], ["delay_0ms", "delay_500ms"]),
    ("timer_floor.py", ["--mode", "sleep", "--seconds", "1"], ["missed_pct", "abs_period_error_us"]),
    ("timer_floor.py", ["--mode", "timerfd", "--seconds", "1"], ["missed_pct", "abs_period_error_us"]),
    ("estimator_noise.py", [], ["finite_difference"]),
    ("interruptions.py", ["--seconds", "0.2"], ["cpus"]),
    ("sweep_throughput.py", ["1"], ["local", "dask"]),
    ("trace_format.py", ["--scenario", "tests/scenarios/contact_short.yaml", "--repeat", "2"],
     ["c_ms_median", "savetxt_ms_median", "identical"]),
    ("experiment_speed.py", ["--runs", "1", "--scenario", "tests/scenarios/contact_short.yaml"],
     ["figures_build", "no_figures_build", "figures_source", "no_figures_source"]),
    # this very checkout as the baseline: the pairing runs, whatever code it points at
    ("experiment_speed.py", ["--runs", "1", "--scenario", "tests/scenarios/contact_short.yaml", "--baseline", "."],
     ["figures_baseline", "no_figures_baseline"]),
]
RAN: list[tuple[str, list[str]]] = []


@pytest.mark.parametrize("script,args,keys", RUNS, ids=[f"{s} {' '.join(a)}" for s, a, _ in RUNS])
def test_a_benchmark_runs_and_writes_its_json(script, args, keys):
    r = subprocess.run([sys.executable, str(ROOT / "bench" / script)] + args, cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    missing = [k for k in keys if k not in out]
    assert not missing, f"{script}: no {missing} in {sorted(out)}"
    RAN.append((script, args))


def test_experiment_speed_says_which_modules_ran():
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "experiment_speed.py"), "--runs", "1", "--scenario",
                        "tests/scenarios/contact_short.yaml"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    assert out["no_figures_source"]["loop_modules"] == "source (TELEOP_PURE_PYTHON is set)"
    for case in ("figures_build", "no_figures_build", "figures_source", "no_figures_source"):
        c = out[case]
        assert c["command_x_realtime_median"] > 0 and c["loop_x_realtime_median"] >= c["command_x_realtime_median"]


def test_every_flag_the_performance_page_names_for_a_benchmark_is_run():
    if len(RAN) < len(RUNS):
        pytest.skip("run with the rest of this module: the record of runs is filled by the tests above")
    text = (ROOT / "docs" / "performance.md").read_text()
    named = set()
    for line in text.splitlines():
        for script in re.findall(r"bench/(\w+\.py)", line):
            named |= {(script, f) for f in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", line)}
    ran = {(s, a) for s, args in RAN for a in args if a.startswith("--")}
    missing = sorted(named - ran)
    assert not missing, f"flags docs/performance.md names that no test runs: {missing}"
