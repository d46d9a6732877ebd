"""What the browser master adds to a master tick, and what its page server costs (JSON out, us).

Times ``MasterSide.tick`` (device read, core step, guarded write) for the master's devices as
the daemons build them: the simulated backend bare, behind the clutch and gain layer
(``common.hal.clutch``), and the browser backend behind it (the hand's impedance in Python);
then the page server's one state message (``BrowserServer._state`` and its JSON), which runs
at 30 Hz beside the loop, never in a tick.  Medians and p99 over many repetitions.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common.core.protocol import Endpoint  # noqa: E402
from common.settings import load_side_config  # noqa: E402
from common.settings.build import build_device, build_side  # noqa: E402

DT = 1 / 1600


def stats(samples: list[float]) -> dict:
    samples.sort()
    return {"median_us": round(samples[len(samples) // 2] * 1e6, 2),
            "p99_us": round(samples[int(len(samples) * 0.99)] * 1e6, 2)}


def tick_cost(backend: str, clutch: bool, n: int = 20000) -> dict:
    cfg = load_side_config(ROOT / "config" / "master.yaml", "master", backend=backend)
    device = build_device(cfg, None, clutch=clutch)
    side = build_side(cfg, Endpoint("master"), device)
    device.configure()
    device.activate()
    if backend == "browser":  # the hand pulling: its goal 3 cm away
        inner = getattr(device, "inner", device)
        g = inner.goal
        inner.set_target((g[0] + 0.03, g[1], g[2]))
    pc = time.perf_counter
    out, t = [], 0.0
    for _ in range(n):
        t += DT
        a = pc()
        side.tick(t)
        out.append(pc() - a)
    return {"backend": backend, "clutch_layer": clutch, **stats(out), "_side": side}


def state_cost(side, n: int = 5000) -> dict:
    from common.runtime.browser_server import BrowserServer

    class Daemon:  # what the server reads of its daemon
        cfg = load_side_config(ROOT / "config" / "master.yaml", "master")
        net = type("Net", (), {"delay_ms": 0.0})()
        page_scene: list = []

        def _link_word(self):
            return "up"

    d = Daemon()
    d.side = side
    server = BrowserServer(d, "127.0.0.1", 0)
    pc = time.perf_counter
    out = []
    for _ in range(n):
        a = pc()
        json.dumps(server._state(), allow_nan=False, default=float)
        out.append(pc() - a)
    return {"what": "one state message to the pages (30 Hz, beside the loop)", **stats(out)}


def main() -> None:
    rows = [tick_cost("simulated", False), tick_cost("simulated", True), tick_cost("browser", True)]
    result = {"master_tick": [{k: v for k, v in r.items() if k != "_side"} for r in rows],
              "page_state": state_cost(rows[-1]["_side"])}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
