"""Reader of ROS1 ``.bag`` files and ROS2 bag folders (through ``rosbags``) into :class:`Recording` s.

A radar topic is either ``sensor_msgs/PointCloud2`` (each message one frame) or a TI mmWave
``RadarScan`` topic (one message per detection, grouped into frames). Several radars, one topic
each, come out together in one car frame. An optional camera topic (``sensor_msgs/Image`` or
``sensor_msgs/CompressedImage``) and odometry topic (``nav_msgs/Odometry``) are matched to each
frame by the nearest message in time within a tolerance. Bags carry no point labels: every label
is -1 (unknown). Defaults fit the radar-lab ``ti_mmwave_rospkg`` driver; ``docs/real_data.md``
lists the driver layouts read and how each was checked.
"""

from __future__ import annotations

import re
import sqlite3
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from sim.dataset import DatasetError
from sim.geometry import to_world
from sim.poses import Mount
from sim.schema import FieldError, Schema, spec

from .base import Recording
from .ragged import group_by_window, ranges
from .ros_messages import COMPRESSED_IMAGE, IMAGE, ODOMETRY, POINTCLOUD2, deserialize, message_points, read_images

__all__ = ["BagWarning", "HeaderStampError", "INTENSITY_UNITS", "RADARSCAN_MSG", "RadarTopic", "RosbagConfig",
           "read_rosbag"]

# radar-lab ti_mmwave_rospkg msg/RadarScan.msg (forks keep the fields, some rename the package);
# registered for bags that carry no message definitions (ROS2 before Iron)
RADARSCAN_MSG = """std_msgs/Header header
uint16 point_id
float32 x
float32 y
float32 z
float32 range
float32 velocity
uint16 doppler_bin
float32 bearing
float32 intensity
"""
# what the TI drivers' ``intensity`` is, by mmWave SDK version (radar-lab DataHandlerClass.cpp)
INTENSITY_UNITS = {"snr_db": "SNR (dB): snr / 10, mmWave SDK 3 and later",
                   "peak_db": "10 log10(peakVal + 1) (dB of the detection peak), mmWave SDK before 3",
                   "unknown": "unknown"}
# the drivers' radar topic names across forks: .../radar_scan_pcl or .../radar_scan, maybe numbered
_DRIVER_TOPIC = re.compile(r"(?:^|/)(radar_scan(?:_pcl)?)(?:_\d+)?$")

# what rosbags and its storage back ends raise for damaged bags
_BAG_ERRORS = (AnyReaderError, Reader1Error, Reader2Error, SerdeError, sqlite3.Error, OSError, struct.error, UnicodeDecodeError)


class HeaderStampError(DatasetError):
    """``stamp = "header"`` on a bag whose header stamps are zero or do not increase."""


class BagWarning(UserWarning):
    """A bag read with a fallback: receive times for unusable header stamps, an auto-picked radar
    topic, or points whose Doppler or strength is unknown."""


@dataclass(frozen=True)
class RadarTopic(Schema):
    """One of several radars whose points come out together in the car frame.

    Attributes:
        topic: its PointCloud2 or RadarScan topic.
        xy, yaw_deg: its mount in the car frame (m, deg; x forward, y left, yaw to the left).
        frame_id: read only messages with this ``header.frame_id``: radars sharing one topic (the
            radar-lab multi-radar launch files remap the PointCloud2 topics but not
            ``/ti_mmwave/radar_scan``). None reads every message of the topic.
    """

    topic: str
    xy: tuple[float, float] = spec((0.0, 0.0), length=2)
    yaw_deg: float = 0.0
    frame_id: str | None = None


@dataclass(frozen=True)
class RosbagConfig(Schema):
    """Topics, fields, clock and synchronisation of a radar recording.

    Attributes:
        radar_topic: PointCloud2 or RadarScan topic of the one radar; absent from a bag, the only
            radar-typed topic named like the drivers' (``.../radar_scan_pcl``, ``.../radar_scan``,
            optionally numbered ``_0``) is read instead, with a warning.
        radars: several radars, one :class:`RadarTopic` each: their points come out in the car
            frame with ``extra["sensor"]``/``extra["sensor_mounts"]``, and their scans are
            grouped into frames by ``frame_window_s``. Replaces ``radar_topic`` and the
            ``radar_xy``/``radar_yaw_deg`` mount.
        x_field, y_field: point position in the radar frame (x forward, y left, m): PointCloud2
            fields or RadarScan members.
        doppler_field, rcs_field: radial velocity (m/s) and strength (stored in the rcs column as
            given). A cloud or message without them has unknown (NaN) values there, counted in
            ``extra["ignored"]`` as ``doppler_unknown``/``rcs_unknown`` and warned about.
        intensity_unit: what the strength is: ``"snr_db"`` (TI mmWave SDK 3 and later),
            ``"peak_db"`` (earlier SDKs: ``10 log10(peakVal + 1)``), or ``"unknown"`` (NaN, as for
            the radar-lab RadarScan messages on SDK 3, whose intensity the driver leaves at 0).
        doppler_sign: factor into our convention (approaching positive); -1 for drivers that
            report range rate (receding positive), as TI's do.
        scan_grouping: how RadarScan messages become frames: ``"point_id"`` (a frame starts where
            ``point_id`` stops increasing: the driver numbers each frame's detections from 0) or
            ``"time"`` (where consecutive messages are more than ``scan_gap_s`` apart).
        scan_gap_s: s, for ``scan_grouping = "time"``.
        frame_window_s: with several radars, a frame takes the scans less than this (s) after its
            first; None: 0.9 times the shortest median frame step of the radars.
        camera_topic: optional ``sensor_msgs/Image`` (rgb8, bgr8, rgba8, bgra8, mono8) or
            ``sensor_msgs/CompressedImage`` (any format Pillow decodes) topic.
        odometry_topic: optional ``nav_msgs/Odometry`` topic (pose in its world frame).
        radar_xy, radar_yaw_deg: radar mount in the ego frame (m, deg); radar_height: m.
        sync_tolerance_s: camera and odometry messages farther than this from a frame (s) are
            not matched to it.
        stamp: the clock: ``"header"`` (message header stamps; a bag whose stamps are zero or do
            not increase raises :class:`HeaderStampError`), ``"bag"`` (recording times) or
            ``"auto"`` (header stamps, else the recording times with a :class:`BagWarning`).
        moving_speed: the ego is ``"dynamic"`` if the matched odometry twist exceeds this (m/s).
    """

    radar_topic: str = "/ti_mmwave/radar_scan_pcl"
    radars: tuple[RadarTopic, ...] = ()
    x_field: str = "x"
    y_field: str = "y"
    doppler_field: str = "velocity"
    rcs_field: str = "intensity"
    intensity_unit: str = spec("snr_db", choices=tuple(INTENSITY_UNITS))
    doppler_sign: float = spec(-1.0, choices=(1.0, -1.0))
    scan_grouping: str = spec("point_id", choices=("point_id", "time"))
    scan_gap_s: float = spec(0.01, gt=0.0)
    frame_window_s: float | None = spec(None, gt=0.0)
    camera_topic: str | None = None
    odometry_topic: str | None = None
    radar_xy: tuple[float, float] = spec((0.0, 0.0), length=2)
    radar_yaw_deg: float = 0.0
    radar_height: float = spec(0.0, min=0.0, max=10.0)
    sync_tolerance_s: float = spec(0.05, min=0.0)
    stamp: str = spec("auto", choices=("auto", "header", "bag"))
    moving_speed: float = spec(0.5, min=0.0)

    def _check(self) -> None:
        if self.radars and (tuple(self.radar_xy) != (0.0, 0.0) or self.radar_yaw_deg != 0.0):
            raise FieldError("radar_xy", "with radars, give each radar's mount in radars instead (radar_xy, radar_yaw_deg)")


def read_rosbag(path: str | Path, config: RosbagConfig | None = None) -> list[Recording]:
    """Sequences of a ROS1 ``.bag`` file, a ROS2 bag folder, or a folder of either (name order).

    Returns:
        One :class:`Recording` per bag: points ``[x, y, doppler, rcs]`` in the radar frame (with
        ``radars``: the car frame), time in s on the chosen clock, ``odometry`` ``[x, y, yaw]``
        (NaN where unmatched, None without an odometry topic), ``images`` (zeros where
        unmatched, ``extra["image_valid"]`` says which).

    Raises:
        DatasetError: naming the bag and the topic or field; :class:`HeaderStampError` for
            unusable header stamps under ``stamp = "header"``.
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


def _read_bag(path: Path, config: RosbagConfig) -> Recording:
    # bags without embedded message definitions (ROS2 before Iron) need a default type store
    store = get_typestore(Stores.ROS1_NOETIC if path.suffix == ".bag" else Stores.ROS2_HUMBLE)
    try:
        with AnyReader([path], default_typestore=store) as reader:
            return _read_open(reader, path, config)
    except _BAG_ERRORS as err:
        raise DatasetError(f"{path}: not a readable ROS bag (truncated or corrupt?): {err}") from err


def _is_radar(msgtype: str) -> bool:
    return msgtype == POINTCLOUD2 or msgtype.endswith("/msg/RadarScan")


def _radar_topic(topics: dict, wanted: str, path: Path) -> str:
    """``wanted`` if the bag has it, else the one driver-named radar topic (preferring the kind
    ``wanted`` names: ``radar_scan_pcl`` or ``radar_scan``); DatasetError listing candidates."""
    if wanted in topics:
        if not _is_radar(topics[wanted].msgtype):
            raise DatasetError(f"{path}: topic {wanted!r} has type {topics[wanted].msgtype}; expected "
                               f"{POINTCLOUD2} or a ti_mmwave RadarScan")
        return wanted
    candidates = sorted(t for t, info in topics.items() if _is_radar(info.msgtype) and _DRIVER_TOPIC.search(t))
    kind = _DRIVER_TOPIC.search(wanted)
    same = [t for t in candidates if kind and _DRIVER_TOPIC.search(t).group(1) == kind.group(1)]
    pick = same if same else candidates
    if len(pick) == 1:
        warnings.warn(f"{path}: radar topic {wanted!r} is not in the bag; reading {pick[0]!r} "
                      f"({topics[pick[0]].msgtype})", BagWarning, stacklevel=4)
        return pick[0]
    found = f"radar topic candidates: {', '.join(pick)} (name one in radar_topic, or each in radars)" if pick \
        else "no PointCloud2 or RadarScan topic is named like the TI drivers' (radar_scan_pcl, radar_scan)"
    raise DatasetError(f"{path}: radar topic {wanted!r} is not in the bag; {found}; "
                       f"its topics: {', '.join(sorted(topics))}")


def _topic(topics: dict, wanted: str, types: tuple[str, ...], role: str, path: Path) -> str:
    if wanted not in topics:
        raise DatasetError(f"{path}: {role} topic {wanted!r} is not in the bag; "
                           f"its topics: {', '.join(sorted(topics))}")
    if topics[wanted].msgtype not in types:
        raise DatasetError(f"{path}: topic {wanted!r} has type {topics[wanted].msgtype}; "
                           f"expected {' or '.join(types)}")
    return wanted


@dataclass
class _Stream:
    """The messages of one radar in recording order: header and bag times (ns), frame ids,
    RadarScan ``point_id`` s, and per message its points ``[x, y, doppler, rcs]`` (radar frame)
    and whether it lacks the Doppler and the strength value."""

    topic: str
    frame_id: str | None
    header_ns: list[int] = field(default_factory=list)
    bag_ns: list[int] = field(default_factory=list)
    frame_ids: list[str] = field(default_factory=list)
    point_id: list[int] = field(default_factory=list)
    blocks: list[np.ndarray] = field(default_factory=list)
    lacking: list[tuple[bool, bool]] = field(default_factory=list)
    missing: set[str] = field(default_factory=set)

    def starts(self, times: np.ndarray, grouping: str, gap_ns: int) -> np.ndarray:
        """First message of each frame: every cloud is one; RadarScan messages by ``grouping``."""
        if not self.point_id:
            return np.arange(len(times))
        if grouping == "point_id":
            split = np.diff(np.array(self.point_id, dtype=np.int64)) <= 0
        else:
            split = np.diff(times) > gap_ns
        return np.concatenate([[0], np.flatnonzero(split) + 1]) if len(times) else np.zeros(0, dtype=np.int64)


def _read_open(reader: AnyReader, path: Path, config: RosbagConfig) -> Recording:
    topics = reader.topics
    specs = config.radars or (RadarTopic(config.radar_topic, config.radar_xy, config.radar_yaw_deg),)
    streams = [_Stream(_radar_topic(topics, s.topic, path), s.frame_id) for s in specs]
    shared = {(s.topic, s.frame_id) for s in streams}
    if len(shared) < len(streams):
        raise DatasetError(f"{path}: radars name one topic (and frame_id) twice: {[s.topic for s in streams]}; "
                           "expected one topic, or one frame_id on a shared topic, per radar")
    for msgtype in {topics[s.topic].msgtype for s in streams}:
        if msgtype != POINTCLOUD2 and msgtype not in reader.typestore.types:
            reader.typestore.register(get_types_from_msg(RADARSCAN_MSG, msgtype))
    extra_topics = {"camera": config.camera_topic and _topic(topics, config.camera_topic, (IMAGE, COMPRESSED_IMAGE),
                                                            "camera", path),
                    "odometry": config.odometry_topic and _topic(topics, config.odometry_topic, (ODOMETRY,),
                                                                "odometry", path)}
    wanted = {s.topic for s in streams} | {t for t in extra_topics.values() if t}
    connections = [c for t in wanted for c in topics[t].connections]
    fields = (config.x_field, config.y_field, config.doppler_field, config.rcs_field)

    side = {role: ([], [], []) for role, t in extra_topics.items() if t}  # header ns, bag ns, odometry rows
    for conn, t_bag, raw in reader.messages(connections=connections):
        role = next((r for r, t in extra_topics.items() if t == conn.topic), None)
        if role == "camera" and config.stamp == "bag":
            side[role][1].append(t_bag)
            continue
        msg = deserialize(reader, raw, conn, path)
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if role is not None:
            side[role][0].append(stamp)
            side[role][1].append(t_bag)
            if role == "odometry":
                p, q, v = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist.linear
                # yaw of the unit quaternion (rotation about z of the ZYX Euler angles)
                yaw = np.arctan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
                side[role][2].append([p.x, p.y, yaw, np.hypot(v.x, v.y)])
        for s in streams:
            if s.topic == conn.topic and s.frame_id in (None, msg.header.frame_id):
                block, missing = message_points(msg, conn.msgtype, fields, path, conn.topic)
                s.header_ns.append(stamp)
                s.bag_ns.append(t_bag)
                s.frame_ids.append(msg.header.frame_id)
                s.blocks.append(block)
                s.lacking.append((config.doppler_field in missing, config.rcs_field in missing))
                s.missing |= missing
                if conn.msgtype != POINTCLOUD2:
                    s.point_id.append(int(msg.point_id))
    for s in streams:
        _check_stream(s, topics, path, config)

    use_bag = _use_bag_clock(streams, side, path, config)
    gap = round(config.scan_gap_s * 1e9)
    frames = []  # per radar: frame times (ns), points per frame, points (n, 4), known doppler and rcs (n, 2)
    for s in streams:
        times = np.array(s.bag_ns if use_bag else s.header_ns, dtype=np.int64)
        starts = s.starts(times, config.scan_grouping, gap)
        sizes = np.array([len(b) for b in s.blocks], dtype=np.int64)
        known = np.repeat(~np.array(s.lacking, dtype=bool).reshape(-1, 2), sizes, axis=0)
        frames.append((times[starts], np.add.reduceat(sizes, starts), np.concatenate(s.blocks), known))
    seq, frame_ns = _assemble(path, frames, specs, streams, config)
    _match_side(seq, frame_ns, reader, side, extra_topics, use_bag, config, path)
    return seq


def _check_stream(s: _Stream, topics: dict, path: Path, config: RosbagConfig) -> None:
    if not s.blocks:
        raise DatasetError(f"{path}: radar topic {s.topic!r} has no messages"
                           + (f" with header.frame_id {s.frame_id!r}" if s.frame_id is not None else ""))
    ids = sorted(set(s.frame_ids))
    if s.frame_id is None and len(ids) > 1:
        raise DatasetError(f"{path}: radar topic {s.topic!r} carries several radars (header.frame_id "
                           f"{', '.join(map(repr, ids))}); expected one radar per topic, or radars entries "
                           "with a frame_id each")
    if s.missing:
        hint = ""
        scans = [t for t, info in topics.items() if info.msgtype.endswith("/msg/RadarScan")]
        if config.doppler_field in s.missing and scans:
            hint = f"; the bag's RadarScan topic {scans[0]!r} may carry the velocity"
        warnings.warn(f"{path}: radar topic {s.topic!r} has no {' or '.join(sorted(s.missing))}: those values "
                      f"are unknown (NaN){hint}", BagWarning, stacklevel=5)


def _stamp_problem(header: list[int], starts: np.ndarray | None = None) -> str | None:
    """Why header stamps (ns, recording order) cannot be the clock, or None; ``starts``: the first
    message of each frame where several messages make one (RadarScan), else every message."""
    t = np.array(header, dtype=np.int64)
    if not len(t):
        return None
    if (t == 0).any():
        return f"{int((t == 0).sum())} of {len(t)} header stamps are zero"
    if (np.diff(t) < 0).any():
        return "header stamps decrease in recording order"
    first = t if starts is None else t[starts]
    if (np.diff(first) <= 0).any():
        return "header stamps repeat from one frame to the next"
    return None


def _use_bag_clock(streams: list[_Stream], side: dict, path: Path, config: RosbagConfig) -> bool:
    """Whether the recording times are the clock: asked for, or (``"auto"``) because the header
    stamps of some topic cannot be (zero, as the radar-lab driver leaves them, or not increasing)."""
    if config.stamp == "bag":
        return True
    gap = round(config.scan_gap_s * 1e9)
    problems = {}
    for s in streams:
        starts = s.starts(np.array(s.header_ns, dtype=np.int64), config.scan_grouping, gap) if s.point_id else None
        problems[s.topic] = _stamp_problem(s.header_ns, starts)
    for role, (header, _, _) in side.items():
        problems[role] = _stamp_problem(header)
    problems = {k: v for k, v in problems.items() if v}
    if not problems:
        return False
    text = "; ".join(f"{k}: {v}" for k, v in problems.items())
    if config.stamp == "header":
        raise HeaderStampError(f"{path}: stamp = 'header', but {text}; expected nonzero, increasing header "
                               "stamps (stamp = 'auto' or 'bag' reads the recording times instead)")
    warnings.warn(f"{path}: {text}: using the recording (receive) times of every topic instead",
                  BagWarning, stacklevel=4)
    return True


def _assemble(path: Path, frames: list, specs: tuple[RadarTopic, ...], streams: list[_Stream],
              config: RosbagConfig) -> tuple[Recording, np.ndarray]:
    """One sequence from each radar's frames, and its frame times (ns): the radar's own frames
    for one radar; scans of several radars moved into the car frame and grouped into frames by
    ``frame_window_s``."""
    scan_t = np.concatenate([f[0] for f in frames])
    scan_n = np.concatenate([f[1] for f in frames])
    scan_sensor = np.repeat(np.arange(len(frames)), [len(f[0]) for f in frames])
    mounts = np.array([[*s.xy, np.radians(s.yaw_deg)] for s in specs], dtype=np.float64)
    points = np.concatenate([f[2] for f in frames])
    if config.radars:
        sensor_of_point = np.repeat(np.arange(len(frames)), [len(f[2]) for f in frames])
        points[:, :2] = to_world(points[:, :2], mounts[sensor_of_point, :2], mounts[sensor_of_point, 2])
    known = np.ones(points.shape, dtype=bool)
    known[:, 2:] = np.concatenate([f[3] for f in frames])
    if config.intensity_unit == "unknown":
        known[:, 3] = False
    scan_start = np.cumsum(scan_n) - scan_n
    order = np.lexsort((scan_sensor, scan_t))
    if len(frames) == 1:
        first = np.arange(len(order))
    else:
        window = config.frame_window_s
        if window is None:
            steps = [np.median(np.diff(f[0])) for f in frames if len(f[0]) > 1]
            window = 0.9 * min(steps) * 1e-9 if steps else 1e-9
        first = group_by_window(scan_t[order], round(window * 1e9))
    frame_of_scan = np.repeat(np.arange(len(first)), np.diff(np.append(first, len(order))))
    rows = ranges(scan_start[order], scan_n[order])
    points, known = points[rows], known[rows]
    point_frame = np.repeat(frame_of_scan, scan_n[order])
    sensor = np.repeat(scan_sensor[order], scan_n[order])
    points[~known] = np.nan
    points[:, 2] *= config.doppler_sign
    keep = (np.isfinite(points) | ~known).all(axis=1)
    ignored = {"nonfinite": int((~keep).sum()),
               "doppler_unknown": int((~known[keep, 2]).sum()), "rcs_unknown": int((~known[keep, 3]).sum())}
    points, point_frame, sensor = points[keep], point_frame[keep], sensor[keep]
    n_frames = len(first)
    frame_ns = scan_t[order][first]
    seq = Recording(
        name=path.name, ego=None, split=None, layout=None,
        time=frame_ns * 1e-9,
        offsets=np.searchsorted(point_frame, np.arange(n_frames + 1)).astype(np.int64),
        points=points.astype(np.float32),
        labels=np.full(len(points), -1, dtype=np.int64),
        odometry=None, pose=None,
        radar_mount=Mount(z=config.radar_height) if config.radars else Mount(*mounts[0, :2], config.radar_height, mounts[0, 2]),
        extra={"ignored": ignored, "unmatched": {}, "frame_id": streams[0].frame_ids[0],
               "radar_topics": [s.topic for s in streams], "rcs_unit": INTENSITY_UNITS[config.intensity_unit]},
    )
    if config.radars:
        seq.extra.update(sensor=sensor.astype(np.int64), sensor_mounts=mounts,
                         sensor_frame_ids=[s.frame_ids[0] for s in streams],
                         scans_per_frame=np.bincount(frame_of_scan, minlength=n_frames))
    return seq, frame_ns


def _match_side(seq: Recording, time_ns: np.ndarray, reader: AnyReader, side: dict, topics: dict, use_bag: bool,
                config: RosbagConfig, path: Path) -> None:
    """Odometry and camera image nearest in time to each frame (``time_ns``), within
    ``sync_tolerance_s``."""
    tolerance = round(config.sync_tolerance_s * 1e9)
    if "odometry" in side:
        header, bag, rows = side["odometry"]
        table = np.array(rows, dtype=np.float64).reshape(-1, 4)
        match = _nearest(bag if use_bag else header, time_ns, tolerance)
        valid = match >= 0
        seq.odometry = np.full((len(time_ns), 3), np.nan)
        seq.odometry[valid] = table[match[valid], :3]
        seq.extra["unmatched"]["odometry"] = int((~valid).sum())
        if valid.any():
            seq.ego = "dynamic" if table[match[valid], 3].max() > config.moving_speed else "static"
    if "camera" in side:
        header, bag, _ = side["camera"]
        match = _nearest(bag if use_bag else header, time_ns, tolerance)
        valid = match >= 0
        seq.extra["unmatched"]["camera"] = int((~valid).sum())
        seq.extra["image_valid"] = valid
        if valid.any():
            seq.images = read_images(reader, reader.topics[topics["camera"]].connections, match, path)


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
