"""``python -m common.runtime.health STATUS_FILE [--max-age S]``: exit 0 if a daemon's status file is fresh.

The daemons rewrite their ``--status-file`` once a second (atomically); a container
healthcheck runs this to tell a live loop from a hung or dead one.
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m common.runtime.health")
    p.add_argument("status_file")
    p.add_argument("--max-age", type=float, default=3.0, help="seconds")
    args = p.parse_args(argv)
    try:
        with open(args.status_file) as f:
            st = json.load(f)
    except (OSError, ValueError) as exc:
        print(f"unhealthy: {args.status_file}: {exc}")
        return 1
    age = time.time() - float(st.get("wall_time", 0.0))
    if age > args.max_age:
        print(f"unhealthy: status is {age:.1f} s old")
        return 1
    print(f"healthy: {st.get('role')} tick {st.get('ticks')} link {st.get('link')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
