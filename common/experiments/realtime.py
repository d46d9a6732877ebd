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
from .trace import merge_traces, write_summary, write_trace

STARTUP_MARGIN_S = 3.0


def run_realtime(args, scenario, mcfg, scfg) -> int:
    out = output_dir(args.out)
    delay = scenario.delay_ms if args.delay_ms is None else args.delay_ms
    try:
        mport, sport = (int(x) for x in args.ports.split(","))
    except ValueError:
        print(f"teleop-experiment: --ports must be two integers MASTER,SLAVE, got {args.ports!r}", file=sys.stderr)
        return EXIT_CONFIG
    duration = scenario.duration_s + STARTUP_MARGIN_S
    common = ["--scenario", args.scenario, "--delay-ms", str(delay), "--duration", str(duration)]
    if getattr(args, "scheme", None):
        common += ["--scheme", args.scheme]
    procs = {}
    logs = {}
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
    try:
        while any(p.poll() is None for p in procs.values()):
            el = time.monotonic() - t0
            if bar is not None:
                bar.n = min(duration, round(el, 1))
                bar.refresh()
            elif not args.quiet and time.monotonic() >= next_line:  # a pipe: a plain line every 10 s
                print(f"teleop-experiment: realtime run {el:.0f}/{duration:.0f} s", file=sys.stderr, flush=True)
                next_line += 10.0
            if el > duration + 30:
                for p in procs.values():
                    p.send_signal(signal.SIGTERM)
            time.sleep(0.2)
    except KeyboardInterrupt:
        for p in procs.values():
            p.send_signal(signal.SIGTERM)
        for p in procs.values():
            p.wait(timeout=10)
    finally:
        for f in logs.values():
            f.close()
    if bar is not None:
        bar.close()
    codes = {r: p.returncode for r, p in procs.items()}
    if any(codes.values()):
        for role, code in codes.items():
            if code:
                tail = (out / f"{role}.log").read_text().strip().splitlines()[-1:] or [""]
                print(f"teleop-experiment: the {role} daemon exited with {code}: {tail[0]}", file=sys.stderr)
        return 1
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


def report(out: Path, scenario, mcfg, delay_ms: float, figures: bool = True) -> dict:
    """The merged run of two daemons' files in ``out`` (master.csv, slave.csv, master.json,
    slave.json): trace.csv, summary.json and the figures, as ``make demo`` leaves them."""
    trace = merge_traces(out / "master.csv", out / "slave.csv")
    trace = trace[trace[:, 0] <= scenario.duration_s]
    write_trace(out / "trace.csv", trace)
    summary = summarize(trace[:, 0], trace[:, 7:10], trace[:, 16:19], trace[:, 19], mcfg.thresholds.eps,
                        back_delay_s=delay_ms / 1000.0, startup_s=scenario.startup_s)
    daemons = {r: json.loads((out / f"{r}.json").read_text()) for r in ("master", "slave")}
    summary.update({"scenario": scenario.name, "mode": "realtime", "delay_ms_each_way": delay_ms,
                    "rate_hz": mcfg.rate_hz, "ticks": int(len(trace)), "duration_s": scenario.duration_s,
                    "daemons": daemons, "startup_s": scenario.startup_s,
                    "scheme": {"name": mcfg.scheme.name,
                               **scheme_metrics(trace, mcfg.model.build().params.k, delay_ms / 1000.0,
                                                scenario.startup_s)}})
    write_summary(out / "summary.json", summary)
    if figures:
        from .plot import plot_dir
        plot_dir(out)
    return summary
