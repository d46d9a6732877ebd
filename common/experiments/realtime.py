"""``teleop-experiment --mode realtime``: both daemons as processes on loopback, traces merged;
``report``: the merge alone, for daemons run elsewhere (``teleop-report``, the compose run).

The merged ``DIR/trace.csv`` has the columns of virtual mode, ``t`` counted from the
moment the master's simulated operator started its script (the link came up);
each master row is paired with the slave row nearest in time (both daemons run
on this host's monotonic clock).  ``DIR/summary.json`` holds the same figures of
merit as virtual mode plus both daemons' own summaries.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from ..settings.reader import EXIT_CONFIG, output_dir
from .metrics import scheme_metrics, summarize
from .trace import COL, joint_cols, merge_traces, write_summary, write_trace

STARTUP_MARGIN_S = 3.0


def udp_port_taken(port: int) -> str | None:
    """Why the daemons could not bind this loopback port (in use, out of range), else None."""
    import errno
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OverflowError:
            return "not a port number (1..65535)"
        except OSError as exc:
            return "the port is in use (is another daemon running?)" if exc.errno == errno.EADDRINUSE else str(exc)
    return None


def daemon_cause(out: Path, role: str) -> str:
    """A daemon's own one-line cause from its log: its ``teleop-ROLE:`` line (a refused start
    says it last), else its last line."""
    try:
        lines = (out / f"{role}.log").read_text(errors="replace").strip().splitlines()
    except OSError:
        return "(no log)"
    own = [ln for ln in lines if ln.startswith(f"teleop-{role}:")]
    return (own or lines or [""])[-1]


def run_realtime(args, scenario, mcfg, scfg, request) -> int:
    out = output_dir(args.out)
    delay = scenario.delay_ms if args.delay_ms is None else args.delay_ms
    try:
        mport, sport = (int(x) for x in args.ports.split(","))
    except ValueError:
        print(f"teleop-experiment: --ports must be two integers MASTER,SLAVE, got {args.ports!r}", file=sys.stderr)
        return EXIT_CONFIG
    for port in (mport, sport):  # claimed before any work: a busy port is one line, at once
        if cause := udp_port_taken(port):
            print(f"teleop-experiment: --ports: cannot bind UDP 127.0.0.1:{port}: {cause}", file=sys.stderr)
            return EXIT_CONFIG
    live = None
    fox = getattr(args, "foxglove_port", None)
    if fox is not None:  # the pair's one live view, served from here (common.experiments.live)
        from ..runtime.ports import FOXGLOVE_HOST, claim_tcp_port
        from ..settings.cli import StartError
        from .live import PairLiveView
        from .trace import _scene
        try:
            claim_tcp_port(FOXGLOVE_HOST, fox, "--foxglove-port")
            live = PairLiveView(fox, out, mcfg.thresholds.eps, _scene(scenario.obstacles))
        except (StartError, RuntimeError) as exc:
            print(f"teleop-experiment: {exc}", file=sys.stderr)
            return EXIT_CONFIG
        print(f"teleop-experiment: live view of both sides on ws://{FOXGLOVE_HOST}:{fox} (Foxglove: Open "
              "connection, Foxglove WebSocket)", file=sys.stderr, flush=True)
    duration = scenario.duration_s + STARTUP_MARGIN_S
    common = ["--scenario", args.scenario, "--delay-ms", str(delay), "--duration", str(duration)]
    if getattr(args, "scheme", None):
        common += ["--scheme", args.scheme]
    procs = {}
    logs = {}
    request.defer()  # a Ctrl-C or SIGTERM from here: the daemons stop, what they recorded is merged
    for role, cfg, listen, peer in (("slave", args.slave_config, sport, mport), ("master", args.master_config, mport, sport)):
        logs[role] = open(out / f"{role}.log", "w")
        cmd = [sys.executable, "-m", role, "--config", cfg, "--listen", f"127.0.0.1:{listen}",
               "--peer", f"127.0.0.1:{peer}", "--record", str(out / f"{role}.csv"),
               "--summary-json", str(out / f"{role}.json")] + common
        procs[role] = subprocess.Popen(cmd, stdout=logs[role], stderr=subprocess.STDOUT)
    t0 = time.monotonic()
    bar = None
    if not args.quiet and sys.stderr.isatty():
        from .progress import terminal_bar
        bar = terminal_bar(round(duration), unit="s", desc="realtime (both daemons)",
                           bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} s [{elapsed}<{remaining}]")
    next_line = t0 + 10.0
    failed = None
    try:
        while [p.poll() for p in procs.values()].count(None):  # (every one polled: a failed one is seen)
            el = time.monotonic() - t0
            if bar is not None:
                bar.n = min(duration, round(el, 1))
                bar.refresh()
            elif not args.quiet and time.monotonic() >= next_line:  # a pipe: a plain line every 10 s
                print(f"teleop-experiment: realtime run {el:.0f}/{duration:.0f} s", file=sys.stderr, flush=True)
                next_line += 10.0
            failed = failed or next((r for r, p in procs.items() if p.returncode), None)
            if live is not None:
                live.poll()
            if failed or request() or el > duration + 30:  # one daemon failed (a busy port): the other
                for p in procs.values():                  # waits for nothing; stop it now
                    if p.poll() is None:
                        p.send_signal(signal.SIGTERM)
                break
            time.sleep(0.2)
        for p in procs.values():
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    finally:
        for f in logs.values():
            f.close()
        if live is not None:
            live.poll()  # the last rows
            live.close()
    if bar is not None:
        bar.close()
    wall = time.monotonic() - t0
    codes = {r: p.returncode for r, p in procs.items()}
    if failed or (any(codes.values()) and not request()):
        for role in ([failed] if failed else []) + [r for r in codes if r != failed]:
            if codes[role] and (codes[role] > 0 or role == failed):
                print(f"teleop-experiment: the {role} daemon exited with {codes[role]}: {daemon_cause(out, role)}",
                      file=sys.stderr)
        return 1 if not failed or codes[failed] != EXIT_CONFIG else EXIT_CONFIG
    if request():
        print(f"teleop-experiment: interrupted ({request.name}) after {wall:.1f} s of the {duration:.0f} s run; "
              "merging what the daemons recorded", file=sys.stderr)
        try:
            summary = report(out, scenario, mcfg, delay, figures=not args.no_figures, interrupted=True)
        except (RuntimeError, OSError, ValueError) as exc:  # the link never came up: nothing to merge
            print(f"teleop-experiment: {out}: nothing to merge ({exc})", file=sys.stderr)
            return request.exit_code
        print(f"wrote {out / 'trace.csv'} and {out / 'summary.json'} (interrupted: true, "
              f"{summary['duration_s']:.1f} s of run)", file=sys.stderr)
        return request.exit_code
    summary = report(out, scenario, mcfg, delay, figures=not args.no_figures)
    rec = getattr(args, "record", None)
    if rec:
        from .trace import mcap_from_daemons
        if rec.endswith(".csv"):
            write_trace(Path(rec), merge_traces(out / "master.csv", out / "slave.csv"))
        else:
            mcap_from_daemons(Path(rec), out / "master.csv", out / "slave.csv", mcfg.thresholds.eps,
                              {"run": {"scenario": scenario.name, "mode": "realtime", "delay_ms_each_way": delay,
                                       "clock": "CLOCK_MONOTONIC of this host"},
                               "summary": {k: v for k, v in summary.items() if k != "daemons"}},
                              obstacles=scenario.obstacles)
    print(f"wrote {out / 'trace.csv'} and {out / 'summary.json'}", file=sys.stderr)
    return 0


def report(out: Path, scenario, mcfg, delay_ms: float, figures: bool = True, interrupted: bool = False) -> dict:
    """The merged run of two daemons' files in ``out`` (master.csv, slave.csv, master.json,
    slave.json): trace.csv, summary.json and the figures, as ``make demo`` leaves them.
    ``interrupted``: the run was cut short (a Ctrl-C); the summary says so, with the duration
    the trace reached, not the scenario's (and so does a daemon stopped by a signal early)."""
    trace = merge_traces(out / "master.csv", out / "slave.csv")
    trace = trace[trace[:, COL["t"]] <= scenario.duration_s]
    write_trace(out / "trace.csv", trace)
    summary = summarize(trace[:, COL["t"]], trace[:, joint_cols("e_m")], trace[:, joint_cols("tau_h")],
                        trace[:, COL["contact"]], mcfg.thresholds.eps, back_delay_s=delay_ms / 1000.0, startup_s=scenario.startup_s)
    daemons = {r: json.loads((out / f"{r}.json").read_text()) for r in ("master", "slave")}
    reached = float(trace[-1, COL["t"]]) if len(trace) else 0.0
    # a daemon stopped by a signal before the scenario's end is a run cut short too
    interrupted = interrupted or (reached < scenario.duration_s - 0.5 and any(
        str(d.get("exit_reason", "")).startswith("signal_") for d in daemons.values()))
    summary.update({"scenario": scenario.name, "mode": "realtime", "delay_ms_each_way": delay_ms,
                    "rate_hz": mcfg.rate_hz, "ticks": int(len(trace)),
                    "duration_s": round(reached, 3) if interrupted else scenario.duration_s,
                    "interrupted": interrupted, "planned_duration_s": scenario.duration_s,
                    "daemons": daemons, "startup_s": scenario.startup_s,
                    "scheme": {"name": mcfg.scheme.name,
                               **scheme_metrics(trace, mcfg.model.build().params.k, delay_ms / 1000.0,
                                                scenario.startup_s)}})
    write_summary(out / "summary.json", summary)
    if figures:
        from .plot import plot_dir
        plot_dir(out)
    return summary
