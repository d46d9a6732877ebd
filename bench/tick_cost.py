"""Per-tick cost of each daemon's loop body, broken down (in-process, JSON out, microseconds).

Each part is timed on its own with the objects the daemons use: estimation, control law,
simulated device (read + write, with its environment), codec (encode + decode), MAC,
recording (formatting one row), and the whole loop body of each role with a UDP socket
on loopback, recording on.  Medians and p99 over many repetitions.
"""

from __future__ import annotations

import json
import socket
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common.core.messages import MasterState  # noqa: E402
from common.core.protocol import Endpoint  # noqa: E402
from common.core.side import SlaveSide  # noqa: E402
from common.runtime.daemon import Daemon  # noqa: E402
from common.runtime.recorder import TraceRecorder  # noqa: E402
from common.settings import load_scenario, load_side_config  # noqa: E402
from common.settings.build import build_device, build_side  # noqa: E402
from common.settings.cli import RunOptions  # noqa: E402
from common.settings.network import NetSettings  # noqa: E402


def make_side(cfg, sc):
    return build_side(cfg, Endpoint(cfg.role), build_device(cfg, sc))

DT = 1 / 1600


def timed(fn, n=20000):
    pc = time.perf_counter
    samples = []
    for _ in range(n):
        t0 = pc()
        fn()
        samples.append(pc() - t0)
    samples.sort()
    return {"p50": round(samples[len(samples) // 2] * 1e6, 2), "p99": round(samples[int(len(samples) * 0.99)] * 1e6, 2)}


def main() -> None:
    sc = load_scenario(ROOT / "config/scenarios/paper.yaml")
    mcfg = load_side_config(ROOT / "config/master.yaml", "master")
    scfg = load_side_config(ROOT / "config/slave.yaml", "slave")
    out = {}
    roles = {"master": make_side(mcfg, sc), "slave": make_side(scfg, sc)}
    for r in roles.values():
        r.device.configure()
        r.device.activate()
    clock = {"t": 100.0}

    def tick_t():
        clock["t"] += DT
        return clock["t"]

    # parts
    m, s = roles["master"], roles["slave"]
    est = m.core.estimator
    out["estimation"] = timed(lambda: est.update((0.1, 0.5, 0.4), tick_t()))
    law = s.core.law
    out["control_law_slave_eq24"] = timed(lambda: law.compute((0.1, 0.5, 0.4), (0.1, 0.1, 0.1), (0.0, 0.0, 0.0),
                                                              (0.1, 0.5, 0.41), (0.1, 0.1, 0.1), (0.0, 0.0, 0.0)))
    mlaw = m.core.law
    out["control_law_master_eq25_active"] = timed(lambda: mlaw.compute((0.1, 0.5, 0.4), (0.1, 0.1, 0.1), (0, 0, 0),
                                                                       (0.2, 0.0, 0.0), (0, 0, 0), (0, 0, 0)))
    dev = s.device
    dev.sync_clock(100.0)
    dev.start_scenario(100.0)

    def device_tick():
        t = tick_t()
        dev.read(t)
        dev.write((0.01, 0.01, 0.01), t)
    clock["t"] = 100.0
    out["simulated_device_slave"] = timed(device_tick)
    key = bytes(range(32))
    for name, k in (("codec", None), ("codec_with_mac", key)):
        a, b = Endpoint("master", key=k), Endpoint("slave", key=k)
        b.receive_datagram(a.encode_hello(0.0), 0.0)
        a.receive_datagram(b.encode_hello(0.0), 0.0)
        seq = {"n": 0}

        def codec():
            seq["n"] += 1
            d = a.encode_state(MasterState(seq["n"], 0.0, (0.1, 0.2, 0.3), (0.0,) * 3, (0.0,) * 3), 0.0)
            b.receive_datagram(d, 0.0)
        out[name] = timed(codec)
    tmp = Path(tempfile.mkdtemp())
    rec = TraceRecorder(str(tmp / "r.csv"), ("t",) + SlaveSide.COLUMNS + ("link_ok",),
                        ("%.6f",) + SlaveSide.FORMATS + ("%d",))
    # one slave row of the trace's shape, whatever its columns (an integer where the format says so)
    row = (1.0,) + tuple(0 if f == "%d" else 0.1 for f in SlaveSide.FORMATS) + (1,)
    out["recording_one_row"] = timed(lambda: rec.add(row, 1.0))
    rec.close()
    # whole loop bodies: the Daemon's tick with a real UDP socket, recording on
    for role_name, cfg, role in (("master", mcfg, make_side(mcfg, sc)), ("slave", scfg, make_side(scfg, sc))):
        net = NetSettings(listen=("127.0.0.1", 0), peer=("127.0.0.1", 9))
        d = Daemon(role, cfg, net, RunOptions(record=str(tmp / f"{role_name}.csv")))
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))

        class Tr:
            def sendto(self, data, addr):
                sock.sendto(data, ("127.0.0.1", sock.getsockname()[1]))
        d.transport = Tr()
        d.peer_addr = ("127.0.0.1", sock.getsockname()[1])
        role.device.configure()
        role.device.activate()
        clock["t"] = time.monotonic()
        d.t_start = clock["t"]

        def body():
            d.tick(tick_t())
            try:
                while True:
                    sock.recv(2048, socket.MSG_DONTWAIT)
            except BlockingIOError:
                pass
        out[f"loop_body_{role_name}_recording"] = timed(body, 16000)
        d.recorder.close()
        sock.close()
    print(json.dumps({"unit": "microseconds per call", "parts": out}, indent=2))


if __name__ == "__main__":
    main()
