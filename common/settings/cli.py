"""The daemons' command line: every flag, and the one place where flags are laid over the YAML.

A flag that stands for a configuration key (``FLAG_KEYS``) is not checked here: it is
laid over the file's ``network`` section (or ``rate_hz``) and read by the same reader
as the file, so a bad value gets the same check and the error names the flag.
"""

from __future__ import annotations

import argparse
import math
import os
import stat
import tempfile
from dataclasses import dataclass

from ..core.schemes import scheme_names
from ..hal.backends import parse_hostport
from ..hal.browser_backend import BrowserSettings
from .network import NETWORKS, NetSettings, is_loopback, read_net
from .reader import ConfigError
from .scenario import Scenario, load_scenario
from .schema import default_of, description, help_default
from .side import DeviceChoice, MasterControl, MasterFile, SideConfig, load_side_config


class StartError(Exception):
    """A condition that stops a daemon at start with one clear line and exit code 2."""


# flag dest -> key of the network section
FLAG_KEYS = {
    "listen": "listen", "peer": "peer", "delay_ms": "delay_ms", "jitter_ms": "jitter_ms", "loss": "loss",
    "seed": "seed", "duplicate": "duplicate", "reorder": "reorder", "outage": "outages",
    "link_timeout_ms": "link_timeout_ms", "max_age_ms": "max_age_ms", "key_file": "key_file",
    "insecure": "insecure", "cpu": "cpu", "rt_priority": "rt_priority",
}


@dataclass(frozen=True)
class RunOptions:
    """What one run does, beyond the configuration: how long, and what it writes."""

    duration: float | None = None
    record: str | None = None
    summary_json: str | None = None
    status_file: str | None = None
    foxglove_port: int | None = None
    http: tuple[str, int] | None = None
    """The browser page's HOST:PORT (master), or None: no page served."""


def build_parser(role: str) -> argparse.ArgumentParser:
    """The daemon's flags; a flag that stands for a configuration key says the schema's
    description and default (``common.settings.schema.help_default``)."""
    net = NETWORKS[role]
    p = argparse.ArgumentParser(prog=f"teleop-{role}", description=f"The {role} daemon of the bilateral teleoperation stack.")
    p.add_argument("--config", default=f"config/{role}.yaml",
                   help=f"YAML config (default config/{role}.yaml: the working directory's, else the shipped one)")
    p.add_argument("--scenario", help="scenario YAML: the simulated " + ("operator" if role == "master" else "obstacles"))
    p.add_argument("--listen", help=help_default(net, "listen", description(net, "listen") + ", over network.listen"))
    p.add_argument("--peer", help=help_default(net, "peer", description(net, "peer") + ", over network.peer"))
    p.add_argument("--rate-hz", type=float, help=help_default(MasterFile, "rate_hz"))
    p.add_argument("--delay-ms", type=float, help=help_default(net, "delay_ms"))
    p.add_argument("--jitter-ms", type=float, help=help_default(net, "jitter_ms"))
    p.add_argument("--loss", type=float, help=help_default(net, "loss"))
    p.add_argument("--seed", type=int, help=help_default(net, "seed"))
    p.add_argument("--duplicate", type=float, help=help_default(net, "duplicate"))
    p.add_argument("--reorder", action="store_true", default=None, help=help_default(net, "reorder"))
    p.add_argument("--burst-loss", help="ENTER:EXIT Gilbert burst loss: per-datagram probability of entering / "
                   f"leaving a burst (default {default_of(net, 'burst_enter'):g}:{default_of(net, 'burst_exit'):g})")
    p.add_argument("--outage", action="append", help="START:DURATION s from the first datagram: send nothing (repeatable)")
    p.add_argument("--link-timeout-ms", type=float, help=help_default(net, "link_timeout_ms"))
    p.add_argument("--max-age-ms", type=float,
                   help="drop data older than this (0: no age check; default: delay + jitter + 50 ms)")
    p.add_argument("--key-file", help=description(net, "key_file"))
    p.add_argument("--cpu", type=int, help="pin this daemon to one CPU (e.g. master 0, slave 1)")
    p.add_argument("--rt-priority", type=int, help=help_default(net, "rt_priority"))
    p.add_argument("--insecure", action="store_true", default=None, help=description(net, "insecure"))
    p.add_argument("--scheme", choices=scheme_names(), help=help_default(
        MasterControl, "scheme", f"bilateral scheme, over control.scheme: {' | '.join(scheme_names())} "
        "(both sides must agree)"))
    if role == "master":
        # the registry's backends (common.hal.backends; checked by the settings, which name the flag)
        p.add_argument("--backend", help="master device backend, over device.backend (default: browser with --http, "
                       "else the config's, whose default is " + str(default_of(DeviceChoice, "backend")) + ")")
        p.add_argument("--http", metavar="HOST:PORT",
                       help="serve the browser page and its WebSocket here (default device.browser.http, "
                            f"{default_of(BrowserSettings, 'http')}, with the browser backend); chooses the browser "
                            "backend unless --backend says another")
        p.add_argument("--http-insecure", action="store_true",
                       help="allow --http on a non-loopback address without the pair's key (pages unauthenticated)")
        p.add_argument("--feedback-gain", type=float,
                       help=help_default(MasterControl, "feedback_gain",
                                         description(MasterControl, "feedback_gain") + ", over control.feedback_gain"))
    p.add_argument("--duration", type=float, help="stop cleanly after S seconds")
    p.add_argument("--record", help="per-tick trace: CSV, or MCAP with ROS 2 messages when PATH ends in .mcap")
    p.add_argument("--summary-json", help="summary written at exit")
    p.add_argument("--status-file", help="JSON status rewritten once a second (for healthchecks)")
    p.add_argument("--foxglove-port", type=int,
                   help="serve this side's topics live to Foxglove on ws://127.0.0.1:PORT (off by default)")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                   type=str.upper, help="log level (default INFO)")
    return p


def _flag(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def load(args: argparse.Namespace, role: str) -> tuple[SideConfig, NetSettings, Scenario | None, RunOptions]:
    """The side's settings: its config file with the flags laid over it, and its scenario."""
    http_flag = getattr(args, "http", None)
    backend = getattr(args, "backend", None) or ("browser" if http_flag is not None else None)
    cfg = load_side_config(args.config, role, rate_hz=args.rate_hz,
                           scheme=args.scheme, backend=backend, feedback_gain=getattr(args, "feedback_gain", None))
    overlay = {key: getattr(args, dest) for dest, key in FLAG_KEYS.items()}
    names = {key: _flag(dest) for dest, key in FLAG_KEYS.items()}
    if args.burst_loss is not None:
        try:
            a, b = (float(x) for x in args.burst_loss.split(":"))
        except ValueError:
            raise ConfigError("command line", "--burst-loss", f"must be ENTER:EXIT, got {args.burst_loss!r}") from None
        overlay["burst_enter"], overlay["burst_exit"] = a, b
        names["burst_enter"] = names["burst_exit"] = "--burst-loss"
    net = read_net(cfg.extra["network"], role, cfg.path, overlay, names)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError("command line", "--duration", f"must be positive, got {args.duration}")
    scenario = load_scenario(args.scenario) if args.scenario else None
    if net.key_file is None and not net.insecure and not is_loopback(net.listen[0]):
        raise StartError(f"refusing to listen on {net.listen[0]} without a key: give --key-file "
                         "(or network.key_file), or --insecure to accept unauthenticated datagrams")
    for flag, path in (("--record", args.record), ("--summary-json", args.summary_json),
                       ("--status-file", args.status_file)):
        if path is not None:
            check_output_path(path, flag)
    if args.foxglove_port is not None and not 0 < args.foxglove_port < 65536:
        raise ConfigError("command line", "--foxglove-port", f"must be 1..65535, got {args.foxglove_port}")
    http = None
    if http_flag is not None:
        try:
            http = parse_hostport(http_flag)
        except ValueError as exc:
            raise ConfigError("command line", "--http", str(exc)) from None
    elif cfg.backend == "browser":
        http = cfg.device.address  # device.browser.http
    if http is not None and not is_loopback(http[0]) and net.key_file is None and not args.http_insecure:
        raise StartError(f"refusing to serve the browser page on {http[0]} without the pair's key: give --key-file "
                         "(or network.key_file; the page then needs the token the log prints), or --http-insecure")
    run = RunOptions(duration=args.duration, record=args.record, summary_json=args.summary_json,
                     status_file=args.status_file, foxglove_port=args.foxglove_port, http=http)
    return cfg, net, scenario, run


def check_output_path(path: str, flag: str) -> None:
    """An output file must be creatable or a regular file we may write, in a writable
    directory: checked at start, so that a run never ends in an error it could have had at
    its beginning, and a device node (``/dev/null``) or a directory is never replaced."""
    if os.path.lexists(path):
        st = os.lstat(path)
        if not stat.S_ISREG(st.st_mode):
            kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file"
            raise ConfigError("command line", flag, f"{path} is {kind}; give a file path (it is never replaced)")
        if not os.access(path, os.W_OK):
            raise ConfigError("command line", flag, f"{path} is not writable")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise ConfigError("command line", flag, f"{parent} does not exist (create it first)")
    try:  # the real test (root passes os.access on a directory it cannot write: a read-only mount)
        fd, probe = tempfile.mkstemp(prefix=".teleop-probe-", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError("command line", flag, f"cannot write into {parent}: {exc.strerror}") from None
