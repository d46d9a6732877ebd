"""``teleop-plot DIR | RUN.mcap [--out DIR]``: draw joint1.png .. joint3.png in the layout of
the paper's Figs 6-11, from DIR/trace.csv (into DIR) or from an MCAP recording (into the
directory of the file, or --out DIR).

Top: master and slave positions; middle: the master-side error e_m with the
+-epsilon band; bottom: tau_s and tau_h.  Shaded: the slave touches an obstacle that pushes
that joint (``contact_intervals``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from .metrics import intervals
from .trace import read_csv
from ..runtime.interrupts import quits_cleanly


load_trace = read_csv  # one reader of trace files (a last line cut short is left out, with a warning)


def load_mcap(path: Path, progress=None) -> tuple[dict[str, np.ndarray], dict]:
    """The trace columns the figures use, from an MCAP of this project (master and slave
    topics: the master's ticks, each paired with the slave message nearest in time).
    ``progress``: as ``mcap_trace.read_trace``'s."""
    from ..runtime.mcap_trace import read_trace
    from mcap.reader import make_reader
    d = read_trace(path, progress)
    if "master" not in d or "slave" not in d:
        raise ValueError(f"{path}: needs both /master/* and /slave/* topics (a run of teleop-experiment)")
    m, s = d["master"], d["slave"]
    j = np.clip(np.searchsorted(s["js_t"], m["js_t"]), 0, len(s["js_t"]) - 1)
    tr = {"t": m["js_t"] - m["js_t"][0]}
    for i in range(3):
        tr[f"q_m{i + 1}"], tr[f"q_s{i + 1}"] = m["q"][:, i], s["q"][j, i]
        tr[f"e_m{i + 1}"], tr[f"tau_h{i + 1}"], tr[f"tau_s{i + 1}"] = m["error"][:, i], m["effort"][:, i], s["effort"][j, i]
    tr["contact"] = (s["contact_mask"][j] > 0).astype(float)
    summary: dict = {}
    with open(path, "rb") as f:
        for md in make_reader(f).iter_metadata():
            if md.name == "summary":
                summary = {k: json.loads(v) if v[:1] in "[{0123456789-tfn\"" else v for k, v in md.metadata.items()}
    return tr, summary


# samples per line after decimation: two per pixel column of the 1100-pixel-wide figures
ENVELOPE_POINTS = 2400


def envelope(t: np.ndarray, y: np.ndarray, points: int = ENVELOPE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` cut to about ``points`` samples that keep, in each of ``points / 2`` equal
    runs of samples, the lowest and the highest in time order: every extreme and every
    spike stays in the figure, at a fraction of the drawing time (a 45 s run has 72 000
    samples a line, some thirty times more than the figure has pixel columns)."""
    n = len(y)
    k = -(-n // max(points // 2, 1))  # samples per run
    if k <= 2:
        return t, y
    m = n // k * k
    runs = y[:m].reshape(-1, k)
    lo = runs.argmin(axis=1)
    hi = runs.argmax(axis=1)
    base = np.arange(0, m, k)
    idx = np.sort(np.concatenate((base + np.minimum(lo, hi), base + np.maximum(lo, hi))))
    if m < n:
        idx = np.concatenate((idx, [m + int(np.argmin(y[m:])), m + int(np.argmax(y[m:]))]))
        idx.sort()
    idx = np.concatenate(([0], idx, [n - 1]))  # the first and last samples: the lines span the run
    return t[idx], y[idx]


def figure_header(scenario: str, delay_ms_each_way: float, eps_rad, duration_s: float | None = None) -> dict:
    """What the figures take from a run's summary (its name, delay, thresholds and planned
    duration), as the summary has it (``metrics.summarize``): for a writer that draws before
    the summary exists."""
    head = {"scenario": scenario, "delay_ms_each_way": delay_ms_each_way,
            "joints": {f"joint{j + 1}": {"threshold_deg": round(math.degrees(eps_rad[j]), 4)} for j in range(3)}}
    if duration_s is not None:
        head["duration_s"] = duration_s
    return head


def cut_short_note(summary: dict, t: np.ndarray) -> str | None:
    """The words a cut-short run's figures carry: its summary says ``interrupted``, or its
    trace ends before the planned duration (a writer that drew before the summary existed)."""
    planned = summary.get("planned_duration_s", summary.get("duration_s"))
    reached = float(t[-1]) if len(t) else 0.0
    if summary.get("interrupted") or (planned is not None and reached < float(planned) - 0.05):
        return (f"INTERRUPTED at t = {reached:.1f} s" + (f" of {float(planned):g} s" if planned is not None else "")
                + ": the run was cut short")
    return None


def figure_labels(summary: dict, name: str = "", thresholds_deg: tuple[float, float, float] | None = None,
                  title: str = "") -> tuple[tuple[float, float, float], str]:
    """The thresholds (deg) and the title of a run's figures, from its summary (or
    ``figure_header``) unless given; ``name`` stands in for a missing scenario."""
    if thresholds_deg is None:
        joints = summary.get("joints", {})
        thresholds_deg = tuple(joints.get(f"joint{j}", {}).get("threshold_deg", d)
                               for j, d in zip((1, 2, 3), (3.0, 7.0, 7.0)))  # type: ignore[assignment]
    if not title:
        delay = summary.get("delay_ms_each_way")
        title = f"{summary.get('scenario', name)}" + (f", delay {delay:g} ms each way" if delay is not None else "")
    return thresholds_deg, title  # type: ignore[return-value]


def plot_dir(out: Path, thresholds_deg: tuple[float, float, float] | None = None, title: str = "",
             source: Path | None = None, progress=None) -> list[Path]:
    """Draw joint1.png..joint3.png into ``out``, from ``source`` (an MCAP) or ``out/trace.csv``
    (with ``out/summary.json`` for the thresholds and the title, unless given)."""
    if source is not None and source.suffix == ".mcap":
        tr, summary = load_mcap(source, progress)
    else:
        tr = load_trace(out / "trace.csv")
        summary_path = out / "summary.json"
        summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    eps, title = figure_labels(summary, out.name, thresholds_deg, title)
    contact = contact_intervals(tr)
    note = cut_short_note(summary, tr["t"])
    return [draw_joint(out / f"joint{j}.png", j, tr, contact, eps[j - 1], title, note) for j in (1, 2, 3)]


ONSET_TICKS = 80  # 50 ms at 1600 Hz: what a contact adds to the torque as it begins


def obstacle_joints(tr: dict[str, np.ndarray], share: float = 0.5) -> dict[int, int]:
    """Bit i of contact_mask (obstacle i) -> the joints it pushes, as a bit set (joint j: bit
    j - 1), from the trace itself: at each onset of obstacle i (its bit set while the others
    stay as they were), how much |tau_env_j| grows over the next ``ONSET_TICKS`` ticks beyond
    the trend it had over as many ticks before; the
    obstacle is joint j's where that, summed over its onsets, is at least ``share`` of its
    largest.  Onsets, not whole contacts: while several obstacles are touched, the others'
    torque changes too.  A joint wall pushes its joint only; a sponge pushes through J^T f,
    mostly on the joint that moves the tip along its normal (the side sponge joint 1, a shelf
    joint 2)."""
    mask = tr["contact_mask"].astype(np.int64)
    env = np.abs(np.column_stack([tr[f"tau_env{j}"] for j in (1, 2, 3)]))
    n, w = len(mask), ONSET_TICKS
    out = {}
    for bit in range(int(mask.max()).bit_length() if n else 0):
        on = (mask >> bit) & 1
        added = np.zeros(3)
        for k in (np.flatnonzero(np.diff(on) == 1) + 1).tolist():
            stop, start = min(n, k + w), max(0, k - 1 - w)
            others = mask[start:stop] & ~(1 << bit)
            if (others != others[-1]).any():
                continue  # another obstacle began or ended meanwhile: not this one's alone
            # what the others were doing goes on: their torque's trend before the onset, extended
            slope = (env[k - 1] - env[start]) / (k - 1 - start) if k - 1 > start else np.zeros(3)
            steps = np.arange(1, stop - k + 1)[:, None]
            added += (env[k:stop] - env[k - 1] - slope * steps).max(axis=0)
        top = float(added.max())
        if top > 0.0:
            out[bit] = sum(1 << j for j in range(3) if added[j] >= share * top)
    return out


def contact_intervals(tr: dict[str, np.ndarray]) -> dict[int, list[tuple[float, float]]]:
    """Per joint (1-3), the intervals in which the slave touches an obstacle that pushes that
    joint (``obstacle_joints``: shaded in joint j's figure); where the trace has no per-obstacle
    columns (an MCAP's), every contact on every joint."""
    if "contact" not in tr:
        return {j: [] for j in (1, 2, 3)}
    if "contact_mask" not in tr or "tau_env1" not in tr:
        every = intervals(tr["contact"] > 0.5, tr["t"])
        return {j: every for j in (1, 2, 3)}
    mask = tr["contact_mask"].astype(np.int64)
    owners = obstacle_joints(tr)
    out = {}
    for j in (1, 2, 3):
        bits = sum(1 << b for b, joints in owners.items() if joints >> (j - 1) & 1)
        out[j] = intervals((mask & bits) != 0, tr["t"])
    return out


DPI = 110  # the figures' resolution
# warm_up() draws at another: matplotlib caches what it measured (text, mathtext) by dpi, with
# the font objects it used, and "FT2Font objects cannot be used across fork()s because they
# reference the same FT_Library object" (matplotlib/font_manager.py, which empties its own
# font cache in a forked child, not these).  Forked figures that drew at the warm-up's dpi
# failed with FT_Load_Glyph errors ("invalid outline", "too many hints").
WARM_UP_DPI = 50


def load_matplotlib():
    """matplotlib, on the file backend: its pyplot module."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def draw_joint(path, j: int, tr: dict[str, np.ndarray], contact, eps_deg: float, title: str,
               note: str | None = None):
    """Joint ``j``'s figure, laid out and drawn at once (``JointFigure``); returns ``path``."""
    return JointFigure(j, eps_deg, title).finish(path, tr, contact, note)


# the tick marks made with a figure's layout, per axis: about what its draw uses (matplotlib
# makes them one by one as a draw needs them, some 15 % of a figure's time)
TICKS_AHEAD = 9


class JointFigure:
    """Joint ``j``'s figure in the layout of the paper's Figs 6-11, laid out before its data
    (axes, labels, legends, title, tick marks): the trace writer lays its figures out while
    the run goes on, and ``finish`` puts the data in and saves."""

    def __init__(self, j: int, eps_deg: float, title: str) -> None:
        plt = load_matplotlib()
        self.j = j
        # a fixed layout: the constrained one measured every label of every figure, which took
        # longer than drawing the lines
        fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True, dpi=DPI,
                                 gridspec_kw={"left": 0.085, "right": 0.985, "top": 0.955, "bottom": 0.07,
                                              "hspace": 0.12})
        self.fig, self.axes = fig, axes
        ax = axes[0]
        self.lines = {"q_m": ax.plot([], [], label=r"$\theta_m$ (master)", color="tab:blue", lw=1.2)[0],
                      "q_s": ax.plot([], [], label=r"$\theta_s$ (slave)", color="tab:orange", lw=1.2, ls="--")[0]}
        ax.set_ylabel("position [deg]")
        ax.legend(loc="upper right", fontsize=8)
        ax.set_title(f"Joint {j} — {title}")
        ax = axes[1]
        self.lines["e_m"] = ax.plot([], [], color="tab:red", lw=1.0, label=r"$e_m$ (master side)")[0]
        ax.axhspan(-eps_deg, eps_deg, color="tab:green", alpha=0.12, label=rf"$\pm\varepsilon$ = {eps_deg:g} deg")
        ax.axhline(eps_deg, color="tab:green", lw=0.8)
        ax.axhline(-eps_deg, color="tab:green", lw=0.8)
        ax.set_ylabel("error [deg]")
        ax.legend(loc="upper right", fontsize=8)
        ax = axes[2]
        self.lines["tau_s"] = ax.plot([], [], color="tab:purple", lw=1.0, label=r"$\tau_s$ (slave)")[0]
        self.lines["tau_h"] = ax.plot([], [], color="black", lw=1.0, label=r"$\tau_h$ (master feedback)")[0]
        ax.set_ylabel("torque [mN·m]")
        ax.set_xlabel("time [s]")
        ax.legend(loc="upper right", fontsize=8)
        for a in axes:
            a.grid(True, alpha=0.3)
        axes[0].text(0.005, 0.95, f"shaded: the slave touches an obstacle that pushes joint {j}", transform=axes[0].transAxes, fontsize=8,
                     va="top", color="0.35")
        for a in axes:  # made last: a tick mark takes the axis' settings as they are when it is made
            a.xaxis.get_major_ticks(TICKS_AHEAD)
            a.yaxis.get_major_ticks(TICKS_AHEAD)

    def measure_text(self) -> None:
        """Lay out the figure's fixed text (title, labels, legends, mathtext) on the renderer
        its draw will use: matplotlib keeps what it measured (by renderer, text, font and
        dpi), and ``finish`` finds it measured.  The trace writer's figures do this while the
        run goes on: 0.03 s of a figure's 0.16-0.19, the same bytes saved."""
        from matplotlib.text import Text
        renderer = self.fig.canvas.get_renderer()
        for text in self.fig.findobj(Text):
            if text.get_visible() and text.get_text():
                text.get_window_extent(renderer)
        for a in self.axes:
            if (legend := a.get_legend()) is not None:
                legend.get_window_extent(renderer)

    def finish(self, path, tr: dict[str, np.ndarray], contact, note: str | None = None):
        """The data in (``tr``: the trace's columns; ``contact``: the intervals to shade, a
        list, or ``contact_intervals``'s per joint, of which this joint's), the axes scaled to
        them, saved to ``path`` (a file name or a binary file object; None: drawn, not saved);
        returns ``path``.  ``note``: a run cut short says so across the top axes
        (``cut_short_note``)."""
        j, t = self.j, tr["t"]
        if isinstance(contact, dict):
            contact = contact[j]
        if note:
            self.axes[0].text(0.5, 0.5, note, transform=self.axes[0].transAxes, ha="center", va="center",
                              fontsize=12, color="tab:red", weight="bold",
                              bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "tab:red"})
        for key in ("q_m", "q_s", "e_m"):
            self.lines[key].set_data(*envelope(t, np.degrees(tr[f"{key}{j}"])))
        for key in ("tau_s", "tau_h"):  # N·m -> mN·m
            self.lines[key].set_data(*envelope(t, tr[f"{key}{j}"] * 1000.0))
        for a in self.axes:
            for (c0, c1) in contact:
                a.axvspan(c0, c1, color="0.5", alpha=0.15, lw=0)
            a.relim()
            a.autoscale_view()
        if path is None:
            self.fig.canvas.draw()
        else:  # zlib level 1: a quarter of the encoding time of the default 6, for files some 15 % larger
            self.fig.savefig(path, dpi=DPI, format="png", pil_kwargs={"compress_level": 1})
        load_matplotlib().close(self.fig)
        return path


def warm_up() -> None:
    """Draw a small figure with what the joint figures hold (a line, mathtext in a legend, a
    title, labels, a grid, a shaded span) at ``WARM_UP_DPI``, not saved: matplotlib's lazy
    modules, its mathtext grammar and its font list are then loaded and built, once, in a
    process that forks its figures afterwards (``trace_writer``).  (Drawing a whole joint
    figure instead took 0.17 s against 0.06, for the same time per figure after the fork.)"""
    plt = load_matplotlib()
    fig, ax = plt.subplots(figsize=(2.0, 2.0), dpi=WARM_UP_DPI)
    ax.plot([0.0, 1.0], [0.0, 1.0], label=r"$\theta_m$ (master)")
    ax.axvspan(0.2, 0.4, color="0.5", alpha=0.15, lw=0)
    ax.axhspan(-0.1, 0.1, color="tab:green", alpha=0.12)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("warm-up")
    ax.set_ylabel("torque [mN·m]")
    ax.grid(True, alpha=0.3)
    fig.canvas.draw()
    plt.close(fig)


def _reading_bar(path: Path):
    """What ``teleop-plot`` shows while it reads an MCAP: a bar on a terminal, a line in a pipe."""
    def make(total):
        if sys.stderr.isatty():
            from .progress import terminal_bar
            return terminal_bar(total, unit="msg", unit_scale=True, desc=f"reading {path.name}")
        print(f"teleop-plot: reading {path}" + (f" ({total} messages)" if total else ""), file=sys.stderr, flush=True)
        return None
    return make


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="teleop-plot", description=__doc__.split("\n\n")[0].replace("``", ""),
                                epilog="Prints the paths it wrote, one a line. Exit 2, with one line, when the "
                                       "input is missing or not a trace of this project.")
    p.add_argument("dir", metavar="DIR | RUN.mcap",
                   help="experiment directory holding trace.csv (and summary.json), or an MCAP recording "
                        "(teleop-experiment --record, a daemon's --record x.mcap)")
    p.add_argument("--out", metavar="DIR", help="directory for joint1.png..joint3.png (created; default: DIR, or the MCAP "
                                 "file's directory)")
    return p


@quits_cleanly("teleop-plot")
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    src = Path(args.dir)
    mcap = src.suffix == ".mcap"
    missing = src if mcap else src / "trace.csv"
    if not missing.is_file():
        print(f"teleop-plot: {missing}: file not found", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else (src.parent if mcap else src)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"teleop-plot: --out: cannot create the directory {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    try:
        if mcap:
            paths = plot_dir(out, source=src, progress=_reading_bar(src))
        elif out != src:  # a trace directory drawn elsewhere: its summary for the labels
            summary_path = src / "summary.json"
            summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
            tr = load_trace(src / "trace.csv")
            eps, title = figure_labels(summary, src.name)
            contact, note = contact_intervals(tr), cut_short_note(summary, tr["t"])
            paths = [draw_joint(out / f"joint{j}.png", j, tr, contact, eps[j - 1], title, note) for j in (1, 2, 3)]
        else:
            paths = plot_dir(out)
    except ValueError as exc:  # a trace that is not one (its file and row named)
        print(f"teleop-plot: {exc}", file=sys.stderr)
        return 2
    except KeyError as exc:
        print(f"teleop-plot: {missing}: no column {exc.args[0]} (not a trace of teleop-experiment)",
              file=sys.stderr)
        return 2
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
