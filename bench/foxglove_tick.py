"""The control loop's tick time with the live Foxglove view off, on without a client, and on
with a client subscribed to every channel (the view is served by the trace writer process;
this checks that the loop does not feel it).  A pair of daemons on loopback, 10 s each case,
the master's summary read.  usage: python bench/foxglove_tick.py [--seconds 10] [--runs 2]
"""

import argparse
import asyncio
import json
import socket
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def client(port: int, stop: threading.Event) -> None:
    import websockets

    async def run():
        for _ in range(100):
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"])
                break
            except OSError:
                await asyncio.sleep(0.1)
        async with ws:
            while not stop.is_set():
                try:
                    m = await asyncio.wait_for(ws.recv(), 0.5)
                except asyncio.TimeoutError:
                    continue
                if isinstance(m, str) and json.loads(m)["op"] == "advertise":
                    chans = json.loads(m)["channels"]
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": i, "channelId": c["id"]} for i, c in enumerate(chans)]}))
    asyncio.run(run())


def case(seconds: float, fox: bool, with_client: bool, out: Path) -> dict:
    out.mkdir(parents=True)
    mp, sp, wp = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM), free_port()
    common = ["--scenario", "config/scenarios/free.yaml", "--duration", str(seconds)]
    s = subprocess.Popen([sys.executable, "-m", "slave", "--listen", f"127.0.0.1:{sp}", "--peer", f"127.0.0.1:{mp}",
                          *common], cwd=ROOT, stderr=subprocess.DEVNULL)
    extra = ["--foxglove-port", str(wp)] if fox else []
    m = subprocess.Popen([sys.executable, "-m", "master", "--listen", f"127.0.0.1:{mp}", "--peer", f"127.0.0.1:{sp}",
                          "--summary-json", str(out / "m.json"), *extra, *common], cwd=ROOT, stderr=subprocess.DEVNULL)
    stop = threading.Event()
    th = None
    if with_client:
        th = threading.Thread(target=client, args=(wp, stop), daemon=True)
        th.start()
    m.wait()
    s.wait()
    stop.set()
    if th:
        th.join(timeout=5)
    sm = json.loads((out / "m.json").read_text())
    return {"tick_busy_us": sm["tick_busy_us"], "missed_ticks": sm["missed_ticks"]}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--runs", type=int, default=2)
    a = p.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="foxglove_tick_"))
    rows = []
    for i in range(a.runs):
        rows.append({name: case(a.seconds, fox, cl, tmp / f"{name}{i}")
                     for name, fox, cl in (("off", False, False), ("on_no_client", True, False),
                                           ("on_client_subscribed", True, True))})
    print(json.dumps({"seconds": a.seconds, "runs": rows}, indent=2))


if __name__ == "__main__":
    main()
