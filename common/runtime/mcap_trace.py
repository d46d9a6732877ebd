"""Traces as MCAP with ROS 2 messages, for Foxglove, PlotJuggler and ``ros2 bag``
(docs/recording.md).

Per tick and device: ``sensor_msgs/msg/JointState`` on ``/master/joint_states`` or
``/slave/joint_states`` (names waist, shoulder, elbow; position rad, velocity rad/s,
effort N*m: the torque applied), and ``teleop_msgs/msg/SideStatus`` on ``/master/status``
or ``/slave/status`` (the errors, thresholds, safety state, link, faults, contact).  The
run's configuration (and, where the writer knows it, its summary) is MCAP metadata.  Log
time is the sender's clock in nanoseconds (the daemons: CLOCK_MONOTONIC; virtual runs:
the run's time); the static topics (robot_description, /tf_static, /scene) are logged at
the first data message's time, so every message lies within the data's time span.

``McapSink`` is used by the trace writer process (a daemon's ``--record x.mcap``: the loop
only packs rows, as for CSV) and by ``teleop-experiment --record x.mcap``.  It writes
chunks as they fill and finishes the file when it is closed, which the writer process
does at the end of its input: a daemon killed even by SIGKILL leaves a file that a reader
opens, short of the last batch.
"""

from __future__ import annotations

import json
from functools import lru_cache
from typing import BinaryIO

from mcap.writer import CompressionType, Writer

from . import ros2

PROFILE = "ros2"


class McapSink:
    def __init__(self, stream: BinaryIO, roles: tuple[str, ...], metadata: dict | None = None,
                 chunk_size: int = 256 * 1024, scene: list[dict] | None = None) -> None:
        self.stream = stream
        self.w = Writer(stream, chunk_size=chunk_size, compression=CompressionType.NONE)
        self.w.start(profile=PROFILE, library="omni-teleop")
        js = self.w.register_schema("sensor_msgs/msg/JointState", "ros2msg", ros2.JOINT_STATE_DEF.encode())
        ss = self.w.register_schema("teleop_msgs/msg/SideStatus", "ros2msg", ros2.SIDE_STATUS_DEF.encode())
        tf = self.w.register_schema("tf2_msgs/msg/TFMessage", "ros2msg", ros2.TF_MESSAGE_DEF.encode())
        st = self.w.register_schema("std_msgs/msg/String", "ros2msg", ros2.STRING_DEF.encode())
        self.tf = self.w.register_channel("/tf", "cdr", tf)
        tf_static = self.w.register_channel("/tf_static", "cdr", tf)
        self.channels = {}
        # the static topics wait for the first data message and are logged at its time: the
        # file's time line is the data's (a daemon's CLOCK_MONOTONIC starts days from 0)
        self._static: list[tuple] = []
        for role in roles:
            self.channels[role] = (self.w.register_channel(f"/{role}/joint_states", "cdr", js),
                                   self.w.register_channel(f"/{role}/status", "cdr", ss))
            desc = self.w.register_channel(f"/{role}/robot_description", "cdr", st)
            self._static.append((desc, ros2.string_message(robot_description(role))))
            self._static.append((tf_static, None, role))  # stamped with the first data time
        if scene:  # the obstacles, once, as ROS 2 markers: every channel decodes with mcap_ros2
            ma = self.w.register_schema("visualization_msgs/msg/MarkerArray", "ros2msg", ros2.MARKER_ARRAY_DEF.encode())
            self._static.append((self.w.register_channel(SCENE_TOPIC, "cdr", ma), ros2.marker_array(scene)))
        for name, value in (metadata or {}).items():
            self.metadata(name, value)
        self.messages = 0
        self._ticks = {role: 0 for role in roles}
        self.closed = False

    def _log_static(self, t: float) -> None:
        ns = int(t * 1e9) if t >= 0 else 0
        for item in self._static:
            channel, data = item[0], item[1]
            if data is None:  # /tf_static, its stamp the first data time too
                data = ros2.tf_message(t if t >= 0 else 0.0, static_transforms(item[2]))
            self.w.add_message(channel, ns, data, ns)
        self._static = []

    def metadata(self, name: str, value: dict) -> None:
        # MCAP metadata maps strings to strings: nested values as JSON
        self.w.add_metadata(name, {k: v if isinstance(v, str) else json.dumps(v) for k, v in value.items()})

    def add(self, role: str, t: float, q, qd, effort, error, threshold, mode: int, link_ok: bool,
            faults: int, contact_mask: int) -> None:
        js, st = self.channels[role]
        if self._static:
            self._log_static(t)
        ns = int(t * 1e9) if t >= 0 else 0
        self.w.add_message(js, ns, ros2.joint_state(t, q, qd, effort), ns)
        self.w.add_message(st, ns, ros2.side_status(t, error, threshold, mode, link_ok, faults, contact_mask), ns)
        self.messages += 2
        k = self._ticks[role]
        self._ticks[role] = k + 1
        if k % TF_EVERY == 0:
            self.w.add_message(self.tf, ns, ros2.tf_message(t, joint_transforms(role, q)), ns)
            self.messages += 1

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            if self._static:  # no data came: the static topics at 0, so that the file still has them
                self._log_static(0.0)
            self.w.finish()
            self.stream.flush()


# the daemons' trace columns (common.core.side) -> the messages' fields, by index, found once
_FIELDS = {"master": ("q_m", "qd_m", "tau_h", "e_m"), "slave": ("q_s", "qd_s", "tau_s", "e_s")}


@lru_cache(maxsize=None)
def _indices(role: str, columns: tuple) -> tuple:
    at = columns.index
    groups = tuple(tuple(at(f"{p}{j}") for j in (1, 2, 3)) for p in _FIELDS[role])
    mask = at("contact_mask") if role == "slave" else None
    return groups, at("t"), at("mode"), at("link_ok"), at("faults"), mask


def add_side_row(sink: McapSink | FoxgloveSink, role: str, columns: tuple, row: tuple, thresholds) -> None:
    """One row of a daemon's trace (its ``COLUMNS`` between ``t`` and ``link_ok``) as messages."""
    (q, qd, eff, err), it, im, il, ifa, imask = _indices(role, columns)
    sink.add(role, row[it], (row[q[0]], row[q[1]], row[q[2]]), (row[qd[0]], row[qd[1]], row[qd[2]]),
             (row[eff[0]], row[eff[1]], row[eff[2]]), (row[err[0]], row[err[1]], row[err[2]]), thresholds,
             int(row[im]), row[il] > 0.5, int(row[ifa]), int(row[imask]) if imask is not None else 0)


def read_trace(path, progress=None) -> dict:
    """An MCAP of this project back as arrays per topic field (teleop-plot): for each role,
    t, q (n x 3), effort, error, mode, link_ok, contact_mask.  ``progress(total)``: a bar's
    maker, given how many messages will be read (from the file's summary); its ``update(n)``
    is called as they are, its ``close()`` at the end."""
    import numpy as np
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict = {}
    topics = [f"/{r}/{k}" for r in ("master", "slave") for k in ("joint_states", "status")]
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        bar = None
        if progress is not None:
            summary = reader.get_summary()
            total = None
            if summary is not None and summary.statistics is not None:
                ids = {cid for cid, ch in summary.channels.items() if ch.topic in topics}
                total = sum(n for cid, n in summary.statistics.channel_message_counts.items() if cid in ids)
            bar = progress(total)
        k = 0
        for k, (schema, channel, message, decoded) in enumerate(reader.iter_decoded_messages(topics=topics), 1):
            if bar is not None and k % 4096 == 0:
                bar.update(4096)
            role = channel.topic.split("/")[1]
            d = out.setdefault(role, {"js_t": [], "q": [], "qd": [], "effort": [], "st_t": [], "error": [],
                                      "mode": [], "link_ok": [], "contact_mask": []})
            t = decoded.stamp if hasattr(decoded, "stamp") else decoded.header.stamp
            tt = t.sec + t.nanosec * 1e-9
            if channel.topic.endswith("joint_states"):
                d["js_t"].append(tt)
                d["q"].append(decoded.position)
                d["qd"].append(decoded.velocity)
                d["effort"].append(decoded.effort)
            else:
                d["st_t"].append(tt)
                d["error"].append(decoded.error)
                d["mode"].append(decoded.mode)
                d["link_ok"].append(decoded.link_ok)
                d["contact_mask"].append(decoded.contact_mask)
        if bar is not None:
            bar.update(k % 4096)
            bar.close()
    return {role: {k: np.asarray(v, float) for k, v in d.items()} for role, d in out.items()}


class FoxgloveSink:
    """The same topics served live over Foxglove's WebSocket protocol (``--foxglove-port N``),
    from the trace writer process: the control loop only packs rows, as for a file.  One row
    in ``every`` is published (at 1600 Hz and every=10: 160 messages a second a topic, what a
    plot or a 3D view needs), in batches as the loop hands them over (every 0.2 s).
    ``role``: one side's name (a daemon), or a tuple of both (``teleop-experiment --mode
    realtime --foxglove-port``: the pair on one port, ``common.experiments.live``).  The
    topics sent once in a file (robot_description, /scene) are re-sent about once a second:
    the WebSocket protocol has no latched topics, and a viewer that connects late needs them."""

    def __init__(self, port: int, role, columns: list[str], thresholds, every: int = 10,
                 host: str = "127.0.0.1", scene: list[dict] | None = None) -> None:
        import foxglove
        roles = (role,) if isinstance(role, str) else tuple(role)
        self.server = foxglove.start_server(name=f"omni-teleop {' + '.join(roles)}", host=host, port=port)
        js = foxglove.Schema(name="sensor_msgs/msg/JointState", encoding="ros2msg", data=ros2.JOINT_STATE_DEF.encode())
        ss = foxglove.Schema(name="teleop_msgs/msg/SideStatus", encoding="ros2msg", data=ros2.SIDE_STATUS_DEF.encode())
        st = foxglove.Schema(name="std_msgs/msg/String", encoding="ros2msg", data=ros2.STRING_DEF.encode())
        self.js = {r: foxglove.Channel(f"/{r}/joint_states", schema=js, message_encoding="cdr") for r in roles}
        self.st = {r: foxglove.Channel(f"/{r}/status", schema=ss, message_encoding="cdr") for r in roles}
        self.desc = {r: foxglove.Channel(f"/{r}/robot_description", schema=st, message_encoding="cdr") for r in roles}
        self._desc = {r: ros2.string_message(robot_description(r)) for r in roles}
        tf = foxglove.Schema(name="tf2_msgs/msg/TFMessage", encoding="ros2msg", data=ros2.TF_MESSAGE_DEF.encode())
        self.tf = foxglove.Channel("/tf", schema=tf, message_encoding="cdr")
        self.columns, self.thresholds, self.every = columns, thresholds, every
        self._n = {r: 0 for r in roles}
        self.scene = None
        if scene:
            self._scene = ros2.marker_array(scene)
            ma = foxglove.Schema(name="visualization_msgs/msg/MarkerArray", encoding="ros2msg",
                                 data=ros2.MARKER_ARRAY_DEF.encode())
            self.scene = foxglove.Channel(SCENE_TOPIC, schema=ma, message_encoding="cdr")

    # the McapSink interface that add_side_row uses
    def add(self, role, t, q, qd, effort, error, threshold, mode, link_ok, faults, contact_mask) -> None:
        n = self._n[role] = self._n[role] + 1
        if n % self.every:
            return
        ns = int(t * 1e9) if t >= 0 else 0
        self.js[role].log(ros2.joint_state(t, q, qd, effort), log_time=ns)
        self.st[role].log(ros2.side_status(t, error, threshold, mode, link_ok, faults, contact_mask), log_time=ns)
        if n % (160 * self.every) == self.every:  # about once a second, from the first published row
            self.desc[role].log(self._desc[role], log_time=ns)
            if self.scene is not None and role == "slave":
                self.scene.log(self._scene, log_time=ns)
        if n % (3 * self.every) == 0:  # the arm in 3D at about 50 Hz (with the base where it stands)
            self.tf.log(ros2.tf_message(t, static_transforms(role)[:1] + joint_transforms(role, q)
                                        + static_transforms(role)[1:]), log_time=ns)

    def close(self) -> None:
        self.server.stop()


# -- the arms in 3D: /tf for each device, side by side, and its URDF -------------------------
URDF_PATH = __import__("pathlib").Path(__file__).resolve().parents[2] / "config" / "urdf" / "phantom_omni.urdf"
BASE_OFFSET = {"master": (-0.2, 0.0, 0.0), "slave": (0.2, 0.0, 0.0)}  # m, in the frame "world"
TF_EVERY = 32  # one /tf per 32 ticks: 50 Hz at 1600 Hz


def _axis_angle(axis, a: float):
    import math
    s = math.sin(0.5 * a)
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(0.5 * a))


def static_transforms(role: str):
    return [("world", f"{role}/base_link", BASE_OFFSET[role], (0.0, 0.0, 0.0, 1.0)),
            (f"{role}/forearm", f"{role}/stylus", (0.0, -0.135, 0.0), (0.0, 0.0, 0.0, 1.0))]


def joint_transforms(role: str, q):
    """The URDF's moving joints (config/urdf/phantom_omni.urdf) at the model's angles q."""
    p = f"{role}/"
    return [(p + "base_link", p + "waist", (0.0, 0.135, -0.135), _axis_angle((0.0, -1.0, 0.0), q[0])),
            (p + "waist", p + "upper_arm", (0.0, 0.0, 0.0), _axis_angle((-1.0, 0.0, 0.0), q[1])),
            (p + "upper_arm", p + "forearm", (0.0, 0.0, 0.135), _axis_angle((-1.0, 0.0, 0.0), q[2] - q[1]))]


def robot_description(role: str) -> str:
    """The URDF with this device's frame prefix (its links are ``role/...``)."""
    import re
    text = URDF_PATH.read_text()
    return re.sub(r'(link(?:\s+name)?=")([a-z_]+)"', lambda m: f'{m.group(1)}{role}/{m.group(2)}"', text)


# -- the obstacles in 3D: visualization_msgs/MarkerArray on /scene --------------------------------------
SCENE_TOPIC = "/scene"
_WALL_COLOR = (0.9, 0.4, 0.1, 0.35)
_SPONGE_COLOR = (0.2, 0.6, 0.9, 0.45)


def _rotation_x_to(n) -> tuple[float, float, float, float]:
    """The quaternion turning the x axis onto the unit vector n."""
    import math
    x, y, z = n
    c = max(-1.0, min(1.0, x))  # x . n
    ax, ay, az = 0.0, -z, y     # x cross n
    s = math.sqrt(ay * ay + az * az)
    if s < 1e-12:
        return (0.0, 0.0, 0.0, 1.0) if c > 0 else (0.0, 0.0, 1.0, 0.0)
    a = math.atan2(s, c)
    return _axis_angle((ax / s, ay / s, az / s), a)


def scene_entities(obstacles: list[dict], role: str = "slave") -> list[dict]:
    """The scenario's obstacles (``GroundTruth.scene()``, a simulator's ``Device.truth``) as plain boxes and labels in the slave's
    base frame, which is the model's (x right, y up, z towards the user; URDF base_link)."""
    import math
    frame = f"{role}/base_link"
    out = []
    for i, ob in enumerate(obstacles):
        if ob["type"] == "sponge":
            n = ob["normal"]
            p = ob["point"]
            t = 0.02  # the sponge's body, behind its surface
            centre = (p[0] - n[0] * t / 2, p[1] - n[1] * t / 2, p[2] - n[2] * t / 2)
            out.append({"id": f"obstacle{i}", "frame": frame, "kind": "cube", "position": centre,
                        "orientation": _rotation_x_to(n), "size": (t, 0.16, 0.16), "color": _SPONGE_COLOR,
                        "label": f"sponge {ob['stiffness']:g} N/m"})
        elif ob["type"] == "joint_wall" and ob["joint"] == 1:
            # a vertical half-plane through the waist axis, at the wall's angle
            th = ob["position"]
            d = (-math.sin(th), 0.0, math.cos(th))  # the arm's horizontal direction at q1 = th
            centre = (0.0 + 0.08 * d[0], 0.135, -0.135 + 0.08 * d[2])
            normal = (math.cos(th), 0.0, math.sin(th))
            out.append({"id": f"obstacle{i}", "frame": frame, "kind": "cube", "position": centre,
                        "orientation": _rotation_x_to(normal), "size": (0.002, 0.2, 0.16), "color": _WALL_COLOR,
                        "label": f"joint 1 wall at {math.degrees(th):g} deg ({ob['side']})"})
        else:  # a joint 2 or 3 wall has no place in Cartesian space: a label at the base
            out.append({"id": f"obstacle{i}", "frame": frame, "kind": "text", "position": (0.0, 0.25 + 0.03 * i, -0.135),
                        "label": f"joint {ob['joint']} wall at {math.degrees(ob['position']):g} deg ({ob['side']})"})
    return out
