"""Figures of merit computed from a trace (Section 5 and 5.1 of the paper)."""

from __future__ import annotations

import math

import numpy as np

JOINTS = (0, 1, 2)


def intervals(mask: np.ndarray, t: np.ndarray, merge_gap_s: float = 0.0) -> list[tuple[float, float]]:
    """[start, end) times of the runs where ``mask`` is true; runs closer than merge_gap_s are joined."""
    m = np.asarray(mask, bool)
    if not m.any():
        return []
    d = np.diff(np.concatenate(([0], m.view(np.int8), [0])))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    out: list[list[float]] = []
    for s, e in zip(starts, ends):
        ts = float(t[s])
        te = float(t[e - 1]) + dt
        if out and ts - out[-1][1] <= merge_gap_s:
            out[-1][1] = te
        else:
            out.append([ts, te])
    return [(a, b) for a, b in out]


def threshold_episodes(t: np.ndarray, e: np.ndarray, eps: float, merge_gap_s: float) -> list[dict]:
    """Episodes where |e| >= eps, with t_e: time from passing the threshold to falling back under it."""
    eps_ = intervals(np.abs(e) >= eps, t, merge_gap_s)
    return [{"start_s": round(a, 6), "end_s": round(b, 6), "t_e_s": round(b - a, 6),
             "peak_error_deg": round(float(np.degrees(np.max(np.abs(e[(t >= a) & (t < b)])))), 4)}
            for a, b in eps_]


def _stats(x: np.ndarray) -> dict:
    if x.size == 0:
        return {"samples": 0, "rms_deg": None, "max_abs_deg": None}
    return {"samples": int(x.size),
            "rms_deg": round(float(np.degrees(np.sqrt(np.mean(x * x)))), 4),
            "max_abs_deg": round(float(np.degrees(np.max(np.abs(x)))), 4)}


def summarize(t: np.ndarray, e_m: np.ndarray, tau_h: np.ndarray, contact: np.ndarray,
              thresholds: tuple[float, float, float], back_delay_s: float,
              startup_s: float, merge_gap_s: float = 0.25) -> dict:
    """Tracking errors per joint in free motion and in contact, t_e episodes, and tau_h facts.

    e_m at the master lags the slave by the slave->master delay, so free/contact
    is classified by the slave's contact state ``back_delay_s`` earlier.
    """
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    shift = int(round(back_delay_s / dt))
    c = np.asarray(contact, bool)
    c_at_slave = np.concatenate((np.zeros(shift, bool), c[: len(c) - shift])) if shift else c
    # "free" keeps a guard band around each contact: the slave bounces off a
    # surface for a few ms while the error it carries is still that of contact
    near = c_at_slave.copy()
    for a, b in intervals(c_at_slave, t, merge_gap_s):
        near[(t >= a - merge_gap_s) & (t < b + merge_gap_s)] = True
    after = t >= startup_s
    out: dict = {"joints": {}, "contacts": [
        {"start_s": round(a, 6), "end_s": round(b, 6)} for a, b in intervals(c, t, merge_gap_s)]}
    for j in JOINTS:
        ej = e_m[:, j]
        free = after & ~near
        touch = after & c_at_slave
        out["joints"][f"joint{j + 1}"] = {
            "threshold_deg": round(math.degrees(thresholds[j]), 4),
            "free": _stats(ej[free]),
            "contact": _stats(ej[touch]),
            "episodes": threshold_episodes(t, ej, thresholds[j], merge_gap_s),
            "tau_h_nonzero_ticks": int(np.count_nonzero(tau_h[:, j])),
            "tau_h_free_nonzero_ticks": int(np.count_nonzero(tau_h[free, j])),
            "tau_h_max_abs_nm": round(float(np.max(np.abs(tau_h[:, j]))) if len(t) else 0.0, 6),
        }
    return out
