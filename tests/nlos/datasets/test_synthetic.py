"""The synthetic reader: lidar scans in the radar frame, specs routed to the right reader."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nlos.autolabel import segment_distance
from nlos.datasets import open_dataset, parse_spec
from sim.dataset import DatasetError
from sim.geometry import to_local


@pytest.fixture(scope="module")
def lidar_dataset(tmp_path_factory, b1):
    from sim.generate import GenerationConfig, generate
    from sim.lidar import LidarConfig
    from sim.plan import split_plan
    from sim.sampler import SamplerConfig

    out = tmp_path_factory.mktemp("lidar_dataset")
    cfg = dataclasses.replace(GenerationConfig(), sampler=SamplerConfig(duration=0.5), camera_enabled=False, lidar_every=2,
                              lidar=LidarConfig(channels=4, azimuth_step_deg=2.0))
    generate(out, {"B1": b1.spec}, split_plan(1), cfg, seed=5, workers=1)
    return out


def test_lidar_wall_hits_lie_on_the_reflectors_in_the_radar_frame(lidar_dataset):
    from sim.dataset import read_manifest, read_scenario

    (seq,) = open_dataset(lidar_dataset)
    entry = read_manifest(lidar_dataset)["scenarios"][0]
    with read_scenario(lidar_dataset / entry["file"]) as f:
        semantic, scans = f["lidar_semantic"], f["lidar_frame"]
    counts = np.diff(seq.lidar_offsets)
    assert counts[scans].sum() == len(seq.lidar_points) and np.all(counts[1::2] == 0) and np.all(counts[scans] > 0)
    pose = seq.radar_pose
    wall = semantic == 3
    for j, k in enumerate(scans):
        rows = slice(seq.lidar_offsets[k], seq.lidar_offsets[k + 1])
        walls = np.hstack([to_local(seq.reflectors[:, :2], pose[k, :2], pose[k, 3]),
                           to_local(seq.reflectors[:, 2:], pose[k, :2], pose[k, 3])])
        hits = seq.lidar_points[rows][wall[rows]]
        # within the range noise (and facet rounding) of some reflector
        assert np.percentile(segment_distance(hits[:, :2], walls).min(axis=1), 95) < 0.1
        ground = seq.lidar_points[rows][semantic[rows] == 1]
        assert np.allclose(ground[:, 2], -seq.radar_mount.z, atol=0.1)


def test_specs_route_by_kind(tmp_path, lidar_dataset):
    assert parse_spec(lidar_dataset) == ("synthetic", lidar_dataset)
    assert parse_spec(f"synthetic:{lidar_dataset}") == ("synthetic", lidar_dataset)
    assert parse_spec("ghost:/data/x.h5")[0] == "ghost"
    with pytest.raises(DatasetError, match="unknown dataset kind 'nuscenes'"):
        parse_spec("nuscenes:/data")
    with pytest.raises(DatasetError, match="in splits eval"):
        open_dataset(lidar_dataset, ("eval",))


def test_files_reads_only_the_named_scenarios_in_manifest_order(tiny_dataset):
    from nlos.datasets.synthetic import read_synthetic

    every = read_synthetic(tiny_dataset)
    names = [s.name for s in every]
    some = read_synthetic(tiny_dataset, files={names[2], names[0]})
    assert [s.name for s in some] == [names[0], names[2]]
    assert np.array_equal(some[1].points, every[2].points)
    assert read_synthetic(tiny_dataset, files=set()) == []
    with pytest.raises(DatasetError, match="scenario_99999.npz"):
        read_synthetic(tiny_dataset, files={"scenario_99999.npz"})


def test_a_scenario_file_of_another_dataset_swapped_in_is_refused(tmp_path, b1):
    """Two datasets of one plan and configuration but other seeds: a file moved from one into the
    other is the right name and shape, but not the scenario its manifest lists."""
    import shutil

    from sim.generate import GenerationConfig, generate
    from sim.plan import split_plan
    from sim.sampler import SamplerConfig

    cfg = dataclasses.replace(GenerationConfig(), sampler=SamplerConfig(duration=0.3), camera_enabled=False)
    mine, theirs = tmp_path / "mine", tmp_path / "theirs"
    generate(mine, {"B1": b1.spec}, split_plan(1), cfg, seed=5)
    generate(theirs, {"B1": b1.spec}, split_plan(1), cfg, seed=6)
    assert len(open_dataset(mine)) == 1
    shutil.copy(theirs / "scenario_00000.npz", mine / "scenario_00000.npz")
    with pytest.raises(DatasetError, match=r"scenario_00000.npz: field 'seed' is 6 in the file and 5 in the manifest"):
        open_dataset(mine)


@pytest.mark.parametrize(("change", "field"), [
    (lambda meta: meta.pop("radar"), "meta.radar"),
    (lambda meta: meta.update(frame_rate_hz="ten"), "meta.frame_rate_hz"),
    (lambda meta: meta["radar"].update(mount=[3.6, 0.0]), "meta.radar.mount"),
    (lambda meta: meta["radar"].pop("fov_deg"), "meta.radar.fov_deg"),
])
def test_a_scenario_file_with_a_missing_or_mistyped_meta_field_is_refused(tmp_path, b1, change, field):
    from sim.dataset import read_scenario, write_scenario
    from sim.generate import GenerationConfig, generate
    from sim.plan import split_plan
    from sim.sampler import SamplerConfig

    cfg = dataclasses.replace(GenerationConfig(), sampler=SamplerConfig(duration=0.2), camera_enabled=False)
    generate(tmp_path, {"B1": b1.spec}, split_plan(1), cfg, seed=5)
    path = tmp_path / "scenario_00000.npz"
    with read_scenario(path) as f:
        meta, arrays = dict(f.meta), {k: f[k] for k in f.fields}
    change(meta)
    write_scenario(path, meta, arrays)
    with pytest.raises(DatasetError, match=f"field '{field}'"):
        open_dataset(tmp_path)
