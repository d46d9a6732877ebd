"""ROS 2 messages as CDR bytes, packed with ``struct`` from fixed templates (no ROS needed).

``mcap_ros2``'s writer costs some 26 µs per JointState in Python; these templates cost
about 1 µs, so a writer process keeps up with two devices at 1600 Hz.  The layouts follow
the OMG CDR rules ROS 2 uses (little-endian encapsulation 00 01 00 00, each field aligned
to its size counted from after the 4-byte header); tests decode every message with
``mcap_ros2``'s decoder.  Message definitions: ``sensor_msgs/msg/JointState`` and the
project's ``teleop_msgs/msg/SideStatus`` (docs/recording.md); the obstacles as
``visualization_msgs/msg/MarkerArray``.
"""

from __future__ import annotations

import struct

JOINT_NAMES = ("waist", "shoulder", "elbow")

# the dependencies of a ros2msg definition follow it, each after a separator line
_SEP = "=" * 80 + "\n"
_TIME = _SEP + "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_HEADER = _SEP + "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"

JOINT_STATE_DEF = """std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
""" + _HEADER + _TIME

SIDE_STATUS_DEF = """# One tick of one side of the teleoperation (omni-teleop, docs/recording.md).
builtin_interfaces/Time stamp
float64[3] error        # master: e_m = theta_s - theta_m (eq 18); slave: e_s = theta_m - theta_s, rad
float64[3] threshold    # master: epsilon of eq 25 per joint, rad; slave: zeros
uint8 mode              # master: 0 feedback, 1 no feedback, 3 waiting; slave: 0 tracking, 1 hold, 2 resuming, 3 waiting
bool link_ok            # the link carried data within the watchdog's timeout
uint32 faults           # faults so far (a non-finite torque answered by the safe state)
uint32 contact_mask     # slave, simulated: bit i while obstacle i is touched
""" + _TIME


def _cdr_string(s: str, offset: int) -> tuple[bytes, int]:
    """A CDR string at ``offset`` (from the start of the payload): its bytes (with padding
    before it) and the new offset."""
    pad = (-offset) % 4
    raw = s.encode() + b"\0"
    return b"\0" * pad + struct.pack("<I", len(raw)) + raw, offset + pad + 4 + len(raw)


def _joint_state_template():
    # header: stamp (int32, uint32) at offset 0, frame_id "" then the names
    head = b""
    off = 8  # after stamp
    chunk, off = _cdr_string("", off)
    head += chunk
    pad = (-off) % 4
    head += b"\0" * pad + struct.pack("<I", len(JOINT_NAMES))
    off += pad + 4
    for n in JOINT_NAMES:
        chunk, off = _cdr_string(n, off)
        head += chunk
    arrays = []
    for _ in range(3):  # position, velocity, effort: uint32 count then float64s aligned to 8
        pad4 = (-off) % 4
        off += pad4 + 4
        pad8 = (-off) % 8
        arrays.append((pad4, pad8))
        off += pad8 + 24
    fmt = "<4siI" + f"{len(head)}s"
    for pad4, pad8 in arrays:
        fmt += f"{pad4}xI{pad8}x3d"
    return struct.Struct(fmt), head


_JS, _JS_HEAD = _joint_state_template()
_ENCAP = b"\x00\x01\x00\x00"
# SideStatus: stamp (8), error at 8 (aligned), threshold at 32, mode at 56, link_ok 57,
# faults at 60 (aligned 4), contact_mask at 64
_SS = struct.Struct("<4siI3d3dBB2xII")


def stamp(t: float) -> tuple[int, int]:
    sec = int(t // 1.0)
    return sec, int(round((t - sec) * 1e9)) % 1000000000


def joint_state(t: float, q, qd, effort) -> bytes:
    sec, nsec = stamp(t)
    return _JS.pack(_ENCAP, sec, nsec, _JS_HEAD, 3, *q, 3, *qd, 3, *effort)


def side_status(t: float, error, threshold, mode: int, link_ok: bool, faults: int, contact_mask: int) -> bytes:
    sec, nsec = stamp(t)
    return _SS.pack(_ENCAP, sec, nsec, *error, *threshold, int(mode), bool(link_ok), int(faults), int(contact_mask))


TF_MESSAGE_DEF = ("geometry_msgs/TransformStamped[] transforms\n" + _SEP
                  + "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\n"
                  "Transform transform\n" + _HEADER + _TIME + _SEP
                  + "MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n" + _SEP
                  + "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n" + _SEP
                  + "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n")

STRING_DEF = "string data\n"

# visualization_msgs/msg/MarkerArray (the Humble layout), for the obstacles on /scene: once
# per run, so it is encoded with mcap_ros2's own serializer rather than a template
MARKER_ARRAY_DEF = ("visualization_msgs/Marker[] markers\n" + _SEP
                    + "MSG: visualization_msgs/Marker\nint32 CUBE=1\nint32 TEXT_VIEW_FACING=9\nint32 ADD=0\n"
                    "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n"
                    "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n"
                    "builtin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\n"
                    "std_msgs/ColorRGBA[] colors\nstring text\nstring mesh_resource\nbool mesh_use_embedded_materials\n"
                    + _HEADER + _TIME + _SEP
                    + "MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n" + _SEP
                    + "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n" + _SEP
                    + "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n" + _SEP
                    + "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n" + _SEP
                    + "MSG: std_msgs/ColorRGBA\nfloat32 r\nfloat32 g\nfloat32 b\nfloat32 a\n" + _SEP
                    + "MSG: builtin_interfaces/Duration\nint32 sec\nuint32 nanosec\n")


def marker_array(entities: list[dict]) -> bytes:
    """The obstacles (``mcap_trace.scene_entities``) as ``visualization_msgs/msg/MarkerArray``:
    a cube per surface and a view-facing label for each."""
    from mcap_ros2._dynamic import serialize_dynamic
    enc = serialize_dynamic("visualization_msgs/msg/MarkerArray", MARKER_ARRAY_DEF)["visualization_msgs/MarkerArray"]
    markers = []
    for i, e in enumerate(entities):
        px, py, pz = e["position"]
        base = {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": e["frame"]}, "ns": "obstacles",
                "action": 0, "lifetime": {"sec": 0, "nanosec": 0}, "frame_locked": True, "points": [], "colors": [],
                "mesh_resource": "", "mesh_use_embedded_materials": False}
        if e["kind"] == "cube":
            qx, qy, qz, qw = e["orientation"]
            r, g, b, a = e["color"]
            sx, sy, sz = e["size"]
            markers.append({**base, "id": 2 * i, "type": 1, "text": "",
                            "pose": {"position": {"x": px, "y": py, "z": pz},
                                     "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}},
                            "scale": {"x": sx, "y": sy, "z": sz}, "color": {"r": r, "g": g, "b": b, "a": a}})
        markers.append({**base, "id": 2 * i + 1, "type": 9, "text": e["label"],
                        "pose": {"position": {"x": px, "y": py + 0.03, "z": pz},
                                 "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                        "scale": {"x": 0.0, "y": 0.0, "z": 0.015}, "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}})
    return bytes(enc({"markers": markers}))


def tf_message(t: float, transforms) -> bytes:
    """``tf2_msgs/msg/TFMessage``: transforms = [(parent, child, (x, y, z), (qx, qy, qz, qw))]."""
    sec, nsec = stamp(t)
    out = bytearray(_ENCAP)
    out += struct.pack("<I", len(transforms))
    for parent, child, tr, rot in transforms:
        off = len(out) - 4
        out += b"\0" * ((-off) % 4) + struct.pack("<iI", sec, nsec)
        for s in (parent, child):
            chunk, _ = _cdr_string(s, len(out) - 4)
            out += chunk
        out += b"\0" * ((-(len(out) - 4)) % 8)
        out += struct.pack("<7d", *tr, *rot)
    return bytes(out)


def string_message(text: str) -> bytes:
    chunk, _ = _cdr_string(text, 0)
    return _ENCAP + chunk
