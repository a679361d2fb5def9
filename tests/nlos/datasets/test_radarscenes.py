"""RadarScenes reader on small sequences written here in the data set's own layout."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from PIL import Image

from nlos.datasets.radarscenes import (DEFAULT_LABEL_MAP, RadarScenesConfig, read_predictions, read_radarscenes,
                                       write_predictions)
from sim.poses import Mount
from sim.dataset import DatasetError

# three cycles of the four radars, 61 ms apart; sensor k scans at its own offset in a cycle
OFFSETS_US = (0, 12_000, 25_000, 40_000)
T0_US = 1_000_000_000
SCAN_T = np.array([T0_US + c * 61_000 + o for c in range(3) for o in OFFSETS_US])
SCAN_SENSOR = np.array([1, 2, 3, 4] * 3)
SCAN_N = np.array([2, 1, 3, 2] * 3)  # points per scan
V, VY, W = 5.0, 0.5, 0.1  # ego motion of the odometry: m/s forward, m/s left, rad/s

RADAR_DTYPE = np.dtype([
    ("timestamp", "<u8"), ("sensor_id", "u1"), ("range_sc", "<f4"), ("azimuth_sc", "<f4"), ("rcs", "<f4"),
    ("vr", "<f4"), ("vr_compensated", "<f4"), ("x_cc", "<f8"), ("y_cc", "<f8"), ("x_seq", "<f8"),
    ("y_seq", "<f8"), ("uuid", "S32"), ("track_id", "S32"), ("label_id", "u1"),
])
ODO_DTYPE = np.dtype([("timestamp", "<u8"), ("x_seq", "<f8"), ("y_seq", "<f8"), ("yaw_seq", "<f8"),
                      ("vx", "<f8"), ("yaw_rate", "<f8")])


def ego_pose(t_us: np.ndarray) -> np.ndarray:
    s = (np.asarray(t_us, dtype=np.float64) - T0_US) * 1e-6
    return np.column_stack([V * s, VY * s, W * s])


def make_radar(extra_rows: int = 0) -> np.ndarray:
    """Detections of every scan (labels cycling through all 12 ids), then ``extra_rows`` rows
    that no scene covers."""
    n = int(SCAN_N.sum())
    rows = np.zeros(n + extra_rows, RADAR_DTYPE)
    scan = np.repeat(np.arange(len(SCAN_T)), SCAN_N)
    rows["timestamp"][:n] = SCAN_T[scan]
    rows["sensor_id"][:n] = SCAN_SENSOR[scan]
    i = np.arange(n + extra_rows)
    rows["x_cc"], rows["y_cc"] = 3.0 + i, -2.0 + 0.5 * i
    rows["vr"], rows["vr_compensated"], rows["rcs"] = -1.0 - 0.1 * i, 0.2 * i, -10.0 + i
    rows["label_id"] = i % 12
    rows["range_sc"], rows["azimuth_sc"] = 1.0 + 0.5 * i, -0.9 + 0.05 * i
    rows["uuid"] = [f"{k:032x}".encode() for k in 7919 * i]  # unique, not in row order
    # the data set leaves track_id empty for the static environment; a dynamic object keeps one per track
    rows["track_id"] = [f"track-{k % 3}".encode() for k in i]
    rows["track_id"][rows["label_id"] == 11] = b""
    # world positions as the data set stores them: car frame at the scan time -> sequence frame
    pose = ego_pose(rows["timestamp"][:n])
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    rows["x_seq"][:n] = pose[:, 0] + c * rows["x_cc"][:n] - s * rows["y_cc"][:n]
    rows["y_seq"][:n] = pose[:, 1] + s * rows["x_cc"][:n] + c * rows["y_cc"][:n]
    return rows


def make_odometry() -> np.ndarray:
    t = T0_US + np.arange(-20_000, 200_001, 10_000)
    odo = np.zeros(len(t), ODO_DTYPE)
    odo["timestamp"] = t
    odo["x_seq"], odo["y_seq"], odo["yaw_seq"] = ego_pose(t).T
    odo["vx"], odo["yaw_rate"] = V, W
    return odo


def make_scenes() -> dict:
    ends = np.cumsum(SCAN_N)
    scenes = {str(t): {"sensor_id": int(s), "prev_timestamp": None, "next_timestamp": None,
                       "prev_timestamp_same_sensor": None, "next_timestamp_same_sensor": None,
                       "odometry_timestamp": int(t), "odometry_index": 0,
                       "image_name": f"{T0_US + 61_000 * (i // 4)}.jpg",
                       "radar_indices": [int(e - n), int(e)]}
              for i, (t, s, n, e) in enumerate(zip(SCAN_T, SCAN_SENSOR, SCAN_N, ends))}
    return {"sequence_name": "sequence_7", "category": "validation", "first_timestamp": int(SCAN_T[0]),
            "last_timestamp": int(SCAN_T[-1]), "scenes": scenes}


def write_sequence(folder: Path, radar: np.ndarray | None = None, scenes: dict | None = None,
                   images: bool = False) -> Path:
    folder.mkdir(parents=True)
    with h5py.File(folder / "radar_data.h5", "w") as f:
        f["radar_data"] = make_radar() if radar is None else radar
        f["odometry"] = make_odometry()
    (folder / "scenes.json").write_text(json.dumps(make_scenes() if scenes is None else scenes))
    if images:
        (folder / "camera").mkdir()
        for c, colour in enumerate([(200, 10, 10), (10, 200, 10), (10, 10, 200)]):
            Image.new("RGB", (8, 6), colour).save(folder / "camera" / f"{T0_US + 61_000 * c}.jpg")
    return folder


def test_frames_follow_the_window(tmp_path):
    folder = write_sequence(tmp_path / "sequence_7")
    (seq,) = read_radarscenes(folder)
    assert (seq.name, seq.split, seq.ego) == ("sequence_7", "val", "dynamic")
    # 60 ms: each cycle of four scans (40 ms long, 61 ms apart) is one frame
    np.testing.assert_array_equal(seq.time, SCAN_T[::4] * 1e-6)
    np.testing.assert_array_equal(np.diff(seq.offsets), [SCAN_N[:4].sum()] * 3)
    np.testing.assert_array_equal(seq.extra["scans_per_frame"], [4, 4, 4])
    # 20 ms: scans 0 and 12 ms together, 25 and 40 ms together
    (seq,) = read_radarscenes(folder, RadarScenesConfig(window_s=0.02))
    np.testing.assert_array_equal(seq.time, SCAN_T[::2] * 1e-6)
    np.testing.assert_array_equal(np.diff(seq.offsets), SCAN_N.reshape(-1, 2).sum(axis=1))
    (seq,) = read_radarscenes(folder, RadarScenesConfig(window_s=0.0))
    assert seq.n_frames == len(SCAN_T)
    radar = make_radar()
    np.testing.assert_allclose(seq.points[:, :2], np.column_stack([radar["x_cc"], radar["y_cc"]]), atol=1e-5)
    np.testing.assert_array_equal(seq.extra["sensor_id"], np.repeat(SCAN_SENSOR, SCAN_N))
    assert np.all(np.diff(seq.offsets) == SCAN_N) and seq.offsets[-1] == len(seq.points) == len(seq.labels)


def test_scenes_are_ordered_by_timestamp_not_by_json_order(tmp_path):
    scenes = make_scenes()
    scenes["scenes"] = dict(reversed(list(scenes["scenes"].items())))
    (seq,) = read_radarscenes(write_sequence(tmp_path / "s", scenes=scenes))
    assert np.all(np.diff(seq.time) > 0)
    np.testing.assert_allclose(seq.points[:, 0], make_radar()["x_cc"], atol=1e-5)


def test_doppler_raw_and_compensated_in_our_sign_convention(tmp_path):
    folder = write_sequence(tmp_path / "s")
    radar = make_radar()
    (raw,) = read_radarscenes(folder)
    (comp,) = read_radarscenes(folder, RadarScenesConfig(doppler="compensated"))
    # RadarScenes gives range rate (receding positive); ours is approaching positive
    np.testing.assert_allclose(raw.points[:, 2], -radar["vr"], atol=1e-6)
    np.testing.assert_allclose(comp.points[:, 2], -radar["vr_compensated"], atol=1e-6)
    np.testing.assert_allclose(raw.points[:, 3], radar["rcs"], atol=1e-6)
    with pytest.raises(ValueError, match="doppler"):
        RadarScenesConfig(doppler="ego")


def test_every_radarscenes_label_id_maps(tmp_path):
    folder = write_sequence(tmp_path / "s")
    (seq,) = read_radarscenes(folder)
    source = make_radar()["label_id"]
    np.testing.assert_array_equal(seq.extra["source_label"], source)
    assert set(source) == set(range(12))
    expected = np.where(np.isin(source, [7, 8]), 1, 0)  # pedestrian and pedestrian group: seen directly
    np.testing.assert_array_equal(seq.labels, expected)
    assert seq.labels.dtype == np.int64 and DEFAULT_LABEL_MAP[7] == DEFAULT_LABEL_MAP[8] == 1
    # animals and other dynamic objects left out, cars unknown
    custom = list(DEFAULT_LABEL_MAP)
    custom[0], custom[9], custom[10] = -1, None, None
    (seq,) = read_radarscenes(folder, RadarScenesConfig(label_map=tuple(custom)))
    kept = ~np.isin(source, [9, 10])
    np.testing.assert_array_equal(seq.extra["source_label"], source[kept])
    np.testing.assert_array_equal(seq.labels, np.select([source[kept] == 0, np.isin(source[kept], [7, 8])], [-1, 1], 0))
    assert seq.extra["ignored"]["label"] == int((~kept).sum())
    assert seq.offsets[-1] == len(seq.points)
    with pytest.raises(ValueError, match="label_map"):
        RadarScenesConfig(label_map=(0,) * 11)


def test_odometry_interpolated_at_frame_times(tmp_path):
    (seq,) = read_radarscenes(write_sequence(tmp_path / "s"), RadarScenesConfig(window_s=0.0))
    # odometry samples every 10 ms, scans between them: the motion is linear, so is the interpolation
    np.testing.assert_allclose(seq.odometry, ego_pose(SCAN_T), atol=1e-9)
    assert seq.pose is None and seq.radar_mount == Mount()


def test_align_scans_moves_points_to_the_frame_time(tmp_path):
    folder = write_sequence(tmp_path / "s")
    (seq,) = read_radarscenes(folder, RadarScenesConfig(align_scans=True))
    radar = make_radar()
    # expected from the data set's own world positions, seen from the pose at each frame's start
    frame_pose = np.repeat(ego_pose(SCAN_T[::4]), SCAN_N[:4].sum(), axis=0)
    dx, dy = radar["x_seq"] - frame_pose[:, 0], radar["y_seq"] - frame_pose[:, 1]
    c, s = np.cos(frame_pose[:, 2]), np.sin(frame_pose[:, 2])
    np.testing.assert_allclose(seq.points[:, :2], np.column_stack([c * dx + s * dy, -s * dx + c * dy]), atol=1e-4)
    # the first scan of a frame is at the frame time: unchanged
    np.testing.assert_allclose(seq.points[:2, :2], np.column_stack([radar["x_cc"][:2], radar["y_cc"][:2]]), atol=1e-5)


def test_ignored_counts(tmp_path):
    radar = make_radar(extra_rows=3)
    radar["rcs"][2] = np.nan  # a detection of sensor 2
    (seq,) = read_radarscenes(write_sequence(tmp_path / "s", radar=radar), RadarScenesConfig(sensors=(1, 2)))
    n_sensor_34 = int(SCAN_N[SCAN_SENSOR >= 3].sum())
    assert seq.extra["ignored"] == {"unindexed": 3, "sensor": n_sensor_34, "label": 0, "nonfinite": 1}
    assert len(seq.points) == SCAN_N[SCAN_SENSOR <= 2].sum() - 1
    assert set(seq.extra["sensor_id"]) == {1, 2} and np.isfinite(seq.points).all()


def test_static_ego_images_mounts_and_sequence_folders(tmp_path):
    scenes = make_scenes()
    write_sequence(tmp_path / "sequence_10", images=True)
    write_sequence(tmp_path / "sequence_2", scenes=scenes | {"sequence_name": "sequence_2"}, images=True)
    with h5py.File(tmp_path / "sequence_2" / "radar_data.h5", "a") as f:
        odo = f["odometry"][()]
        odo["vx"] = 0.1
        del f["odometry"]
        f["odometry"] = odo
    mounts = {f"radar_{i}": {"id": i, "x": 3.0 + i, "y": -1.0 + i, "yaw": 0.1 * i} for i in range(1, 5)}
    (tmp_path / "sensors.json").write_text(json.dumps(mounts))
    seqs = read_radarscenes(tmp_path, RadarScenesConfig(load_images=True))
    assert [s.name for s in seqs] == ["sequence_2", "sequence_7"]  # numeric folder order
    assert [s.ego for s in seqs] == ["static", "dynamic"]
    np.testing.assert_allclose(seqs[0].extra["sensor_mounts"][2], [6.0, 2.0, 0.3])
    images = seqs[0].images
    assert images.shape == (3, 6, 8, 3) and images.dtype == np.uint8
    # frame k shows the image its first scene names: red, green, blue
    np.testing.assert_array_equal(np.argmax(images.reshape(3, -1, 3).mean(axis=1), axis=1), [0, 1, 2])
    (half,) = read_radarscenes(tmp_path / "sequence_2", RadarScenesConfig(load_images=True, image_step=2))
    assert half.images.shape == (3, 3, 4, 3)
    assert read_radarscenes(tmp_path / "sequence_2")[0].images is None


def _missing_column(folder: Path) -> None:
    radar = make_radar()
    names = [n for n in radar.dtype.names if n != "vr_compensated"]
    with h5py.File(folder / "radar_data.h5", "a") as f:
        del f["radar_data"]
        f["radar_data"] = radar[names]


def _retyped(column: str, dtype: str):
    """A damage that gives ``radar_data.column`` another type (and every row zeros)."""
    def damage(folder: Path) -> None:
        radar = make_radar()
        with h5py.File(folder / "radar_data.h5", "a") as f:
            del f["radar_data"]
            f["radar_data"] = np.zeros(len(radar), [(n, dtype if n == column else radar.dtype[n]) for n in radar.dtype.names])
    return damage


def _truncated(folder: Path) -> None:
    data = (folder / "radar_data.h5").read_bytes()
    (folder / "radar_data.h5").write_bytes(data[: len(data) // 2])


def _drop_scene_key(folder: Path) -> None:
    scenes = make_scenes()
    del scenes["scenes"][str(SCAN_T[3])]["radar_indices"]
    (folder / "scenes.json").write_text(json.dumps(scenes))


def _bad_label(folder: Path) -> None:
    radar = make_radar()
    radar["label_id"][4] = 12
    with h5py.File(folder / "radar_data.h5", "a") as f:
        del f["radar_data"]
        f["radar_data"] = radar


def _shifted_indices(folder: Path) -> None:
    scenes = make_scenes()
    n = int(SCAN_N.sum())
    for s in scenes["scenes"].values():
        s["radar_indices"] = [s["radar_indices"][0] + 1, min(s["radar_indices"][1] + 1, n)]
    (folder / "scenes.json").write_text(json.dumps(scenes))


@pytest.mark.parametrize(("damage", "file", "words"), [
    (lambda f: (f / "radar_data.h5").unlink(), "radar_data.h5", ["missing"]),
    (lambda f: (f / "scenes.json").unlink(), "scenes.json", ["missing"]),
    (_missing_column, "radar_data.h5", ["radar_data", "vr_compensated"]),
    (_retyped("x_cc", "S8"), "radar_data.h5", ["radar_data.x_cc", "numeric"]),
    (_retyped("uuid", "<i8"), "radar_data.h5", ["radar_data.uuid", "string"]),
    (_truncated, "radar_data.h5", ["truncated"]),
    (_drop_scene_key, "scenes.json", [str(SCAN_T[3]), "radar_indices"]),
    (lambda f: (f / "scenes.json").write_text('{"sequence_name": "x", "scenes": {}}'), "scenes.json", ["category"]),
    (_bad_label, "radar_data.h5", ["label_id", "row 4"]),
    (_shifted_indices, "radar_data.h5", ["timestamp", "row"]),
    (lambda f: (f / "camera" / f"{T0_US + 61_000}.jpg").unlink(), f"{T0_US + 61_000}.jpg", ["missing"]),
], ids=["no-h5", "no-scenes", "missing-column", "mistyped-column", "numeric-uuid", "truncated-h5", "scene-key",
        "top-key", "label-range", "indices-misaligned", "no-image"])
def test_malformed_sequences_name_file_and_field(tmp_path, damage, file, words):
    folder = write_sequence(tmp_path / "sequence_1", images=True)
    damage(folder)
    with pytest.raises(DatasetError) as err:
        read_radarscenes(folder, RadarScenesConfig(load_images=True))
    text = str(err.value)
    assert file in text and all(w in text for w in words), text


def test_no_sequence_in_folder(tmp_path):
    with pytest.raises(DatasetError, match="no RadarScenes sequence"):
        read_radarscenes(tmp_path)


# animals left out: the kept rows are not all rows
NO_ANIMALS = DEFAULT_LABEL_MAP[:9] + (None,) + DEFAULT_LABEL_MAP[10:]


def test_ids_and_polar_columns_kept_per_point(tmp_path):
    (seq,) = read_radarscenes(write_sequence(tmp_path / "s"), RadarScenesConfig(label_map=NO_ANIMALS))
    radar = make_radar()
    kept = radar[radar["label_id"] != 9]
    for column in ("uuid", "track_id", "range_sc", "azimuth_sc"):
        np.testing.assert_array_equal(seq.extra[column], kept[column])
    assert seq.extra["uuid"].dtype.kind == "S" and len(set(seq.extra["uuid"].tolist())) == len(seq.points)


def test_predictions_round_trip_through_the_official_file(tmp_path):
    (seq,) = read_radarscenes(write_sequence(tmp_path / "s"), RadarScenesConfig(label_map=NO_ANIMALS))
    n = len(seq.points)
    classes = np.arange(n) * 5 % 7 - 1  # -1 (no prediction) to 5
    _, instances = np.unique(seq.extra["track_id"], return_inverse=True)
    contents = write_predictions(tmp_path / "pred.json", seq, classes, instances, label_map=NO_ANIMALS)
    data = json.loads((tmp_path / "pred.json").read_text())
    assert data == json.loads(json.dumps(contents))
    # the viewer's schema: 2 = [class, instance] per uuid; the label mapping it scores against
    assert data["schema"] == 2 and data["label_mapping"]["9"] is None and data["label_mapping"]["7"] == 1
    assert data["new_label_names"]["3"] == "3rd bounce"
    radar = make_radar()
    row_of = {u.decode(): i for i, u in enumerate(radar["uuid"])}
    assert len(data["predictions"]) == int((classes >= 0).sum())
    track_instance = {}
    for uuid, (cls, inst) in data["predictions"].items():
        row = row_of[uuid]
        point = int(np.flatnonzero(seq.extra["uuid"] == uuid.encode())[0])
        assert cls == classes[point] >= 0
        np.testing.assert_allclose(seq.points[point, 0], radar["x_cc"][row], atol=1e-5)
        # one instance per RadarScenes track and one track per instance
        assert track_instance.setdefault(radar["track_id"][row], inst) == inst
    assert len(set(track_instance.values())) == len(track_instance)
    back, back_instances = read_predictions(tmp_path / "pred.json", seq)
    np.testing.assert_array_equal(back, np.where(classes >= 0, classes, -1))
    np.testing.assert_array_equal(back_instances, np.where(classes >= 0, instances, -1))
    # the semantic schema: one class per uuid
    write_predictions(tmp_path / "sem.json", seq, classes)
    assert json.loads((tmp_path / "sem.json").read_text())["schema"] == 1
    assert read_predictions(tmp_path / "sem.json", seq)[1] is None
    with pytest.raises(ValueError, match="classes"):
        write_predictions(tmp_path / "bad.json", seq, classes[:-1])
    (tmp_path / "bad.json").write_text('{"schema": 3, "predictions": {}}')
    with pytest.raises(DatasetError, match="bad.json.*schema"):
        read_predictions(tmp_path / "bad.json", seq)


@pytest.mark.parametrize("name", ["sensors.json", "sensor.json"])
def test_both_spellings_of_the_mount_file(tmp_path, name):
    folder = write_sequence(tmp_path / "sequence_3")
    mounts = {f"radar_{i}": {"id": i, "x": 3.0 + i, "y": -1.0 + i, "yaw": 0.1 * i} for i in range(1, 5)}
    (folder / name).write_text(json.dumps(mounts))
    (seq,) = read_radarscenes(folder)
    np.testing.assert_allclose(seq.extra["sensor_mounts"], [[3.0 + i, -1.0 + i, 0.1 * i] for i in range(1, 5)])
    np.testing.assert_array_equal(seq.extra["sensor"], seq.extra["sensor_id"] - 1)
