"""Dataset generation: determinism across workers, Ray and subsets, resuming, and the file contents."""

from __future__ import annotations

import dataclasses
import logging
import math
import shutil
import struct
import sys

import numpy as np
import pytest

from sim.camera import CameraConfig
from sim.dataset import DatasetError, read_manifest, read_scenario
from sim.generate import ClusterError, GenerationConfig, GenerationInterrupted, RayCluster, generate
from sim.lidar import LidarConfig
from sim.plan import EgoCycle, PlannedScenario, split_plan
from sim.sampler import SamplerConfig

TINY = GenerationConfig(sampler=SamplerConfig(duration=0.4), camera=CameraConfig(width=32, height=16))
NAMES = ["scenario_00000.npz", "scenario_00001.npz", "scenario_00002.npz"]


def _bytes(d):
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


@pytest.fixture(scope="module")
def scenes(b1, b2):
    return {"B1": b1.spec, "B2": b2.spec}


@pytest.fixture(scope="module")
def full(tmp_path_factory, scenes):
    """``split_plan(3)``, seed 5, one worker: (directory, summary, bytes of every file)."""
    out = tmp_path_factory.mktemp("full")
    summary = generate(out, scenes, split_plan(3), TINY, seed=5, workers=1)
    return out, summary, _bytes(out)


def test_full_run_writes_the_plan(full):
    out, summary, files = full
    assert sorted(files) == sorted(NAMES + ["manifest.json"])
    assert (summary.scenarios, summary.generated, summary.skipped) == (3, 3, 0)
    assert summary.frames == summary.generated_frames == 3 * 4
    man = read_manifest(out)
    assert [e["file"] for e in man["scenarios"]] == NAMES
    assert summary.points == sum(e["points"] for e in man["scenarios"]) > 0
    assert man["seed"] == 5


def test_same_files_with_two_workers(tmp_path, scenes, full):
    _, _, files = full
    generate(tmp_path, scenes, split_plan(3), TINY, seed=5, workers=2)
    assert _bytes(tmp_path) == files


@pytest.fixture(scope="module")
def on_ray():
    """A local Ray instance of two CPUs (the test extra installs Ray), which generations with
    ``RayCluster()`` use as it is."""
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level=logging.WARNING)
    yield RayCluster()
    ray.shutdown()


def test_ray_writes_the_files_of_a_local_run(tmp_path, scenes, full, on_ray):
    _, _, files = full
    summary = generate(tmp_path, scenes, split_plan(3), TINY, seed=5, ray=on_ray)
    assert (summary.generated, summary.skipped, summary.frames) == (3, 0, 12)
    assert _bytes(tmp_path) == files


def _interrupt_after_one(entries, total, desc):
    for entry in entries:
        yield entry
        raise KeyboardInterrupt


def test_ray_completes_an_interrupted_local_run_into_the_full_one(tmp_path, scenes, full, on_ray):
    _, _, files = full
    with pytest.raises(GenerationInterrupted, match="1 of 3 scenarios complete"):
        generate(tmp_path, scenes, split_plan(3), TINY, seed=5, progress=_interrupt_after_one)
    assert read_manifest(tmp_path, require_complete=False)["complete"] is False
    summary = generate(tmp_path, scenes, split_plan(3), TINY, seed=5, ray=on_ray)
    assert (summary.generated, summary.skipped) == (2, 1)
    assert _bytes(tmp_path) == files


@pytest.mark.parametrize(("backend", "error"), [("processes", FileNotFoundError), ("ray", ClusterError)])
def test_a_failed_job_raises_its_own_error(tmp_path, scenes, on_ray, backend, error):
    """A worker's error reaches the caller as itself (not wrapped by the pool or by Ray); a Ray
    node that does not see the output directory says so."""
    from sim.executors import _Processes, _RayTasks
    from sim.generate import _Job

    runner = _Processes(2) if backend == "processes" else _RayTasks(on_ray, 2)
    try:
        runner.submit(_Job(split_plan(1)[0], scenes, TINY, 5, tmp_path / "not_there"))
        with pytest.raises(error, match="not_there"):
            runner.next_done()
    finally:
        runner.close(failed=True)


def test_ray_without_the_extra_is_one_clear_error_before_anything_is_written(tmp_path, scenes, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # what a missing package looks like to `import ray`
    with pytest.raises(ClusterError, match=r"pip install 'nlos-radar\[ray\]'"):
        generate(tmp_path / "new", scenes, split_plan(1), TINY, seed=5, ray=RayCluster())
    assert not (tmp_path / "new").exists()


def test_a_scenario_does_not_depend_on_what_else_is_generated(tmp_path, scenes, full):
    _, _, files = full
    alone = [p for p in split_plan(4) if p.index == 2]
    # the same plan entry as in the full run (index, ego and split)
    assert alone == [p for p in split_plan(3) if p.index == 2] == [PlannedScenario(2, "dynamic", "train")]
    summary = generate(tmp_path, scenes, alone, TINY, seed=5)
    assert summary.generated == 1
    assert (tmp_path / "scenario_00002.npz").read_bytes() == files["scenario_00002.npz"]
    assert not (tmp_path / "scenario_00000.npz").exists()


def test_resume_regenerates_only_the_missing_and_damaged(tmp_path, scenes, full):
    src, _, files = full
    out = tmp_path / "d"
    shutil.copytree(src, out)
    (out / NAMES[0]).unlink()
    data = files[NAMES[1]]
    (out / NAMES[1]).write_bytes(data[: len(data) // 2])
    summary = generate(out, scenes, split_plan(3), TINY, seed=5)
    assert (summary.generated, summary.skipped, summary.scenarios) == (2, 1, 3)
    assert summary.frames == 12 and summary.generated_frames == 8
    assert _bytes(out) == files


def test_resume_of_a_complete_run_generates_nothing(tmp_path, scenes, full):
    src, _, files = full
    out = tmp_path / "d"
    shutil.copytree(src, out)
    summary = generate(out, scenes, split_plan(3), TINY, seed=5)
    assert (summary.generated, summary.skipped, summary.generated_frames) == (0, 3, 0)
    assert _bytes(out) == files


def test_resume_regenerates_a_file_with_flipped_bytes(tmp_path, scenes, full):
    """Regression: a damaged deflate stream raised ``zlib.error`` out of the resume check."""
    src, _, files = full
    out = tmp_path / "d"
    shutil.copytree(src, out)
    data = bytearray(files[NAMES[2]])
    # the start of the first member's compressed data (camera_depth.npy) is right after its header
    n_name, n_extra = struct.unpack("<HH", bytes(data[26:30]))
    for k in range(30 + n_name + n_extra + 2, 30 + n_name + n_extra + 18):
        data[k] ^= 0xFF
    (out / NAMES[2]).write_bytes(bytes(data))
    summary = generate(out, scenes, split_plan(3), TINY, seed=5)
    assert (summary.generated, summary.skipped) == (1, 2)
    assert _bytes(out) == files


def _hashes(d):
    import hashlib

    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.iterdir())}


def test_a_changed_configuration_is_refused_and_forced_regenerates_everything(tmp_path, scenes, full):
    src, _, files = full
    out = tmp_path / "d"
    shutil.copytree(src, out)
    changed = dataclasses.replace(TINY, camera_enabled=False)
    with pytest.raises(DatasetError, match="config_hash.*--force"):
        generate(out, scenes, split_plan(3), changed, seed=5)
    assert _bytes(out) == files
    summary = generate(out, scenes, split_plan(3), changed, seed=5, force=True)
    assert (summary.generated, summary.skipped) == (3, 0)
    new = _bytes(out)
    for name in NAMES:
        assert new[name] != files[name]
        with read_scenario(out / name) as f:
            assert f.meta["camera"] is None and "camera_rgb" not in f
    assert read_manifest(out)["config_hash"] != read_manifest(src)["config_hash"]


def test_another_seed_is_refused_and_forced_gives_other_files(tmp_path, scenes, full):
    src, _, files = full
    out = tmp_path / "d"
    shutil.copytree(src, out)
    with pytest.raises(DatasetError, match="seed 5 \\(this run: 7\\)"):
        generate(out, scenes, split_plan(3), TINY, seed=7)
    assert _bytes(out) == files
    summary = generate(out, scenes, split_plan(3), TINY, seed=7, force=True)
    assert (summary.generated, summary.skipped) == (3, 0)
    other = _bytes(out)
    assert sorted(other) == sorted(files)
    for name in files:
        assert other[name] != files[name], name


def test_a_grown_plan_equals_a_fresh_run_of_it(tmp_path, scenes, full):
    _, _, files = full
    out = tmp_path / "d"
    first = generate(out, scenes, split_plan(1), TINY, seed=5)
    assert first.generated == 1
    before = (out / NAMES[0]).read_bytes()
    summary = generate(out, scenes, split_plan(3), TINY, seed=5)
    assert (summary.generated, summary.skipped) == (2, 1)
    assert (out / NAMES[0]).read_bytes() == before
    assert _bytes(out) == files


def test_an_ego_cycle_grows_like_the_papers_plan(tmp_path, scenes):
    plan = EgoCycle(3, ("static", "dynamic"))
    assert [(p.index, p.ego, p.split) for p in plan] == [(0, "static", "eval"), (1, "dynamic", "eval"), (2, "static", "eval")]
    assert list(EgoCycle(5, ("dynamic",)))[:2] == list(EgoCycle(2, ("dynamic",)))
    out = tmp_path / "d"
    generate(out, scenes, EgoCycle(1, ("static", "dynamic")), TINY, seed=5)
    before = (out / NAMES[0]).read_bytes()
    summary = generate(out, scenes, EgoCycle(2, ("static", "dynamic")), TINY, seed=5)
    assert (summary.generated, summary.skipped) == (1, 1)
    assert (out / NAMES[0]).read_bytes() == before
    with pytest.raises(DatasetError, match="refusing to write"):  # another cycle is another plan
        generate(out, scenes, EgoCycle(3, ("dynamic",)), TINY, seed=5)
    with pytest.raises(ValueError, match="egos"):
        EgoCycle(2, ("parked",))


def test_a_smaller_plan_is_refused(tmp_path, scenes, full):
    src, _, files = full
    out = tmp_path / "d"
    shutil.copytree(src, out)
    with pytest.raises(DatasetError, match="plan of 3 scenarios.*orphaned"):
        generate(out, scenes, split_plan(2), TINY, seed=5)
    assert _bytes(out) == files


@pytest.mark.parametrize("stray", [
    {"manifest.json": b'{"schema": "somebody-else"}'},
    {"scenario_00000.npz": b"not ours"},
    {"notes.txt": b"keep me"},
])
def test_a_directory_the_dataset_does_not_own_is_refused(tmp_path, scenes, stray):
    for name, data in stray.items():
        (tmp_path / name).write_bytes(data)
    before = _hashes(tmp_path)
    with pytest.raises(DatasetError, match="refusing to write.*--force"):
        generate(tmp_path, scenes, split_plan(1), TINY, seed=5)
    assert _hashes(tmp_path) == before


def test_force_keeps_files_that_are_not_the_datasets(tmp_path, scenes):
    (tmp_path / "notes.txt").write_text("keep me")
    (tmp_path / "scenario_00007.npz").write_bytes(b"stale")
    generate(tmp_path, scenes, split_plan(1), TINY, seed=5, force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["manifest.json", "notes.txt", "scenario_00000.npz"]


def test_unknown_files_beside_a_dataset_are_refused(tmp_path, scenes, full):
    src, _, _ = full
    out = tmp_path / "d"
    shutil.copytree(src, out)
    (out / "scenario_00009.npz").write_bytes(b"orphan")
    with pytest.raises(DatasetError, match="does not know.*scenario_00009"):
        generate(out, scenes, split_plan(3), TINY, seed=5)


def test_a_second_writer_is_refused_and_a_stale_lock_taken_over(tmp_path, scenes):
    import json
    import os
    import socket
    import subprocess
    import sys

    from sim.ownership import LOCK

    lock = tmp_path / LOCK
    lock.write_text(json.dumps({"pid": os.getppid(), "host": socket.gethostname()}))
    with pytest.raises(DatasetError, match=f"another generation \\(pid {os.getppid()}"):
        generate(tmp_path, scenes, split_plan(1), TINY, seed=5)
    assert sorted(p.name for p in tmp_path.iterdir()) == [LOCK]
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True).stdout
    lock.write_text(json.dumps({"pid": int(gone), "host": socket.gethostname()}))
    generate(tmp_path, scenes, split_plan(1), TINY, seed=5)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["manifest.json", "scenario_00000.npz"]


def test_an_incomplete_dataset_is_not_read(tmp_path, scenes, full):
    import json

    src, _, _ = full
    out = tmp_path / "d"
    shutil.copytree(src, out)
    body = json.loads((out / "manifest.json").read_text())
    (out / "manifest.json").write_text(json.dumps({**body, "complete": False, "scenarios": body["scenarios"][:2]}))
    with pytest.raises(DatasetError, match="incomplete \\(2 of 3 scenarios\\)"):
        read_manifest(out)
    assert generate(out, scenes, split_plan(3), TINY, seed=5).generated == 0
    assert read_manifest(out)["complete"] is True


def test_check_dataset_names_what_differs(full, scenes):
    from sim.generate import check_dataset

    out, _, _ = full
    check_dataset(out, scenes, split_plan(3), TINY, 5)
    with pytest.raises(DatasetError, match="seed 5 \\(needed: 0\\)"):
        check_dataset(out, scenes, split_plan(3), TINY, 0)
    with pytest.raises(DatasetError, match="3 scenarios \\(needed: 4\\)"):
        check_dataset(out, scenes, split_plan(4), TINY, 5)


# --- contents ------------------------------------------------------------------------------------


def test_meta_follows_the_plan_and_the_arrays(full, b1, b2):
    out, _, _ = full
    plan = split_plan(3)
    entries = read_manifest(out)["scenarios"]
    for p, entry in zip(plan, entries):
        with read_scenario(out / entry["file"]) as f:
            m = f.meta
            assert (m["index"], m["split"], m["ego"]) == (p.index, p.split, p.ego)
            assert (entry["index"], entry["split"], entry["ego"]) == (p.index, p.split, p.ego)
            assert m["layout"] in {"B1", "B2"} and entry["layout"] == m["layout"]
            assert m["frames"] == len(f["time"]) == 4 == entry["frames"]
            np.testing.assert_allclose(f["time"], [0.0, 0.1, 0.2, 0.3])
            assert m["points"] == len(f["radar_points"]) == len(f["radar_label"]) == entry["points"]
            assert f["radar_points"].shape[1] == len(m["radar_points_columns"]) == 5
            assert f["camera_rgb"].shape == (4, 16, 32, 3) and f["camera_rgb"].dtype == np.uint8
            assert f["camera_semantic"].shape == (4, 16, 32)
            assert f["camera_depth"].shape == (4, 16, 32) and f["camera_depth"].dtype == np.uint16
            assert f["camera_extrinsics"].shape == (4, 4, 4) and f["camera_intrinsics"].shape == (3, 3)
            n_ped = len(m["pedestrian_kinds"])
            assert f["ped_position"].shape == (4, n_ped, 2) and f["ped_nlos"].shape == (4, n_ped)
            if p.ego == "static":
                assert np.ptp(f["ego_pose"], axis=0).max() == 0.0
            else:
                assert np.linalg.norm(f["ego_pose"][-1, :2] - f["ego_pose"][0, :2]) > 0.9 * 0.3 * 5 / 3.6  # at least 5 km/h for 0.3 s
            assert m["scenario"]["duration"] == 0.4


def test_objects_list_the_scene_objects_then_the_pedestrians(full, b1, b2):
    out, _, _ = full
    for name in NAMES:
        with read_scenario(out / name) as f:
            m = f.meta
            base = b1 if m["layout"] == "B1" else b2
            n_obj, n_ped = len(base.objects), len(m["pedestrian_kinds"])
            assert [o["name"] for o in m["objects"][:n_obj]] == [o.name for o in base.objects]
            assert m["objects"][n_obj:] == [{"name": f"pedestrian_{i}", "kind": "pedestrian"} for i in range(n_ped)]
            chain = f["radar_chain_object"]
            assert chain.min() >= -1 and chain.max() < len(m["objects"])
            # every point scattered by pedestrian i names pedestrian i's object in its chain
            inst = f["radar_instance"]
            for row, i in zip(chain[inst >= 0], inst[inst >= 0]):
                assert f"pedestrian_{i}" in [m["objects"][j]["name"] for j in row if j >= 0]
            # reflectors belong to walls
            assert {m["objects"][j]["kind"] for j in f["reflector_object"]} == {"wall"}


def test_road_depth_matches_the_camera_geometry(full):
    """Depth (uint16 mm along the ray) of road pixels against a flat ground seen from the mount."""
    out, _, _ = full
    cam = CameraConfig(width=32, height=16)
    x, y, z, yaw, pitch = cam.mount
    f_px = (cam.width / 2) / math.tan(math.radians(cam.hfov_deg) / 2)
    cx, cy = (cam.width - 1) / 2, (cam.height - 1) / 2
    p = math.radians(pitch)
    checked = 0
    for name in NAMES:
        with read_scenario(out / name) as f:
            assert f.meta["camera"]["depth_scale"] == 1000.0
            sem, depth = f["camera_semantic"], f["camera_depth"]
            for k in range(f.n_frames):
                i, j = np.nonzero(sem[k] == 1)  # road
                xo, yo = (j - cx) / f_px, (i - cy) / f_px
                # optical ray (xo, yo, 1) = forward - xo * left - yo * up, pitched down by p
                down = math.sin(p) + yo * math.cos(p)
                expected = z * np.sqrt(1 + xo**2 + yo**2) / down
                np.testing.assert_allclose(depth[k][i, j] / 1000.0, expected, atol=0.0006)
                checked += len(i)
                # the sky has depth 0
                assert np.all(depth[k][sem[k] == 0] == 0)
    assert checked > 100


def test_lidar_every_second_frame(tmp_path, scenes):
    cfg = dataclasses.replace(
        TINY, camera_enabled=False, lidar_every=2,
        lidar=LidarConfig(channels=4, min_deg=-10.0, max_deg=5.0, azimuth_step_deg=5.0),
    )
    generate(tmp_path, scenes, [PlannedScenario(0, "dynamic", "train")], cfg, seed=3)
    with read_scenario(tmp_path / "scenario_00000.npz") as f:
        np.testing.assert_array_equal(f["lidar_frame"], [0, 2])
        off = f["lidar_offsets"]
        assert len(off) == 3 and off[0] == 0 and np.all(np.diff(off) > 0)
        assert off[-1] == len(f["lidar_points"]) == len(f["lidar_semantic"])
        assert f["lidar_extrinsics"].shape == (2, 4, 4)
        assert f.meta["lidar"]["channels"] == 4
        # lidar origin = ego pose of that frame plus the mount
        mx, my, mz, _ = cfg.lidar.mount
        for m, k in enumerate([0, 2]):
            ex, ey, eyaw = f["ego_pose"][k]
            expected = [ex + math.cos(eyaw) * mx - math.sin(eyaw) * my, ey + math.sin(eyaw) * mx + math.cos(eyaw) * my, mz]
            np.testing.assert_allclose(f["lidar_extrinsics"][m][:3, 3], expected, atol=1e-9)
        # at most one return per beam: 4 rings x 72 azimuths
        assert np.all(np.diff(off) <= 4 * 72)


def test_a_dataset_that_would_not_fit_is_refused_before_anything_is_written(tmp_path, scenes, monkeypatch):
    import shutil as shutil_module
    from collections import namedtuple

    from sim.generate import estimate_bytes

    need = estimate_bytes(TINY, 2)
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil_module, "disk_usage", lambda path: usage(10 * need, 10 * need - need // 2, need // 2))
    out = tmp_path / "d"
    with pytest.raises(DatasetError, match=r"still to generate need about .* GB, and it has .* GB free; generate fewer"):
        generate(out, scenes, split_plan(2), TINY, seed=5)
    assert not out.exists()
    assert generate(out, scenes, split_plan(2), TINY, seed=5, force=True).generated == 2


def test_the_size_estimate_scales_with_the_scenarios_and_the_camera():
    import dataclasses

    from sim.camera import CameraConfig
    from sim.generate import estimate_bytes

    assert estimate_bytes(TINY, 20) == pytest.approx(10 * estimate_bytes(TINY, 2), abs=10)  # whole bytes
    bigger = dataclasses.replace(TINY, camera=CameraConfig(width=640, height=320), camera_enabled=True)
    smaller = dataclasses.replace(bigger, camera_enabled=False)
    assert estimate_bytes(bigger, 1) > estimate_bytes(smaller, 1) > 0
