"""``teleop-plot DIR``: draw joint1.png .. joint3.png from DIR/trace.csv (layout of the paper's Figs 6-11).

Top: master and slave positions; middle: the master-side error e_m with the
+-epsilon band; bottom: tau_s and tau_h.  Slave contact intervals are shaded.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .metrics import intervals


def load_trace(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, i] for i, name in enumerate(header)}


def plot_dir(out: Path, thresholds_deg: tuple[float, float, float] | None = None, title: str = "") -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = load_trace(out / "trace.csv")
    summary_path = out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    if thresholds_deg is None:
        joints = summary.get("joints", {})
        thresholds_deg = tuple(joints.get(f"joint{j}", {}).get("threshold_deg", d)
                               for j, d in zip((1, 2, 3), (3.0, 7.0, 7.0)))  # type: ignore[assignment]
    if not title:
        delay = summary.get("delay_ms_each_way")
        title = f"{summary.get('scenario', out.name)}" + (f", delay {delay:g} ms each way" if delay is not None else "")
    t = tr["t"]
    contact = intervals(tr["contact"] > 0.5, t) if "contact" in tr else []
    written = []
    for j in (1, 2, 3):
        fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True, constrained_layout=True)
        ax = axes[0]
        ax.plot(t, np.degrees(tr[f"q_m{j}"]), label=r"$\theta_m$ (master)", color="tab:blue", lw=1.2)
        ax.plot(t, np.degrees(tr[f"q_s{j}"]), label=r"$\theta_s$ (slave)", color="tab:orange", lw=1.2, ls="--")
        ax.set_ylabel("position [deg]")
        ax.legend(loc="upper right", fontsize=8)
        ax.set_title(f"Joint {j} — {title}")
        ax = axes[1]
        eps = thresholds_deg[j - 1]
        ax.plot(t, np.degrees(tr[f"e_m{j}"]), color="tab:red", lw=1.0, label=r"$e_m$ (master side)")
        ax.axhspan(-eps, eps, color="tab:green", alpha=0.12, label=rf"$\pm\varepsilon$ = {eps:g} deg")
        ax.axhline(eps, color="tab:green", lw=0.8)
        ax.axhline(-eps, color="tab:green", lw=0.8)
        ax.set_ylabel("error [deg]")
        ax.legend(loc="upper right", fontsize=8)
        ax = axes[2]
        ax.plot(t, tr[f"tau_s{j}"] * 1000.0, color="tab:purple", lw=1.0, label=r"$\tau_s$ (slave)")
        ax.plot(t, tr[f"tau_h{j}"] * 1000.0, color="black", lw=1.0, label=r"$\tau_h$ (master feedback)")
        ax.set_ylabel("torque [mN·m]")
        ax.set_xlabel("time [s]")
        ax.legend(loc="upper right", fontsize=8)
        for a in axes:
            for (c0, c1) in contact:
                a.axvspan(c0, c1, color="0.5", alpha=0.15, lw=0)
            a.grid(True, alpha=0.3)
        axes[0].text(0.005, 0.95, "shaded: slave in contact", transform=axes[0].transAxes, fontsize=8,
                     va="top", color="0.35")
        path = out / f"joint{j}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="teleop-plot", description=__doc__.splitlines()[0])
    p.add_argument("dir", help="experiment directory holding trace.csv (and summary.json)")
    args = p.parse_args(argv)
    out = Path(args.dir)
    if not (out / "trace.csv").exists():
        print(f"teleop-plot: {out / 'trace.csv'}: file not found", file=sys.stderr)
        return 2
    for path in plot_dir(out):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
