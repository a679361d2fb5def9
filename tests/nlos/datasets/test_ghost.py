"""Radar Ghost Dataset reader: label codes, frame grouping, geometry, lidar alignment, bad input."""

from __future__ import annotations

from pathlib import Path

import json

import h5py
import numpy as np
import pytest

from nlos.datasets.ghost import CATEGORIES, PRESETS, GhostConfig, decode_label, read_ghost, split_by_scenario
from sim.poses import Mount
from sim.dataset import DatasetError

LEFT = (3.739, 0.658, 0.523599)  # documented mounts: x, y (m), yaw (rad)
RIGHT = (3.739, -0.658, -0.523599)

RADAR_DTYPE = [("frame", "<i8"), ("frame_timestamp", "<f8"), ("timestamp", "<f8"), ("sensor", "S5"),
               ("x_cc", "<f8"), ("y_cc", "<f8"), ("r_sc", "<f8"), ("phi_sc", "<f8"), ("vr_sc", "<f8"),
               ("amp", "<f8"), ("uuid", "S36"), ("label_id", "<i8"), ("instance_id", "<i8"),
               ("human_readable_label", "S32"), ("group", "?"), ("mirror", "S16")]


def _radar(frames, times, sensors, r, phi, labels, vr=None, amp=None, virtual=False) -> np.ndarray:
    """Radar rows with car-frame x_cc, y_cc computed from r, phi and the documented mounts."""
    n = len(frames)
    dtype = RADAR_DTYPE + ([("original_uuid", "S36")] if virtual else [])
    rows = np.zeros(n, dtype=dtype)
    rows["frame"], rows["frame_timestamp"], rows["timestamp"] = frames, times, times
    rows["sensor"] = sensors
    rows["r_sc"], rows["phi_sc"] = r, phi
    mount = np.array([LEFT if s == "left" else RIGHT for s in sensors])
    rows["x_cc"] = mount[:, 0] + np.asarray(r) * np.cos(mount[:, 2] + phi)
    rows["y_cc"] = mount[:, 1] + np.asarray(r) * np.sin(mount[:, 2] + phi)
    rows["vr_sc"] = np.arange(n) * 0.5 if vr is None else vr
    rows["amp"] = np.arange(n) + 10.0 if amp is None else amp
    rows["label_id"] = labels
    rows["instance_id"] = np.arange(n)
    rows["uuid"] = [f"u{i}".encode() for i in range(n)]
    return rows


def _lidar(times, xyz, version="1.1") -> np.ndarray:
    axes = "_cc" if version == "1.1" else "_sc"
    dtype = [("timestamp", "<f8")] + [(a + axes, "<f8") for a in "xyz"]
    if version == "1.1":
        dtype += [("r_sc", "<f8"), ("theta_sc", "<f8"), ("phi_sc", "<f8"), ("uuid", "S36")]
    rows = np.zeros(len(times), dtype=dtype)
    rows["timestamp"] = times
    for i, a in enumerate("xyz"):
        rows[a + axes] = np.asarray(xyz, dtype=float).reshape(-1, 3)[:, i]
    return rows


def _write(path: Path, radar=None, lidar=None) -> Path:
    with h5py.File(path, "w") as f:
        if radar is not None:
            f.create_dataset("radar", data=radar)
        if lidar is not None:
            f.create_dataset("lidar", data=lidar)
    return path


def _basic(virtual=False) -> np.ndarray:
    """Five rows, frames out of order, both sensors, frame times 0.1 s apart."""
    frames = [2, 0, 1, 2, 0]
    return _radar(frames, [0.2, 0.0, 0.1, 0.2, 0.0], ["left", "right", "left", "right", "left"],
                  [2.0, 3.0, 4.0, 5.0, 6.0], [0.0, 0.1, -0.1, 0.2, 0.3], [1111, 0, 1112, -1, 1124],
                  virtual=virtual)


# (code, config overrides, our id): every documented code and example of label_convention.md
LABEL_TABLE = [
    (0, {}, 0), (-1, {}, -1), (-2, {}, -1),
    (1111, {}, 1), (1011, {}, 1),  # main / other pedestrian, real
    (1112, {}, 2), (1122, {}, 2), (1132, {}, 2),  # 2nd order of type 1, 2 or either
    (1102, {}, -1), (1102, {"undecided": 0}, 0), (1101, {"undecided": 0}, 0),  # T = 0: undecided
    (1124, {}, 3),  # type 2 third order
    (1114, {}, -1), (1134, {}, -1), (1104, {}, -1),  # other third order
    (1113, {}, -1), (1126, {}, -1), (1100, {}, -1), (1000, {}, -1),  # ambiguous / undecided
    (2111, {}, -1), (2100, {}, -1), (2126, {}, -1), (2132, {}, -1), (2000, {}, -1),  # cyclist
    (3011, {}, -1), (4011, {}, -1), (5011, {}, -1), (5000, {}, -1),  # car, large vehicle, motorcycle
    (-1112, {}, -1), (-3011, {}, -1), (-1111, {}, -1),  # sketchy
    (-1112, {"sketchy": None}, 2), (-1124, {"sketchy": None}, 3), (-3011, {"sketchy": None}, -1),
    (-1111, {"sketchy": 0}, 0),
    (2111, {"target_classes": (1, 2)}, 1), (2132, {"target_classes": (1, 2)}, 2),
    (2111, {"other_class": 0}, 0),
    (1114, {"third_other": 3}, 3), (1113, {"order_1_or_2": 2}, 2), (1126, {"order_2_or_3": 3}, 3),
    (1100, {"undecided": 0}, 0), (-2, {"noise": 0}, 0), (-1, {"ignore": 0}, 0), (0, {"background": -1}, -1),
    (1111, {"first": 5}, 5), (1122, {"second": 3}, 3), (1124, {"third": 2}, 2),
]


@pytest.mark.parametrize("code, overrides, expected", LABEL_TABLE)
def test_decode_label_maps_documented_codes(code, overrides, expected):
    assert decode_label(np.array([code]), GhostConfig(**overrides)).tolist() == [expected]


def test_decode_label_vectorised_keeps_shape():
    codes = np.array([[0, 1111], [1124, -1112]], dtype=np.int32)
    assert decode_label(codes).tolist() == [[0, 1], [3, -1]]


UNDOCUMENTED = [1, 5, 999, -3, -999, 10000, -10000, 6111, 111, 1211, 1141, 1115, 1117, -6111, 9111, 1152]


@pytest.mark.parametrize("code", UNDOCUMENTED)
def test_undocumented_codes_are_unknown_or_rejected_when_strict(code):
    with pytest.warns(UserWarning, match=rf"label_id.*\[{code}\].*undocumented"):
        assert decode_label(np.array([0, code, 1111])).tolist() == [0, -1, 1]
    with pytest.raises(DatasetError, match=rf"label_id.*\[{code}\]"):
        decode_label(np.array([0, code]), GhostConfig(strict_labels=True))


def test_an_undocumented_code_is_counted_not_fatal(tmp_path):
    radar = _basic()
    radar["label_id"][[0, 3]] = [1152, 1152]  # both rows of frame 2; the other codes are documented
    path = _write(tmp_path / "scenario-07_sequence-01_ped_train.h5", radar, _lidar([], []))
    with pytest.warns(UserWarning, match=r"scenario-07.*'label_id'.*2 rows.*\[1152\]"):
        (seq,) = read_ghost(path)
    order = [1, 4, 2, 0, 3]
    assert seq.labels.tolist() == [0, 3, 2, -1, -1]
    assert seq.extra["label_code"].tolist() == radar["label_id"][order].tolist()
    assert seq.extra["ignored"]["undocumented"] == 2 and seq.extra["ignored"]["ignore"] == 0
    with pytest.raises(DatasetError, match=r"scenario-07.*label_id.*\[1152\]"):
        read_ghost(path, GhostConfig(strict_labels=True))


def test_decode_label_rejects_float_codes():
    with pytest.raises(DatasetError, match="label_id.*float64.*integer"):
        decode_label(np.array([1111.0]))


@pytest.mark.parametrize("overrides", [{"first": 7}, {"noise": None}, {"target_classes": ()},
                                       {"target_classes": (6,)}, {"time_unit": "min"},
                                       {"lidar_max_dt_s": 0.0}, {"mount_tolerance_m": -1.0}])
def test_config_rejects_bad_values(overrides):
    with pytest.raises(ValueError, match="GhostConfig"):
        GhostConfig(**overrides)


def test_original_v11_groups_frames_and_counts_ignored(tmp_path):
    radar = _basic()
    path = _write(tmp_path / "scenario-05_sequence-02_ped_val.h5", radar, _lidar([0.0], [[1, 2, 3]]))
    (seq,) = read_ghost(path)
    assert seq.name == path.name and seq.split == "val" and seq.layout == "scenario-05"
    assert seq.extra["version"] == "1.1" and seq.extra["kind"] == "original"
    assert seq.offsets.tolist() == [0, 2, 3, 5]
    np.testing.assert_allclose(seq.time, [0.0, 0.1, 0.2])
    assert seq.extra["time_unit"] == "s" and seq.extra["frame"].tolist() == [0, 1, 2]
    order = [1, 4, 2, 0, 3]  # stable sort by frame
    np.testing.assert_array_equal(seq.points[:, 0], radar["x_cc"][order])
    np.testing.assert_array_equal(seq.points[:, 1], radar["y_cc"][order])
    np.testing.assert_array_equal(seq.points[:, 2], radar["vr_sc"][order])
    np.testing.assert_array_equal(seq.points[:, 3], radar["amp"][order])
    assert seq.labels.dtype == np.int64 and seq.labels.tolist() == [0, 3, 2, 1, -1]
    assert seq.extra["label_code"].tolist() == [0, 1124, 1112, 1111, -1]
    assert seq.extra["sensor"].tolist() == [1, 0, 0, 0, 1]
    assert seq.extra["instance_id"].tolist() == order
    assert seq.extra["ignored"] == {**dict.fromkeys(CATEGORIES, 0), "ignore": 1,
                                    "lidar_nonfinite": 0, "lidar_unmatched": 0}
    assert seq.radar_mount == Mount() and seq.odometry is None and seq.ego is None
    assert seq.extra["main_objects"] == ("ped",)


def test_ignored_counts_by_reason_only_for_ignored_points(tmp_path):
    codes = [0, -1, -2, -2, -1112, 2111, 3011, 1114, 1113, 1126, 1100, 1000, 1111]
    n = len(codes)
    radar = _radar([0] * n, [0.0] * n, ["left"] * n, [1.0] * n, [0.0] * n, codes)
    path = _write(tmp_path / "a.h5", radar, _lidar([], []))
    (seq,) = read_ghost(path, GhostConfig(undecided=0, time_unit="s"))
    ignored = seq.extra["ignored"]
    assert ignored["noise"] == 2 and ignored["ignore"] == 1 and ignored["sketchy"] == 1
    assert ignored["other_class"] == 2 and ignored["third_other"] == 1
    assert ignored["order_1_or_2"] == 1 and ignored["order_2_or_3"] == 1
    assert ignored["undecided"] == 0 and ignored["background"] == 0 and ignored["first"] == 0
    assert sum(ignored[c] for c in CATEGORIES) == int((seq.labels == -1).sum()) == 9


def test_virtual_v10_lidar_shifted_by_documented_mount(tmp_path):
    radar = _basic(virtual=True)
    lidar = _lidar([0.0, 0.1], [[1.0, 2.0, 3.0], [-1.0, 0.5, 0.0]], version="1.0")
    name = "scenario-03_sequences-1-4_start-frames-0-12_ped-cycl_train.h5"
    (seq,) = read_ghost(_write(tmp_path / name, radar, lidar))
    assert seq.extra["version"] == "1.0" and seq.extra["kind"] == "virtual" and seq.split == "train"
    # v1.0 lidar: sensor frame = car frame shifted to the mount (3.739, -0.194, 0.2806)
    np.testing.assert_allclose(seq.lidar_points, [[4.739, 1.806, 3.2806], [2.739, 0.306, 0.2806]])
    assert seq.lidar_offsets.tolist() == [0, 1, 2, 2]


def test_car_frame_agrees_with_hand_worked_mount_geometry(tmp_path):
    radar = _radar([0, 0], [0.0, 0.0], ["right", "left"], [2.0, 1.0], [0.0, np.pi / 6], [1111, 0])
    # right radar, boresight 30 deg right: 2 m along it; left radar, 30 deg left of its boresight (60 deg)
    expected = [[3.739 + np.sqrt(3.0), -0.658 - 1.0], [3.739 + 0.5, 0.658 + np.sqrt(3.0) / 2]]
    np.testing.assert_allclose(np.column_stack([radar["x_cc"], radar["y_cc"]]), expected, atol=1e-5)
    path = _write(tmp_path / "a.h5", radar, _lidar([], []))
    (seq,) = read_ghost(path, GhostConfig(time_unit="s", mount_tolerance_m=1e-4))
    assert seq.extra["mount_residual_m"] < 1e-5
    radar["sensor"] = [b"left", b"right"]  # swapped sensor names put the points 1.6 m off
    _write(path, radar, _lidar([], []))
    with pytest.raises(DatasetError, match=r"a\.h5.*'x_cc', 'y_cc'.*'r_sc', 'phi_sc'"):
        read_ghost(path, GhostConfig(time_unit="s", mount_tolerance_m=0.05))
    assert read_ghost(path, GhostConfig(time_unit="s"))[0].extra["mount_residual_m"] > 1.0


def test_lidar_grouped_by_nearest_radar_frame(tmp_path):
    n = 4
    radar = _radar(list(range(n)), [0.0, 0.1, 0.2, 0.3], ["left"] * n, [1.0] * n, [0.0] * n, [0] * n)
    times = [0.31, 0.01, 0.12, 0.13, 0.9, 0.2]
    xyz = np.arange(18, dtype=float).reshape(6, 3)
    xyz[5, 2] = np.nan
    (seq,) = read_ghost(_write(tmp_path / "a.h5", radar, _lidar(times, xyz)))
    assert seq.lidar_offsets.tolist() == [0, 1, 3, 3, 4]  # frame 2 has no lidar
    np.testing.assert_array_equal(seq.lidar_points, xyz[[1, 2, 3, 0]])
    assert seq.extra["ignored"]["lidar_unmatched"] == 1 and seq.extra["ignored"]["lidar_nonfinite"] == 1
    assert seq.extra["lidar_max_dt_s"] == pytest.approx(0.05)
    (wide,) = read_ghost(tmp_path / "a.h5", GhostConfig(lidar_max_dt_s=1.0))
    assert wide.lidar_offsets.tolist() == [0, 1, 3, 3, 5] and wide.extra["ignored"]["lidar_unmatched"] == 0


@pytest.mark.parametrize("scale, unit", [(1.0, "s"), (1e3, "ms"), (1e6, "us"), (1e9, "ns")])
def test_time_unit_inferred_from_frame_step(tmp_path, scale, unit):
    radar = _radar([0, 1, 2], np.array([0.0, 0.075, 0.15]) * scale, ["left"] * 3, [1.0] * 3, [0.0] * 3, [0] * 3)
    lidar = _lidar(np.array([0.074]) * scale, [[0, 0, 0]])
    (seq,) = read_ghost(_write(tmp_path / "a.h5", radar, lidar))
    np.testing.assert_allclose(seq.time, [0.0, 0.075, 0.15])
    assert seq.extra["time_unit"] == unit and seq.lidar_offsets.tolist() == [0, 0, 1, 1]


def test_explicit_time_unit_and_doppler_sign(tmp_path):
    radar = _radar([0, 1], [0.0, 75.0], ["left"] * 2, [1.0] * 2, [0.0] * 2, [0] * 2, vr=[1.5, -2.0])
    (seq,) = read_ghost(_write(tmp_path / "a.h5", radar, _lidar([], [])),
                        GhostConfig(time_unit="ms", doppler_sign=-1.0, radar_height_m=0.5))
    np.testing.assert_allclose(seq.time, [0.0, 0.075])
    assert seq.points[:, 2].tolist() == [-1.5, 2.0] and seq.radar_mount == Mount(z=0.5)


def test_directory_read_sorted_and_variable_length_sensor_strings(tmp_path):
    radar = _basic()
    vlen = np.zeros(len(radar), dtype=[(n, h5py.string_dtype() if n == "sensor" else radar.dtype[n])
                                       for n in radar.dtype.names])
    for n in radar.dtype.names:
        vlen[n] = radar[n]
    (tmp_path / "test").mkdir()
    _write(tmp_path / "test" / "scenario-02_sequence-01_cycl_test.h5", vlen, _lidar([], []))
    _write(tmp_path / "scenario-01_sequence-01_ped_train.h5", radar, _lidar([], []))
    seqs = read_ghost(tmp_path)
    assert [s.name for s in seqs] == ["scenario-01_sequence-01_ped_train.h5", "scenario-02_sequence-01_cycl_test.h5"]
    assert [s.split for s in seqs] == ["train", "test"]
    np.testing.assert_array_equal(seqs[0].extra["sensor"], seqs[1].extra["sensor"])


def _without(rows: np.ndarray, name: str) -> np.ndarray:
    keep = [n for n in rows.dtype.names if n != name]
    out = np.zeros(len(rows), dtype=[(n, rows.dtype[n]) for n in keep])
    for n in keep:
        out[n] = rows[n]
    return out


def _retyped(rows: np.ndarray, name: str, values: np.ndarray) -> np.ndarray:
    """A copy whose column ``name`` is ``values``, with their dtype."""
    out = np.zeros(len(rows), dtype=[(n, values.dtype if n == name else rows.dtype[n]) for n in rows.dtype.names])
    for n in rows.dtype.names:
        out[n] = values if n == name else rows[n]
    return out


def _edited(rows: np.ndarray, name: str, index, value) -> np.ndarray:
    rows = rows.copy()
    rows[name][index] = value
    return rows


def _case(name: str, tmp_path: Path) -> Path:
    """A malformed input of the named kind, written under tmp_path."""
    radar, lidar, path = _basic(), _lidar([0.0], [[0, 0, 0]]), tmp_path / "bad_seq.h5"
    if name == "missing_path":
        return path
    if name == "empty_dir":
        (tmp_path / "bad_seq_dir").mkdir()
        return tmp_path / "bad_seq_dir"
    if name == "not_h5":
        path.write_text("frame,x\n0,1\n")
        return path
    if name == "truncated":
        _write(path, radar, lidar)
        path.write_bytes(path.read_bytes()[:1000])
        return path
    contents = {
        "no_radar": (None, lidar),
        "no_lidar": (radar, None),
        "radar_not_compound": (np.zeros((3, 4)), lidar),
        "radar_empty": (radar[:0], lidar),
        "label_float": (_retyped(radar, "label_id", radar["label_id"].astype("<f8")), lidar),
        "label_string": (_retyped(radar, "label_id", radar["label_id"].astype("S6")), lidar),
        "x_missing": (_without(radar, "x_cc"), lidar),
        "x_nan": (_edited(radar, "x_cc", 2, np.nan), lidar),
        "frame_float": (_retyped(radar, "frame", radar["frame"].astype("<f8")), lidar),
        "sensor_unknown": (_edited(radar, "sensor", 0, b"front"), lidar),
        "sensor_int": (_retyped(radar, "sensor", np.zeros(len(radar), "<i4")), lidar),
        "time_backwards": (_edited(radar, "frame_timestamp", slice(None), -radar["frame_timestamp"]), lidar),
        "lidar_no_xyz": (radar, _without(lidar, "z_cc")),
        "lidar_no_time": (radar, _without(lidar, "timestamp")),
    }
    return _write(path, *contents[name])


MALFORMED = [
    ("missing_path", "no such file"), ("empty_dir", "no .h5 files"), ("not_h5", "HDF5"), ("truncated", "HDF5"),
    ("no_radar", "'radar'"), ("no_lidar", "'lidar'"), ("radar_not_compound", "'radar'.*compound"),
    ("radar_empty", "'radar' has no rows"),
    ("label_float", "'label_id'.*float64.*integer"), ("label_string", "'label_id'.*S6.*integer"),
    ("x_missing", "no column 'x_cc'"),
    ("x_nan", "'x_cc'.*non-finite"), ("frame_float", "'frame'.*integer"),
    ("sensor_unknown", "'sensor'.*front"), ("sensor_int", "'sensor'.*int32.*string"),
    ("time_backwards", "'frame_timestamp' decreases"),
    ("lidar_no_xyz", "'lidar'.*'x_cc', 'y_cc', 'z_cc'"), ("lidar_no_time", "'lidar' has no column 'timestamp'"),
]


@pytest.mark.parametrize("name, field", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_input_raises_naming_file_and_field(tmp_path, name, field):
    path = _case(name, tmp_path)
    with pytest.raises(DatasetError, match=field) as info:
        read_ghost(path)
    assert path.name in str(info.value)


def test_single_frame_needs_explicit_time_unit(tmp_path):
    radar = _radar([0], [5.0], ["left"], [1.0], [0.0], [0])
    path = _write(tmp_path / "one.h5", radar, _lidar([], []))
    with pytest.raises(DatasetError, match="one.h5.*'frame_timestamp'.*time_unit"):
        read_ghost(path)
    assert read_ghost(path, GhostConfig(time_unit="s"))[0].time.tolist() == [5.0]


def test_frame_step_fitting_no_unit_raises(tmp_path):
    radar = _radar([0, 1, 2], [0.0, 5e-4, 1e-3], ["left"] * 3, [1.0] * 3, [0.0] * 3, [0] * 3)
    path = _write(tmp_path / "fast.h5", radar, _lidar([], []))
    with pytest.raises(DatasetError, match="fast.h5.*'frame_timestamp'.*fits no unit"):
        read_ghost(path)


def test_vru_preset_keeps_cyclists_as_targets():
    codes = np.array([2111, 2112, 2124, 2000, 1111, 3011])
    assert decode_label(codes).tolist() == [-1, -1, -1, -1, 1, -1]
    assert decode_label(codes, PRESETS["vru"]).tolist() == [1, 2, 3, -1, 1, -1]
    assert PRESETS["pedestrian"] == GhostConfig()


def test_mirror_column_names_the_reflecting_surface(tmp_path):
    radar = _basic()
    radar["mirror"] = [b"building_left", b"", b"guard_rail", b"building_left", b"none"]
    folder = tmp_path / "original" / "train"
    folder.mkdir(parents=True)
    path = _write(folder / "scenario-05_sequence-04_cycl_train.h5", radar, _lidar([], []))
    (seq,) = read_ghost(path)
    names, index = seq.extra["mirror_names"], seq.extra["mirror"]
    order = [1, 4, 2, 0, 3]
    assert sorted(names) == ["building_left", "guard_rail"]
    assert [names[i] if i >= 0 else None for i in index] == [
        {b"": None, b"none": None}.get(m, m.decode() if m else None) for m in radar["mirror"][order]]
    assert "mirror_descriptions" not in seq.extra and seq.extra["main_objects"] == ("cycl",)
    # the dataset's mirrors.zip unpacked beside original/: a description per surface
    (tmp_path / "mirrors").mkdir()
    described = {"building_left": "Industrial building on left hand side with metal doors.",
                 "guard_rail": "Guard rail in front of car."}
    (tmp_path / "mirrors" / "scenario-05_sequence-04_cycl_train_mirrors.json").write_text(json.dumps(described))
    assert read_ghost(path)[0].extra["mirror_descriptions"] == described


def _scenario_files(tmp_path: Path, names: list[str]) -> list:
    for name in names:
        _write(tmp_path / f"{name}.h5", _basic(), _lidar([], []))
    return read_ghost(tmp_path)


def test_split_by_scenario_keeps_each_scenario_in_one_split(tmp_path):
    names = [f"scenario-{s:02d}_sequence-0{q}_ped_train" for s in range(1, 11) for q in (1, 2, 3)]
    seqs = _scenario_files(tmp_path, names)
    split = split_by_scenario(seqs, val=0.2, test=0.3, seed=4, together=(("scenario-01", "scenario-02"),))
    assert len(split) == 10 and split["scenario-01"] == split["scenario-02"]
    # nine groups: round(0.3 * 9) = 3 test, round(0.2 * 9) = 2 val, 4 train
    groups = {("scenario-01",) if k == "scenario-02" else (k,): v for k, v in split.items()}
    assert sorted(groups.values()) == ["test"] * 3 + ["train"] * 4 + ["val"] * 2
    for seq in seqs:
        assert seq.split == split[seq.layout]
    again = split_by_scenario(_scenario_files(tmp_path, []), val=0.2, test=0.3, seed=4,
                              together=(("scenario-01", "scenario-02"),))
    assert again == split and split_by_scenario(seqs, 0.2, 0.3, seed=5) != split
    # the same through the reader's configuration (a TOML file can set it)
    config = GhostConfig(scenario_split=(0.2, 0.3), split_seed=4, scenario_groups=(("scenario-01", "scenario-02"),))
    assert {s.layout: s.split for s in read_ghost(tmp_path, config)} == split
    with pytest.raises(ValueError, match="scenario_groups"):
        GhostConfig(scenario_groups=(("scenario-01",), ("scenario-01", "scenario-03")))
    with pytest.raises(ValueError, match="scenario_split"):
        GhostConfig(scenario_split=(0.5, 0.5))
    _write(tmp_path / "unnamed.h5", _basic(), _lidar([], []))
    with pytest.raises(DatasetError, match="unnamed.h5.*scenario"):
        read_ghost(tmp_path, config)


@pytest.mark.parametrize(("field", "value"), [("doppler_sign", 0.0), ("radar_height_m", -1e9)])
def test_a_physically_meaningless_setting_is_refused(field, value):
    with pytest.raises(ValueError, match=f"field '{field}'"):
        GhostConfig(**{field: value})
