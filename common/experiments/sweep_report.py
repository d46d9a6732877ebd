"""What ``teleop-sweep`` writes: results.csv and results.json (one row per point, in grid
order), the heatmaps and report.md (docs/sweep.md)."""

from __future__ import annotations

import csv
import io
import json
import os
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


HEADER_TAIL = ["error", *METRICS, "wall_s"]


def _csv_line(cells: list[str]) -> bytes:
    buf = io.StringIO()
    csv.writer(buf).writerow(cells)
    return buf.getvalue().encode()


def _line(keys: list[str], p: dict, r: dict) -> bytes:
    return _csv_line([_cell(p[k]) for k in keys] + [r.get("error", "")] + [_cell(r.get(m)) for m in METRICS]
                     + [_cell(r.get("wall_s"))])


def _replace(path: Path, data: bytes) -> None:
    """``path`` holds ``data`` or what it held before, never a part (a Ctrl-C, a full disk)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_results(out: Path, keys: list[str], pts: list[dict], rows: list[dict]) -> None:
    """results.csv in grid order (it replaces the file the points were logged to as they
    finished) and results.json."""
    _replace(out / "results.csv", _csv_line(keys + HEADER_TAIL) + b"".join(_line(keys, p, r) for p, r in zip(pts, rows)))
    _replace(out / "results.json", json.dumps([{"point": p, **r} for p, r in zip(pts, rows)], indent=1).encode())


class ResultsLog:
    """results.csv while the sweep runs: a row appended as each point finishes (in the order
    they finish), each with one ``os.write`` of the whole line, so a Ctrl-C or a kill keeps
    every finished point and never half a row.  ``done``: rows already there (a resumed
    sweep), written first."""

    def __init__(self, out: Path, keys: list[str], done: list[tuple[dict, dict]]) -> None:
        self.keys = keys
        path = out / "results.csv"
        _replace(path, _csv_line(keys + HEADER_TAIL) + b"".join(_line(keys, p, r) for p, r in done))
        self.fd = os.open(path, os.O_WRONLY | os.O_APPEND)

    def add(self, p: dict, r: dict) -> None:
        os.write(self.fd, _line(self.keys, p, r))

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def _value(text: str):
    if text == "":
        return None
    try:
        return json.loads(text)
    except ValueError:
        return text


def read_done(out: Path, keys: list[str], pts: list[dict]) -> dict[int, dict]:
    """The points results.csv already holds (``--resume``), by their index in ``pts``;
    ConfigError when the file is not this grid's."""
    from ..settings.reader import ConfigError
    path = out / "results.csv"
    try:
        with open(path, newline="") as f:
            table = list(csv.reader(f))
    except OSError as exc:
        raise ConfigError(str(path), "(file)", f"cannot be read to resume: {exc.strerror or exc}") from None
    if not table or table[0] != keys + HEADER_TAIL:
        raise ConfigError(str(path), "header", "is not this grid's (keys " + ", ".join(keys) + "): resume with the "
                          "grid the sweep ran")
    index = {tuple(_cell(p[k]) for k in keys): i for i, p in enumerate(pts)}
    done: dict[int, dict] = {}
    for cells in table[1:]:
        if len(cells) != len(table[0]):
            continue  # (a row cut short: run again)
        i = index.get(tuple(cells[:len(keys)]))
        if i is None:
            continue  # a point this grid no longer has
        rest = cells[len(keys):]
        row = {"error": rest[0], **{m: _value(v) for m, v in zip(METRICS, rest[1:-1])}, "wall_s": _value(rest[-1])}
        done[i] = row
    return done


# the units of grid keys (by their last dotted part) and of the mapped metrics, for the labels
KEY_UNITS = {"delay_ms": "ms", "jitter_ms": "ms", "loss": "fraction lost", "duration_s": "s", "stiffness": "N/m",
             "damping": "N·s/m", "position": "rad", "startup_s": "s", "rate_hz": "Hz"}
MAPPED = {"energy_generated_j": "energy generated (most negative port observer) [J]",
          "peak_env_torque_nm": "peak environment torque on the slave [N·m]",
          "gap_after_contact_deg": "master-slave gap at rest after the last contact [deg]",
          "transparency_misfit": "transparency misfit in contact [1]"}


def key_label(key: str) -> str:
    unit = KEY_UNITS.get(key.split(".")[-1])
    return f"{key} [{unit}]" if unit else key


def heatmaps(out: Path, keys: list[str], pts: list[dict], rows: list[dict]) -> list[str]:
    """Per metric, a map over the first two numeric grid keys, one panel per combination of
    the others (for example delay x wall stiffness, per scheme), on one colour scale for all
    the metric's panels (so that schemes compare by colour), axes with units, and a cell the
    metric has no value for (a run that does not end at rest has no gap) marked n/a."""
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
    xs = sorted({p[x] for p in pts})
    ys = sorted({p[y] for p in pts}) if y else [None]
    for metric, title in MAPPED.items():
        grids = []
        for g in groups:
            grid = np.full((len(ys), len(xs)), np.nan)
            for p, r in zip(pts, rows):
                if tuple(_cell(p[k]) for k in others) == g and r.get(metric) is not None:
                    grid[ys.index(p[y]) if y else 0, xs.index(p[x])] = r[metric]
            grids.append(grid)
        finite = np.concatenate([gr[np.isfinite(gr)] for gr in grids])
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        if hi == lo:  # one value everywhere: a scale around it
            lo, hi = lo - 0.5 * (abs(lo) or 1.0), hi + 0.5 * (abs(hi) or 1.0)
        norm = matplotlib.colors.Normalize(lo, hi)
        cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.88")
        fig, axes = plt.subplots(1, len(groups), figsize=(4.2 * len(groups) + 1.2, 3.9), squeeze=False,
                                 layout="constrained")
        im = None
        for ax, g, grid in zip(axes[0], groups, grids):
            im = ax.imshow(np.ma.masked_invalid(grid), origin="lower", aspect="auto", cmap=cmap, norm=norm)
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys] if y else [""])
            ax.set_xlabel(key_label(x))
            if y:
                ax.set_ylabel(key_label(y))
            ax.set_title(", ".join(f"{k}={v}" for k, v in zip(others, g)) or title, fontsize=9)
            for (iy, ix), v in np.ndenumerate(grid):
                if np.isnan(v):
                    ax.text(ix, iy, "n/a", ha="center", va="center", color="0.35", fontsize=7)
                else:  # dark text on the light end of the map, light on the dark end
                    r_, g_, b_, _ = cmap(norm(v))
                    dark = 0.299 * r_ + 0.587 * g_ + 0.114 * b_ > 0.5
                    ax.text(ix, iy, f"{v:.3g}", ha="center", va="center", color="black" if dark else "white",
                            fontsize=7)
        assert im is not None  # (a grid has at least one panel)
        fig.colorbar(im, ax=list(axes[0]), label=title.rsplit(" [", 1)[-1].rstrip("]"))
        fig.suptitle(title + ("" if finite.size else ": no point has a value (n/a)"))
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
