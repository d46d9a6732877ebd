"""Entry point of both daemons (``teleop-master``, ``teleop-slave``): parse, build, run, exit code.

Exit codes: 0 after a clean stop (duration, signal), 2 when the daemon cannot start
(bad configuration, unusable address or device), with one line naming the cause.
"""

from __future__ import annotations

import asyncio
import logging
import sys

from ..core.protocol import Endpoint
from ..hal.device import DeviceError
from ..settings.build import build_device, build_side
from ..settings.cli import StartError, build_parser, load
from ..settings.network import read_key
from ..settings.reader import EXIT_CONFIG, ConfigError
from .daemon import Daemon


def run_daemon(role: str, argv: list[str] | None = None) -> int:
    args = build_parser(role).parse_args(argv)
    logging.basicConfig(level=getattr(logging, args.log_level, logging.INFO),
                        format=f"%(asctime)s {role} %(levelname)s %(message)s", stream=sys.stderr)
    prog = f"teleop-{role}"
    try:
        cfg, net, scenario, run = load(args, role)
        key = read_key(net.key_file, cfg.path) if net.key_file else None
        endpoint = Endpoint(role, link_timeout_s=net.link_timeout_ms / 1000.0, key=key,
                            max_age_s=net.max_age_s, hello_interval_s=net.hello_interval_ms / 1000.0,
                            scheme=cfg.scheme.code)
        del key
        side = build_side(cfg, endpoint, build_device(cfg, scenario), logging.getLogger(f"teleop.{role}"))
        daemon = Daemon(side, cfg, net, run)
    except (ConfigError, StartError, DeviceError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    try:
        import uvloop
        runner = uvloop.run
    except ImportError:  # documented fallback: the standard loop
        logging.getLogger(f"teleop.{role}").warning("uvloop not installed; using the standard asyncio loop")
        runner = asyncio.run
    try:
        return runner(daemon.run())
    except StartError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        return 0
