"""``teleop-experiment``: run a scenario with the master and slave cores.

``--mode virtual`` runs both cores in one process on a simulated link in
virtual time: deterministic, the same inputs give the same trace byte for byte.
The delay is applied each way (the paper's 500 ms case is 500 ms master->slave
and 500 ms slave->master).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import struct
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .assembly import build_core, build_device
from .config import EXIT_CONFIG, ConfigError
from .link import DelayLine
from .metrics import summarize
from .settings import MAX_DELAY_MS, Scenario, SideConfig, load_scenario, load_side_config
from .teleop import command, finite3

log = logging.getLogger("teleop.experiment")

TRACE_COLUMNS = ("t", "q_m1", "q_m2", "q_m3", "q_s1", "q_s2", "q_s3", "e_m1", "e_m2", "e_m3",
                 "e_s1", "e_s2", "e_s3", "tau_s1", "tau_s2", "tau_s3", "tau_h1", "tau_h2", "tau_h3",
                 "contact", "link_ok", "contact_mask")
_FMT = ["%.6f"] + ["%.7g"] * 18 + ["%d", "%d", "%d"]


@dataclass
class RunResult:
    trace: np.ndarray
    summary: dict
    wall_s: float


def run_virtual(scenario: Scenario, master_cfg: SideConfig, slave_cfg: SideConfig,
                delay_ms: float | None = None, progress: bool = False) -> RunResult:
    if master_cfg.rate_hz != slave_cfg.rate_hz:
        raise ConfigError(slave_cfg.path, "rate_hz",
                          f"virtual mode runs both sides on one clock; master has {master_cfg.rate_hz}")
    rate = master_cfg.rate_hz
    dt = 1.0 / rate
    delay_s = (scenario.delay_ms if delay_ms is None else delay_ms) / 1000.0
    n = int(round(scenario.duration_s * rate))

    master = build_core(master_cfg)
    slave = build_core(slave_cfg)
    mdev = build_device(master_cfg, scenario)
    sdev = build_device(slave_cfg, scenario)
    for dev in (mdev, sdev):
        dev.configure()
        dev.activate()
    m2s = DelayLine(delay_s)
    s2m = DelayLine(delay_s)

    rows = bytearray()
    pack = struct.Struct("%dd" % len(TRACE_COLUMNS)).pack
    faults: list[str] = []
    wall0 = time.perf_counter()
    next_report = wall0 + 1.0
    # bound methods hoisted out of the loop: 72 000 ticks of attribute lookups add up
    m_read, m_step, m_on = mdev.read, master.step, master.on_errors
    s_read, s_step, s_on = sdev.read, slave.step, slave.on_state
    m2s_send, m2s_recv, s2m_send, s2m_recv = m2s.send, m2s.receive, s2m.send, s2m.receive
    for i in range(n):
        t = i * dt
        # --- master tick
        reading = m_read(t)
        for msg in s2m_recv(t, dt):
            m_on(msg, t)
        tau_h, state = m_step(t, reading.q)
        if not finite3(state.q):
            tau_h = (math.nan, 0.0, 0.0)  # refuse to act on a non-finite state
        if not command(mdev, tau_h, t):
            faults.append(f"t={t:.4f}: master non-finite state or torque; zero torque, device disabled")
        m2s_send(state, t)
        # --- slave tick
        sreading = s_read(t)
        for msg in m2s_recv(t, dt):
            s_on(msg, t)
        tau_s, errors = s_step(t, sreading.q)
        if not command(sdev, tau_s, t):
            faults.append(f"t={t:.4f}: slave non-finite torque; zero torque, device disabled")
        if errors is not None:
            s2m_send(errors, t)
        qm, qs = mdev.q, sdev.q
        em, es = master.e, slave.e
        ta, th = sdev.applied, mdev.applied
        rows += pack(t, *qm, *qs, *em, *es, *ta, *th, sdev.in_contact, master.latest is not None, sdev.contact_mask)
        if progress and (i & 1023) == 0:
            now = time.perf_counter()
            if now >= next_report:
                next_report = now + 1.0
                _progress(i, n)
    if progress:
        _progress(n, n)
        sys.stderr.write("\n")
    wall = time.perf_counter() - wall0
    rec = np.frombuffer(rows, dtype=float).reshape(-1, len(TRACE_COLUMNS)).copy()
    summary = summarize(rec[:, 0], rec[:, 7:10], rec[:, 16:19], rec[:, 19],
                        master_cfg.thresholds.eps, back_delay_s=delay_s, startup_s=scenario.startup_s)
    summary.update({
        "scenario": scenario.name, "mode": "virtual", "delay_ms_each_way": delay_s * 1000.0,
        "rate_hz": rate, "ticks": n, "duration_s": scenario.duration_s,
        "wall_s": round(wall, 3), "speed_x_realtime": round(scenario.duration_s / wall, 2) if wall > 0 else None,
        "faults": faults, "startup_s": scenario.startup_s,
        "master_stale": master.stale, "slave_stale": slave.stale, "physics_step": sdev.kernel,
    })
    for dev in (mdev, sdev):
        dev.shutdown()
    return RunResult(rec, summary, wall)


def _progress(i: int, n: int) -> None:
    width = 30
    frac = i / n if n else 1.0
    bar = "#" * int(frac * width)
    sys.stderr.write(f"\r[{bar:<{width}}] {frac * 100:5.1f}%  tick {i}/{n}")
    sys.stderr.flush()


def write_trace(path: Path, trace: np.ndarray) -> None:
    with open(path, "w", newline="") as f:
        f.write(",".join(TRACE_COLUMNS) + "\n")
        np.savetxt(f, trace, fmt=_FMT, delimiter=",")


def write_summary(path: Path, summary: dict) -> None:
    # deterministic content first, wall-clock numbers are the only part that varies
    path.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="teleop-experiment", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", required=True, help="scenario YAML (config/scenarios/*.yaml)")
    p.add_argument("--delay-ms", type=float, default=None,
                   help="injected delay each way in ms (default: the scenario's delay_ms)")
    p.add_argument("--mode", choices=("virtual", "realtime"), default="virtual")
    p.add_argument("--out", required=True, help="output directory for trace.csv and summary.json")
    p.add_argument("--master-config", default="config/master.yaml")
    p.add_argument("--slave-config", default="config/slave.yaml")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--ports", default="47001,47002", help="realtime mode: master,slave UDP ports on loopback")
    p.add_argument("--no-figures", action="store_true", help="do not draw joint1.png..joint3.png")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if args.delay_ms is not None and not (0.0 <= args.delay_ms <= MAX_DELAY_MS and math.isfinite(args.delay_ms)):
        print(f"teleop-experiment: --delay-ms must be within 0..{MAX_DELAY_MS:g}, got {args.delay_ms}",
              file=sys.stderr)
        return EXIT_CONFIG
    try:
        scenario = load_scenario(args.scenario)
        mcfg = load_side_config(args.master_config, "master")
        scfg = load_side_config(args.slave_config, "slave")
        from .daemon import read_net
        for cfg in (mcfg, scfg):
            read_net(cfg.extra.get("network"), cfg.role, cfg.path)
        if args.mode == "realtime":
            from .realtime import run_realtime
            return run_realtime(args, scenario, mcfg, scfg)
        if mcfg.backend != "simulated" or scfg.backend != "simulated":
            raise ConfigError(mcfg.path if mcfg.backend != "simulated" else scfg.path, "device.backend",
                              "virtual mode needs the simulated backend")
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        log.info("virtual run of %s, delay %.0f ms each way", scenario.name,
                 scenario.delay_ms if args.delay_ms is None else args.delay_ms)
        res = run_virtual(scenario, mcfg, scfg, args.delay_ms, progress=not args.quiet and sys.stderr.isatty())
    except ConfigError as exc:
        print(f"teleop-experiment: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    write_trace(out / "trace.csv", res.trace)
    write_summary(out / "summary.json", res.summary)
    if not args.no_figures:
        from .plot import plot_dir
        plot_dir(out)
    for f in res.summary["faults"]:
        log.error("%s", f)
    log.info("%d ticks in %.2f s wall (%.1fx real time); wrote %s", res.summary["ticks"], res.wall_s,
             res.summary["speed_x_realtime"] or 0.0, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
