"""ROS bag reader on ROS1 and ROS2 bags written here with rosbags' own writers, in the layouts
the TI mmWave drivers publish (radar-lab ``ti_mmwave_rospkg``, ethz-asl's fork)."""

from __future__ import annotations

import io
import sqlite3
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from nlos.datasets.rosbag import BagWarning, HeaderStampError, RadarTopic, RosbagConfig, read_rosbag
from sim.poses import Mount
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
# PointCloud2 layouts (field name, byte offset; float32, 32-byte points) of the drivers:
LAYOUTS = {
    # TI's x, y, z, intensity, velocity (PCL_ADD_POINT4D, then intensity and velocity)
    "xyziv": (("x", 0), ("y", 4), ("z", 8), ("intensity", 16), ("velocity", 20)),
    # radar-lab ti_mmwave_rospkg: pcl::PointXYZI, no velocity
    "radar_lab": (("x", 0), ("y", 4), ("z", 8), ("intensity", 16)),
    # ethz-asl ti_mmwave_rospkg: radar_pcl::PointXYZIVR
    "ethz": (("x", 0), ("y", 4), ("z", 8), ("intensity", 16), ("velocity", 20), ("range", 24)),
}
# radar-lab ti_mmwave_rospkg msg/RadarScan.msg, as published upstream
RADARSCAN = "ti_mmwave_rospkg/msg/RadarScan"
RADARSCAN_DEF = """std_msgs/Header header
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
        self.store.register(get_types_from_msg(RADARSCAN_DEF, RADARSCAN))
        self.types = self.store.types
        self.writer = Writer1(path) if version == 1 else Writer2(path, version=9)
        self.pending: list[tuple[int, str, object]] = []
        self.connections: dict[str, object] = {}

    def header(self, t: int, frame_id: str = "ti_mmwave"):
        extra = {"seq": 0} if self.version == 1 else {}
        stamp = self.types["builtin_interfaces/msg/Time"](sec=int(t // 10**9), nanosec=int(t % 10**9))
        return self.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id, **extra)

    def add(self, topic: str, t_bag: int, msg: object) -> None:
        self.pending.append((t_bag, topic, msg))

    def close(self) -> None:
        serialize = self.store.serialize_ros1 if self.version == 1 else self.store.serialize_cdr
        with self.writer as w:
            for t_bag, topic, msg in sorted(self.pending, key=lambda m: m[0]):
                if topic not in self.connections:
                    self.connections[topic] = w.add_connection(topic, msg.__msgtype__, typestore=self.store)
                w.write(self.connections[topic], int(t_bag), serialize(msg, msg.__msgtype__))

    def cloud(self, t: int, pts: np.ndarray, height: int, layout: str = "xyziv", big_endian: bool = False,
              frame_id: str = "ti_mmwave"):
        """A cloud in one of the drivers' ``LAYOUTS`` of ``pts`` (n, 4) x, y, velocity, intensity,
        with z = 0.25 m and range from x, y, z; 8 padding bytes after each row."""
        order = ">" if big_endian else "<"
        fields, offsets = zip(*LAYOUTS[layout])
        dtype = np.dtype({"names": list(fields), "formats": [order + "f4"] * len(fields), "offsets": list(offsets),
                          "itemsize": 32})
        rec = np.zeros(len(pts), dtype)
        values = {"x": pts[:, 0], "y": pts[:, 1], "z": 0.25, "velocity": pts[:, 2], "intensity": pts[:, 3],
                  "range": np.sqrt(pts[:, 0] ** 2 + pts[:, 1] ** 2 + 0.25**2)}
        for name in fields:
            rec[name] = values[name]
        width = len(pts) // height if height else 0
        rows = rec.view(np.uint8).reshape(height, width * 32)
        data = np.concatenate([rows, np.full((height, 8), 0xAB, np.uint8)], axis=1).reshape(-1)
        PointField = self.types["sensor_msgs/msg/PointField"]
        return self.types["sensor_msgs/msg/PointCloud2"](
            header=self.header(t, frame_id), height=height, width=width,
            fields=[PointField(name=n, offset=o, datatype=7, count=1) for n, o in zip(fields, offsets)],
            is_bigendian=big_endian, point_step=32, row_step=width * 32 + 8, data=data, is_dense=False)

    def scan(self, t: int, point_id: int, pt: np.ndarray, frame_id: str = "ti_mmwave"):
        """A radar-lab RadarScan detection of ``pt`` (x, y, velocity, intensity)."""
        return self.types[RADARSCAN](
            header=self.header(t, frame_id), point_id=point_id, x=float(pt[0]), y=float(pt[1]), z=0.25,
            range=float(np.hypot(pt[0], pt[1])), velocity=float(pt[2]), doppler_bin=7,
            bearing=float(np.degrees(np.arctan2(pt[1], pt[0]))), intensity=float(pt[3]))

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
              layout: str = "xyziv", speed: float = 2.0, radar_stamps: np.ndarray = RADAR_T,
              radar_topic: str = TOPICS["radar"]) -> Path:
    """Five radar clouds, five camera images, 18 odometry messages; recording (bag) times lag the
    header stamps by 3, 1 and 2 ms (the radar's: ``RADAR_T`` by 3 ms, whatever its stamps)."""
    bag = BagWriter(path, version)
    for k, (t, stamp) in enumerate(zip(RADAR_T, radar_stamps)):
        bag.add(radar_topic, t + 3 * MS, bag.cloud(int(stamp), cloud_points(k), SHAPES[k][0], layout, big_endian=k == 2))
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
    assert seq.extra["radar_topics"] == [TOPICS["radar"]] and seq.extra["rcs_unit"].startswith("SNR")
    assert seq.n_frames == 5 and seq.offsets[-1] == len(seq.points) == len(seq.labels)
    for k in range(5):
        pts = cloud_points(k)
        pts = pts[np.isfinite(pts).all(axis=1)]
        got = seq.points[seq.frame(k)]
        np.testing.assert_array_equal(got[:, :2], pts[:, :2])
        np.testing.assert_array_equal(got[:, 2], -pts[:, 2])  # TI range rate -> approaching positive
        np.testing.assert_array_equal(got[:, 3], pts[:, 3])
    assert np.all(seq.labels == -1) and seq.labels.dtype == np.int64
    assert seq.extra["ignored"] == {"nonfinite": 1, "doppler_unknown": 0, "rcs_unknown": 0}
    np.testing.assert_allclose([seq.radar_mount.x, seq.radar_mount.y, seq.radar_mount.yaw], [1.5, -0.2, np.pi / 2])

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


def test_missing_position_field_lists_the_fields(tmp_path):
    path = write_bag(tmp_path / "f.bag", 1, layout="radar_lab")
    with pytest.raises(DatasetError) as err:
        read_rosbag(path, RosbagConfig(y_field="py"))
    text = str(err.value)
    assert str(path) in text and TOPICS["radar"] in text and "'py'" in text and "x, y, z, intensity" in text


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


# ---- the drivers' layouts -------------------------------------------------------------------

# radar-lab driver, four frames: the point ids of the detections it published (ids missing where its
# angle filter dropped a detection: frame 1 starts at 2, the id frame 0 ended on)
SCAN_IDS = [[0, 1, 2], [2, 3], [0, 2, 3, 4], [0]]
RADAR_LAB = (("ti_mmwave", 0, "/ti_mmwave/radar_scan_pcl"),)  # (frame_id, ms after RADAR_T, cloud topic) per radar
# its multi-radar launch files: the clouds remapped per radar, the RadarScan topic shared
TWO_RADARS = (("/ti_mmwave_0", 0, "/ti_mmwave/radar_scan_pcl_0"), ("/ti_mmwave_1", 40, "/ti_mmwave/radar_scan_pcl_1"))
MOUNTS = ((3.6, 0.5, 30.0), (3.5, -0.4, -45.0))  # x, y (m), yaw (deg) of the two radars


def scan_points(k: int, radar: int = 0) -> np.ndarray:
    """(n, 4) x, y, velocity, intensity of frame k's detections of one radar."""
    return np.random.default_rng(100 * radar + k).uniform(-5, 5, (len(SCAN_IDS[k]), 4)).astype(np.float32)


def write_radar_lab(path: Path, version: int, radars=RADAR_LAB, sdk3: bool = False, definitions: bool = True) -> Path:
    """The radar-lab ti_mmwave_rospkg's topics: per frame one RadarScan per detection on
    /ti_mmwave/radar_scan, stamped like ros::Time::now() (1 us apart, received 1 ms later), then the
    pcl::PointXYZI cloud of the same detections with its header stamp left zero (received 5 ms after
    the frame). On SDK 3 the driver leaves the RadarScan intensity at 0."""
    bag = BagWriter(path, version)
    for r, (frame_id, offset, cloud_topic) in enumerate(radars):
        for k, ids in enumerate(SCAN_IDS):
            t, pts = int(RADAR_T[k]) + offset * MS, scan_points(k, r)
            for i, (pid, pt) in enumerate(zip(ids, pts)):
                msg_pt = pt * np.array([1, 1, 1, 0], np.float32) if sdk3 else pt
                bag.add("/ti_mmwave/radar_scan", t + i * 1000 + MS, bag.scan(t + i * 1000, pid, msg_pt, frame_id))
            bag.add(cloud_topic, t + 5 * MS, bag.cloud(0, pts, 1, "radar_lab", frame_id=frame_id))
    bag.close()
    if not definitions:
        # a bag as ROS2 before Iron records it: no message definitions
        with sqlite3.connect(next(path.glob("*.db3"))) as db:
            db.execute("DELETE FROM message_definitions")
    return path


@contextmanager
def no_bag_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error", BagWarning)
        yield


def frames_of(seq) -> list[np.ndarray]:
    return [seq.points[seq.frame(k)] for k in range(seq.n_frames)]


@pytest.mark.parametrize("version", [1, 2])
def test_radar_lab_cloud_without_velocity_and_zero_stamps(tmp_path, version):
    path = write_radar_lab(bag_path(tmp_path, version), version)
    with pytest.warns(BagWarning) as caught:
        (seq,) = read_rosbag(path)
    text = " ".join(str(w.message) for w in caught)
    assert "header stamps are zero" in text and "recording (receive) times" in text
    assert "no velocity" in text and "/ti_mmwave/radar_scan" in text
    # the recording times, increasing, stand in for the zero stamps
    np.testing.assert_allclose(seq.time, (RADAR_T[:4] + 5 * MS) * 1e-9, rtol=0, atol=1e-6)
    for k, got in enumerate(frames_of(seq)):
        np.testing.assert_array_equal(got[:, [0, 1, 3]], scan_points(k)[:, [0, 1, 3]])
        assert np.isnan(got[:, 2]).all()
    n = sum(map(len, SCAN_IDS))
    assert seq.extra["ignored"] == {"nonfinite": 0, "doppler_unknown": n, "rcs_unknown": 0}
    with pytest.raises(HeaderStampError, match=r"radar_scan_pcl.*zero") as err, pytest.warns(BagWarning, match="velocity"):
        read_rosbag(path, RosbagConfig(stamp="header"))
    assert str(path) in str(err.value) and isinstance(err.value, DatasetError)


@pytest.mark.parametrize("version, definitions", [(1, True), (2, True), (2, False)])
def test_radar_lab_radarscan_grouped_by_point_id(tmp_path, version, definitions):
    path = write_radar_lab(bag_path(tmp_path, version), version, definitions=definitions)
    # the type stores the reader falls back on do not know the driver's message: the reader adds it
    assert RADARSCAN not in get_typestore(Stores.ROS2_HUMBLE).types
    for grouping in ("point_id", "time"):
        with no_bag_warnings():
            (seq,) = read_rosbag(path, RosbagConfig(radar_topic="/ti_mmwave/radar_scan", scan_grouping=grouping))
        assert seq.n_frames == len(SCAN_IDS)
        # a frame's time is its first detection's stamp
        np.testing.assert_allclose(seq.time, RADAR_T[:4] * 1e-9, rtol=0, atol=1e-6)
        for k, got in enumerate(frames_of(seq)):
            pts = scan_points(k)
            np.testing.assert_array_equal(got[:, :2], pts[:, :2])
            np.testing.assert_array_equal(got[:, 2], -pts[:, 2])  # range rate -> approaching positive
            np.testing.assert_array_equal(got[:, 3], pts[:, 3])


def test_radarscan_on_sdk3_has_unknown_intensity(tmp_path):
    path = write_radar_lab(tmp_path / "s.bag", 1, sdk3=True)
    (seq,) = read_rosbag(path, RosbagConfig(radar_topic="/ti_mmwave/radar_scan", intensity_unit="unknown"))
    assert np.isnan(seq.points[:, 3]).all() and np.isfinite(seq.points[:, :3]).all()
    assert seq.extra["ignored"]["rcs_unknown"] == len(seq.points) == sum(map(len, SCAN_IDS))
    assert seq.extra["rcs_unit"] == "unknown"
    (seq,) = read_rosbag(path, RosbagConfig(radar_topic="/ti_mmwave/radar_scan", intensity_unit="peak_db"))
    assert (seq.points[:, 3] == 0).all() and "peakVal" in seq.extra["rcs_unit"]


@pytest.mark.parametrize("version", [1, 2])
def test_ethz_pointxyzivr_under_a_namespace(tmp_path, version):
    topic = "/zero/ti_mmwave/radar_scan_pcl"  # ethz-asl advertises relative radar_scan_pcl under /<mav>/ti_mmwave
    path = write_bag(bag_path(tmp_path, version), version, layout="ethz", radar_topic=topic)
    with pytest.warns(BagWarning, match=f"'/ti_mmwave/radar_scan_pcl' is not in the bag; reading '{topic}'"):
        (seq,) = read_rosbag(path)
    with no_bag_warnings():
        (named,) = read_rosbag(path, RosbagConfig(radar_topic=topic))
    for s in (seq, named):
        assert s.extra["radar_topics"] == [topic]
        np.testing.assert_allclose(s.time, RADAR_T * 1e-9, rtol=0, atol=1e-6)
        for k, got in enumerate(frames_of(s)):
            pts = cloud_points(k)
            pts = pts[np.isfinite(pts).all(axis=1)]
            np.testing.assert_array_equal(got, np.column_stack([pts[:, :2], -pts[:, 2], pts[:, 3]]))


@pytest.mark.parametrize("stamps, reason", [(np.zeros(5, np.int64), "zero"), (RADAR_T[[0, 0, 1, 2, 3]], "repeat"),
                                            (RADAR_T[[0, 2, 1, 3, 4]], "decrease")])
def test_unusable_stamps_fall_back_to_recording_times(tmp_path, stamps, reason):
    path = write_bag(tmp_path / "z.bag", 1, radar_stamps=stamps)
    with pytest.warns(BagWarning, match=f"{TOPICS['radar']}.*{reason}"):
        (seq,) = read_rosbag(path, CONFIG)
    np.testing.assert_allclose(seq.time, (RADAR_T + 3 * MS) * 1e-9, rtol=0, atol=1e-6)
    assert np.all(np.diff(seq.time) > 0)
    # camera and odometry follow onto the recording clock: their receive lags (1, 2 ms) keep the matches
    assert seq.extra["unmatched"] == {"camera": 1, "odometry": 1}
    with pytest.raises(HeaderStampError, match=reason):
        read_rosbag(path, RosbagConfig(stamp="header"))


def test_missing_radar_topic_names_the_candidates(tmp_path):
    path = write_radar_lab(tmp_path / "two.bag", 1, radars=TWO_RADARS)
    with pytest.raises(DatasetError) as err:
        read_rosbag(path)
    text = str(err.value)
    assert str(path) in text and "candidates: /ti_mmwave/radar_scan_pcl_0, /ti_mmwave/radar_scan_pcl_1" in text
    # one topic, two radars told apart only by their frame ids
    with pytest.raises(DatasetError, match="several radars.*'/ti_mmwave_0', '/ti_mmwave_1'"):
        read_rosbag(path, RosbagConfig(radar_topic="/ti_mmwave/radar_scan"))
    with pytest.raises(DatasetError, match="no PointCloud2 or RadarScan topic is named like"):
        read_rosbag(write_bag(tmp_path / "p.bag", 1, radar_topic="/radar/points"))


def car_frame(pts: np.ndarray, mount) -> np.ndarray:
    x, y, yaw = mount[0], mount[1], np.radians(mount[2])
    return np.column_stack([x + np.cos(yaw) * pts[:, 0] - np.sin(yaw) * pts[:, 1],
                            y + np.sin(yaw) * pts[:, 0] + np.cos(yaw) * pts[:, 1]])


@pytest.mark.parametrize("kind", ["clouds", "shared_radarscan"])
def test_two_radars_in_one_car_frame(tmp_path, kind):
    path = write_radar_lab(tmp_path / "two.bag", 1, radars=TWO_RADARS)
    if kind == "clouds":
        radars = tuple(RadarTopic(t, m[:2], m[2]) for (_, _, t), m in zip(TWO_RADARS, MOUNTS))
        with pytest.warns(BagWarning) as caught:
            (seq,) = read_rosbag(path, RosbagConfig(radars=radars))
        text = " ".join(str(w.message) for w in caught)
        assert "zero" in text and all(f"'{t}' has no velocity" in text for _, _, t in TWO_RADARS)
        expected_t = RADAR_T[:4] + 5 * MS  # zero stamps: the first radar's recording times
    else:
        radars = tuple(RadarTopic("/ti_mmwave/radar_scan", m[:2], m[2], frame_id=f)
                       for (f, _, _), m in zip(TWO_RADARS, MOUNTS))
        with no_bag_warnings():
            (seq,) = read_rosbag(path, RosbagConfig(radars=radars))
        expected_t = RADAR_T[:4]
    # each frame: the first radar's scan, then the second's 40 ms later (within 0.9 x 100 ms)
    np.testing.assert_allclose(seq.time, expected_t * 1e-9, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(seq.extra["scans_per_frame"], [2] * 4)
    np.testing.assert_allclose(seq.extra["sensor_mounts"], [[m[0], m[1], np.radians(m[2])] for m in MOUNTS])
    assert seq.radar_mount == Mount()
    for k, got in enumerate(frames_of(seq)):
        sensor = seq.extra["sensor"][seq.frame(k)]
        np.testing.assert_array_equal(sensor, np.repeat([0, 1], len(SCAN_IDS[k])))
        for r in (0, 1):
            pts = scan_points(k, r)
            np.testing.assert_allclose(got[sensor == r, :2], car_frame(pts, MOUNTS[r]), atol=1e-5)
            np.testing.assert_array_equal(got[sensor == r, 3], pts[:, 3])
    with pytest.raises(ValueError, match="radar_xy"):
        RosbagConfig(radars=radars, radar_xy=(1.0, 0.0))


@pytest.mark.parametrize("overrides, field", [({"intensity_unit": "dBsm"}, "intensity_unit"),
                                              ({"scan_grouping": "seq"}, "scan_grouping"),
                                              ({"scan_gap_s": 0.0}, "scan_gap_s"),
                                              ({"frame_window_s": -1.0}, "frame_window_s")])
def test_config_rejects_bad_values(overrides, field):
    with pytest.raises(ValueError, match=field):
        RosbagConfig(**overrides)


def test_random_bytes_named_bag_is_one_error(tmp_path):
    path = tmp_path / "garbage.bag"
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 3000, dtype=np.uint8).tobytes())
    with pytest.raises(DatasetError, match="not a readable ROS bag"):
        read_rosbag(path, CONFIG)


@pytest.mark.parametrize(("field", "value"), [("doppler_sign", 0.0), ("radar_height", -1e9)])
def test_a_physically_meaningless_setting_is_refused(field, value):
    with pytest.raises(ValueError, match=f"field '{field}'"):
        RosbagConfig(**{field: value})
