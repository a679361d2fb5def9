"""The scenario file format: exact round trips, reproducible bytes, atomic writes, clear errors."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import zipfile
from contextlib import contextmanager

import numpy as np
import pytest

from sim.camera import CameraConfig
from sim.dataset import V2_FRAME, V2_PEDESTRIAN, VERSION, DatasetError, read_manifest, read_scenario, write_manifest, write_scenario
from sim.generate import GenerationConfig, simulate_scenario
from sim.plan import PlannedScenario
from sim.sampler import SamplerConfig

TINY = GenerationConfig(sampler=SamplerConfig(duration=0.4), camera=CameraConfig(width=32, height=16))


@pytest.fixture(scope="module")
def simulated(b1, b2):
    """One simulated ego-static scenario (4 frames, a 32x16 camera)."""
    meta, arrays = simulate_scenario(PlannedScenario(1, "static", "val"), {"B1": b1.spec, "B2": b2.spec}, TINY, seed=5)
    return meta, arrays


def minimal(counts=(2, 0, 3), n_ped=1):
    """A hand-made valid scenario: ``counts`` radar points per frame, numbered rows."""
    n_frames, n = len(counts), sum(counts)
    arrays = {
        "time": np.arange(n_frames) / 10.0,
        "ego_pose": np.zeros((n_frames, 3)),
        "odometry": np.zeros((n_frames, 3)),
        "radar_pose": np.zeros((n_frames, 4)),
        "radar_velocity": np.zeros((n_frames, 3)),
        "radar_offsets": np.array([0, *np.cumsum(counts)], dtype=np.int64),
        "radar_points": np.arange(n * 5, dtype=np.float32).reshape(n, 5),
        "radar_label": np.arange(n, dtype=np.int8) % 6,
        "radar_order": np.zeros(n, dtype=np.int8),
        "radar_kind": np.zeros(n, dtype=np.int8),
        "radar_chain_object": np.full((n, 4), -1, dtype=np.int32),
        "radar_chain_reflector": np.full((n, 4), -1, dtype=np.int32),
        "radar_chain_point": np.full((n, 4, 3), np.nan, dtype=np.float32),
        "radar_scatterer": np.zeros((n, 3), dtype=np.float32),
        "radar_instance": np.full(n, -1, dtype=np.int16),
        "radar_n_merged": np.ones(n, dtype=np.int16),
        "ped_position": np.zeros((n_frames, n_ped, 2), dtype=np.float32),
        "ped_velocity": np.zeros((n_frames, n_ped, 2), dtype=np.float32),
        "ped_heading": np.zeros((n_frames, n_ped), dtype=np.float32),
        "ped_nlos": np.zeros((n_frames, n_ped), dtype=bool),
        "ped_los": np.zeros((n_frames, n_ped), dtype=bool),
        "ped_nlos_observed": np.zeros((n_frames, n_ped), dtype=bool),
        "ped_t_first_nlos": np.full(n_ped, np.nan),
        "ped_t_emerge": np.full(n_ped, np.nan),
        "ped_t_conflict": np.full(n_ped, np.nan),
        "reflectors": np.array([[0.0, 0.0, 1.0, 0.0]]),
        "reflector_normal": np.array([[0.0, 1.0]]),
        "reflector_object": np.array([0], dtype=np.int32),
    }
    return {"frames": n_frames, "points": n, "camera": None}, arrays


@contextmanager
def raises_naming(path, *words):
    """A DatasetError whose message names ``path`` and every one of ``words``."""
    with pytest.raises(DatasetError) as info:
        yield info
    msg = str(info.value)
    assert str(path) in msg, msg
    for w in words:
        assert w in msg, msg


# --- round trip -----------------------------------------------------------------------------------


def test_round_trip_keeps_every_array_and_the_meta(tmp_path, simulated):
    meta, arrays = simulated
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    with read_scenario(path) as f:
        assert sorted(f.fields) == sorted(arrays)
        for name, a in arrays.items():
            a = np.asarray(a)
            b = f[name]
            assert b.dtype == a.dtype, name
            assert b.shape == a.shape, name
            if a.dtype.kind == "f":
                assert np.array_equal(np.isnan(a), np.isnan(b)), name
            assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), name
        expected = json.loads(json.dumps({"schema": "nlos-radar-scenario", "version": VERSION, **meta}))
        assert f.meta == expected
        assert f.n_frames == 4 == len(f["time"])
    # the case exercises NaN padding, the camera and several pedestrians
    assert np.isnan(arrays["radar_chain_point"]).any()
    assert "camera_rgb" in arrays and arrays["ped_position"].shape[1] >= 1


def test_frame_points_of_a_simulated_file(tmp_path, simulated):
    meta, arrays = simulated
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    off = arrays["radar_offsets"]
    with read_scenario(path) as f:
        for k in range(4):
            np.testing.assert_array_equal(f.frame_points(k), arrays["radar_points"][off[k] : off[k + 1]])
            np.testing.assert_array_equal(f.frame_points(k, "radar_label"), arrays["radar_label"][off[k] : off[k + 1]])
        assert sum(len(f.frame_points(k)) for k in range(4)) == meta["points"] == len(arrays["radar_label"])


def test_frame_points_by_offsets_hand_made(tmp_path):
    meta, arrays = minimal(counts=(2, 0, 3))
    path = tmp_path / "m.npz"
    write_scenario(path, meta, arrays)
    with read_scenario(path) as f:
        np.testing.assert_array_equal(f.frame_points(0), [[0, 1, 2, 3, 4], [5, 6, 7, 8, 9]])
        assert f.frame_points(1).shape == (0, 5)
        np.testing.assert_array_equal(f.frame_points(2)[:, 0], [10, 15, 20])
        np.testing.assert_array_equal(f.frame_points(2, "radar_label"), [2, 3, 4])


def test_file_opens_with_numpy_alone(tmp_path, simulated):
    meta, arrays = simulated
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    code = (
        "import json, sys, numpy as np\n"
        "z = np.load(sys.argv[1], allow_pickle=False)\n"
        "m = z['meta']\n"
        "assert m.ndim == 0 and m.dtype.kind == 'U', (m.dtype, m.shape)\n"
        "meta = json.loads(str(m[()]))\n"
        "assert not any(k == 'sim' or k.startswith('sim.') for k in sys.modules)\n"
        "print(json.dumps({'schema': meta['schema'], 'version': meta['version'], 'frames': meta['frames'],"
        " 'n': int(z['radar_points'].shape[0]), 'rgb': list(z['camera_rgb'].shape)}))\n"
    )
    res = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True)
    got = json.loads(res.stdout)
    assert got == {"schema": "nlos-radar-scenario", "version": VERSION, "frames": 4, "n": meta["points"], "rgb": [4, 16, 32, 3]}


# --- reproducible, atomic writes ----------------------------------------------------------------------


def test_same_content_gives_the_same_bytes(tmp_path, simulated):
    meta, arrays = simulated
    write_scenario(tmp_path / "a.npz", meta, arrays)
    # another insertion order of the arrays and of the meta keys
    write_scenario(tmp_path / "b.npz", dict(reversed(list(meta.items()))), dict(reversed(list(arrays.items()))))
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    with zipfile.ZipFile(tmp_path / "a.npz") as zf:
        names = [i.filename for i in zf.infolist()]
        assert names == sorted(names)
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}


def test_different_content_gives_different_bytes(tmp_path):
    meta, arrays = minimal()
    write_scenario(tmp_path / "a.npz", meta, arrays)
    arrays["radar_points"] = arrays["radar_points"] + 1
    write_scenario(tmp_path / "b.npz", meta, arrays)
    assert (tmp_path / "a.npz").read_bytes() != (tmp_path / "b.npz").read_bytes()


def test_a_write_leaves_no_temporary_file(tmp_path, simulated):
    meta, arrays = simulated
    write_scenario(tmp_path / "s.npz", meta, arrays)
    write_scenario(tmp_path / "s.npz", meta, arrays)
    assert sorted(os.listdir(tmp_path)) == ["s.npz"]


def test_a_failed_rename_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    meta, arrays = minimal()
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    before = path.read_bytes()

    def boom(src, dst):
        raise OSError("disk gone")

    monkeypatch.setattr(os, "replace", boom)
    arrays["radar_points"] = arrays["radar_points"] * 2
    with pytest.raises(OSError, match="disk gone"):
        write_scenario(path, meta, arrays)
    assert sorted(os.listdir(tmp_path)) == ["s.npz"]
    assert path.read_bytes() == before


def test_an_existing_file_is_replaced_atomically(tmp_path):
    path = tmp_path / "s.npz"
    meta_a, arrays_a = minimal(counts=(2, 0, 3))
    write_scenario(path, meta_a, arrays_a)
    old = read_scenario(path)  # keeps its file open and reads lazily
    meta_b, arrays_b = minimal(counts=(1, 1, 1, 1))
    write_scenario(path, meta_b, arrays_b)
    with read_scenario(path) as f:
        assert f.n_frames == 4
        np.testing.assert_array_equal(f["radar_offsets"], [0, 1, 2, 3, 4])
    # a reader that had the old file open still reads the old content in full: the new file was
    # renamed into place rather than written over the old one
    try:
        np.testing.assert_array_equal(old["radar_offsets"], [0, 2, 2, 5])
        np.testing.assert_array_equal(old["radar_points"], arrays_a["radar_points"])
    finally:
        old.close()


# --- errors name the file and the field ---------------------------------------------------------


def test_missing_file(tmp_path):
    path = tmp_path / "nope.npz"
    with raises_naming(path, "not found"):
        read_scenario(path)


def test_truncated_file(tmp_path, simulated):
    meta, arrays = simulated
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with raises_naming(path, "truncated"):
        read_scenario(path)


def test_random_bytes(tmp_path):
    path = tmp_path / "s.npz"
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 40_000, dtype=np.uint8).tobytes())
    with raises_naming(path, "corrupt"):
        read_scenario(path)


def _member_data_start(path, member):
    """Offset of a zip member's compressed data (after its local header)."""
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(member)
    raw = path.read_bytes()
    n_name, n_extra = struct.unpack("<HH", raw[info.header_offset + 26 : info.header_offset + 30])
    return info.header_offset + 30 + n_name + n_extra, info.compress_size


def _flip(path, start, n=16):
    data = bytearray(path.read_bytes())
    for k in range(start, start + n):
        data[k] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("where", ["file_middle", "data_head", "data_middle"])
@pytest.mark.parametrize("check", [True, False])
def test_flipped_bytes_are_reported_by_file_and_field(tmp_path, simulated, where, check):
    """Regression: damaged deflate data raised a bare ``zlib.error`` instead of DatasetError."""
    meta, arrays = simulated
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    start, size = _member_data_start(path, "radar_points.npy")
    assert size > 200
    pos = {"file_middle": None, "data_head": start + 2, "data_middle": start + size // 2}[where]
    if pos is None:
        pos = len(path.read_bytes()) // 2
        assert start <= pos < start + size - 16  # the middle of the file is inside radar_points
    _flip(path, pos)
    with raises_naming(path, "radar_points", "corrupt"):
        f = read_scenario(path, check=check)
        try:
            f["radar_points"]
        finally:
            f.close()


def test_corrupt_meta_member(tmp_path, simulated):
    meta, arrays = simulated
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    start, size = _member_data_start(path, "meta.npy")
    _flip(path, start + 2)
    with raises_naming(path):
        read_scenario(path)


def _savez(path, meta, arrays):
    np.savez(path, meta=np.array(json.dumps(meta)), **arrays)


def test_unknown_schema_version(tmp_path):
    meta, arrays = minimal()
    path = tmp_path / "v99.npz"
    _savez(path, {"schema": "nlos-radar-scenario", "version": 99, **meta}, arrays)
    with raises_naming(path, "version", "99"):
        read_scenario(path)


def test_wrong_schema_name(tmp_path):
    meta, arrays = minimal()
    path = tmp_path / "other.npz"
    _savez(path, {"schema": "someone-elses-format", "version": 1, **meta}, arrays)
    with raises_naming(path, "schema", "someone-elses-format"):
        read_scenario(path)


def test_a_crafted_valid_file_reads(tmp_path):
    """The crafting route of the error tests makes a readable file when nothing is wrong."""
    meta, arrays = minimal()
    path = tmp_path / "ok.npz"
    _savez(path, {"schema": "nlos-radar-scenario", "version": VERSION, **meta}, arrays)
    with read_scenario(path) as f:
        assert f.n_frames == 3


def test_a_version_1_file_still_reads_without_the_window_arrays(tmp_path):
    meta, arrays = minimal()
    old = {k: v for k, v in arrays.items() if k not in V2_FRAME and k not in V2_PEDESTRIAN}
    path = tmp_path / "v1.npz"
    _savez(path, {"schema": "nlos-radar-scenario", "version": 1, **meta}, old)
    with read_scenario(path) as f:
        assert f.meta["version"] == 1 and "ped_los" not in f
    # the same arrays are refused as version 2, naming the first missing one
    _savez(path, {"schema": "nlos-radar-scenario", "version": 2, **meta}, old)
    with raises_naming(path, "ped_los", "missing"):
        read_scenario(path)


@pytest.mark.parametrize("name, shape", [("ped_los", (3, 2)), ("ped_t_emerge", (2,))])
def test_window_arrays_of_the_wrong_shape_are_refused(tmp_path, name, shape):
    meta, arrays = minimal()
    arrays[name] = np.zeros(shape, dtype=arrays[name].dtype)
    path = tmp_path / "bad.npz"
    _savez(path, {"schema": "nlos-radar-scenario", "version": VERSION, **meta}, arrays)
    with raises_naming(path, name, "expected"):
        read_scenario(path)


def test_no_meta_member(tmp_path):
    _, arrays = minimal()
    path = tmp_path / "nometa.npz"
    np.savez(path, **arrays)
    with raises_naming(path):
        read_scenario(path)


def test_meta_that_is_not_a_json_object(tmp_path):
    """Regression: a meta member holding a JSON list raised AttributeError."""
    _, arrays = minimal()
    path = tmp_path / "listmeta.npz"
    np.savez(path, meta=np.array(json.dumps([1, 2])), **arrays)
    with raises_naming(path, "meta"):
        read_scenario(path)


def test_a_refused_file_is_closed(tmp_path, monkeypatch):
    """Regression: every refusal after np.load left the zip open until the collector found it (a
    ResourceWarning at some later, unrelated place). The exception is kept alive, and with it the
    reader's frame, so only an explicit close frees the handle."""
    _, arrays = minimal()
    path = tmp_path / "listmeta.npz"
    np.savez(path, meta=np.array(json.dumps([1, 2])), **arrays)
    opened = []
    load = np.load
    monkeypatch.setattr(np, "load", lambda *a, **k: opened.append(load(*a, **k)) or opened[-1])
    with pytest.raises(DatasetError) as refused:
        read_scenario(path)
    assert refused.value is not None and len(opened) == 1
    assert opened[0].fid is None  # NpzFile.close() drops its file


def test_missing_required_field(tmp_path):
    meta, arrays = minimal()
    del arrays["radar_label"]
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    with raises_naming(path, "radar_label", "missing"):
        read_scenario(path)


def test_missing_camera_field_when_the_meta_has_a_camera(tmp_path, simulated):
    meta, arrays = simulated
    arrays = {k: v for k, v in arrays.items() if k != "camera_depth"}
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    with raises_naming(path, "camera_depth", "missing"):
        read_scenario(path)


def test_last_offset_not_the_number_of_points(tmp_path):
    meta, arrays = minimal(counts=(2, 0, 3))
    arrays["radar_offsets"] = np.array([0, 2, 2, 4], dtype=np.int64)
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    with raises_naming(path, "radar_offsets"):
        read_scenario(path)


def test_decreasing_offsets(tmp_path):
    meta, arrays = minimal(counts=(2, 0, 3))
    arrays["radar_offsets"] = np.array([0, 3, 2, 5], dtype=np.int64)
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    with raises_naming(path, "radar_offsets"):
        read_scenario(path)


def test_offsets_of_the_wrong_length(tmp_path):
    meta, arrays = minimal(counts=(2, 0, 3))
    arrays["radar_offsets"] = np.array([0, 2, 5], dtype=np.int64)
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    with raises_naming(path, "radar_offsets"):
        read_scenario(path)


@pytest.mark.parametrize("name", ["ego_pose", "ped_nlos", "radar_pose"])
def test_per_frame_array_with_the_wrong_number_of_rows(tmp_path, name):
    meta, arrays = minimal(counts=(2, 0, 3))
    a = arrays[name]
    arrays[name] = np.concatenate([a, a[:1]])
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    with raises_naming(path, name, "3"):
        read_scenario(path)


def test_time_with_the_wrong_number_of_frames(tmp_path):
    meta, arrays = minimal(counts=(2, 0, 3))
    meta["frames"] = 4
    arrays["radar_offsets"] = np.array([0, 2, 2, 5, 5], dtype=np.int64)
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    with raises_naming(path, "time"):
        read_scenario(path)


def test_per_point_array_with_the_wrong_number_of_rows(tmp_path):
    meta, arrays = minimal(counts=(2, 0, 3))
    arrays["radar_kind"] = arrays["radar_kind"][:-1]
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    with raises_naming(path, "radar_kind", "5"):
        read_scenario(path)


def test_field_of_the_wrong_dtype(tmp_path):
    meta, arrays = minimal()
    arrays["radar_label"] = arrays["radar_label"].astype(np.float32)
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    with raises_naming(path, "radar_label", "dtype"):
        read_scenario(path)


def test_per_frame_field_with_the_wrong_number_of_dims(tmp_path):
    meta, arrays = minimal()
    arrays["odometry"] = np.zeros(3)
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    with raises_naming(path, "odometry"):
        read_scenario(path)


def test_per_frame_field_that_is_a_scalar(tmp_path):
    """Regression: a 0-d per-frame array raised IndexError (``a.shape[0]``) instead of DatasetError."""
    meta, arrays = minimal()
    arrays["ego_pose"] = np.array(0.0)
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    with raises_naming(path, "ego_pose"):
        read_scenario(path)


def test_unknown_field_access_names_the_field(tmp_path):
    meta, arrays = minimal()
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    with read_scenario(path) as f:
        with raises_naming(path, "lidar_points"):
            f["lidar_points"]


# --- manifest ------------------------------------------------------------------------------------


def _entry(index: int, **change) -> dict:
    return {"index": index, "file": f"scenario_{index:05d}.npz", "split": "train", "frames": 4, "points": 10, **change}


def test_manifest_round_trip_sorts_by_index(tmp_path):
    entries = [_entry(2), _entry(0)]
    path = write_manifest(tmp_path, {"seed": 3}, entries)
    assert path == tmp_path / "manifest.json"
    body = read_manifest(tmp_path)
    assert body["seed"] == 3 and body["schema"] == "nlos-radar-dataset" and body["version"] == VERSION
    assert [e["file"] for e in body["scenarios"]] == ["scenario_00000.npz", "scenario_00002.npz"]
    assert sorted(os.listdir(tmp_path)) == ["manifest.json"]


def test_manifest_missing(tmp_path):
    with raises_naming(tmp_path / "manifest.json", "not found"):
        read_manifest(tmp_path)


def test_manifest_invalid_json(tmp_path):
    (tmp_path / "manifest.json").write_text('{"schema": "nlos-radar-dataset", ')
    with raises_naming(tmp_path / "manifest.json", "JSON"):
        read_manifest(tmp_path)


def test_manifest_binary_garbage(tmp_path):
    """Regression: a manifest that is not UTF-8 raised UnicodeDecodeError."""
    (tmp_path / "manifest.json").write_bytes(bytes(range(256)))
    with raises_naming(tmp_path / "manifest.json"):
        read_manifest(tmp_path)


def test_manifest_not_an_object(tmp_path):
    """Regression: a manifest holding a JSON list raised AttributeError."""
    (tmp_path / "manifest.json").write_text("[1, 2]")
    with raises_naming(tmp_path / "manifest.json"):
        read_manifest(tmp_path)


def test_manifest_unknown_schema(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"schema": "other", "version": 1, "scenarios": []}))
    with raises_naming(tmp_path / "manifest.json", "schema", "other"):
        read_manifest(tmp_path)


def test_manifest_unknown_version(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"schema": "nlos-radar-dataset", "version": 99, "scenarios": []}))
    with raises_naming(tmp_path / "manifest.json", "version", "99"):
        read_manifest(tmp_path)


def test_manifest_scenarios_not_a_list(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"schema": "nlos-radar-dataset", "version": 1, "scenarios": {}}))
    with raises_naming(tmp_path / "manifest.json", "scenarios"):
        read_manifest(tmp_path)


def test_a_file_of_another_kind_is_named_as_such_without_numpys_pickle_advice(tmp_path):
    path = tmp_path / "notes.npz"
    path.write_text("hello, this is text")
    with raises_naming(path, "not a scenario file", "another kind of file") as info:
        read_scenario(path)
    assert "pickle" not in str(info.value)


def test_a_fifo_is_refused_before_anything_blocks_on_it(tmp_path):
    import os

    fifo = tmp_path / "scenario_00000.npz"
    os.mkfifo(fifo)
    with raises_naming(fifo, "not a regular file"):
        read_scenario(fifo)
    os.mkfifo(tmp_path / "manifest.json")
    with raises_naming(tmp_path / "manifest.json", "not a regular file"):
        read_manifest(tmp_path)


def test_a_member_that_would_inflate_past_the_limit_is_refused_before_unpacking(tmp_path, simulated, monkeypatch):
    import sim.dataset

    meta, arrays = simulated
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    monkeypatch.setattr(sim.dataset, "MAX_MEMBER_BYTES", 1000)
    with raises_naming(path, "would inflate to", "refused before unpacking"):
        read_scenario(path)


@pytest.mark.parametrize(("entries", "words"), [
    ([_entry(0, file="../elsewhere/scenario_00000.npz")], ("scenarios[0].file'", "the entry's own file")),
    ([_entry(0, file="/tmp/scenario_00000.npz")], ("scenarios[0].file'",)),
    ([_entry(0, file="scenario_00001.npz")], ("scenarios[0].file'", "expected scenario_00000.npz")),
    ([_entry(0), _entry(0)], ("scenarios[1].index'", "listed twice")),
    ([{k: v for k, v in _entry(0).items() if k != "file"}], ("scenarios[0].file'", "expected a string")),
    ([_entry(0, frames=-1)], ("scenarios[0].frames'", "expected an integer >= 0")),
    (["scenario_00000.npz"], ("scenarios[0]'", "expected an object")),
])
def test_a_manifest_entry_outside_its_dataset_or_malformed_is_refused(tmp_path, entries, words):
    write_manifest(tmp_path, {"seed": 3}, [])
    body = json.loads((tmp_path / "manifest.json").read_text())
    body["scenarios"] = entries
    (tmp_path / "manifest.json").write_text(json.dumps(body))
    with raises_naming(tmp_path / "manifest.json", *words):
        read_manifest(tmp_path)


@pytest.mark.parametrize(("name", "value", "words"), [
    ("radar_label", 99, ("field 'radar_label'", "expected class ids 0-5")),
    ("radar_points", np.nan, ("field 'radar_points'", "expected finite values")),
])
def test_an_impossible_label_or_point_is_refused_on_read(tmp_path, simulated, name, value, words):
    meta, arrays = simulated
    arrays = {**arrays, name: arrays[name].copy()}
    arrays[name][0] = value
    path = tmp_path / "s.npz"
    write_scenario(path, meta, arrays)
    with raises_naming(path, *words):
        read_scenario(path)
