"""``python -m master``, ``teleop-master``: the master daemon (common.runtime.main)."""

import sys

from common.runtime.main import run_daemon


def main(argv=None) -> int:
    return run_daemon("master", argv)


if __name__ == "__main__":
    sys.exit(main())
