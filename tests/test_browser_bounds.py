"""What a page may send the browser master, against a real master daemon (a process, its
WebSocket on loopback): NaN, jumps, floods, oversize and malformed commands, a watching
tab, the gain's range.  Nothing a page sends may crash the daemon or move the arm far;
each refusal is counted and said.  The clutch and gain layer itself, in memory, at the end.
"""

from __future__ import annotations

import json
import math
import signal
import socket
import time

import pytest

from daemons import free_udp_port, start

websockets_sync = pytest.importorskip("websockets.sync.client")
pytestmark = [pytest.mark.integration, pytest.mark.filterwarnings("ignore:connect\\(\\) must be used")]


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def master(tmp_path):
    port = free_tcp_port()
    p = start("master", tmp_path, free_udp_port(), free_udp_port(), "--http", f"127.0.0.1:{port}",
              "--rt-priority", "0")
    deadline = time.monotonic() + 20
    while "browser page at" not in (tmp_path / "master.log").read_text():
        assert p.poll() is None and time.monotonic() < deadline, (tmp_path / "master.log").read_text()
        time.sleep(0.05)
    yield f"ws://127.0.0.1:{port}/ws", p, tmp_path
    if p.poll() is None:
        p.kill()
        p.wait()


def stop(p, out):
    p.send_signal(signal.SIGINT)
    assert p.wait(20) == 0
    log = (out / "master.log").read_text()
    assert "Traceback" not in log, log
    return json.loads((out / "master.json").read_text()), log


class Client:
    def __init__(self, url):
        self.ws = websockets_sync.connect(url, max_size=2 ** 20)
        self.hello = json.loads(self.ws.recv(5))
        self.refused: list[dict] = []

    def send(self, msg) -> None:
        self.ws.send(msg if isinstance(msg, str) else json.dumps(msg))

    def state(self, after: float = 0.0) -> dict:
        """The first state at least ``after`` seconds from now (refusals kept aside)."""
        t_end = time.monotonic() + after
        while True:
            m = json.loads(self.ws.recv(5))
            if m["t"] == "refused":
                self.refused.append(m)
            elif m["t"] == "state" and time.monotonic() >= t_end:
                return m


def tip_distance(a, b) -> float:
    return math.dist(a["tip"], b["tip"])


def test_a_drag_moves_the_hand_and_a_nan_or_a_jump_lets_go(master):
    url, p, out = master
    c = Client(url)
    assert c.hello["role"] == "driver" and c.hello["drives"]
    s0 = c.state()
    c.send({"t": "grab"})
    c.send({"t": "drag", "d": [0.04, 0.0, 0.0]})
    s1 = c.state(after=1.0)
    assert 0.03 < tip_distance(s0, s1) < 0.05  # the tip went where the hand pulled it, by the plant's physics
    c.send('{"t": "drag", "d": [NaN, 0, 0]}')  # a NaN: the hand lets go where the tip is
    s2 = c.state(after=0.2)
    assert s2["let_go"] == "non-finite" and math.dist(s2["goal"], s2["tip"]) < 0.005
    c.send({"t": "drag", "d": [0.1, None, 0.0]})  # JavaScript's JSON of a NaN: null
    c.send({"t": "grab"})
    c.send({"t": "drag", "d": [0.35, 0.0, 0.0]})  # a jump past jump_m: let go, nothing moves
    s3 = c.state(after=0.8)
    assert s3["let_go"] == "jump" and tip_distance(s2, s3) < 0.01
    c.ws.close()
    summary, log = stop(p, out)
    assert summary["device_diagnostics"]["let_go"]["non-finite"] >= 2
    assert summary["device_diagnostics"]["let_go"]["jump"] == 1
    assert "page command refused" in log


def test_a_flood_is_rate_limited_and_oversize_or_malformed_commands_are_refused(master):
    url, p, out = master
    c = Client(url)
    for _ in range(600):
        c.send({"t": "beat"})
    time.sleep(1.0)  # the bucket refills
    c.send("not json")
    c.send({"t": "teleport", "q": [0, 0, 0]})
    c.send({"t": "gain", "v": 2.0})
    c.send({"t": "gain", "v": 0.3})
    s = c.state(after=0.3)
    assert s["gain_set"] == 0.3
    assert {r["reason"] for r in c.refused} >= {"malformed"}
    with pytest.raises(Exception):  # 5 KB: the connection is closed (1009), the daemon goes on
        c.send({"t": "beat", "pad": "x" * 5000})
        for _ in range(40):
            c.state()
    d = Client(url)  # the next page drives
    assert d.hello["role"] == "driver"
    d.ws.close()
    summary, log = stop(p, out)
    b = summary["browser"]
    assert b["rate_limited"] >= 500 and b["refused"] == 3 and b["pages"] == 2
    assert log.count("commands/s") == 1  # said once, not per dropped command
    assert summary["exit_reason"] == "signal_SIGINT"


def test_a_second_tab_watches_and_takes_over_when_the_driver_closes(master):
    url, p, out = master
    a, b = Client(url), Client(url)
    assert (a.hello["role"], b.hello["role"]) == ("driver", "watcher")
    s0 = b.state()
    b.send({"t": "grab"})
    b.send({"t": "drag", "d": [0.04, 0.0, 0.0]})
    s1 = b.state(after=0.8)
    assert tip_distance(s0, s1) < 0.003 and b.refused and b.refused[0]["reason"] == "watching"
    a.send({"t": "grab"})
    a.send({"t": "drag", "d": [0.0, 0.04, 0.0]})
    a.ws.close()  # the driver's tab closes: the hand lets go, the watcher drives
    s2 = b.state(after=1.0)
    assert s2["role"] == "driver"
    s3 = b.state(after=0.5)
    assert tip_distance(s2, s3) < 0.003  # the master holds
    b.ws.close()
    summary, _ = stop(p, out)
    assert summary["device_diagnostics"]["let_go"]["tab closed"] == 2  # a's close, then b's


def test_the_clutch_layer_holds_the_core_keeps_the_offset_and_ramps_the_gain():
    from common.hal.clutch import with_clutch
    from common.hal.sim.plant import SimulatedOmni

    class Push:  # a hand pushing joint 1 and carrying nothing else
        in_contact, contact_mask = False, 0

        def torque(self, t, q, qd):
            return (0.05 if t > 0.01 else 0.0, 0.0, 0.0)

    dev = with_clutch(SimulatedOmni(q0=(0.0, 0.3, 0.3), encoder_quantum=0.0, environment=Push()), feedback_gain=0.5,
                      reengage_s=0.5)
    assert dev.name == "simulated"
    dev.configure()
    dev.activate()
    dev.sync_clock(0.0)
    dt = 1.0 / 1600
    dev.read(dt)
    dev.write((0.1, 0.0, 0.0), dt)
    assert dev.applied[0] == pytest.approx(0.05)  # the gain scales what the device applies
    dev.set_clutch(True)
    held = dev.read(2 * dt).q
    t = 2 * dt
    for _ in range(800):  # clutched: the device is pushed, the core sees it still, no torque applied
        t += dt
        q = dev.read(t).q
        assert q == held
        dev.write((0.1, 0.0, 0.0), t)
        assert dev.applied == (0.0, 0.0, 0.0)
    moved = dev.inner.truth.true_position()[0] - held[0]
    assert moved > 0.05 and dev.clutch_offset[0] == pytest.approx(moved, abs=1e-3)
    dev.set_clutch(False)
    before = dev.inner.truth.true_position()
    t += dt
    q = dev.read(t).q
    step = [a - b for a, b in zip(dev.inner.truth.true_position(), before)]  # the device's own motion in that tick
    # released: what the core sees goes on from where it was held, by that tick's motion only (no jump)
    assert max(abs(a - b - d) for a, b, d in zip(q, held, step)) < 1e-9
    gains = []
    for _ in range(1600):
        t += dt
        dev.read(t)
        dev.write((0.1, 0.0, 0.0), t)
        gains.append(dev.feedback_gain)
    assert gains[0] < 0.01 and gains[-1] == 0.5 and all(b >= a for a, b in zip(gains, gains[1:]))
    with pytest.raises(ValueError):
        dev.set_feedback_gain(float("nan"))
    with pytest.raises(ValueError):
        dev.set_feedback_gain(1.5)


def test_the_openhaptics_stylus_button_is_the_clutch():
    """HD_CURRENT_BUTTONS, read by the C servo callback in each frame, through the fake libHD."""
    import fakehd
    from common.hal.clutch import with_clutch
    from common.hal.openhaptics import OpenHapticsOmni
    path = fakehd.build()
    if path is None:
        pytest.skip("needs a C compiler (gcc) to build the fake libHD")
    fake = fakehd.Fake(path)
    fake.reset()
    fake.lib.fakehd_set_buttons.argtypes = [__import__("ctypes").c_int]
    dev = with_clutch(OpenHapticsOmni(library=path, calibration_timeout_s=5.0, clutch_button=1))
    try:
        dev.configure()
        dev.activate()

        def run(seconds):
            qs, clutched, end = [], [], time.monotonic() + seconds
            while time.monotonic() < end:
                now = time.monotonic()
                qs.append(dev.read(now).q)
                clutched.append(dev.clutched)
                dev.write((0.0, 0.0, 0.0), now)
                time.sleep(0.0006)
            return qs, clutched

        _, c = run(0.2)
        assert not any(c)
        fake.lib.fakehd_set_buttons(2)  # the other button: not the clutch
        _, c = run(0.2)
        assert not any(c)
        fake.lib.fakehd_set_buttons(1)
        qs, c = run(0.5)
        k = c.index(1)
        assert k < 100 and all(c[k:])  # pressed within a few servo frames, held while pressed
        assert len(set(qs[k:])) == 1   # the core sees the pose held
        assert max(abs(v) for v in dev.clutch_offset) > 0.01  # while the unpowered arm moved (it falls)
        fake.lib.fakehd_set_buttons(0)
        _, c = run(0.2)
        assert c[-1] == 0 and dev.clutch_presses == 1
    finally:
        for step in (dev.deactivate, dev.shutdown):
            try:
                step()
            except Exception:
                pass
        fake.reset()


def test_with_the_pairs_key_the_websocket_needs_the_logged_token(tmp_path):
    import re
    import secrets
    key = tmp_path / "teleop.key"
    key.write_text(secrets.token_hex(32) + "\n")
    key.chmod(0o600)
    port = free_tcp_port()
    p = start("master", tmp_path, free_udp_port(), free_udp_port(), "--http", f"127.0.0.1:{port}",
              "--key-file", str(key), "--rt-priority", "0")
    try:
        deadline = time.monotonic() + 20
        while "browser page at" not in (tmp_path / "master.log").read_text():
            assert p.poll() is None and time.monotonic() < deadline, (tmp_path / "master.log").read_text()
            time.sleep(0.05)
        token = re.search(r"\?token=([0-9a-f]{32})", (tmp_path / "master.log").read_text()).group(1)
        assert token not in key.read_text()  # a token derived from the key, not the key
        with pytest.raises(Exception, match="403"):
            websockets_sync.connect(f"ws://127.0.0.1:{port}/ws", open_timeout=5)
        with pytest.raises(Exception, match="403"):
            websockets_sync.connect(f"ws://127.0.0.1:{port}/ws?token={'0' * 32}", open_timeout=5)
        c = Client(f"ws://127.0.0.1:{port}/ws?token={token}")
        assert c.hello["role"] == "driver"
        c.ws.close()
        summary, _ = stop(p, tmp_path)
        assert summary["browser"]["pages"] == 1
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
