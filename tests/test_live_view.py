"""One live view of the pair: a realtime teleop-experiment given --foxglove-port serves both
sides, both robot_description topics, /tf and /scene on one port; a real WebSocket client
subscribes and receives messages of every one of them while the run goes on."""

import asyncio
import json
import os
import socket
import struct
import subprocess
import sys

import pytest

from daemons import ROOT, free_udp_port

pytestmark = pytest.mark.integration
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
WANTED = {"/master/joint_states", "/slave/joint_states", "/master/status", "/slave/status",
          "/master/robot_description", "/slave/robot_description", "/tf", "/scene"}


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def watch(port: int, p: subprocess.Popen, subprotocol: str = "foxglove.sdk.v1") -> set[str]:
    import websockets
    for _ in range(600):  # until the runner serves (it starts the daemons after)
        if p.poll() is not None:
            raise AssertionError(f"the run ended: {p.returncode}")
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[subprotocol])
            break
        except OSError:
            await asyncio.sleep(0.1)
    seen: set[str] = set()
    topics: dict[int, str] = {}
    async with ws:
        while seen != WANTED:
            m = await asyncio.wait_for(ws.recv(), 30)
            if isinstance(m, str):
                j = json.loads(m)
                if j["op"] == "advertise":
                    new = [c for c in j["channels"] if c["topic"] in WANTED]
                    base = len(topics)
                    topics.update({base + i: c["topic"] for i, c in enumerate(new)})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": base + i, "channelId": c["id"]} for i, c in enumerate(new)]}))
            elif m[0] == 1:  # messageData: op, subscription id, log time, payload
                sub, = struct.unpack_from("<I", m, 1)
                seen.add(topics[sub])
    return seen


async def refused(port: int, subprotocol: str) -> int | None:
    import websockets
    try:
        ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[subprotocol])
    except websockets.InvalidStatus as exc:
        return exc.response.status_code
    await ws.close()
    return None


def test_realtime_experiment_serves_the_pair_on_one_port(tmp_path):
    scenario = tmp_path / "short.yaml"
    scenario.write_text((ROOT / "config/scenarios/wall.yaml").read_text().replace("duration_s: 20", "duration_s: 8"))
    port = free_tcp_port()
    p = subprocess.Popen([sys.executable, "-m", "common.experiments.cli", "--mode", "realtime", "--scenario",
                          str(scenario), "--out", str(tmp_path / "run"), "--no-figures", "--foxglove-port", str(port),
                          "--ports", f"{free_udp_port()},{free_udp_port()}"], cwd=ROOT, env=ENV,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert asyncio.run(watch(port, p)) == WANTED
        assert asyncio.run(refused(port, "foxglove.websocket.v1")) == 400  # as docs/recording.md says
    finally:
        _, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    assert f"ws://127.0.0.1:{port}" in err


def test_a_virtual_run_refuses_foxglove_port(tmp_path):
    r = subprocess.run([sys.executable, "-m", "common.experiments.cli", "--scenario", "config/scenarios/paper.yaml",
                        "--out", str(tmp_path), "--foxglove-port", str(free_tcp_port())], cwd=ROOT, env=ENV,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--foxglove-port" in r.stderr and "Traceback" not in r.stderr
