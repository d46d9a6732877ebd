"""What ``teleop-sweep`` writes: results.csv and results.json (one row per point, in grid
order), the heatmaps and report.md (docs/sweep.md)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

METRICS = ("energy_generated_j", "energy_final_master_j", "energy_final_slave_j", "gap_after_contact_deg",
           "free_error_deg_j1", "free_error_deg_j2", "free_error_deg_j3", "contact_error_deg_j1",
           "contact_error_deg_j2", "contact_error_deg_j3", "peak_env_torque_nm", "transparency_misfit",
           "transparency_gain", "chatter_slave_rms_nm", "peak_force_n", "max_penetration_mm", "contacts",
           "t_e_max_s", "faults", "energy_into_devices_j", "master_jumps")


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def write_results(out: Path, keys: list[str], pts: list[dict], rows: list[dict]) -> None:
    header = keys + ["error"] + list(METRICS) + ["wall_s"]
    with open(out / "results.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for p, r in zip(pts, rows):
            w.writerow([_cell(p[k]) for k in keys] + [r.get("error", "")] + [_cell(r.get(m)) for m in METRICS]
                       + [_cell(r.get("wall_s"))])
    (out / "results.json").write_text(json.dumps([{"point": p, **r} for p, r in zip(pts, rows)], indent=1))


def heatmaps(out: Path, keys: list[str], pts: list[dict], rows: list[dict]) -> list[str]:
    """Per metric, a map over the first two numeric grid keys, one panel per combination of
    the others (for example delay x wall stiffness, per scheme)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    numeric = [k for k in keys if all(isinstance(p[k], (int, float)) and not isinstance(p[k], bool) for p in pts)]
    if not numeric:
        return []
    x = numeric[0]
    y = numeric[1] if len(numeric) > 1 else None
    others = [k for k in keys if k not in (x, y)]
    groups = sorted({tuple(_cell(p[k]) for k in others) for p in pts})
    files = []
    for metric in ("energy_generated_j", "peak_env_torque_nm", "gap_after_contact_deg", "transparency_misfit"):
        fig, axes = plt.subplots(1, len(groups), figsize=(4.5 * len(groups), 3.8), squeeze=False)
        xs = sorted({p[x] for p in pts})
        ys = sorted({p[y] for p in pts}) if y else [None]
        for ax, g in zip(axes[0], groups):
            grid = np.full((len(ys), len(xs)), np.nan)
            for p, r in zip(pts, rows):
                if tuple(_cell(p[k]) for k in others) == g and r.get(metric) is not None:
                    grid[ys.index(p[y]) if y else 0, xs.index(p[x])] = r[metric]
            im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys] if y else [""])
            ax.set_xlabel(x)
            if y:
                ax.set_ylabel(y)
            ax.set_title(", ".join(f"{k}={v}" for k, v in zip(others, g)) or metric, fontsize=9)
            for (iy, ix), v in np.ndenumerate(grid):
                if not np.isnan(v):
                    ax.text(ix, iy, f"{v:.3g}", ha="center", va="center", color="w", fontsize=7)
            fig.colorbar(im, ax=ax)
        fig.suptitle(metric)
        fig.tight_layout()
        name = f"heatmap_{metric}.png"
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        files.append(name)
    return files


def write_report(out: Path, grid: dict, keys, pts, rows, figures, backend: str, wall: float, workers) -> None:
    failed = [(p, r["error"]) for p, r in zip(pts, rows) if r.get("error")]
    shape = " x ".join(f"{k} [{len(grid['grid'][k])}]" for k in keys)
    lines = ["# Sweep", "", f"Grid `{grid['path']}` on `{grid['base']}`"
             + (f", {grid['duration_s']:g} s a run" if grid["duration_s"] else "") + f": {len(pts)} points "
             f"({shape}), backend `{backend}`, {workers} workers: "
             f"{wall:.1f} s, {60.0 * len(pts) / wall:.1f} points per minute.", "",
             f"Failed: {len(failed)}." if failed else "Every point ran.", ""]
    for p, e in failed:
        lines.append(f"- {json.dumps(p)}: {e}")
    lines += ["", "| " + " | ".join(keys + ["energy generated (J)", "gap (deg)", "peak env torque", "misfit",
                                          "faults"]) + " |", "|" + " --- |" * (len(keys) + 5)]
    for p, r in zip(pts, rows):
        lines.append("| " + " | ".join([_cell(p[k]) for k in keys] + [_cell(r.get(m)) for m in (
            "energy_generated_j", "gap_after_contact_deg", "peak_env_torque_nm", "transparency_misfit", "faults")])
            + " |")
    lines += [""] + [f"![{f}]({f})" for f in figures]
    (out / "report.md").write_text("\n".join(lines) + "\n")
