"""Recordings of a robot (docs/spec.md section 1c): a ROS 1 bag, a ROS 2 bag folder (sqlite3 or
mcap) or a bare .mcap file, read with rosbags (no ROS installation). The only module that speaks
rosbags.

Two passes, one message at a time (a recording is never held whole in memory):

1. :func:`scan`: the joint topic (sensor_msgs/JointState) whole (small: positions at 50-1000
   Hz), the camera_info topic's first message, and each image message's stamp. Each frame's
   joint readings are interpolated linearly to its stamp; its speed is the largest |velocity|
   of each joint within ``window`` seconds of the stamp (the JointState velocities, or the
   positions' finite differences when the velocities are empty). A frame outside the joint
   topic's time span has no reading.
2. :func:`frames`: the image messages again, decoded to 8-bit grey one at a time
   (sensor_msgs/Image mono8, bgr8, rgb8, bgra8, rgba8; sensor_msgs/CompressedImage JPEG or PNG),
   for the frames the caller asks for.

Times: a message's header stamp [s] (the bag's receive time when the stamp is zero). A frame is
named ``topic@sec.nanosec`` from its stamp's integers. :func:`write_bag` writes recordings (ROS 2
sqlite3 or mcap, ROS 1), for the simulator and the tests.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import CaptureError

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
JOINT_TYPE = "sensor_msgs/msg/JointState"
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
FORMATS = ("ros2-mcap", "ros2-sqlite3", "ros1")
"""Recording formats :func:`write_bag` writes."""


@dataclass(frozen=True)
class RecordingSpec:
    """capture.yaml's ``recording`` block."""

    path: Path
    """The bag (resolved against the capture folder)."""
    image_topic: str
    joint_topic: str
    camera_info_topic: str | None = None
    max_joint_speed: float = 0.002
    """[rad/s or m/s] A frame is used only while every chain joint is slower than this..."""
    window: float = 0.2
    """[s] ... within this long of its stamp."""


@dataclass(frozen=True)
class Scan:
    """What the first pass learns of a recording."""

    names: tuple[str, ...]
    """Frame names, ``topic@sec.nanosec``, in recording order."""
    stamps: np.ndarray
    """(N,) [s]."""
    joint_names: tuple[str, ...]
    """Every joint the joint topic names."""
    joints: np.ndarray
    """(N, J) readings interpolated to the frames' stamps [rad or m]."""
    speed: np.ndarray
    """(N, J) largest |velocity| of each joint within the window of each frame."""
    covered: np.ndarray
    """(N,) bool: the joint topic has readings before and after the frame."""
    camera_info: tuple | None
    """(K (3, 3), dist (5,), (width, height)) of the camera_info topic, or None."""
    image_size: tuple[int, int] | None
    """(width, height) of the first raw image message (None for compressed images)."""


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def _open(path: Path):
    from rosbags.highlevel import AnyReader

    if not path.exists():
        raise CaptureError(str(path), "no such recording (recording.path in capture.yaml)")
    try:
        reader = AnyReader([path], default_typestore=_typestore())
        reader.open()
    except Exception as exc:  # rosbags' own errors: a bag that cannot be read is bad input
        raise CaptureError(str(path), f"cannot be read as a ROS bag ({type(exc).__name__}: "
                                      f"{' '.join(str(exc).split())[:200]})") from None
    return reader


def _connections(reader, spec: RecordingSpec, topic: str | None, types: tuple, what: str):
    if topic is None:
        return []
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        listed = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections}))
        raise CaptureError(str(spec.path), f"no topic '{topic}' ({what}); the recording holds: "
                                           f"{listed or 'no topics'}")
    bad = [c for c in conns if c.msgtype not in types]
    if bad:
        raise CaptureError(str(spec.path), f"topic '{topic}' is {bad[0].msgtype}, not "
                                           + " or ".join(types))
    return conns


def _stamp(msg, t_ns: int) -> tuple[int, int]:
    st = msg.header.stamp
    sec, nsec = int(st.sec), int(getattr(st, "nanosec", getattr(st, "nsec", 0)))
    if sec == 0 and nsec == 0:
        return t_ns // 1_000_000_000, t_ns % 1_000_000_000
    return sec, nsec


def _info(msg) -> tuple:
    K = np.array(getattr(msg, "k", getattr(msg, "K", None)), float).reshape(3, 3)
    d = np.array(getattr(msg, "d", getattr(msg, "D", [])), float).ravel()
    dist = np.zeros(5)
    dist[: min(5, d.size)] = d[:5]
    return K, dist, (int(msg.width), int(msg.height))


def scan(spec: RecordingSpec) -> Scan:
    """The first pass (see the module's docstring)."""
    reader = _open(spec.path)
    try:
        img_c = _connections(reader, spec, spec.image_topic, IMAGE_TYPES, "recording.image_topic")
        jnt_c = _connections(reader, spec, spec.joint_topic, (JOINT_TYPE,),
                             "recording.joint_topic")
        info_c = _connections(reader, spec, spec.camera_info_topic, (INFO_TYPE,),
                              "recording.camera_info_topic")
        names: list[str] = []
        order: dict[str, int] = {}
        t_j, rows = [], []
        for conn, t_ns, raw in reader.messages(connections=jnt_c):
            m = reader.deserialize(raw, conn.msgtype)
            sec, nsec = _stamp(m, t_ns)
            for n in m.name:
                if n not in order:
                    order[n] = len(names)
                    names.append(n)
            idx = [order[n] for n in m.name]
            rows.append((idx, np.asarray(m.position, float), np.asarray(m.velocity, float)))
            t_j.append(sec + nsec * 1e-9)
        if not t_j:
            raise CaptureError(str(spec.path), f"topic '{spec.joint_topic}' holds no message")
        J = len(names)
        P = np.full((len(rows), J), np.nan)
        V = np.full((len(rows), J), np.nan)
        for r, (idx, pos, vel) in enumerate(rows):  # readings by name (messages may differ)
            P[r, idx[: pos.size]] = pos[: len(idx)]
            V[r, idx[: vel.size]] = vel[: len(idx)]
        tj = np.array(t_j)
        o = np.argsort(tj, kind="stable")
        tj, P, V = tj[o], P[o], V[o]
        camera_info = None
        # (an empty list of connections would mean every message: asked only when there is one)
        for conn, _, raw in (reader.messages(connections=info_c) if info_c else ()):
            camera_info = _info(reader.deserialize(raw, conn.msgtype))
            break
        frame_names, stamps, size = [], [], None
        for conn, t_ns, raw in reader.messages(connections=img_c):
            m = reader.deserialize(raw, conn.msgtype)
            sec, nsec = _stamp(m, t_ns)
            frame_names.append(f"{spec.image_topic}@{sec}.{nsec:09d}")
            stamps.append(sec + nsec * 1e-9)
            if size is None and conn.msgtype == IMAGE_TYPES[0]:
                size = (int(m.width), int(m.height))
        if not frame_names:
            raise CaptureError(str(spec.path), f"topic '{spec.image_topic}' holds no image")
    finally:
        reader.close()
    ts = np.array(stamps)
    joints = np.column_stack([_interp(ts, tj, P[:, j]) for j in range(J)])
    speed = np.column_stack([_speed(ts, tj, P[:, j], V[:, j], spec.window) for j in range(J)])
    covered = (ts >= tj[0]) & (ts <= tj[-1])
    return Scan(tuple(frame_names), ts, tuple(names), joints, speed, covered, camera_info, size)


def _interp(t: np.ndarray, tj: np.ndarray, p: np.ndarray) -> np.ndarray:
    ok = np.isfinite(p)
    if not ok.any():
        return np.full(t.shape, np.nan)
    return np.interp(t, tj[ok], p[ok])


def _speed(t: np.ndarray, tj: np.ndarray, p: np.ndarray, v: np.ndarray,
           window: float) -> np.ndarray:
    """Largest |velocity| within +- window of each t: the recorded velocities where the joint
    has them, else the positions' finite differences (each difference dated at its midpoint,
    and the two around t always counted)."""
    ok = np.isfinite(p)
    tj, p, v = tj[ok], p[ok], v[ok]
    if len(tj) < 2:
        return np.zeros(t.shape)
    if np.isfinite(v).all() and v.size:
        ts, speed = tj, np.abs(v)
    else:
        dt = np.diff(tj)
        with np.errstate(divide="ignore", invalid="ignore"):
            speed = np.where(dt > 0, np.abs(np.diff(p)) / dt, 0.0)
        ts = 0.5 * (tj[1:] + tj[:-1])
    lo = np.searchsorted(ts, t - window, side="left")
    hi = np.searchsorted(ts, t + window, side="right")
    # the samples on either side of t count even when the window holds none
    lo = np.minimum(lo, np.maximum(np.searchsorted(ts, t) - 1, 0))
    hi = np.maximum(hi, np.minimum(np.searchsorted(ts, t) + 1, len(ts)))
    out = np.empty(t.shape)
    for k in range(len(t)):  # windows of a few samples each
        out[k] = speed[lo[k]:hi[k]].max() if hi[k] > lo[k] else 0.0
    return out


def frames(spec: RecordingSpec, wanted) -> Iterator[tuple[int, np.ndarray | None]]:
    """(frame index, grey image or None when it cannot be decoded) for the frames whose index
    is in ``wanted``, one message at a time, in recording order."""
    from ..vision.detect import gray_from_encoded, gray_from_raw

    wanted = set(int(i) for i in wanted)
    reader = _open(spec.path)
    try:
        conns = _connections(reader, spec, spec.image_topic, IMAGE_TYPES,
                             "recording.image_topic")
        for k, (conn, _, raw) in enumerate(reader.messages(connections=conns)):
            if k not in wanted:
                continue
            m = reader.deserialize(raw, conn.msgtype)
            try:
                if conn.msgtype == IMAGE_TYPES[0]:
                    gray = gray_from_raw(m.data, int(m.height), int(m.width), int(m.step),
                                         str(m.encoding))
                else:
                    gray = gray_from_encoded(m.data)
            except ValueError as exc:
                raise CaptureError(str(spec.path), f"topic '{spec.image_topic}': {exc}") \
                    from None
            yield k, gray
    finally:
        reader.close()


# ------------------------------------------------------------------------------ writing
def write_bag(path: Path, fmt: str, joint_names, joint_times_ns: np.ndarray,
              joint_positions: np.ndarray, joint_velocities: np.ndarray | None,
              images, camera: tuple | None = None, image_topic: str = "/camera/image_raw",
              joint_topic: str = "/joint_states",
              camera_info_topic: str = "/camera/camera_info", compressed: bool = False) -> Path:
    """A recording: JointState messages at ``joint_times_ns`` [ns, integers] (positions (M, J),
    velocities (M, J) or None for empty ones), and one image message per item of ``images``
    ((time [ns], 8-bit grey image), in time order, consumed one at a time), as mono8
    sensor_msgs/Image or PNG CompressedImage; with ``camera`` = (K, dist, (w, h)), a CameraInfo
    at every image. Each header stamp is the message's time."""
    from ..vision.detect import encode_png

    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS}")
    ts = _typestore()
    T = ts.types
    ros1 = fmt == "ros1"
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1
        from rosbags.typesys import Stores, get_typestore

        ts = get_typestore(Stores.ROS1_NOETIC)
        T = ts.types
        writer = Writer1(path)
        ser = ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if fmt == "ros2-mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
        ser = ts.serialize_cdr

    def header(t_ns: int, frame: str):
        t_ns = int(t_ns)
        stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // 10 ** 9, nanosec=t_ns % 10 ** 9)
        kw = {"seq": 0} if ros1 else {}
        return T["std_msgs/msg/Header"](**kw, stamp=stamp, frame_id=frame), t_ns

    def kwargs_info(K, dist, size, h):
        R = np.eye(3).ravel()
        P = np.hstack([K, np.zeros((3, 1))]).ravel()
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                   do_rectify=False)
        keys = ("D", "K", "R", "P") if ros1 else ("d", "k", "r", "p")
        return {"header": h, "height": int(size[1]), "width": int(size[0]),
                "distortion_model": "plumb_bob", keys[0]: np.asarray(dist, float).ravel(),
                keys[1]: np.asarray(K, float).ravel(), keys[2]: R, keys[3]: P,
                "binning_x": 0, "binning_y": 0, "roi": roi}

    with writer:
        kw = {"typestore": ts}
        jc = writer.add_connection(joint_topic, JOINT_TYPE, **kw)
        ic = writer.add_connection(image_topic, IMAGE_TYPES[1 if compressed else 0], **kw)
        cc = writer.add_connection(camera_info_topic, INFO_TYPE, **kw) if camera else None
        # messages in time order: joint states and images interleaved
        events = [(int(t), 0, k) for k, t in enumerate(joint_times_ns)]
        img_iter = iter(images)
        pending = next(img_iter, None)
        jn = list(joint_names)
        empty = np.zeros(0)
        for t, _, k in events + [(None, 1, -1)]:
            while pending is not None and (t is None or pending[0] <= t):
                t_img, gray = pending
                h, t_ns = header(t_img, "camera")
                if compressed:
                    msg = T[IMAGE_TYPES[1]](header=h, format="mono8; png compressed mono8",
                                            data=np.frombuffer(encode_png(gray), np.uint8))
                else:
                    msg = T[IMAGE_TYPES[0]](header=h, height=gray.shape[0], width=gray.shape[1],
                                            encoding="mono8", is_bigendian=0,
                                            step=gray.shape[1],
                                            data=np.ascontiguousarray(gray).ravel())
                writer.write(ic, t_ns, ser(msg, msg.__msgtype__))
                if cc is not None:
                    info = T[INFO_TYPE](**kwargs_info(*camera, h))
                    writer.write(cc, t_ns, ser(info, info.__msgtype__))
                pending = next(img_iter, None)
            if k < 0:
                break
            h, t_ns = header(t, "base")
            vel = (empty if joint_velocities is None
                   else np.ascontiguousarray(joint_velocities[k], dtype=np.float64))
            msg = T[JOINT_TYPE](header=h, name=jn,
                                position=np.ascontiguousarray(joint_positions[k],
                                                              dtype=np.float64),
                                velocity=vel, effort=empty)
            writer.write(jc, t_ns, ser(msg, msg.__msgtype__))
    return path
