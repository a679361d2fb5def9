"""Samples of the synthetic dataset: accumulation, query points, labels, camera rays."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nlos.bev import BevConfig
from nlos.data import DataConfig, FrameDataset, collate
from nlos.datasets import open_dataset
from sim.schema import ConfigError

CFG = DataConfig(bev=BevConfig(resolution=1.0), history=3)


@pytest.fixture(scope="module")
def sequences(tiny_dataset):
    return open_dataset(tiny_dataset)


def test_sample_holds_k_frames_of_points_with_their_age(sequences):
    ds = FrameDataset(sequences, CFG)
    seq = sequences[0]
    k = 5
    s = ds[k]
    n_k = seq.offsets[k + 1] - seq.offsets[k]
    total = seq.offsets[k + 1] - seq.offsets[k - 2]
    assert s.points.shape == (total, 5) and s.n_query == n_k
    age = s.points[:, 4].numpy()
    assert np.all(age[:n_k] == 0)
    assert sorted(set(np.round(age, 6))) == [0.0, 0.1, 0.2]
    # the query rows are the frame's own points, untouched, with their labels
    np.testing.assert_allclose(s.points[:n_k, :4].numpy(), seq.points[seq.frame(k)], rtol=1e-6)
    assert torch.equal(s.labels, torch.from_numpy(seq.labels[seq.frame(k)]))
    # the first frame has no history
    assert ds[0].points.shape[0] == seq.offsets[1]


def test_collate_concatenates_and_indexes(sequences):
    ds = FrameDataset(sequences, CFG)
    items = [ds[2], ds[7]]
    b = collate(items)
    n0, n1 = len(items[0].points), len(items[1].points)
    assert b.points.shape == (n0 + n1, 5) and b.batch.tolist() == [0] * n0 + [1] * n1
    assert b.query.tolist() == list(range(items[0].n_query)) + list(range(n0, n0 + items[1].n_query))
    assert b.image.shape == (2, 3, 32, 64) and b.image.dtype == torch.float32
    assert b.semantic.dtype == torch.int64 and b.surface.shape == (2, *CFG.bev.shape)
    assert b.rays.shape == (2, 4, 8, 3)


def test_camera_rays_point_forward_from_the_camera(sequences):
    ds = FrameDataset(sequences, CFG)
    rays = ds[0].rays.numpy()
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=1e-5)
    # the camera looks forward and slightly down (pitch 5 deg): central rays have x > 0.95
    centre = rays[rays.shape[0] // 2, rays.shape[1] // 2]
    assert centre[0] > 0.95 and centre[2] < 0
    # left columns look left (+y in the radar frame)
    assert rays[2, 0, 1] > 0 > rays[2, -1, 1]


@pytest.mark.parametrize("field, value", [("history", 0), ("history", -1), ("surface_past", -1), ("sigma_perp", 0.0),
                                          ("image_scale", 0.0)])
def test_a_data_configuration_out_of_range_names_its_field(field, value):
    with pytest.raises(ConfigError, match=f"DataConfig: field '{field}'"):
        DataConfig(**{field: value})


def test_the_surface_splat_is_longer_along_the_surface_than_across():
    assert DataConfig(sigma_parallel=0.2, sigma_perp=0.2).sigma_parallel == 0.2
    with pytest.raises(ConfigError, match="sigma_parallel"):
        DataConfig(sigma_parallel=0.1, sigma_perp=0.2)


def test_the_age_of_a_point_is_the_time_since_its_frames_timestamp(sequences):
    """A recording at another frame rate, with jitter, gives the ages its timestamps say."""
    import dataclasses

    seq = sequences[0]
    rng = np.random.default_rng(3)
    time = np.cumsum(rng.uniform(0.03, 0.09, seq.n_frames))  # a 15-30 Hz radar with jitter
    s = FrameDataset([dataclasses.replace(seq, time=time)], CFG)[5]
    frames = np.repeat([5, 4, 3], np.diff(seq.offsets[[5, 6]]).tolist() + np.diff(seq.offsets[[4, 5]]).tolist()
                       + np.diff(seq.offsets[[3, 4]]).tolist())
    np.testing.assert_allclose(s.points[:, 4].numpy(), time[5] - time[frames], atol=1e-6)


def test_lift_rays_are_cast_through_the_camera_encoders_cells(sequences):
    from nlos.models import CAMERA_STRIDE

    seq = sequences[0]
    rays = FrameDataset([seq], CFG)[0].rays
    camera = seq.camera_config()
    assert tuple(rays.shape[:2]) == (camera.height // CAMERA_STRIDE, camera.width // CAMERA_STRIDE)


def test_runs_saved_with_the_retired_data_fields_still_load_and_other_values_are_refused():
    from nlos.checkpoint import RunError
    from nlos.train import TrainConfig, saved_config
    from sim.schema import to_dict

    old = to_dict(TrainConfig())
    old["data"] |= {"camera_stride": 8, "frame_period": 0.1}
    assert saved_config(old, "old/config.json") == TrainConfig()
    old["data"]["frame_period"] = 0.2
    with pytest.raises(RunError, match=r"old/config.json: a retired field with another value: data.frame_period = 0.2"):
        saved_config(old, "old/config.json")


def test_accumulate_moves_past_frames_into_the_newest_and_drops_unknown_poses():
    from nlos.data import accumulate

    newest = np.array([[2.0, 0.0, 1.0, 5.0]])
    older = np.array([[1.0, 0.0, -1.0, 3.0], [0.0, 1.0, 0.0, 0.0]])
    lost = np.array([[9.0, 9.0, 0.0, 0.0]])
    # the radar moved 1 m forward and turned left by 90 deg: a point 1 m ahead of the old pose is
    # at the new pose's origin; one 1 m to the old pose's left, at world (0, 1), is 1 m ahead of
    # the new pose (which faces +y) and 1 m to its left
    poses = np.array([[1.0, 0.0, np.pi / 2], [0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]])
    pts, kept = accumulate([newest, older, lost], poses, 0)
    assert kept.tolist() == [True, True, False]
    np.testing.assert_allclose(pts[:, :2], [[2.0, 0.0], [0.0, 0.0], [1.0, 1.0]], atol=1e-12)
    np.testing.assert_array_equal(pts[:, 2:], [[1.0, 5.0], [-1.0, 3.0], [0.0, 0.0]])  # Doppler and RCS ride along
    # a target of unknown pose keeps only its own points
    pts, kept = accumulate([lost, older], poses[[2, 1]], 0)
    assert kept.tolist() == [True, False] and np.array_equal(pts, lost)
