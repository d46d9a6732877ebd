"""The merged trace of a run (both sides, one row per 1600 Hz tick) and its files.

``TRACE_COLUMNS`` is what ``trace.csv`` holds in both modes (README lists the units).
The virtual runner builds it directly; the realtime runner merges the two daemons'
own traces (``merge_traces``): each master row paired with the slave row nearest in
time, both daemons being on one host's monotonic clock, with ``t`` counted from the
moment the master's simulated operator started its script.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

TRACE_COLUMNS = ("t", "q_m1", "q_m2", "q_m3", "q_s1", "q_s2", "q_s3", "e_m1", "e_m2", "e_m3",
                 "e_s1", "e_s2", "e_s3", "tau_s1", "tau_s2", "tau_s3", "tau_h1", "tau_h2", "tau_h3",
                 "contact", "link_ok", "contact_mask")
FORMATS = ["%.6f"] + ["%.7g"] * 18 + ["%d", "%d", "%d"]


def write_trace(path: Path, trace: np.ndarray) -> None:
    with open(path, "w", newline="") as f:
        f.write(",".join(TRACE_COLUMNS) + "\n")
        np.savetxt(f, trace, fmt=FORMATS, delimiter=",")


def write_summary(path: Path, summary: dict) -> None:
    path.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, i] for i, name in enumerate(header)}


def merge_traces(master_csv: Path, slave_csv: Path) -> np.ndarray:
    m, s = read_csv(master_csv), read_csv(slave_csv)
    started = m["script_t"] >= 0.0
    if not started.any():
        raise RuntimeError("the master never started its script (the link never came up)")
    tm = m["t"][started]
    j = np.clip(np.searchsorted(s["t"], tm), 1, len(s["t"]) - 1)
    j = np.where(np.abs(s["t"][j - 1] - tm) < np.abs(s["t"][j] - tm), j - 1, j)
    cols = {
        "t": m["script_t"][started],
        **{f"q_m{i}": m[f"q_m{i}"][started] for i in (1, 2, 3)},
        **{f"q_s{i}": s[f"q_s{i}"][j] for i in (1, 2, 3)},
        **{f"e_m{i}": m[f"e_m{i}"][started] for i in (1, 2, 3)},
        **{f"e_s{i}": s[f"e_s{i}"][j] for i in (1, 2, 3)},
        **{f"tau_s{i}": s[f"tau_s{i}"][j] for i in (1, 2, 3)},
        **{f"tau_h{i}": m[f"tau_h{i}"][started] for i in (1, 2, 3)},
        "contact": s["contact"][j],
        "link_ok": m["link_ok"][started],
        "contact_mask": s["contact_mask"][j],
    }
    return np.column_stack([cols[c] for c in TRACE_COLUMNS])
