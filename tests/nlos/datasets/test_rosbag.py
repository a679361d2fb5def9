"""ROS bag reader on ROS1 and ROS2 bags written here with rosbags' own writers."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from nlos.datasets.rosbag import RosbagConfig, read_rosbag
from sim.dataset import DatasetError

T0 = 1_700_000_000 * 10**9  # ns
MS = 10**6
RADAR_T = T0 + np.arange(5) * 100 * MS
CAMERA_T = T0 + 20 * MS + np.arange(5) * 66 * MS  # ends at 284 ms: the 400 ms frame has none
ODO_T = T0 + 7 * MS + np.arange(18) * 20 * MS  # ends at 347 ms: none within 50 ms of 400 ms
SHAPES = [(1, 3), (1, 0), (1, 4), (2, 2), (1, 5)]  # (height, width) of each cloud
TOPICS = {"radar": "/ti_mmwave/radar_scan_pcl", "camera": "/camera/image_raw", "odometry": "/odom"}
CONFIG = RosbagConfig(camera_topic=TOPICS["camera"], odometry_topic=TOPICS["odometry"],
                      radar_xy=(1.5, -0.2), radar_yaw_deg=90.0)


def yaw_at(t_ns: np.ndarray) -> np.ndarray:
    """Ego yaw (rad), passing pi so that the quaternion conversion must wrap."""
    return 3.0 + 1.0 * (np.asarray(t_ns) - T0) * 1e-9


def cloud_points(k: int) -> np.ndarray:
    """(n, 4) x, y, velocity, intensity of cloud k, point 1 of the last cloud not finite."""
    h, w = SHAPES[k]
    rng = np.random.default_rng(k)
    pts = rng.uniform(-5, 5, (h * w, 4))
    if k == 4:
        pts[1, 0] = np.nan
    return pts.astype(np.float32)


def camera_colour(j: int) -> tuple[int, int, int]:
    return (40 * j, 100, 200 - 30 * j)


class BagWriter:
    """One bag of either version: messages are written in recording order."""

    def __init__(self, path: Path, version: int):
        self.version = version
        self.store = get_typestore(Stores.ROS1_NOETIC if version == 1 else Stores.ROS2_HUMBLE)
        self.types = self.store.types
        self.writer = Writer1(path) if version == 1 else Writer2(path, version=9)
        self.pending: list[tuple[int, str, object]] = []
        self.connections: dict[str, object] = {}

    def header(self, t: int):
        extra = {"seq": 0} if self.version == 1 else {}
        stamp = self.types["builtin_interfaces/msg/Time"](sec=int(t // 10**9), nanosec=int(t % 10**9))
        return self.types["std_msgs/msg/Header"](stamp=stamp, frame_id="ti_mmwave", **extra)

    def add(self, topic: str, t_bag: int, msg: object) -> None:
        self.pending.append((t_bag, topic, msg))

    def close(self) -> None:
        serialize = self.store.serialize_ros1 if self.version == 1 else self.store.serialize_cdr
        with self.writer as w:
            for t_bag, topic, msg in sorted(self.pending, key=lambda m: m[0]):
                if topic not in self.connections:
                    self.connections[topic] = w.add_connection(topic, msg.__msgtype__, typestore=self.store)
                w.write(self.connections[topic], int(t_bag), serialize(msg, msg.__msgtype__))

    def cloud(self, t: int, pts: np.ndarray, height: int, fields=("x", "y", "z", "intensity", "velocity"),
              big_endian: bool = False):
        """A TI-driver-like cloud: float32 fields at offsets 0, 4, 8, 16, 20 of 32-byte points, 8
        padding bytes after each row."""
        order = ">" if big_endian else "<"
        offsets = [0, 4, 8, 16, 20][: len(fields)]
        dtype = np.dtype({"names": list(fields), "formats": [order + "f4"] * len(fields), "offsets": offsets, "itemsize": 32})
        rec = np.zeros(len(pts), dtype)
        for name, col in zip(("x", "y", "velocity", "intensity"), (0, 1, 2, 3)):
            if name in fields:
                rec[name] = pts[:, col]
        width = len(pts) // height if height else 0
        rows = rec.view(np.uint8).reshape(height, width * 32)
        data = np.concatenate([rows, np.full((height, 8), 0xAB, np.uint8)], axis=1).reshape(-1)
        PointField = self.types["sensor_msgs/msg/PointField"]
        return self.types["sensor_msgs/msg/PointCloud2"](
            header=self.header(t), height=height, width=width,
            fields=[PointField(name=n, offset=o, datatype=7, count=1) for n, o in zip(fields, offsets)],
            is_bigendian=big_endian, point_step=32, row_step=width * 32 + 8, data=data, is_dense=False)

    def image(self, t: int, rgb: tuple[int, int, int], encoding: str):
        pixels = np.broadcast_to(np.array(rgb, np.uint8), (4, 6, 3))
        if encoding == "bgr8":
            pixels = pixels[:, :, ::-1]
        elif encoding in ("mono8", "yuv422"):
            pixels = pixels[:, :, : {"mono8": 1, "yuv422": 2}[encoding]]
        channels = pixels.shape[2]
        step = 6 * channels + 2  # rows padded, as drivers may
        data = np.zeros((4, step), np.uint8)
        data[:, : 6 * channels] = pixels.reshape(4, -1)
        return self.types["sensor_msgs/msg/Image"](header=self.header(t), height=4, width=6, encoding=encoding,
                                                    is_bigendian=0, step=step, data=data.reshape(-1))

    def compressed(self, t: int, rgb: tuple[int, int, int]):
        buf = io.BytesIO()
        Image.new("RGB", (6, 4), rgb).save(buf, format="PNG")
        return self.types["sensor_msgs/msg/CompressedImage"](header=self.header(t), format="png",
                                                              data=np.frombuffer(buf.getvalue(), np.uint8))

    def odometry(self, t: int, yaw: float, speed: float):
        T = self.types
        s = (t - T0) * 1e-9
        pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=2.0 * s, y=-s, z=0.0),
                                            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2)))
        zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        twist = T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=speed, y=0.0, z=0.0), angular=zero)
        return T["nav_msgs/msg/Odometry"](
            header=self.header(t), child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))


def write_bag(path: Path, version: int, camera: str = "image", encoding: str | None = None,
              fields=("x", "y", "z", "intensity", "velocity"), speed: float = 2.0) -> Path:
    """Five radar clouds, five camera images, 18 odometry messages; recording (bag) times lag the
    header stamps by 3, 1 and 2 ms."""
    bag = BagWriter(path, version)
    for k, t in enumerate(RADAR_T):
        bag.add(TOPICS["radar"], t + 3 * MS, bag.cloud(t, cloud_points(k), SHAPES[k][0], fields, big_endian=k == 2))
    for j, t in enumerate(CAMERA_T):
        msg = (bag.compressed(t, camera_colour(j)) if camera == "compressed"
               else bag.image(t, camera_colour(j), encoding or ("rgb8", "bgr8")[j % 2]))
        bag.add(TOPICS["camera"], t + MS, msg)
    for t in ODO_T:
        bag.add(TOPICS["odometry"], t + 2 * MS, bag.odometry(t, float(yaw_at(t)), speed))
    bag.close()
    return path


def bag_path(tmp_path: Path, version: int) -> Path:
    return tmp_path / ("drive.bag" if version == 1 else "drive")


def nearest(times: np.ndarray, t: int, tolerance: int = 50 * MS) -> int:
    j = int(np.argmin(np.abs(times - t)))
    return j if abs(times[j] - t) <= tolerance else -1


@pytest.mark.parametrize("version", [1, 2])
def test_bag_reads_back(tmp_path, version):
    (seq,) = read_rosbag(write_bag(bag_path(tmp_path, version), version), CONFIG)
    assert seq.name == bag_path(tmp_path, version).name
    np.testing.assert_allclose(seq.time, RADAR_T * 1e-9, rtol=0, atol=1e-6)
    assert seq.n_frames == 5 and seq.offsets[-1] == len(seq.points) == len(seq.labels)
    for k in range(5):
        pts = cloud_points(k)
        pts = pts[np.isfinite(pts).all(axis=1)]
        got = seq.points[seq.frame(k)]
        np.testing.assert_array_equal(got[:, :2], pts[:, :2])
        np.testing.assert_array_equal(got[:, 2], -pts[:, 2])  # TI range rate -> approaching positive
        np.testing.assert_array_equal(got[:, 3], pts[:, 3])
    assert np.all(seq.labels == -1) and seq.labels.dtype == np.int64
    assert seq.extra["ignored"] == {"nonfinite": 1}
    np.testing.assert_allclose(seq.radar_mount, [1.5, -0.2, np.pi / 2])

    cam = [nearest(CAMERA_T, t) for t in RADAR_T]
    assert cam[-1] == -1 and all(j >= 0 for j in cam[:-1])
    np.testing.assert_array_equal(seq.extra["image_valid"], [j >= 0 for j in cam])
    assert seq.images.shape == (5, 4, 6, 3) and seq.images.dtype == np.uint8
    for k, j in enumerate(cam):
        expected = camera_colour(j) if j >= 0 else (0, 0, 0)
        np.testing.assert_array_equal(seq.images[k], np.broadcast_to(expected, (4, 6, 3)))

    odo = [nearest(ODO_T, t) for t in RADAR_T]
    assert odo[-1] == -1 and all(j >= 0 for j in odo[:-1])
    assert seq.extra["unmatched"] == {"camera": 1, "odometry": 1}
    matched = np.array(odo[:-1])
    s = (ODO_T[matched] - T0) * 1e-9
    np.testing.assert_allclose(seq.odometry[:-1, :2], np.column_stack([2.0 * s, -s]), atol=1e-12)
    np.testing.assert_allclose(seq.odometry[:-1, 2], np.angle(np.exp(1j * yaw_at(ODO_T[matched]))), atol=1e-9)
    assert np.isnan(seq.odometry[-1]).all() and seq.ego == "dynamic"


def test_bag_clock_and_static_ego(tmp_path):
    path = write_bag(tmp_path / "b.bag", 1, speed=0.1)
    (seq,) = read_rosbag(path, RosbagConfig(stamp="bag", odometry_topic=TOPICS["odometry"]))
    np.testing.assert_allclose(seq.time, (RADAR_T + 3 * MS) * 1e-9, rtol=0, atol=1e-6)
    assert seq.ego == "static" and seq.images is None and "camera" not in seq.extra["unmatched"]
    (seq,) = read_rosbag(path)  # radar only
    assert seq.odometry is None and seq.ego is None


def test_compressed_images_and_mono(tmp_path):
    (seq,) = read_rosbag(write_bag(tmp_path / "c", 2, camera="compressed"), CONFIG)
    np.testing.assert_array_equal(seq.images[0], np.broadcast_to(camera_colour(0), (4, 6, 3)))
    (seq,) = read_rosbag(write_bag(tmp_path / "m.bag", 1, encoding="mono8"), CONFIG)
    np.testing.assert_array_equal(seq.images[1], np.full((4, 6, 3), camera_colour(1)[0]))


def test_folder_of_bags(tmp_path):
    write_bag(tmp_path / "b.bag", 1)
    write_bag(tmp_path / "a", 2)
    assert [s.name for s in read_rosbag(tmp_path)] == ["a", "b.bag"]


@pytest.mark.parametrize("version", [1, 2])
def test_missing_topic_lists_the_bags_topics(tmp_path, version):
    path = write_bag(bag_path(tmp_path, version), version)
    with pytest.raises(DatasetError) as err:
        read_rosbag(path, RosbagConfig(camera_topic="/usb_cam/image_raw"))
    text = str(err.value)
    assert str(path) in text and "/usb_cam/image_raw" in text and all(t in text for t in TOPICS.values())
    with pytest.raises(DatasetError, match="/odom.*nav_msgs/msg/Odometry.*sensor_msgs/msg/Image"):
        read_rosbag(path, RosbagConfig(camera_topic="/odom"))


def test_missing_field_lists_the_fields(tmp_path):
    path = write_bag(tmp_path / "f.bag", 1, fields=("x", "y", "z", "intensity"))
    with pytest.raises(DatasetError) as err:
        read_rosbag(path)
    text = str(err.value)
    assert str(path) in text and TOPICS["radar"] in text and "'velocity'" in text and "x, y, z, intensity" in text


def test_unsupported_encoding(tmp_path):
    path = write_bag(tmp_path / "e.bag", 1, encoding="yuv422")
    with pytest.raises(DatasetError, match="camera/image_raw.*yuv422.*rgb8"):
        read_rosbag(path, CONFIG)


@pytest.mark.parametrize("version", [1, 2])
def test_truncated_bag(tmp_path, version):
    path = write_bag(bag_path(tmp_path, version), version)
    file = path if version == 1 else next(path.glob("*.db3"))
    data = file.read_bytes()
    file.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="truncated or corrupt") as err:
        read_rosbag(path, CONFIG)
    assert str(path) in str(err.value)


def test_not_a_bag(tmp_path):
    with pytest.raises(DatasetError, match="missing"):
        read_rosbag(tmp_path / "nothing.bag")
    with pytest.raises(ValueError, match="stamp"):
        RosbagConfig(stamp="receive")
