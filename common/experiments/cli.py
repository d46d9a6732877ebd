"""``teleop-experiment``: run a scenario with the master and slave sides.

``--mode virtual`` runs both sides in one process on a simulated link in virtual time
(``common.experiments.virtual``): deterministic, the same inputs give the same trace
byte for byte.  ``--mode realtime`` runs the two daemons as processes over loopback UDP
(``common.experiments.realtime``).  The delay is applied each way.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import shutil
import sys
from pathlib import Path

from ..core.schemes import scheme_names
from ..runtime.interrupts import Interrupted, StopRequest
from .trace_writer import TraceWriter

log = logging.getLogger("teleop.experiment")


PORTS_HELP = "realtime mode: master,slave UDP ports on loopback"


class _Parser(argparse.ArgumentParser):
    """Defaults that come from the settings' schema are written into the help only when the
    help is shown: the schema's modules are not imported before the trace writer starts."""

    def format_help(self) -> str:
        from ..settings.network import default_ports
        for action in self._actions:
            if action.dest == "ports":
                action.help = f"{PORTS_HELP} (default {default_ports()}: the sides' network.listen defaults)"
        return super().format_help()


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="teleop-experiment", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", required=True, help="scenario YAML (config/scenarios/*.yaml)")
    p.add_argument("--delay-ms", type=float, default=None,
                   help="injected delay each way in ms (default: the scenario's delay_ms)")
    p.add_argument("--mode", choices=("virtual", "realtime"), default="virtual")
    p.add_argument("--out", required=True, help="output directory for trace.csv and summary.json")
    p.add_argument("--master-config", default="config/master.yaml",
                   help="the master's YAML (default config/master.yaml: the working directory's, else the shipped one)")
    p.add_argument("--slave-config", default="config/slave.yaml",
                   help="the slave's YAML (default config/slave.yaml: the working directory's, else the shipped one)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--scheme", choices=scheme_names(), help="bilateral scheme for both sides, over control.scheme")
    p.add_argument("--ports", help=PORTS_HELP)
    p.add_argument("--no-figures", action="store_true", help="do not draw joint1.png..joint3.png")
    p.add_argument("--record", help="also write the merged run here: PATH.csv (the trace) or PATH.mcap "
                                    "(ROS 2 messages, docs/recording.md)")
    p.add_argument("--foxglove-port", type=int, metavar="P",
                   help="realtime mode: both sides live to Foxglove on ws://127.0.0.1:P, one connection "
                        "(docs/recording.md)")
    return p


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    request = StopRequest()  # Ctrl-C, SIGTERM: an end, never a traceback (interrupts.py)
    writer = None
    try:
        with request.installed():
            # a virtual run's trace.csv and figures are made by a process of its own: started first,
            # it imports numpy and matplotlib while this one imports its modules and reads the files
            writer = TraceWriter(Path(args.out), figures=not args.no_figures) if args.mode == "virtual" else None
            try:
                code = _run(args, writer, request)
            except BaseException:
                if writer is not None:
                    writer.abort()
                raise
    except Interrupted as exc:  # before the run began (or while a realtime run's daemons started)
        print(f"teleop-experiment: interrupted ({exc.name}) before the run began; nothing written", file=sys.stderr)
        return exc.exit_code
    if code != 0 and writer is not None and writer.proc.returncode is None:
        writer.abort()
    return code


def _run(args, writer: TraceWriter | None, request: StopRequest) -> int:
    from ..model import compiled
    from ..settings.network import read_net
    from ..settings.reader import EXIT_CONFIG, ConfigError, output_dir  # (numpy and the rest: after the writer starts)
    from ..settings.scenario import MAX_DELAY_MS, load_scenario
    from ..settings.side import load_side_config
    from .plot import figure_header
    from .trace import write_summary

    if args.delay_ms is not None and not (0.0 <= args.delay_ms <= MAX_DELAY_MS and math.isfinite(args.delay_ms)):
        print(f"teleop-experiment: --delay-ms must be within 0..{MAX_DELAY_MS:g}, got {args.delay_ms}",
              file=sys.stderr)
        return EXIT_CONFIG
    try:
        scenario = load_scenario(args.scenario)
        mcfg = load_side_config(args.master_config, "master", scheme=args.scheme)
        scfg = load_side_config(args.slave_config, "slave", scheme=args.scheme)
        if mcfg.scheme.name != scfg.scheme.name:
            raise ConfigError(scfg.path, "control.scheme", f"is {scfg.scheme.name!r} but the master's "
                              f"({mcfg.path}) is {mcfg.scheme.name!r}: both sides must run one scheme")
        for cfg in (mcfg, scfg):
            read_net(cfg.extra.get("network"), cfg.role, cfg.path)
        if args.foxglove_port is not None and not 0 < args.foxglove_port < 65536:
            raise ConfigError("command line", "--foxglove-port", f"must be 1..65535, got {args.foxglove_port}")
        if args.foxglove_port is not None and args.mode != "realtime":
            raise ConfigError("command line", "--foxglove-port", "needs --mode realtime (a virtual run is faster "
                              "than real time: record it with --record PATH.mcap and open the file)")
        if args.record is not None:  # claimed at the start: a run never ends in an error it could have had first
            from ..settings.cli import check_output_path
            check_output_path(args.record, "--record")
        if args.mode == "realtime":
            from ..settings.network import default_ports
            from .realtime import run_realtime
            args.ports = args.ports or default_ports()
            return run_realtime(args, scenario, mcfg, scfg, request)
        assert writer is not None
        if mcfg.backend != "simulated" or scfg.backend != "simulated":
            raise ConfigError(mcfg.path if mcfg.backend != "simulated" else scfg.path, "device.backend",
                              "virtual mode needs the simulated backend")
        from .virtual import run_virtual
        if args.record is not None and not args.record.endswith((".csv", ".mcap")):
            raise ConfigError("command line", "--record", f"must end in .csv or .mcap, got {args.record!r}")
        out = output_dir(args.out)
        delay_ms = scenario.delay_ms if args.delay_ms is None else args.delay_ms
        log.info("virtual run of %s, delay %.0f ms each way, loop modules %s", scenario.name, delay_ms,
                 compiled.status())
        if stale := compiled.stale_warning():
            log.warning("%s", stale)
        writer.begin(figure_header(scenario.name, delay_ms, mcfg.thresholds.eps, scenario.duration_s))
        request.defer()  # from here a signal ends the loop where it is, and the files are written whole
        res = run_virtual(scenario, mcfg, scfg, delay_ms, progress=not args.quiet and sys.stderr.isatty(),
                          extra=bool(args.record and args.record.endswith(".mcap")), on_rows=writer.rows,
                          on_end=writer.end, stop=request)
    except ConfigError as exc:
        print(f"teleop-experiment: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    try:
        write_summary(out / "summary.json", res.summary)
    except OSError as exc:
        print(f"teleop-experiment: cannot write {out / 'summary.json'}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    try:
        writer.finish()
    except RuntimeError as exc:  # the writer's own reason (a full disk, a figure that cannot be written)
        print(f"teleop-experiment: {out}: {exc}", file=sys.stderr)
        return 1
    if args.record:
        record(Path(args.record), res, scenario, mcfg, out / "trace.csv")
    for f in res.summary["faults"]:
        log.error("%s", f)
    if res.summary["interrupted"]:
        print(f"teleop-experiment: interrupted ({request.name}) at {res.summary['simulated_s']:g} s of "
              f"{scenario.duration_s:g} s simulated ({res.wall_s:.1f} s wall); wrote {out} (summary.json says "
              "interrupted: true)", file=sys.stderr)
        return request.exit_code
    log.info("%d ticks in %.2f s wall (%.1fx real time); wrote %s", res.summary["ticks"], res.wall_s,
             res.summary["speed_x_realtime"] or 0.0, out)
    return 0


def record(path: Path, res, scenario, mcfg, trace_csv: Path) -> None:
    if path.suffix == ".csv":
        shutil.copyfile(trace_csv, path)  # the same rows: trace.csv as written
    else:
        from .trace import write_mcap
        n = write_mcap(path, res.trace, res.extra, mcfg.thresholds.eps,
                       {"run": {"scenario": scenario.name, "scenario_file": scenario.path, "mode": "virtual",
                                "delay_ms_each_way": res.summary["delay_ms_each_way"], "rate_hz": mcfg.rate_hz,
                                "clock": "run time from 0"},
                        "summary": {k: v for k, v in res.summary.items() if k not in ("wall_s", "speed_x_realtime")}},
                       obstacles=scenario.obstacles)
        log.info("wrote %s (%d messages)", path, n)


def entry() -> None:
    """The ``teleop-experiment`` command.  A virtual run leaves without the interpreter's
    teardown of numpy and the compiled modules (some 30 ms of a 1.2-1.5 s command): its files
    are written, synced and closed by then, and its log and streams are flushed here."""
    args = build_parser().parse_args()
    code = run(args)
    if args.mode != "virtual":  # the daemons' runner: the usual exit
        sys.exit(code)
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    entry()
