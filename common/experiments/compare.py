"""The schemes compared on the same scenarios (``teleop-study --schemes paper,tdpa,wave``).

Every (scenario, scheme, delay) point is one virtual run through the real wire format,
with the jitter and loss given, run in a pool of processes.  Written to DIR:
``runs/<scenario>_<scheme>_<delay>ms.json`` (each run's summary), ``compare.json`` (all of
them), ``<scenario>_observers.png`` (both ports' observers against time at the delay
nearest 500 ms), ``<scenario>_vs_delay.png`` (the figures of merit against delay) and
``compare.md``, the report, which states which scheme does better or worse where.
"""

from __future__ import annotations

import json
import math
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

def _point(job: tuple) -> dict:
    scenario_path, scheme, delay, jitter, loss, mcfg_path, scfg_path = job
    from ..settings import load_scenario, load_side_config
    from .trace import COL
    from .virtual import run_virtual
    sc = load_scenario(scenario_path)
    m = load_side_config(mcfg_path, "master", scheme=scheme)
    s = load_side_config(scfg_path, "slave", scheme=scheme)
    res = run_virtual(sc, m, s, delay_ms=delay, jitter_ms=jitter, loss=loss, seed=7)
    tr = res.trace
    step = max(1, len(tr) // 2000)
    c = {name: tr[::step, COL[name]] for name in ("t", "energy_m", "energy_s", "q_m1", "q_s1")}
    series = {"t": c["t"].tolist(), "energy_m": c["energy_m"].tolist(), "energy_s": c["energy_s"].tolist(),
              "gap1": (c["q_m1"] - c["q_s1"]).tolist()}
    return {"scenario": sc.name, "scheme": scheme, "delay_ms": delay, "jitter_ms": jitter, "loss": loss,
            "summary": res.summary, "series": series}


def run_compare(scenarios: list[str], schemes: list[str], delays: list[float], jitter_ms: float, loss: float,
                out: Path, master_config: str, slave_config: str, workers: int | None = None) -> list[dict]:
    jobs = [(sc, scheme, d, jitter_ms if d > 0 else 0.0, loss, master_config, slave_config)
            for sc in scenarios for scheme in schemes for d in delays]
    workers = workers or min(len(jobs), os.cpu_count() or 1)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    results = []
    bar = None
    if sys.stderr.isatty():  # a progress bar on a terminal, a line per run in a pipe
        from .progress import terminal_bar
        bar = terminal_bar(len(jobs), unit="run", desc="schemes")
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for i, r in enumerate(pool.map(_point, jobs)):
            results.append(r)
            name = f"{r['scenario']}_{r['scheme']}_{int(r['delay_ms'])}ms.json"
            (out / "runs" / name).write_text(json.dumps(r["summary"], indent=1, sort_keys=True))
            if bar is not None:
                bar.update(1)
            else:
                print(f"[{i + 1}/{len(jobs)}] {r['scenario']} {r['scheme']} {r['delay_ms']:g} ms", file=sys.stderr,
                      flush=True)
    if bar is not None:
        bar.close()
    (out / "compare.json").write_text(json.dumps([{k: v for k, v in r.items() if k != "series"} for r in results],
                                                 indent=1, sort_keys=True))
    _figures(results, out)
    (out / "compare.md").write_text(build_compare_report(results, jitter_ms, loss))
    return results


def _m(r: dict) -> dict:
    return r["summary"]["scheme"]


def _gap(r: dict) -> float | None:
    d = _m(r)["drift_after_contact_rad"]
    return None if d is None else math.degrees(max(d))


def _figures(results: list[dict], out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    for scen in sorted({r["scenario"] for r in results}):
        rs = [r for r in results if r["scenario"] == scen]
        delays = sorted({r["delay_ms"] for r in rs})
        ref = min(delays, key=lambda d: abs(d - 500.0))
        fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for r in (r for r in rs if r["delay_ms"] == ref):
            s = r["series"]
            axes[0].plot(s["t"], s["energy_m"], label=r["scheme"])
            axes[1].plot(s["t"], s["energy_s"], label=r["scheme"])
        for ax, port in zip(axes, ("master", "slave")):
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_ylabel(f"{port} port observer (J)")
            ax.legend()
        axes[1].set_xlabel("t (s)")
        fig.suptitle(f"{scen}: passivity observers at {ref:g} ms each way")
        fig.tight_layout()
        fig.savefig(out / f"{scen}_observers.png", dpi=110)
        plt.close(fig)
        fig, axes = plt.subplots(2, 2, figsize=(10, 7))
        panels = (("energy generated (J, most negative observer)",
                   lambda r: min(_m(r)["energy_generated_j"].values())),
                  ("gap after the last contact (deg, worst joint)", _gap),
                  ("peak environment torque (N·m)", lambda r: _m(r)["peak_env_torque_nm"]),
                  ("transparency misfit (0 best)", lambda r: _m(r)["transparency"]["misfit"]))
        for ax, (title, f) in zip(axes.flat, panels):
            for scheme in sorted({r["scheme"] for r in rs}):
                pts = [(r["delay_ms"], f(r)) for r in rs if r["scheme"] == scheme]
                pts = [(d, v) for d, v in sorted(pts) if v is not None]
                if pts:
                    ax.plot(*zip(*pts), marker="o", label=scheme)
            ax.set_title(title, fontsize=9)
            ax.set_xlabel("delay each way (ms)")
            ax.legend(fontsize=8)
        fig.suptitle(f"{scen}: the schemes against delay")
        fig.tight_layout()
        fig.savefig(out / f"{scen}_vs_delay.png", dpi=110)
        plt.close(fig)


def _f(v, fmt="{:.3f}") -> str:
    return "–" if v is None else fmt.format(v)


def build_compare_report(results: list[dict], jitter_ms: float, loss: float) -> str:
    lines = ["# The bilateral schemes compared", "",
             f"Virtual runs through the real wire format; jitter 0..{jitter_ms:g} ms and loss {loss:g} each way on "
             "every delayed run. Definitions of every figure: docs/schemes.md. `energy generated` is the most "
             "negative value of either port's passivity observer (0: never negative); `gap` the master-slave "
             "distance over the last second, at rest after the last contact.", ""]
    for scen in sorted({r["scenario"] for r in results}):
        rs = sorted((r for r in results if r["scenario"] == scen), key=lambda r: (r["delay_ms"], r["scheme"]))
        lines += [f"## {scen}", "", f"![observers]({scen}_observers.png)", "", f"![against delay]({scen}_vs_delay.png)",
                  "", "| delay | scheme | energy generated (J) | W_m end | W_s end | gap after contact (deg) | "
                  "free error j1 (deg) | contact error j1 (deg) | peak env torque | transparency misfit | gain | "
                  "chatter slave rms | faults |", "|" + " --- |" * 13]
        for r in rs:
            m, s = _m(r), r["summary"]
            pe = m["position_error_rad"]["joint1"]
            chat = s["contact_quality"].get("chatter_slave_nm", {}).get("rms")
            lines.append(
                f"| {r['delay_ms']:g} | {r['scheme']} | {_f(min(m['energy_generated_j'].values()), '{:+.4f}')} | "
                f"{_f(m['energy_final_j']['master_port'], '{:+.4f}')} | {_f(m['energy_final_j']['slave_port'], '{:+.4f}')} | "
                f"{_f(_gap(r), '{:.2f}')} | {_f(pe['free_rms'] and math.degrees(pe['free_rms']), '{:.2f}')} | "
                f"{_f(pe['contact_rms'] and math.degrees(pe['contact_rms']), '{:.2f}')} | "
                f"{_f(m['peak_env_torque_nm'])} | {_f(m['transparency']['misfit'], '{:.2f}')} | "
                f"{_f(m['transparency']['gain'], '{:+.2f}')} | {_f(chat, '{:.5f}')} | {len(s['faults'])} |")
        lines += ["", *verdicts(rs), ""]
    return "\n".join(lines) + "\n"


def verdicts(rs: list[dict]) -> list[str]:
    """Plain statements of what the table shows, each with its numbers."""
    out = []
    by = {(r["scheme"], r["delay_ms"]): r for r in rs}
    delays = sorted({r["delay_ms"] for r in rs})
    for scheme in sorted({r["scheme"] for r in rs}):
        neg = [d for d in delays if (scheme, d) in by and min(_m(by[(scheme, d)])["energy_generated_j"].values()) < -1e-6]
        if neg:
            out.append(f"- `{scheme}`: an observer goes negative (energy generated) at {', '.join(f'{d:g}' for d in neg)} ms.")
        else:
            out.append(f"- `{scheme}`: both observers stay >= 0 (within 1e-6 J) at every delay run.")
    for d in delays:
        row = {sch: by[(sch, d)] for sch in ("paper", "tdpa", "wave") if (sch, d) in by}
        gaps = {k: _gap(v) for k, v in row.items() if _gap(v) is not None}
        if len(gaps) > 1:
            best = min(gaps, key=gaps.get)
            worst = max(gaps, key=gaps.get)
            out.append(f"- {d:g} ms: smallest gap after contact `{best}` ({gaps[best]:.2f} deg), largest `{worst}` "
                       f"({gaps[worst]:.2f} deg).")
        tr = {k: _m(v)["transparency"]["misfit"] for k, v in row.items() if _m(v)["transparency"]["misfit"] is not None}
        if len(tr) > 1:
            best = min(tr, key=tr.get)
            out.append(f"- {d:g} ms: most transparent in contact `{best}` (misfit {tr[best]:.2f}); "
                       + ", ".join(f"`{k}` {v:.2f}" for k, v in sorted(tr.items()) if k != best) + ".")
    return out

