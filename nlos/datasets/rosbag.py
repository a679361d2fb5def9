"""Reader of ROS1 ``.bag`` files and ROS2 bag folders (through ``rosbags``) into :class:`Sequence` s.

Each message on the radar topic (``sensor_msgs/PointCloud2``) is one frame. An optional camera
topic (``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage``) and odometry topic
(``nav_msgs/Odometry``) are matched to each frame by the nearest message in time within a
tolerance. Bags carry no point labels: every label is -1 (unknown). Defaults fit the TI mmWave ROS
driver (``/ti_mmwave/radar_scan_pcl`` with fields x, y, z, intensity, velocity).
"""

from __future__ import annotations

import io
import sqlite3
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from sim.dataset import DatasetError
from sim.schema import Schema

from .base import Sequence

__all__ = ["RosbagConfig", "read_rosbag"]

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
ODOMETRY = "nav_msgs/msg/Odometry"

# sensor_msgs/PointField datatype constants -> numpy type codes
_POINT_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
# sensor_msgs/Image encodings: channels per pixel and the channel order that gives RGB
_ENCODINGS = {"rgb8": (3, [0, 1, 2]), "bgr8": (3, [2, 1, 0]), "rgba8": (4, [0, 1, 2]),
              "bgra8": (4, [2, 1, 0]), "mono8": (1, [0, 0, 0])}
# what rosbags and its storage back ends raise for damaged bags
_BAG_ERRORS = (AnyReaderError, Reader1Error, Reader2Error, SerdeError, sqlite3.Error, OSError, struct.error)


@dataclass(frozen=True)
class RosbagConfig(Schema):
    """Topics, PointCloud2 fields and synchronisation of a radar recording.

    Attributes:
        radar_topic: ``sensor_msgs/PointCloud2`` topic; each message is one frame.
        x_field, y_field: point position in the radar frame (x forward, y left, m).
        doppler_field, rcs_field: radial velocity (m/s) and strength (stored in the rcs column as
            given: the TI driver's ``intensity`` is an SNR in dB, not dBsm).
        doppler_sign: factor into our convention (approaching positive); -1 for drivers that
            report range rate (receding positive), as TI's do.
        camera_topic: optional ``sensor_msgs/Image`` (rgb8, bgr8, rgba8, bgra8, mono8) or
            ``sensor_msgs/CompressedImage`` (any format Pillow decodes) topic.
        odometry_topic: optional ``nav_msgs/Odometry`` topic (pose in its world frame).
        radar_xy, radar_yaw_deg: radar mount in the ego frame (m, deg); radar_height: m.
        sync_tolerance_s: camera and odometry messages farther than this from a frame (s) are
            not matched to it.
        stamp: ``"header"`` (message header stamps) or ``"bag"`` (recording times) as the clock.
        moving_speed: the ego is ``"dynamic"`` if the matched odometry twist exceeds this (m/s).
    """

    radar_topic: str = "/ti_mmwave/radar_scan_pcl"
    x_field: str = "x"
    y_field: str = "y"
    doppler_field: str = "velocity"
    rcs_field: str = "intensity"
    doppler_sign: float = -1.0
    camera_topic: str | None = None
    odometry_topic: str | None = None
    radar_xy: tuple[float, float] = (0.0, 0.0)
    radar_yaw_deg: float = 0.0
    radar_height: float = 0.0
    sync_tolerance_s: float = 0.05
    stamp: str = "header"
    moving_speed: float = 0.5

    def __post_init__(self) -> None:
        if self.doppler_sign not in (1.0, -1.0):
            raise ValueError(f"doppler_sign: {self.doppler_sign} must be 1 or -1")
        if self.stamp not in ("header", "bag"):
            raise ValueError(f"stamp: {self.stamp!r} must be 'header' or 'bag'")
        if not self.sync_tolerance_s >= 0:
            raise ValueError(f"sync_tolerance_s: {self.sync_tolerance_s} must be >= 0 s")
        if len(self.radar_xy) != 2:
            raise ValueError(f"radar_xy: {self.radar_xy!r} must be (x, y) in m")
        if not self.moving_speed >= 0:
            raise ValueError(f"moving_speed: {self.moving_speed} must be >= 0 m/s")


def read_rosbag(path: str | Path, config: RosbagConfig | None = None) -> list[Sequence]:
    """Sequences of a ROS1 ``.bag`` file, a ROS2 bag folder, or a folder of either (name order).

    Returns:
        One :class:`Sequence` per bag: points ``[x, y, doppler, rcs]`` in the radar frame, time in
        s on the chosen clock, ``odometry`` ``[x, y, yaw]`` (NaN where unmatched, None without an
        odometry topic), ``images`` (zeros where unmatched, ``extra["image_valid"]`` says which).
    """
    config = config or RosbagConfig()
    return [_read_bag(p, config) for p in _find_bags(Path(path))]


def _find_bags(path: Path) -> list[Path]:
    if path.is_file() and path.suffix == ".bag" or (path / "metadata.yaml").is_file():
        return [path]
    if path.is_dir():
        bags = sorted(p for p in path.iterdir()
                      if p.is_file() and p.suffix == ".bag" or (p / "metadata.yaml").is_file())
        if bags:
            return bags
    state = "" if path.exists() else " (missing)"
    raise DatasetError(f"{path}{state}: not a ROS1 .bag file, a ROS2 bag folder (with metadata.yaml) "
                       "or a folder of them")


def _read_bag(path: Path, config: RosbagConfig) -> Sequence:
    # bags without embedded message definitions (ROS2 before Iron) need a default type store
    store = get_typestore(Stores.ROS1_NOETIC if path.suffix == ".bag" else Stores.ROS2_HUMBLE)
    try:
        with AnyReader([path], default_typestore=store) as reader:
            return _read_open(reader, path, config)
    except _BAG_ERRORS as err:
        raise DatasetError(f"{path}: not a readable ROS bag (truncated or corrupt?): {err}") from err


def _read_open(reader: AnyReader, path: Path, config: RosbagConfig) -> Sequence:
    topics = reader.topics
    roles = {"radar": (config.radar_topic, (POINTCLOUD2,)),
             "camera": (config.camera_topic, (IMAGE, COMPRESSED_IMAGE)),
             "odometry": (config.odometry_topic, (ODOMETRY,))}
    connections: dict[str, list] = {}
    for role, (topic, types) in roles.items():
        if topic is None:
            continue
        if topic not in topics:
            raise DatasetError(f"{path}: {role} topic {topic!r} is not in the bag; "
                               f"its topics: {', '.join(sorted(topics))}")
        if topics[topic].msgtype not in types:
            raise DatasetError(f"{path}: topic {topic!r} has type {topics[topic].msgtype}; "
                               f"expected {' or '.join(types)}")
        connections[role] = topics[topic].connections
    role_of = {c.id: role for role, conns in connections.items() for c in conns}
    fields = (config.x_field, config.y_field, config.doppler_field, config.rcs_field)

    radar_t, clouds, odo_t, odo, camera_t = [], [], [], [], []
    frame_id = ""
    for conn, t_bag, raw in reader.messages(connections=[c for conns in connections.values() for c in conns]):
        role = role_of[conn.id]
        if role == "camera" and config.stamp == "bag":
            camera_t.append(t_bag)
            continue
        msg = _deserialize(reader, raw, conn, path)
        t = _stamp(msg, t_bag, config.stamp)
        if role == "radar":
            radar_t.append(t)
            clouds.append(_decode_cloud(msg, fields, path, conn.topic))
            frame_id = frame_id or msg.header.frame_id
        elif role == "odometry":
            p, q, v = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist.linear
            odo_t.append(t)
            # yaw of the unit quaternion (rotation about z of the ZYX Euler angles)
            yaw = np.arctan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
            odo.append([p.x, p.y, yaw, np.hypot(v.x, v.y)])
        else:
            camera_t.append(t)
    if not radar_t:
        raise DatasetError(f"{path}: radar topic {config.radar_topic!r} has no messages")

    order = np.argsort(np.array(radar_t, dtype=np.int64), kind="stable")
    time_ns = np.array(radar_t, dtype=np.int64)[order]
    clouds = [clouds[i] for i in order]
    points = np.concatenate(clouds).astype(np.float32)
    points[:, 2] *= config.doppler_sign
    point_frame = np.repeat(np.arange(len(clouds)), [len(c) for c in clouds])
    finite = np.isfinite(points).all(axis=1)
    points, point_frame = points[finite], point_frame[finite]
    tolerance = round(config.sync_tolerance_s * 1e9)

    seq = Sequence(
        name=path.name, ego=None, split=None, layout=None,
        time=time_ns * 1e-9,
        offsets=np.searchsorted(point_frame, np.arange(len(clouds) + 1)).astype(np.int64),
        points=points,
        labels=np.full(len(points), -1, dtype=np.int64),
        odometry=None, pose=None,
        radar_mount=np.array([*config.radar_xy, np.radians(config.radar_yaw_deg)], dtype=np.float64),
        radar_height=config.radar_height,
        extra={"ignored": {"nonfinite": int((~finite).sum())}, "unmatched": {}, "frame_id": frame_id},
    )
    if "odometry" in connections:
        table = np.array(odo, dtype=np.float64).reshape(-1, 4)
        match = _nearest(odo_t, time_ns, tolerance)
        valid = match >= 0
        seq.odometry = np.full((len(time_ns), 3), np.nan)
        seq.odometry[valid] = table[match[valid], :3]
        seq.extra["unmatched"]["odometry"] = int((~valid).sum())
        if valid.any():
            seq.ego = "dynamic" if table[match[valid], 3].max() > config.moving_speed else "static"
    if "camera" in connections:
        match = _nearest(camera_t, time_ns, tolerance)
        valid = match >= 0
        seq.extra["unmatched"]["camera"] = int((~valid).sum())
        seq.extra["image_valid"] = valid
        if valid.any():
            seq.images = _read_images(reader, connections["camera"], match, path)
    return seq


def _deserialize(reader: AnyReader, raw: bytes, conn: Any, path: Path) -> Any:
    try:
        return reader.deserialize(raw, conn.msgtype)
    except (AnyReaderError, SerdeError, IndexError, ValueError, struct.error) as err:
        raise DatasetError(f"{path}: topic {conn.topic!r}: a {conn.msgtype} message does not deserialize: "
                           f"{err}") from err


def _stamp(msg: Any, t_bag: int, clock: str) -> int:
    """Message time (ns): its header stamp, or the time it was recorded."""
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec if clock == "header" else t_bag


def _nearest(times: list[int], query: np.ndarray, tolerance: int) -> np.ndarray:
    """Index into ``times`` (ns, any order) of the nearest to each ``query`` (ns), -1 where none
    lies within ``tolerance`` (ns)."""
    if not times:
        return np.full(len(query), -1, dtype=np.int64)
    order = np.argsort(np.array(times, dtype=np.int64), kind="stable")
    t = np.array(times, dtype=np.int64)[order]
    j = np.searchsorted(t, query)
    lo, hi = np.clip(j - 1, 0, len(t) - 1), np.clip(j, 0, len(t) - 1)
    best = np.where(np.abs(t[hi] - query) < np.abs(query - t[lo]), hi, lo)
    return np.where(np.abs(t[best] - query) <= tolerance, order[best], -1)


def _decode_cloud(msg: Any, names: tuple[str, ...], path: Path, topic: str) -> np.ndarray:
    """Columns ``names`` of a PointCloud2 message as (n, len(names)) float64, without a loop."""
    present = {f.name: f for f in msg.fields}
    endian = ">" if msg.is_bigendian else "<"
    formats, offsets = [], []
    for name in names:
        if name not in present:
            raise DatasetError(f"{path}: topic {topic!r}: PointCloud2 has no field {name!r} "
                               f"(fields: {', '.join(present) or 'none'})")
        f = present[name]
        if f.datatype not in _POINT_TYPES:
            raise DatasetError(f"{path}: topic {topic!r}: field {name!r} has PointField datatype {f.datatype}; "
                               "expected 1-8")
        code = np.dtype(endian + _POINT_TYPES[f.datatype])
        if f.offset + code.itemsize > msg.point_step:
            raise DatasetError(f"{path}: topic {topic!r}: field {name!r} at offset {f.offset} overruns "
                               f"point_step {msg.point_step}")
        formats.append(code)
        offsets.append(f.offset)
    n_row = msg.width * msg.point_step
    if msg.width * msg.height == 0:
        return np.zeros((0, len(names)))
    if msg.row_step < n_row or len(msg.data) < msg.height * msg.row_step:
        raise DatasetError(f"{path}: topic {topic!r}: PointCloud2 data of {len(msg.data)} bytes is shorter than "
                           f"height {msg.height} x row_step {msg.row_step} "
                           f"(row_step >= width {msg.width} x point_step {msg.point_step})")
    # positional names: one field may serve two columns
    dtype = np.dtype({"names": [f"c{i}" for i in range(len(names))], "formats": formats, "offsets": offsets,
                      "itemsize": msg.point_step})
    # rows may carry padding beyond width x point_step
    rows = msg.data[: msg.height * msg.row_step].reshape(msg.height, msg.row_step)[:, :n_row]
    rows = np.ascontiguousarray(rows)
    rec = rows.view(dtype).reshape(-1)
    return np.column_stack([rec[f"c{i}"].astype(np.float64) for i in range(len(names))])


def _read_images(reader: AnyReader, connections: list, wanted: np.ndarray, path: Path) -> np.ndarray:
    """(F, H, W, 3) uint8 RGB: camera message ``wanted[k]`` (recording order) for frame k, zeros
    where -1; each message is decoded once, in a second pass so that the bag's images are never
    all in memory."""
    needed = set(wanted[wanted >= 0].tolist())
    decoded: dict[int, np.ndarray] = {}
    for i, (conn, _, raw) in enumerate(reader.messages(connections=connections)):
        if i in needed:
            decoded[i] = _decode_image(_deserialize(reader, raw, conn, path), conn, path)
    shapes = {img.shape for img in decoded.values()}
    if len(shapes) > 1:
        raise DatasetError(f"{path}: topic {connections[0].topic!r}: images of different sizes {sorted(shapes)}; "
                           "expected one size")
    shape = shapes.pop()
    return np.stack([decoded[i] if i >= 0 else np.zeros(shape, dtype=np.uint8) for i in wanted.tolist()])


def _decode_image(msg: Any, conn: Any, path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an Image or CompressedImage message."""
    where = f"{path}: topic {conn.topic!r}"
    if conn.msgtype == COMPRESSED_IMAGE:
        from PIL import Image, UnidentifiedImageError

        try:
            with Image.open(io.BytesIO(msg.data.tobytes())) as im:
                return np.asarray(im.convert("RGB"), dtype=np.uint8)
        except (OSError, UnidentifiedImageError) as err:
            raise DatasetError(f"{where}: CompressedImage ({msg.format!r}) does not decode: {err}") from err
    if msg.encoding.lower() not in _ENCODINGS:
        raise DatasetError(f"{where}: Image encoding {msg.encoding!r}; expected one of {', '.join(_ENCODINGS)}")
    channels, rgb = _ENCODINGS[msg.encoding.lower()]
    if msg.step < msg.width * channels or len(msg.data) < msg.height * msg.step:
        raise DatasetError(f"{where}: Image data of {len(msg.data)} bytes is shorter than height {msg.height} x "
                           f"step {msg.step} (step >= width {msg.width} x {channels} bytes)")
    pixels = msg.data[: msg.height * msg.step].reshape(msg.height, msg.step)[:, : msg.width * channels]
    return np.ascontiguousarray(pixels.reshape(msg.height, msg.width, channels)[:, :, rgb])
