"""The schemes compared on the same scenarios (``teleop-study --schemes paper,tdpa,wave``).

A sweep: every (scenario, scheme, delay) point is one virtual run through the real wire
format, run by ``teleop-sweep``'s own point runner (``sweep.run_summary``: the same point
gives the same trace in both commands, one seed policy, ``sweep.DEFAULT_SEED``), with the
jitter and loss given on the delayed points, in a pool of processes.  Written to DIR:
``runs/<scenario>_<scheme>_<delay>ms.json`` (each run's summary), ``compare.json`` (all of
them), ``<scenario>_vs_delay.png`` (the figures of merit against delay) and ``compare.md``,
the report, which states which scheme does better or worse where.  The energy figures are
the trace's audit (``energy_audit``: what the controllers and the channel put into the
devices), beside the schemes' own observers.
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
    from .sweep import prepare, run_summary
    shared = prepare({"base": scenario_path, "master_config": mcfg_path, "slave_config": scfg_path,
                      "duration_s": None})
    summary = run_summary(shared, {"scheme": scheme, "delay_ms": delay, "jitter_ms": jitter, "loss": loss})
    return {"scenario": summary["scenario"], "scheme": scheme, "delay_ms": delay, "jitter_ms": jitter, "loss": loss,
            "summary": summary}


def audit_point(scenario_path: str, scheme: str, delay_ms: float, jitter_ms: float = 0.0, loss: float = 0.0,
                seed: int | None = None, changes: dict | None = None, master_config: str = "config/master.yaml",
                slave_config: str = "config/slave.yaml") -> dict:
    """Issue 27's check of one point: a virtual run of ``scheme`` (the sweep's runner;
    ``changes``: more of the point's keys, dotted scenario keys and ``duration_s`` too) and
    the trace's audit (``energy_audit.device_energy``), with ``contact_s`` and ``passes``:
    the energy put into the devices within ``LIMIT_J`` and the master's torque jumps within
    ``MAX_CHATTER``."""
    from .energy_audit import LIMIT_J, MAX_CHATTER
    from .sweep import DEFAULT_SEED, prepare, run_summary
    changes = dict(changes or {})
    shared = prepare({"base": scenario_path, "master_config": master_config, "slave_config": slave_config,
                      "duration_s": changes.pop("duration_s", None)})
    summary = run_summary(shared, {"scheme": scheme, "delay_ms": delay_ms, "jitter_ms": jitter_ms, "loss": loss,
                                   "seed": DEFAULT_SEED if seed is None else seed, **changes})
    out = dict(summary["scheme"]["audit"])
    out["contact_s"] = summary["contact_quality"]["contact_s"]
    out["passes"] = out["energy_in_max_j"] <= LIMIT_J and out["chatter_ticks"] <= MAX_CHATTER
    return out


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
    (out / "compare.json").write_text(json.dumps(results, indent=1, sort_keys=True))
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
        fig, axes = plt.subplots(2, 2, figsize=(10, 7))
        panels = (("energy put into the devices (mJ, audit of the trace)", _audit_mj),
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


def _audit_mj(r: dict) -> float:
    return 1e3 * _m(r)["audit"]["energy_in_max_j"]


def _f(v, fmt="{:.3f}") -> str:
    return "–" if v is None else fmt.format(v)


def build_compare_report(results: list[dict], jitter_ms: float, loss: float) -> str:
    lines = ["# The bilateral schemes compared", "",
             f"Virtual runs through the real wire format (teleop-sweep's point runner, seed {_seed()}); jitter "
             f"0..{jitter_ms:g} ms and loss {loss:g} each way on every delayed run. Definitions of every figure: "
             "docs/schemes.md. `into devices` is the most energy the controllers and the channel have put into the "
             "two devices at any time, audited from the trace (applied torques beyond N(q) times the true "
             "displacements; a passive scheme keeps it at 0); `jumps` the ticks at which the master's torque "
             "changes by more than 0.1 N·m; `observer min` the most negative value of either port's own passivity "
             "observer (the scheme's books); `gap` the master-slave distance over the last second, at rest after "
             "the last contact.", ""]
    for scen in sorted({r["scenario"] for r in results}):
        rs = sorted((r for r in results if r["scenario"] == scen), key=lambda r: (r["delay_ms"], r["scheme"]))
        lines += [f"## {scen}", "", f"![against delay]({scen}_vs_delay.png)",
                  "", "| delay | scheme | into devices (mJ) | jumps | observer min (J) | contact (s) | "
                  "gap after contact (deg) | free error j1 (deg) | contact error j1 (deg) | peak env torque | "
                  "transparency misfit | gain | chatter slave rms | faults |", "|" + " --- |" * 14]
        for r in rs:
            m, s = _m(r), r["summary"]
            pe = m["position_error_rad"]["joint1"]
            chat = s["contact_quality"].get("chatter_slave_nm", {}).get("rms")
            lines.append(
                f"| {r['delay_ms']:g} | {r['scheme']} | {_audit_mj(r):.3f} | {m['audit']['chatter_ticks']} | "
                f"{_f(min(m['energy_generated_j'].values()), '{:+.4f}')} | {s['contact_quality']['contact_s']:.2f} | "
                f"{_f(_gap(r), '{:.2f}')} | {_f(pe['free_rms'] and math.degrees(pe['free_rms']), '{:.2f}')} | "
                f"{_f(pe['contact_rms'] and math.degrees(pe['contact_rms']), '{:.2f}')} | "
                f"{_f(m['peak_env_torque_nm'])} | {_f(m['transparency']['misfit'], '{:.2f}')} | "
                f"{_f(m['transparency']['gain'], '{:+.2f}')} | {_f(chat, '{:.5f}')} | {len(s['faults'])} |")
        lines += ["", *verdicts(rs), ""]
    return "\n".join(lines) + "\n"


def _seed() -> int:
    from .sweep import DEFAULT_SEED
    return DEFAULT_SEED


def verdicts(rs: list[dict]) -> list[str]:
    """Plain statements of what the table shows, each with its numbers."""
    out = []
    by = {(r["scheme"], r["delay_ms"]): r for r in rs}
    delays = sorted({r["delay_ms"] for r in rs})
    for scheme in sorted({r["scheme"] for r in rs}):
        runs = [by[(scheme, d)] for d in delays if (scheme, d) in by]
        worst = max(runs, key=_audit_mj)
        jumps = max(_m(r)["audit"]["chatter_ticks"] for r in runs)
        out.append(f"- `{scheme}`: the controllers and the channel put at most {_audit_mj(worst):.3f} mJ into the "
                   f"devices (at {worst['delay_ms']:g} ms; the bound for a passive scheme: 2 mJ); the master's "
                   f"torque jumps by more than 0.1 N·m on at most {jumps} ticks of a run.")
    for d in delays:
        row = {sch: by[(sch, d)] for sch in ("paper", "tdpa", "wave") if (sch, d) in by}
        gaps: dict[str, float] = {name: g for name, v in row.items() if (g := _gap(v)) is not None}
        if len(gaps) > 1:
            low = min(gaps, key=lambda name: gaps[name])
            high = max(gaps, key=lambda name: gaps[name])
            if f"{gaps[low]:.2f}" == f"{gaps[high]:.2f}":  # a tie at the shown precision: no smallest, no largest
                out.append(f"- {d:g} ms: the same gap after contact under {', '.join(gaps)} ({gaps[low]:.2f} deg).")
            else:
                out.append(f"- {d:g} ms: smallest gap after contact `{low}` ({gaps[low]:.2f} deg), largest `{high}` "
                           f"({gaps[high]:.2f} deg).")
        tr = {k: _m(v)["transparency"]["misfit"] for k, v in row.items() if _m(v)["transparency"]["misfit"] is not None}
        if len(tr) > 1:
            best = min(tr, key=lambda k: tr[k])
            out.append(f"- {d:g} ms: most transparent in contact `{best}` (misfit {tr[best]:.2f}); "
                       + ", ".join(f"`{k}` {v:.2f}" for k, v in sorted(tr.items()) if k != best) + ".")
    return out

