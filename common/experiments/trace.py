"""The merged trace of a run (both sides, one row per 1600 Hz tick) and its files.

``TRACE_COLUMNS`` is what ``trace.csv`` holds in both modes (README lists the units).
The virtual runner builds it directly; the realtime runner merges the two daemons'
own traces (``merge_traces``): each master row paired with the slave row nearest in
time, both daemons being on one host's monotonic clock, with ``t`` counted from the
moment the master's simulated operator started its script.
"""

from __future__ import annotations

import io
import json
import logging
from pathlib import Path

import numpy as np

from ..model import kernels

TRACE_COLUMNS = ("t", "q_m1", "q_m2", "q_m3", "q_s1", "q_s2", "q_s3", "e_m1", "e_m2", "e_m3",
                 "e_s1", "e_s2", "e_s3", "tau_s1", "tau_s2", "tau_s3", "tau_h1", "tau_h2", "tau_h3",
                 "contact", "link_ok", "contact_mask", "energy_m", "energy_s", "tau_env1", "tau_env2", "tau_env3",
                 "tau_op1", "tau_op2", "tau_op3", "felt_op1", "felt_op2", "felt_op3", "op_state", "op_clock")
OPERATOR_COLUMNS = TRACE_COLUMNS[-8:]
"""What the simulated operator did, from the master's device (docs/operator.md): the hand's torque
on the master (N*m), the interaction it feels now (N*m; it perceives it reaction_s later), its
state (0 push, 1 hold, 2 withdrawn, 3 scripted) and where in its script it is (s)."""
EXTRA_COLUMNS = ("qd_m1", "qd_m2", "qd_m3", "qd_s1", "qd_s2", "qd_s3", "mode_m", "mode_s", "link_s", "faults_s")
"""A virtual run's extra rows (``RunResult.extra``, for its MCAP): the estimated velocities, the
cores' modes, the slave's link and its faults."""
log = logging.getLogger("teleop.trace")
COL = {name: i for i, name in enumerate(TRACE_COLUMNS)}  # a column's index by name


def joint_cols(prefix: str) -> slice:
    """The columns ``prefix1`` .. ``prefix3`` (one per joint, side by side in TRACE_COLUMNS):
    ``trace[:, joint_cols("e_m")]`` is a view of a trace's three, not a copy."""
    first = COL[f"{prefix}1"]
    if TRACE_COLUMNS[first:first + 3] != (f"{prefix}1", f"{prefix}2", f"{prefix}3"):
        raise KeyError(f"{prefix}1..3 are not side by side in TRACE_COLUMNS")
    return slice(first, first + 3)


CSV_HEADER = (",".join(TRACE_COLUMNS) + "\n").encode()  # trace.csv's first line
# each column's format by name (the rest "%.7g"): the clocks to the microsecond, the flags and
# the contact mask as integers, the energies (sums over a run) to nine digits
_FORMAT_OF = {"t": "%.6f", "op_clock": "%.6f", "contact": "%d", "link_ok": "%d", "contact_mask": "%d",
              "energy_m": "%.9g", "energy_s": "%.9g"}
FORMATS = [_FORMAT_OF.get(name, "%.7g") for name in TRACE_COLUMNS]


def format_rows(rows: np.ndarray, formats=FORMATS) -> bytes:
    """``rows`` (float64, one column per format) as CSV lines, the bytes ``np.savetxt`` writes
    with these formats: by the C kernel (``common/model/_tracefmt.c``, ten times faster)
    where it is built, else by ``np.savetxt`` itself (``format_rows_reference``)."""
    if kernels.tracefmt is None:
        return format_rows_reference(rows, formats)
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] != len(formats):
        raise ValueError(f"format_rows: rows of shape {rows.shape} for {len(formats)} formats")
    return kernels.tracefmt.format_rows(rows, formats)


def format_rows_reference(rows: np.ndarray, formats=FORMATS) -> bytes:
    buf = io.StringIO()
    np.savetxt(buf, rows, fmt=formats, delimiter=",")
    return buf.getvalue().encode()


def write_trace(path: Path, trace: np.ndarray) -> None:
    with open(path, "wb") as f:
        f.write(CSV_HEADER)
        f.write(format_rows(trace))


def write_summary(path: Path, summary: dict) -> None:
    path.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """A trace CSV by column.  A last line cut short (a writer killed mid-write, a machine that
    lost power) is left out with a warning; anything else malformed is an error."""
    with open(path) as f:
        lines = f.read().splitlines()
    if not lines:
        raise ValueError(f"{path}: empty (no header)")
    header = lines[0].strip().split(",")
    if len(lines) > 1 and len(lines[-1].split(",")) != len(header):
        log.warning("%s: its last line is incomplete (a write cut short); read without it", path)
        lines.pop()
    try:
        data = np.loadtxt(lines[1:], delimiter=",", ndmin=2) if len(lines) > 1 else np.zeros((0, len(header)))
    except ValueError as exc:  # numpy's message counts rows from the first data line
        raise ValueError(f"{path}: {exc}") from None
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
        "energy_m": m["energy_m"][started],
        "energy_s": s["energy_s"][j],
        **{f"tau_env{i}": s[f"tau_env{i}"][j] for i in (1, 2, 3)},
        **{c: m[c][started] for c in OPERATOR_COLUMNS},
    }
    return np.column_stack([cols[c] for c in TRACE_COLUMNS])


def _scene(obstacles) -> list[dict] | None:
    from ..hal.sim.environment import describe
    from ..runtime.mcap_trace import scene_entities
    return scene_entities(describe(obstacles)) if obstacles else None


def write_mcap(path: Path, trace: np.ndarray, extra: np.ndarray, thresholds, metadata: dict, obstacles=()) -> int:
    """A merged run (virtual mode) as MCAP: both devices' JointState and SideStatus per tick,
    the obstacles on /scene."""
    from ..runtime.mcap_trace import McapSink
    with open(path, "wb") as f:
        sink = McapSink(f, ("master", "slave"), metadata=metadata, scene=_scene(obstacles))
        x_col = {name: i for i, name in enumerate(EXTRA_COLUMNS)}
        qd_m, qd_s = slice(x_col["qd_m1"], x_col["qd_m3"] + 1), slice(x_col["qd_s1"], x_col["qd_s3"] + 1)
        mode_m, mode_s, link_s, faults_s = x_col["mode_m"], x_col["mode_s"], x_col["link_s"], x_col["faults_s"]
        t_, link_ok, mask = COL["t"], COL["link_ok"], COL["contact_mask"]
        q_m, q_s, tau_h, tau_s, e_m, e_s = (joint_cols(p) for p in ("q_m", "q_s", "tau_h", "tau_s", "e_m", "e_s"))
        for r, x in zip(trace, extra):
            t = float(r[t_])
            sink.add("master", t, r[q_m], x[qd_m], r[tau_h], r[e_m], thresholds, int(x[mode_m]), r[link_ok] > 0.5,
                     0, 0)
            sink.add("slave", t, r[q_s], x[qd_s], r[tau_s], r[e_s], (0.0, 0.0, 0.0), int(x[mode_s]), x[link_s] > 0.5,
                     int(x[faults_s]), int(r[mask]))
        sink.close()
        return sink.messages


def mcap_from_daemons(path: Path, master_csv: Path, slave_csv: Path, thresholds, metadata: dict,
                      obstacles=()) -> int:
    """The two daemons' CSV traces (realtime mode) as one MCAP, on their one clock (both
    daemons ran on this host's CLOCK_MONOTONIC): the rows of both in time order, so that
    every topic, /tf (which both write) included, goes forward in time."""
    from ..runtime.mcap_trace import McapSink, add_side_row
    sides = []
    for role, csv in (("master", master_csv), ("slave", slave_csv)):
        cols = read_csv(csv)
        names = tuple(cols)
        sides.append((role, names, np.column_stack([cols[c] for c in names]),
                      thresholds if role == "master" else (0.0, 0.0, 0.0)))
    times = np.concatenate([d[:, names.index("t")] for _, names, d, _ in sides])
    which = np.concatenate([np.full(len(d), k) for k, (_, _, d, _) in enumerate(sides)])
    at = np.concatenate([np.arange(len(d)) for _, _, d, _ in sides])
    with open(path, "wb") as f:
        sink = McapSink(f, ("master", "slave"), metadata=metadata, scene=_scene(obstacles))
        for i in np.argsort(times, kind="stable"):
            role, names, data, thr = sides[which[i]]
            add_side_row(sink, role, names, tuple(data[at[i]]), thr)
        sink.close()
        return sink.messages
