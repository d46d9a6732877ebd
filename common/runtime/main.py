"""Entry point of both daemons (``teleop-master``, ``teleop-slave``): parse, build, run, exit code.

Exit codes: 0 after a clean stop (duration, signal), 2 when the daemon cannot start
(bad configuration, unusable address or device), with one line naming the cause.
"""

from __future__ import annotations

import asyncio
import logging
import os
import sys

from ..core.protocol import Endpoint
from ..hal.device import DeviceError
from ..settings.build import build_device, build_side
from ..settings.cli import StartError, build_parser, load
from ..settings.network import read_key
from ..settings.reader import EXIT_CONFIG, ConfigError
from .daemon import Daemon
from .logs import start_logging


def run_daemon(role: str, argv: list[str] | None = None) -> int:
    args = build_parser(role).parse_args(argv)
    # started here, before the loop takes SCHED_FIFO: the log's writes wait at ordinary
    # priority, never in a tick (common/runtime/logs.py)
    log_writer = start_logging(sys.stderr, getattr(logging, args.log_level, logging.INFO),
                               f"%(asctime)s {role} %(levelname)s %(message)s")
    code, error = 1, None
    try:
        code, error = _run(role, args)
    finally:
        if not log_writer.stop():
            # stderr has not taken a line for 2 s (a pipe nobody reads): the interpreter's
            # exit would wait on it forever (logging's shutdown, the flush of sys.stderr).
            # The files are closed by now; the lines still queued are lost.
            os._exit(code)
    if error is not None:  # after the queued lines: the cause is the last line
        print(f"teleop-{role}: {error}", file=sys.stderr)
    return code


def _run(role: str, args) -> tuple[int, Exception | None]:
    """The exit code, and the error that stopped the start (said by the caller, last)."""
    try:
        cfg, net, scenario, run = load(args, role)
        key = read_key(net.key_file, *net.key_origin) if net.key_file else None
        endpoint = Endpoint(role, link_timeout_s=net.link_timeout_ms / 1000.0, key=key,
                            max_age_s=net.max_age_s, hello_interval_s=net.hello_interval_ms / 1000.0,
                            scheme=cfg.scheme.code)
        del key
        # a master daemon's device behind the clutch and gain layer: the page or a button may use it
        device = build_device(cfg, scenario, clutch=role == "master")
        side = build_side(cfg, endpoint, device, logging.getLogger(f"teleop.{role}"))
        daemon = Daemon(side, cfg, net, run)
        if scenario is not None and run.http is not None:  # the obstacles, for the page (the slave has them)
            from ..hal.sim.environment import describe
            daemon.page_scene = describe(scenario.obstacles)
    except (ConfigError, StartError, DeviceError) as exc:
        return EXIT_CONFIG, exc
    try:
        import uvloop
        runner = uvloop.run
    except ImportError:  # documented fallback: the standard loop
        logging.getLogger(f"teleop.{role}").warning("uvloop not installed; using the standard asyncio loop")
        runner = asyncio.run
    try:
        return runner(daemon.run()), None
    except StartError as exc:
        return EXIT_CONFIG, exc
    except KeyboardInterrupt:
        return 0, None
