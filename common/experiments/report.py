"""``teleop-report DIR``: merge what two daemons left in DIR into what ``make demo`` leaves.

DIR holds ``master.csv``, ``slave.csv``, ``master.json`` and ``slave.json`` (the daemons'
``--record`` and ``--summary-json``, run anywhere: two hosts, two containers); this writes
``trace.csv``, ``summary.json`` and ``joint1.png``..``joint3.png`` there.  The compose run's
``report`` service calls it once both daemons have exited successfully.  Exit 2, with one
line, when a file is missing or a daemon did not finish cleanly.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..settings.reader import EXIT_CONFIG, ConfigError
from ..settings.scenario import load_scenario
from ..settings.side import load_side_config
from .realtime import report
from ..runtime.interrupts import quits_cleanly


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="teleop-report", description=__doc__.splitlines()[0])
    p.add_argument("dir", help="directory with master.csv, slave.csv, master.json, slave.json")
    p.add_argument("--scenario", required=True, help="the scenario the daemons ran")
    p.add_argument("--master-config", default="config/master.yaml", help="for the thresholds of eq 25")
    p.add_argument("--no-figures", action="store_true", help="do not draw joint1.png..joint3.png")
    return p


@quits_cleanly("teleop-report")
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = Path(args.dir)
    prog = "teleop-report"
    for name in ("master.csv", "slave.csv", "master.json", "slave.json"):
        if not (out / name).is_file():
            print(f"{prog}: {out / name}: file not found (did both daemons run with --record and "
                  "--summary-json into this directory?)", file=sys.stderr)
            return EXIT_CONFIG
    sums = {r: json.loads((out / f"{r}.json").read_text()) for r in ("master", "slave")}
    for role, s in sums.items():
        if s.get("exit_reason") not in ("duration", "signal_SIGTERM", "signal_SIGINT"):
            print(f"{prog}: the {role} daemon ended with {s.get('exit_reason')!r}, not a clean stop", file=sys.stderr)
            return EXIT_CONFIG
    try:
        scenario = load_scenario(args.scenario)
        mcfg = load_side_config(args.master_config, "master")
    except ConfigError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    delay = float(sums["master"]["injected"]["delay_ms"])
    try:
        summary = report(out, scenario, mcfg, delay, figures=not args.no_figures)
    except RuntimeError as exc:  # the link never came up: nothing to merge
        print(f"{prog}: {exc}", file=sys.stderr)
        return 1
    print(f"{prog}: wrote {out / 'trace.csv'}, {out / 'summary.json'}"
          f"{'' if args.no_figures else ' and joint1-3.png'}; {summary['ticks']} ticks, "
          f"one-way delay p50 {sums['master']['one_way_delay_ms']['p50']} / {sums['slave']['one_way_delay_ms']['p50']} ms "
          "(at the master / slave)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
