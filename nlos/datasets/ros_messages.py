"""Decoding ROS messages of a bag into arrays: point clouds (``sensor_msgs/PointCloud2``, or a
TI mmWave ``RadarScan`` detection) and camera images (``sensor_msgs/Image`` and
``CompressedImage``), each without a per-point loop; a message that does not decode is a
:class:`~sim.dataset.DatasetError` naming the bag and the topic."""

from __future__ import annotations

import io
import struct
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.serde import SerdeError

from sim.dataset import DatasetError

__all__ = ["POINTCLOUD2", "IMAGE", "COMPRESSED_IMAGE", "ODOMETRY", "deserialize", "message_points", "read_images"]

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
ODOMETRY = "nav_msgs/msg/Odometry"

# sensor_msgs/PointField datatype constants -> numpy type codes
_POINT_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
# sensor_msgs/Image encodings: channels per pixel and the channel order that gives RGB
_ENCODINGS = {"rgb8": (3, [0, 1, 2]), "bgr8": (3, [2, 1, 0]), "rgba8": (4, [0, 1, 2]),
              "bgra8": (4, [2, 1, 0]), "mono8": (1, [0, 0, 0])}


def deserialize(reader: AnyReader, raw: bytes, conn: Any, path: Path) -> Any:
    try:
        return reader.deserialize(raw, conn.msgtype)
    except (AnyReaderError, SerdeError, IndexError, ValueError, struct.error) as err:
        raise DatasetError(f"{path}: topic {conn.topic!r}: a {conn.msgtype} message does not deserialize: "
                           f"{err}") from err


def message_points(msg: Any, msgtype: str, names: tuple[str, ...], path: Path, topic: str) -> tuple[np.ndarray, set[str]]:
    """(n, 4) float64 ``names`` of a message (a PointCloud2's points, or one RadarScan detection)
    and which of the value names (doppler, strength) it lacks: those columns are NaN."""
    if msgtype == POINTCLOUD2:
        return _decode_cloud(msg, names, path, topic)
    values, missing = [], set()
    for i, name in enumerate(names):
        if not hasattr(msg, name):
            if i < 2:
                raise DatasetError(f"{path}: topic {topic!r}: {msgtype} has no member {name!r}")
            missing.add(name)
        values.append(float(getattr(msg, name, np.nan)))
    return np.array([values]), missing


def _decode_cloud(msg: Any, names: tuple[str, ...], path: Path, topic: str) -> tuple[np.ndarray, set[str]]:
    """Columns ``names`` of a PointCloud2 message as (n, len(names)) float64, without a loop, and
    the value names (all but the first two) it lacks: those columns are NaN."""
    present = {f.name: f for f in msg.fields}
    endian = ">" if msg.is_bigendian else "<"
    formats, offsets, columns, missing = [], [], [], set()
    for i, name in enumerate(names):
        if name not in present:
            if i >= 2:
                missing.add(name)
                continue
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
        columns.append(i)
    n_row = msg.width * msg.point_step
    out = np.full((msg.width * msg.height, len(names)), np.nan)
    if not len(out):
        return out, missing
    if msg.row_step < n_row or len(msg.data) < msg.height * msg.row_step:
        raise DatasetError(f"{path}: topic {topic!r}: PointCloud2 data of {len(msg.data)} bytes is shorter than "
                           f"height {msg.height} x row_step {msg.row_step} "
                           f"(row_step >= width {msg.width} x point_step {msg.point_step})")
    # positional names: one field may serve two columns
    dtype = np.dtype({"names": [f"c{i}" for i in columns], "formats": formats, "offsets": offsets,
                      "itemsize": msg.point_step})
    # rows may carry padding beyond width x point_step
    rows = msg.data[: msg.height * msg.row_step].reshape(msg.height, msg.row_step)[:, :n_row]
    rec = np.ascontiguousarray(rows).view(dtype).reshape(-1)
    for i in columns:
        out[:, i] = rec[f"c{i}"]
    return out, missing


def read_images(reader: AnyReader, connections: list, wanted: np.ndarray, path: Path) -> np.ndarray:
    """(F, H, W, 3) uint8 RGB: camera message ``wanted[k]`` (recording order) for frame k, zeros
    where -1; each message is decoded once, in a second pass so that the bag's images are never
    all in memory."""
    needed = set(wanted[wanted >= 0].tolist())
    decoded: dict[int, np.ndarray] = {}
    for i, (conn, _, raw) in enumerate(reader.messages(connections=connections)):
        if i in needed:
            decoded[i] = _decode_image(deserialize(reader, raw, conn, path), conn, path)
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
