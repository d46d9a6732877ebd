"""``python -m slave``, ``teleop-slave``: the slave daemon (common.runtime.main)."""

import sys

from common.runtime.main import run_daemon


def main(argv=None) -> int:
    return run_daemon("slave", argv)


if __name__ == "__main__":
    sys.exit(main())
