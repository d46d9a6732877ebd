"""``teleop-study``: the delay study of Section 5.1 in one command.

Runs a scenario (paper.yaml by default) at 0 ms and at 500 ms each way, virtual or
realtime, and writes DIR/delay_0ms/ and DIR/delay_500ms/ (trace, summary, figures)
and DIR/report.md: tracking errors per joint in free motion and in contact, t_e per
contact episode and joint at both delays, tau_h in free motion, and the paper's
claims of Section 5.1 checked in numbers.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
from pathlib import Path

from ..core.schemes import scheme_names
from ..settings.reader import EXIT_CONFIG, ConfigError, output_dir
from ..runtime.interrupts import quits_cleanly


def _run(mode: str, scenario: str, delay: float, out: Path, extra: list[str]) -> int:
    cmd = [sys.executable, "-m", "common.experiments.cli", "--scenario", scenario, "--mode", mode,
           "--delay-ms", str(delay), "--out", str(out)] + extra
    child = subprocess.Popen(cmd)
    try:
        return child.wait()
    except KeyboardInterrupt:  # a terminal's Ctrl-C reached the run too: it ends itself, files whole
        try:
            child.wait(timeout=2)
        except subprocess.TimeoutExpired:  # the Ctrl-C was this process's alone: passed on
            child.send_signal(signal.SIGINT)
            try:
                child.wait(timeout=60)
            except subprocess.TimeoutExpired:
                child.kill()
        raise


def _fmt(v, digits=2) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


PAPER_FREE_MAX_DEG = (2.0, 6.0, 6.0)  # the paper's free-motion errors, about (Section 5.1)


def pair_by_time(first: list[dict], second: list[dict], shift: float, window: float) -> list[tuple]:
    """Events of two runs paired by time, not by index: ``second``'s event k pairs with
    ``first``'s event i when it starts ``shift`` s later (the round trip a delay adds) give or
    take ``window`` s, the nearest such, in order (pairs never cross), each event at most once.
    Returns (a, b) in time order with None for an event of one run that has no partner."""
    pairs: list[tuple] = []
    j = 0
    for a in first:
        best, best_k = None, None
        for k in range(j, len(second)):
            d = second[k]["start_s"] - a["start_s"] - shift
            if d > window:
                break
            if abs(d) <= window and (best is None or abs(d) < best):
                best, best_k = abs(d), k
        if best_k is None:
            pairs.append((a, None))
            continue
        pairs += [(None, b) for b in second[j:best_k]]
        pairs.append((a, second[best_k]))
        j = best_k + 1
    pairs += [(None, b) for b in second[j:]]
    return pairs


def _profile_line(scenario: str) -> list[str]:
    """The device profile the scenario's plants are made of, with its source's caveats."""
    try:
        from ..hal.sim.profiles import PROFILES
        from ..settings.scenario import load_scenario
        prof = PROFILES[load_scenario(scenario).model_error.profile]
    except (ConfigError, OSError, KeyError):
        return []
    if prof.gravity is None:
        return [f"Plants: device profile `{prof.name}` ({prof.source}).", ""]
    return [f"Plants: device profile `{prof.name}`: friction and gravity identified on two Touch/Omni arms "
            f"({prof.source}; common/hal/sim/profiles.py). The source's caveats: not peer reviewed, Cartesian "
            "excitation (per-joint values biased), inertia a constant per joint (not used here: the paper's M is kept), "
            "shoulder and elbow friction fits with R² 0.36-0.53.", ""]


def build_report(dirs: dict[float, Path], scenario: str, mode: str) -> str:
    sums = {d: json.loads((p / "summary.json").read_text()) for d, p in dirs.items()}
    d0, d5 = sorted(sums)
    s0, s5 = sums[d0], sums[d5]
    # events of the delayed run come about one round trip later; paired within a second of that
    shift, window = 2.0 * (d5 - d0) / 1000.0, 1.0 + (d5 - d0) / 1000.0
    lines = [f"# Delay study: `{scenario}`, {mode} mode", "",
             f"Two runs of the same scenario, {d0:g} ms and {d5:g} ms of added delay each way "
             f"(round trip {2 * d5:g} ms). Figures: `delay_{int(d0)}ms/joint*.png`, `delay_{int(d5)}ms/joint*.png`.", ""]
    lines += _profile_line(scenario)
    lines += ["## Tracking error |e_m| per joint (degrees)", "",
              f"| joint | threshold | free rms, {d0:g} ms | free max, {d0:g} ms | contact rms, {d0:g} ms | contact max, {d0:g} ms "
              f"| free rms, {d5:g} ms | free max, {d5:g} ms | contact rms, {d5:g} ms | contact max, {d5:g} ms | paper, free max |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for j in (1, 2, 3):
        a, b = s0["joints"][f"joint{j}"], s5["joints"][f"joint{j}"]
        lines.append(f"| {j} | {a['threshold_deg']:g} | {_fmt(a['free']['rms_deg'])} | {_fmt(a['free']['max_abs_deg'])} | "
                     f"{_fmt(a['contact']['rms_deg'])} | {_fmt(a['contact']['max_abs_deg'])} | {_fmt(b['free']['rms_deg'])} | "
                     f"{_fmt(b['free']['max_abs_deg'])} | {_fmt(b['contact']['rms_deg'])} | {_fmt(b['contact']['max_abs_deg'])} | "
                     f"about {PAPER_FREE_MAX_DEG[j - 1]:g} |")
    lines += ["", "## t_e per episode: error past the threshold until back under it (s)", "",
              f"Episodes of the two runs paired by time (the {d5:g} ms one starting {shift:g} s later, within "
              f"{window:g} s), not by their order: an episode without a partner has a dash on the other side.", "",
              f"| joint | episode | start ({d0:g} ms) | t_e ({d0:g} ms) | start ({d5:g} ms) | t_e ({d5:g} ms) | ratio |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    ratios = []
    episode_pairs = {}
    for j in (1, 2, 3):
        e0 = s0["joints"][f"joint{j}"]["episodes"]
        e5 = s5["joints"][f"joint{j}"]["episodes"]
        episode_pairs[j] = pair_by_time(e0, e5, shift, window)
        for k, (a, b) in enumerate(episode_pairs[j]):
            r = b["t_e_s"] / a["t_e_s"] if a and b and a["t_e_s"] > 0 else None
            if r is not None:
                ratios.append(r)
            lines.append(f"| {j} | {k + 1} | {_fmt(a and a['start_s'])} | {_fmt(a and a['t_e_s'])} | "
                         f"{_fmt(b and b['start_s'])} | {_fmt(b and b['t_e_s'])} | {_fmt(r)} |")
    lines += ["", "## Feedback torque tau_h in free motion", "",
              f"| joint | ticks with tau_h != 0, free ({d0:g} ms) | same ({d5:g} ms) | max |tau_h| overall, N·m ({d0:g} / {d5:g} ms) |",
              "| --- | --- | --- | --- |"]
    for j in (1, 2, 3):
        a, b = s0["joints"][f"joint{j}"], s5["joints"][f"joint{j}"]
        lines.append(f"| {j} | {a['tau_h_free_nonzero_ticks']} | {b['tau_h_free_nonzero_ticks']} | "
                     f"{a['tau_h_max_abs_nm']:.3f} / {b['tau_h_max_abs_nm']:.3f} |")
    # the claims of Section 5.1
    free_zero = all(s["joints"][f"joint{j}"]["tau_h_free_nonzero_ticks"] == 0 for s in (s0, s5) for j in (1, 2, 3))
    onsets, extra_lag = [], []

    def contact_lag(summary, start):
        # time from the slave's last contact onset before this episode to the episode's start
        before = [c["start_s"] for c in summary["contacts"] if c["start_s"] <= start]
        return start - max(before) if before else None

    for j in (1, 2, 3):
        for a, b in episode_pairs[j]:
            if a is None or b is None:
                continue
            onsets.append(b["start_s"] - a["start_s"])
            l0, l5 = contact_lag(s0, a["start_s"]), contact_lag(s5, b["start_s"])
            if l0 is not None and l5 is not None:
                extra_lag.append(l5 - l0)
    worst_ratio = max((max(r, 1 / r) for r in ratios), default=None)
    n_ep0 = sum(len(s0["joints"][f"joint{j}"]["episodes"]) for j in (1, 2, 3))
    n_ep5 = sum(len(s5["joints"][f"joint{j}"]["episodes"]) for j in (1, 2, 3))
    unpaired = sum(a is None or b is None for j in (1, 2, 3) for a, b in episode_pairs[j])
    te_verdict = ("holds" if worst_ratio is not None and worst_ratio <= 1.5 and n_ep0 == n_ep5 and not unpaired
                  else "does NOT hold")
    c0s, c5s = s0.get("contacts", []), s5.get("contacts", [])
    # the slave meets an obstacle one way's delay later; the contacts paired by time too
    contact_pairs = pair_by_time(c0s, c5s, (d5 - d0) / 1000.0, window)
    ddur = [(b["end_s"] - b["start_s"]) - (a["end_s"] - a["start_s"]) for a, b in contact_pairs if a and b]
    dur_verdict = ("holds" if ddur and max(abs(x) for x in ddur) < 0.3 and all(a and b for a, b in contact_pairs)
                   else "does NOT hold")
    lines += ["", "## Contacts (the slave touching an obstacle)", "",
              f"Paired by time (the {d5:g} ms one starting {(d5 - d0) / 1000:g} s later, within {window:g} s).", "",
              f"| contact | start ({d0:g} ms) | duration ({d0:g} ms) | start ({d5:g} ms) | duration ({d5:g} ms) |",
              "| --- | --- | --- | --- | --- |"]
    for k, (a, b) in enumerate(contact_pairs):
        lines.append(f"| {k + 1} | {_fmt(a and a['start_s'])} | {_fmt(a and a['end_s'] - a['start_s'])} | "
                     f"{_fmt(b and b['start_s'])} | {_fmt(b and b['end_s'] - b['start_s'])} |")
    q0, q5 = s0.get("contact_quality"), s5.get("contact_quality")
    if q0 and q5:
        lines += ["", "| contact quality | " + f"{d0:g} ms | {d5:g} ms |", "| --- | --- | --- |",
                  f"| peak contact force (sponges), N | {q0['peak_force_n']:.2f} | {q5['peak_force_n']:.2f} |",
                  f"| largest penetration, mm | {q0['max_penetration_mm']:.2f} | {q5['max_penetration_mm']:.2f} |",
                  f"| chatter, slave torque change per tick in contact, rms / max, mN·m | "
                  f"{1e3 * q0.get('chatter_slave_nm', {}).get('rms', 0):.2f} / {1e3 * q0.get('chatter_slave_nm', {}).get('max', 0):.1f} | "
                  f"{1e3 * q5.get('chatter_slave_nm', {}).get('rms', 0):.2f} / {1e3 * q5.get('chatter_slave_nm', {}).get('max', 0):.1f} |",
                  f"| chatter, master torque, rms / max, mN·m | "
                  f"{1e3 * q0.get('chatter_master_nm', {}).get('rms', 0):.2f} / {1e3 * q0.get('chatter_master_nm', {}).get('max', 0):.1f} | "
                  f"{1e3 * q5.get('chatter_master_nm', {}).get('rms', 0):.2f} / {1e3 * q5.get('chatter_master_nm', {}).get('max', 0):.1f} |",
                  f"| contact ticks with the slave torque saturated | {100 * q0.get('saturated_fraction', 0):.1f} % | "
                  f"{100 * q5.get('saturated_fraction', 0):.1f} % |"]
    lines += ["", "## The paper's claims (Section 5.1), checked", "",
              f"* *No torque is applied to the master while no obstacle is met* — {'holds' if free_zero else 'does NOT hold'}: "
              f"tau_h is exactly 0 at every tick of free motion at both delays." if free_zero else
              "* *No torque is applied to the master while no obstacle is met* — does NOT hold (see the table).",
              f"* *The master's torque comes later under delay* — each feedback episode starts "
              f"{_fmt(min(onsets) if onsets else None)}–{_fmt(max(onsets) if onsets else None)} s later at {d5:g} ms than at {d0:g} ms: "
              f"the forward delay brings the slave to the obstacle {d5 / 1000:g} s later and the return delay brings its error back "
              f"another {d5 / 1000:g} s later. Counted from the slave's contact, the master's feedback starts "
              f"{_fmt(min(extra_lag) if extra_lag else None)}–{_fmt(max(extra_lag) if extra_lag else None)} s later than at "
              f"{d0:g} ms (the return delay is {d5 / 1000:g} s).",
              f"* *The added delay has no obvious effect on t_e* — {te_verdict}: t_e at {d5:g} ms is within a factor "
              f"{_fmt(worst_ratio)} of t_e at {d0:g} ms over {len(ratios)} paired episodes "
              f"({n_ep0} episodes at {d0:g} ms, {n_ep5} at {d5:g} ms, {unpaired} without a partner in time; criterion: "
              f"the same episodes, each within 1.5).",
              f"* *The delay does not change how long the contacts last* (implied by the claim on t_e) — {dur_verdict}: "
              f"the contact durations differ by {_fmt(min(ddur) if ddur else None)} to {_fmt(max(ddur) if ddur else None)} s "
              f"between the two delays (criterion: within 0.3 s). With a scripted operator this holds by construction (the "
              f"script sets the durations); an operator who reacts to the feedback feels a contact a round trip later and "
              f"leaves it later.",
              "* *The slave follows the master in free motion* — max |e_m| in free motion "
              + ", ".join(f"joint {j}: {_fmt(max(s0['joints'][f'joint{j}']['free']['max_abs_deg'] or 0, s5['joints'][f'joint{j}']['free']['max_abs_deg'] or 0))}°" for j in (1, 2, 3))
              + " (the paper reports about [2, 6, 6]°).", ""]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="teleop-study", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="config/scenarios/paper.yaml")
    p.add_argument("--mode", choices=("virtual", "realtime"), default="virtual")
    p.add_argument("--out", default="out/study")
    p.add_argument("--delays", default=None,
                   help="delays each way, ms: two (default 0,500); with --schemes any number (default 0,100,250,500,1000)")
    p.add_argument("--scheme", choices=scheme_names(), help="the scheme of both sides for the two-delay study (over control.scheme)")
    p.add_argument("--schemes", help="compare these schemes (comma list of paper,tdpa,wave) at every delay, on "
                   "every --scenarios, virtual: DIR/compare.md with figures")
    p.add_argument("--scenarios", help="with --schemes: comma list of scenario files (default: --scenario)")
    p.add_argument("--jitter-ms", type=float, default=0.0, help="with --schemes: jitter 0..J ms each way")
    p.add_argument("--loss", type=float, default=0.0, help="with --schemes: loss probability each way")
    p.add_argument("--workers", type=int, default=None, help="with --schemes: processes (default: the CPUs)")
    p.add_argument("--master-config", default="config/master.yaml")
    p.add_argument("--slave-config", default="config/slave.yaml")
    p.add_argument("--compare-gravity", action="store_true",
                   help="also run with control.gravity_compensation: always, and compare the feedback's direction")
    return p


def feedback_direction(trace_csv: Path, eps_deg=(3.0, 7.0, 7.0), always: bool = False) -> list[float | None]:
    """Per joint, of the ticks where eq 25's feedback is on (|e_m| past the threshold), the
    fraction in which it pulls the master toward the slave (the same sign as e_m); with
    ``always``, the feedback is tau_h minus the N̂(θm) applied at every tick."""
    import numpy as np

    from ..model.dynamics import OmniParameters, gravity3
    from .trace import joint_cols
    d = np.loadtxt(trace_csv, delimiter=",", skiprows=1, ndmin=2)
    e, tau = d[:, joint_cols("e_m")], d[:, joint_cols("tau_h")].copy()
    if always:
        k = OmniParameters().k
        n = np.array([gravity3(k, q2, q3) for q2, q3 in d[:, joint_cols("q_m")][:, 1:3]])  # (joints 2 and 3)
        tau -= n
    out = []
    for j in range(3):
        on = np.abs(e[:, j]) >= np.radians(eps_deg[j])
        on &= np.abs(tau[:, j]) > 1e-12
        out.append(round(float((np.sign(tau[on, j]) == np.sign(e[on, j])).mean()), 3) if on.any() else None)
    return out


@quits_cleanly("teleop-study")
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.schemes:
        return _compare(args)
    try:
        delays = [float(x) for x in (args.delays or "0,500").split(",")]
        assert len(delays) == 2
    except (ValueError, AssertionError):
        print(f"teleop-study: --delays must be two numbers like 0,500; got {args.delays!r}", file=sys.stderr)
        return EXIT_CONFIG
    out = _output_dir(args.out)
    if out is None:
        return EXIT_CONFIG
    dirs = {}
    for i, d in enumerate(delays):
        sub = out / f"delay_{int(d)}ms"
        print(f"[{i + 1}/2] {args.mode} run at {d:g} ms each way -> {sub}", file=sys.stderr)
        rc = _run(args.mode, args.scenario, d, sub, ["--master-config", args.master_config,
                                                      "--slave-config", args.slave_config]
                  + (["--scheme", args.scheme] if args.scheme else []))
        if rc != 0:
            return rc
        dirs[d] = sub
    report = build_report(dirs, args.scenario, args.mode)
    if args.compare_gravity:
        import yaml

        from ..settings.reader import load_yaml
        cfg = load_yaml(args.master_config)
        cfg.setdefault("control", {})["gravity_compensation"] = "always"
        always_cfg = out / "master_gravity_always.yaml"
        out.mkdir(parents=True, exist_ok=True)
        always_cfg.write_text(yaml.safe_dump(cfg))
        rows = ["", "## Gravity compensation at the master: as printed (thresholded) against always", "",
                "`control.gravity_compensation: thresholded` is eq 25 as printed (N̂(θm) only inside the torque of a "
                "joint past its threshold); `always` applies N̂(θm) at every tick and eq 25's remainder past the threshold. "
                "Per joint: of the ticks with feedback, the fraction in which it pulls the master toward the slave "
                "(restoring).", "",
                "| delay | form | joint 1 | joint 2 | joint 3 |", "| --- | --- | --- | --- | --- |"]
        for d in delays:
            sub = out / f"delay_{int(d)}ms_gravity_always"
            rc = _run(args.mode, args.scenario, d, sub, ["--master-config", str(always_cfg),
                                                         "--slave-config", args.slave_config, "--no-figures"])
            if rc != 0:
                return rc
            for form, path, always in (("thresholded", dirs[d], False), ("always", sub, True)):
                fr = feedback_direction(path / "trace.csv", always=always)
                rows.append(f"| {d:g} ms | {form} | " + " | ".join("–" if x is None else f"{100 * x:.0f} %" for x in fr) + " |")
        report += "\n".join(rows) + "\n"
    (out / "report.md").write_text(report)
    print(f"wrote {out / 'report.md'}", file=sys.stderr)
    return 0


def _output_dir(path: str) -> Path | None:
    """The study's --out, created; None (its one-line error printed) when it cannot be."""
    try:
        return output_dir(path)
    except ConfigError as exc:
        print(f"teleop-study: {exc}", file=sys.stderr)
        return None


def _compare(args) -> int:
    from .compare import run_compare
    schemes = [x.strip() for x in args.schemes.split(",") if x.strip()]
    bad = [x for x in schemes if x not in scheme_names()]
    if bad or not schemes:
        print(f"teleop-study: --schemes: unknown {bad or args.schemes!r}; known: {', '.join(scheme_names())}", file=sys.stderr)
        return EXIT_CONFIG
    try:
        delays = [float(x) for x in (args.delays or "0,100,250,500,1000").split(",")]
        assert delays and all(0.0 <= d <= 5000.0 for d in delays)
    except (ValueError, AssertionError):
        print(f"teleop-study: --delays must be numbers 0..5000 like 0,100,500; got {args.delays!r}", file=sys.stderr)
        return EXIT_CONFIG
    for flag, v, ok in (("--jitter-ms", args.jitter_ms, 0.0 <= args.jitter_ms <= 1000.0),
                        ("--loss", args.loss, 0.0 <= args.loss < 1.0),
                        ("--workers", args.workers, args.workers is None or args.workers >= 1)):
        if not ok:
            print(f"teleop-study: {flag}: out of range, got {v}", file=sys.stderr)
            return EXIT_CONFIG
    if args.mode != "virtual":
        print("teleop-study: --schemes runs virtual mode only (--mode virtual)", file=sys.stderr)
        return EXIT_CONFIG
    scenarios = [x.strip() for x in (args.scenarios or args.scenario).split(",") if x.strip()]
    for sc in scenarios:
        if not Path(sc).is_file():
            print(f"teleop-study: --scenarios: {sc} is not a file", file=sys.stderr)
            return EXIT_CONFIG
    out = _output_dir(args.out)
    if out is None:
        return EXIT_CONFIG
    run_compare(scenarios, schemes, delays, args.jitter_ms, args.loss, out, args.master_config, args.slave_config,
                args.workers)
    print(f"wrote {out / 'compare.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
