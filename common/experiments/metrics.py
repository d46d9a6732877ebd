"""Figures of merit computed from a trace (Section 5 and 5.1 of the paper)."""

from __future__ import annotations

import math

import numpy as np

from ..model.rows import gravity3_array, tip_positions
from .trace import COL, joint_cols
from .energy_audit import device_energy

JOINTS = (0, 1, 2)


def _rows(values: list[float]) -> np.ndarray:
    """A model function's values at every row (``common.model.rows``: the model's own scalar
    function in one compiled loop), as an (n, 3) array."""
    return np.array(values, dtype=float).reshape(-1, 3)


def _window(t: np.ndarray, a: float, b: float, ordered: bool) -> slice | np.ndarray:
    """The rows with a <= t < b: a slice where t is in order (a virtual run's always is:
    two binary searches, where a mask compares every row), else the mask."""
    if ordered:
        return slice(int(np.searchsorted(t, a, "left")), int(np.searchsorted(t, b, "left")))
    return (t >= a) & (t < b)


def _in_order(t: np.ndarray) -> bool:
    return t.size < 2 or bool((t[1:] >= t[:-1]).all())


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


def threshold_episodes(t: np.ndarray, e: np.ndarray, eps: float, merge_gap_s: float,
                       ordered: bool | None = None) -> list[dict]:
    """Episodes where |e| >= eps, with t_e: time from passing the threshold to falling back under it."""
    ordered = _in_order(t) if ordered is None else ordered
    eps_ = intervals(np.abs(e) >= eps, t, merge_gap_s)
    return [{"start_s": round(a, 6), "end_s": round(b, 6), "t_e_s": round(b - a, 6),
             "peak_error_deg": round(float(np.degrees(np.max(np.abs(e[_window(t, a, b, ordered)])))), 4)}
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
    ordered = _in_order(t)
    for a, b in intervals(c_at_slave, t, merge_gap_s):
        near[_window(t, a - merge_gap_s, b + merge_gap_s, ordered)] = True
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
            "episodes": threshold_episodes(t, ej, thresholds[j], merge_gap_s, ordered),
            "tau_h_nonzero_ticks": int(np.count_nonzero(tau_h[:, j])),
            "tau_h_free_nonzero_ticks": int(np.count_nonzero(tau_h[free, j])),
            "tau_h_max_abs_nm": round(float(np.max(np.abs(tau_h[:, j]))) if len(t) else 0.0, 6),
        }
    return out


def contact_quality(trace: np.ndarray, obstacles, torque_limit: float = 0.35) -> dict:
    """How a contact went, from the merged trace (TRACE_COLUMNS) and the scenario's obstacles.

    ``peak_force_n`` and ``max_penetration_mm``: from the slave's true angles and the
    surfaces' geometry (a sponge's spring force k * depth; a joint wall's in N*m);
    ``chatter``: the tick-to-tick change of the slave's and the master's torque while in
    contact (rms and max, N*m); ``saturated_fraction``: of the contact ticks, those with a
    slave torque at its limit (a limit cycle spends its time there); ``contact_s`` in all.
    """

    t, qs = trace[:, COL["t"]], trace[:, joint_cols("q_s")]
    contact = trace[:, COL["contact"]] > 0.5
    out: dict = {"contact_s": round(float(contact.sum() * (t[1] - t[0])) if len(t) > 1 else 0.0, 4)}
    depth_max, force_max = 0.0, 0.0
    # a surface is penetrated only while the slave touches something: the tips are computed at
    # the contact ticks and their neighbours (the mask is that of the tick's last physics step)
    near = contact.copy()
    near[1:] |= contact[:-1]
    near[:-1] |= contact[1:]
    sponges = [ob for ob in obstacles if hasattr(ob, "normal")]
    tips = _rows(tip_positions(*qs[near].T.tolist())) if sponges and near.any() else None
    for ob in sponges:
        if tips is not None:
            depth = -((tips - np.asarray(ob.point)) @ np.asarray(ob.normal))
            d = float(max(0.0, depth.max()))
            depth_max = max(depth_max, d)
            force_max = max(force_max, ob.stiffness * d)
    out["max_penetration_mm"] = round(depth_max * 1e3, 3)
    out["peak_force_n"] = round(force_max, 3)
    if contact.sum() > 1:
        both = contact[1:] & contact[:-1]
        for name, cols in (("slave", joint_cols("tau_s")), ("master", joint_cols("tau_h"))):
            x = trace[:, cols]
            d = np.abs(x[1:][both] - x[:-1][both])  # (np.diff's values, at the contact rows only)
            out[f"chatter_{name}_nm"] = {"rms": round(float(np.sqrt((d ** 2).mean())), 5) if d.size else 0.0,
                                         "max": round(float(d.max()), 5) if d.size else 0.0}
        # (the contact rows only)
        sat = (np.abs(trace[contact, joint_cols("tau_s")]) >= torque_limit - 1e-6).any(axis=1)
        out["saturated_fraction"] = round(float(sat.mean()), 4)
    return out


def scheme_metrics(trace: np.ndarray, k, back_delay_s: float, startup_s: float) -> dict:
    """What the schemes are compared on (docs/schemes.md), from the merged trace.

    ``position_error_rad``: |theta_m - theta_s| (true angles) rms per joint, free and in
    contact; ``transparency``: in contact, what the operator feels (tau_h beyond the
    gravity compensation N̂(theta_m)) against what the environment exerts on the slave
    (tau_env) a delay earlier: the relative rms misfit (0 is transparent, 1 feels nothing)
    and the gain feel/env; ``peak_env_torque_nm``; ``energy_generated_j``: the most
    negative value of each port's observer (0 when it never went negative);
    ``drift_after_contact_rad``: |theta_m - theta_s| per joint over the last second, when
    the run ends at rest after its last contact; ``audit``: ``energy_audit.device_energy``.
    """
    def cols(prefix):
        return trace[:, joint_cols(prefix)]
    t = trace[:, COL["t"]]
    qm, qs, tau_h, env = cols("q_m"), cols("q_s"), cols("tau_h"), cols("tau_env")
    energy_m, energy_s = trace[:, COL["energy_m"]], trace[:, COL["energy_s"]]
    contact = trace[:, COL["contact"]] > 0.5
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    after = t >= startup_s
    gap = qm - qs
    out: dict = {"position_error_rad": {}}
    for j in JOINTS:
        free, touch = gap[after & ~contact, j], gap[after & contact, j]
        out["position_error_rad"][f"joint{j + 1}"] = {
            "free_rms": round(float(np.sqrt((free ** 2).mean())), 6) if free.size else None,
            "contact_rms": round(float(np.sqrt((touch ** 2).mean())), 6) if touch.size else None}
    shift = int(round(back_delay_s / dt))
    env_then = np.concatenate((np.zeros((shift, 3)), env[: len(env) - shift])) if shift else env
    c_then = np.concatenate((np.zeros(shift, bool), contact[: len(contact) - shift])) if shift else contact
    sel = c_then & after
    if sel.sum() > 10:
        # what the operator feels: tau_h beyond N̂(θm), the model's one definition, at the rows used
        g = gravity3_array(tuple(k), qm[sel])
        e, f = env_then[sel], tau_h[sel] - g
        norm = float(np.sqrt((e ** 2).sum(axis=1).mean()))
        misfit = float(np.sqrt(((f - e) ** 2).sum(axis=1).mean()))
        gain = float((f * e).sum() / (e * e).sum()) if (e * e).sum() > 0 else None
        out["transparency"] = {"misfit": round(misfit / norm, 4) if norm > 0 else None,
                               "gain": round(gain, 4) if gain is not None else None}
    else:
        out["transparency"] = {"misfit": None, "gain": None}
    out["peak_env_torque_nm"] = round(float(np.abs(env).max()), 5) if len(env) else 0.0
    out["energy_generated_j"] = {"master_port": round(float(min(0.0, energy_m.min())), 6),
                                 "slave_port": round(float(min(0.0, energy_s.min())), 6)}
    out["energy_final_j"] = {"master_port": round(float(energy_m[-1]), 6), "slave_port": round(float(energy_s[-1]), 6)}
    # what the controllers and the channel put into the devices, from the trace alone (energy_audit)
    out["audit"] = {key: (round(v, 7) if isinstance(v, float) else v) for key, v in device_energy(trace, k).items()}
    ends = np.flatnonzero(contact)
    if ends.size and t[-1] - t[ends[-1]] > 2.0:
        tail = t >= t[-1] - 1.0
        out["drift_after_contact_rad"] = [round(float(np.abs(gap[tail, j]).mean()), 6) for j in JOINTS]
    else:
        out["drift_after_contact_rad"] = None
    return out
