"""MCAP recordings with ROS 2 messages, read back with the mcap reader; the live Foxglove view;
the progress bar on a terminal and plain lines in a pipe."""

import json
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from daemons import ROOT, free_udp_port, run_on_a_terminal, start, wait

pytestmark = pytest.mark.integration

BIN = Path(sys.executable).parent
SHORT = "tests/scenarios/contact_short.yaml"


def decode_all(path: Path):
    counts, joint_states, meta = {}, [], {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if schema.name == "sensor_msgs/msg/JointState":
                assert list(msg.name) == ["waist", "shoulder", "elbow"]
                assert len(msg.position) == len(msg.velocity) == len(msg.effort) == 3
                joint_states.append((channel.topic, msg))
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return counts, joint_states, meta


def test_the_experiment_records_the_merged_run_as_ros2_messages(tmp_path):
    r = subprocess.run([str(BIN / "teleop-experiment"), "--scenario", SHORT, "--delay-ms", "100", "--out",
                        str(tmp_path), "--no-figures", "--record", str(tmp_path / "x.mcap")], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    counts, js, meta = decode_all(tmp_path / "x.mcap")
    ticks = json.loads((tmp_path / "summary.json").read_text())["ticks"]
    for topic in ("/master/joint_states", "/slave/joint_states", "/master/status", "/slave/status"):
        assert counts[topic] == ticks  # one per tick and device
    assert json.loads(meta["run"]["delay_ms_each_way"]) == 100.0 and "joints" in meta["summary"]
    # the trace and the recording say the same
    trace = (tmp_path / "trace.csv").read_text().splitlines()
    last = [float(x) for x in trace[-1].split(",")]
    master = [m for t, m in js if t == "/master/joint_states"][-1]
    assert master.position[0] == pytest.approx(last[1], abs=1e-6)
    # the arms in 3D: /tf through the URDF's chain puts each stylus where the model's kinematics does
    import numpy as np

    from common.model.dynamics import tip_position

    def rotate(r, v):
        u, w = np.array([r.x, r.y, r.z]), r.w
        return 2 * u.dot(v) * u + (w * w - u.dot(u)) * v + 2 * w * np.cross(u, v)

    last, checked = {}, 0
    with open(tmp_path / "x.mcap", "rb") as f:
        for schema, channel, message, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if channel.topic.endswith("joint_states"):
                last[channel.topic.split("/")[1]] = msg.position
            elif channel.topic == "/tf":
                tr = {t.child_frame_id: t.transform for t in msg.transforms}
                role = msg.transforms[0].child_frame_id.split("/")[0]
                p = np.array([0.0, -0.135, 0.0])
                for link in ("forearm", "upper_arm", "waist"):
                    t = tr[f"{role}/{link}"]
                    p = rotate(t.rotation, p) + np.array([t.translation.x, t.translation.y, t.translation.z])
                assert np.allclose(p, tip_position(*last[role]), atol=1e-12)
                checked += 1
    assert checked >= 2 * ticks // 32 and counts["/master/robot_description"] == 1
    # the obstacles in 3D: contact_short.yaml's joint-1 wall as a box and its label, once
    assert counts["/scene"] == 1
    with open(tmp_path / "x.mcap", "rb") as f:
        scene = [m for _, _, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=["/scene"])][0]
    cube, label = scene.markers
    assert (cube.type, label.type, cube.header.frame_id) == (1, 9, "slave/base_link")
    assert label.text == "joint 1 wall at 8 deg (upper)" and 0.0 < cube.color.a < 1.0
    # the shipped Foxglove layout is the generated one, and every topic it names is in the file
    from common.runtime.foxglove_layout import layout_json
    shipped = (ROOT / "docs" / "foxglove-layout.json").read_text()
    assert shipped == layout_json()
    named = set(re.findall(r'"(?:value|topic)": "(/[a-z_/]+)', shipped)) | set(re.findall(r'"(/[a-z_/]+)": \{', shipped))
    assert named and named <= set(counts), named - set(counts)
    # and teleop-plot draws the figures from it
    r = subprocess.run([str(BIN / "teleop-plot"), str(tmp_path / "x.mcap")], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0 and (tmp_path / "joint1.png").stat().st_size > 10000


def test_a_daemons_recording_decodes_and_survives_sigkill(tmp_path):
    mport, sport = free_udp_port(), free_udp_port()
    s = start("slave", tmp_path, mport, sport, "--scenario", "config/scenarios/free.yaml")
    status = tmp_path / "master.status"
    # no --duration: the master is killed once it has demonstrably recorded 2 s, whatever the
    # machine's speed (a fixed sleep raced its start-up on a loaded machine)
    m = subprocess.Popen([sys.executable, "-m", "master", "--listen", f"127.0.0.1:{mport}", "--peer",
                          f"127.0.0.1:{sport}", "--scenario", "config/scenarios/free.yaml",
                          "--record", str(tmp_path / "master.mcap"), "--status-file", str(status)],
                         cwd=ROOT, stderr=subprocess.DEVNULL)
    deadline, ticks = time.monotonic() + 60, 0
    while ticks < 3200 and time.monotonic() < deadline:
        time.sleep(0.05)
        try:
            ticks = json.loads(status.read_text())["ticks"]
        except (OSError, ValueError, KeyError):
            pass
    assert ticks >= 3200, "the master never ran 2 s"
    m.send_signal(signal.SIGKILL)
    m.wait(timeout=10)
    s.send_signal(signal.SIGTERM)
    assert wait(s, 30) == 0
    deadline = time.monotonic() + 10
    counts = None
    while time.monotonic() < deadline:  # the writer finishes the file once it sees the end of its input
        try:
            counts, js, meta = decode_all(tmp_path / "master.mcap")
            break
        except Exception:
            time.sleep(0.2)
    assert counts is not None, "the killed daemon's MCAP cannot be read"
    n = counts["/master/joint_states"]
    # ``ticks`` (the status file, at most a second old) is a lower bound of the ticks made before
    # the kill: the file holds them all but at most a batch (0.2 s), and no more than were made
    assert ticks - 1600 * 0.25 <= n <= ticks + 1600 * 3 and counts["/master/status"] == n
    assert json.loads(meta["run"]["rate_hz"]) == 1600.0


def _free_tcp_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_websocket_client_on_the_foxglove_port_gets_the_server_the_channels_and_messages(tmp_path):
    import asyncio

    import websockets
    port = _free_tcp_port()
    d = start("slave", tmp_path, free_udp_port(), free_udp_port(), "--scenario", SHORT,
              "--duration", "6", "--foxglove-port", str(port))

    async def client():
        for _ in range(50):
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"])
                break
            except OSError:
                await asyncio.sleep(0.1)
        async with ws:
            ops, chans, binary = [], {}, 0
            while binary < 6:
                m = await asyncio.wait_for(ws.recv(), 5)
                if isinstance(m, str):
                    j = json.loads(m)
                    ops.append(j["op"])
                    if j["op"] == "advertise":
                        chans.update({c["topic"]: c for c in j["channels"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": i, "channelId": c["id"]} for i, c in enumerate(chans.values())]}))
                else:
                    assert m[0] == 1  # messageData
                    binary += 1
            return ops, chans

    ops, chans = asyncio.run(client())
    assert ops[:2] == ["serverInfo", "advertise"]
    assert {t: (c["encoding"], c["schemaName"]) for t, c in chans.items()} == {
        "/slave/joint_states": ("cdr", "sensor_msgs/msg/JointState"),
        "/slave/status": ("cdr", "teleop_msgs/msg/SideStatus"), "/tf": ("cdr", "tf2_msgs/msg/TFMessage"),
        "/scene": ("cdr", "visualization_msgs/msg/MarkerArray"),
        "/slave/robot_description": ("cdr", "std_msgs/msg/String")}
    assert wait(d, 30) == 0


def test_a_progress_bar_on_a_terminal_and_none_in_a_pipe(tmp_path):
    cmd = [str(BIN / "teleop-experiment"), "--scenario", SHORT, "--out", str(tmp_path), "--no-figures"]
    rc, tty = run_on_a_terminal(cmd)
    assert rc == 0 and "5.0/5.0 s simulated" in tty and "100%" in tty
    pipe = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert pipe.returncode == 0 and "simulated" not in pipe.stderr and "\r" not in pipe.stderr
    # teleop-study: its runs' bars (the two-delay study), its own in the schemes comparison
    study = [str(BIN / "teleop-study"), "--scenario", SHORT, "--schemes", "paper,tdpa", "--delays", "0",
             "--out", str(tmp_path / "cmp"), "--workers", "2"]
    rc, tty = run_on_a_terminal(study, timeout=120)
    assert rc == 0 and "schemes: 100%" in tty and "2/2" in tty
    pipe = subprocess.run(study, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert pipe.returncode == 0 and "%|" not in pipe.stderr and "[2/2]" in pipe.stderr
