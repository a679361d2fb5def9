"""The Embree lidar (`sim.lidar`) against hand-worked geometry.

Conventions (module docstring): lidar frame x forward, y left, z up; ring i at elevation
``min + i (max - min) / (channels - 1)``; azimuth positive to the left. The test wall is a 0.3 m
thick box around the line x = 10 (face at x = 9.85), 12 m high and 60 m long.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.actors import Pedestrian, PedestrianSpec, body_mesh
from sim.labels import Semantic
from sim.lidar import Lidar, LidarConfig
from sim.scene import SceneSpec, WallSpec
from sim.meshing import build_scene
from sim.schema import ConfigError, from_dict

FACE_X = 9.85
H = 1.5  # lidar height in the wall tests


@pytest.fixture(scope="module")
def wall():
    spec = WallSpec(name="w", start=(10.0, -30.0), end=(10.0, 30.0), thickness=0.3, height=12.0)
    return build_scene(SceneSpec(name="wall", walls=(spec,), ground_margin=20.0))


def angles(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Range, azimuth and elevation of lidar-frame points (n, 3)."""
    p = points.astype(np.float64)
    r = np.linalg.norm(p, axis=1)
    return r, np.arctan2(p[:, 1], p[:, 0]), np.arcsin(p[:, 2] / r)


def test_config_validation():
    assert from_dict(LidarConfig, {}, source="t") == LidarConfig()
    with pytest.raises(ConfigError, match="max_deg"):
        from_dict(LidarConfig, {"min_deg": 10.0, "max_deg": -10.0}, source="t")
    with pytest.raises(ConfigError, match="dropout"):
        from_dict(LidarConfig, {"dropout": 1.5}, source="t")


def test_ranges_to_wall_exact_without_noise(wall):
    cfg = LidarConfig(
        channels=16, min_deg=-10.0, max_deg=10.0, azimuth_step_deg=1.0, range_noise_sd=0.0, mount=(0.0, 0.0, H, 0.0)
    )
    scan = Lidar(wall, cfg).scan(np.zeros(3), None, np.random.default_rng(0))
    r, az, el = angles(scan.points)
    on_wall = scan.semantic == Semantic.WALL
    # every wall return lies on the face; its range is 9.85 / (cos el cos az)
    np.testing.assert_allclose(scan.points[on_wall, 0], FACE_X, atol=1e-4)
    np.testing.assert_allclose(r[on_wall], FACE_X / (np.cos(el[on_wall]) * np.cos(az[on_wall])), rtol=1e-5)
    # straight ahead, the horizontal-ish rings see the wall; the lowest ring (-10 deg) meets the
    # ground first, 1.5 / tan(10 deg) = 8.5 m ahead
    ahead = np.abs(az) < 1e-6
    assert np.all(on_wall[ahead & (el > math.radians(-5))])
    low = ahead & (scan.ring == 0)
    assert low.sum() == 1 and scan.semantic[low][0] == Semantic.ROAD
    assert r[low][0] == pytest.approx(H / math.sin(math.radians(10)), rel=1e-5)
    # the half turn looking away from the wall only sees the ground (downward rings)
    away = np.abs(az) > math.radians(95)
    assert np.all(scan.semantic[away] == Semantic.ROAD) and np.all(el[away] < 0)
    np.testing.assert_allclose(scan.points[away, 2], -H, atol=1e-4)


def test_range_noise_statistics(wall):
    cfg = LidarConfig(range_noise_sd=0.02, mount=(0.0, 0.0, H, 0.0))
    scan = Lidar(wall, cfg).scan(np.zeros(3), None, np.random.default_rng(1))
    r, az, el = angles(scan.points)
    on_wall = scan.semantic == Semantic.WALL
    # noise moves points along their beams only, so the true range follows from their angles
    err = r[on_wall] - FACE_X / (np.cos(el[on_wall]) * np.cos(az[on_wall]))
    assert on_wall.sum() > 5000
    assert abs(err.mean()) < 0.002
    assert err.std() == pytest.approx(0.02, rel=0.05)


def test_rings_and_elevations(b1):
    scan = Lidar(b1, LidarConfig()).scan(np.array([-9.0, -1.375, 0.0]), None, np.random.default_rng(0))
    assert scan.ring.dtype == np.int16
    np.testing.assert_array_equal(np.unique(scan.ring), np.arange(32))
    _, _, el = angles(scan.points)
    expected = np.radians(-15.0 + scan.ring * 30.0 / 31.0)  # by hand: 32 rings over 30 deg
    np.testing.assert_allclose(el, expected, atol=2e-6)
    # azimuths step by 0.4 deg from -180: 900 beams per ring, none repeated at +180
    _, az, _ = angles(scan.points)
    k = (np.degrees(az) + 180.0) / 0.4
    np.testing.assert_allclose(k, np.round(k), atol=1e-3)
    assert np.max(np.bincount(scan.ring)) <= 900
    for name in ("points", "world"):
        assert getattr(scan, name).dtype == np.float32 and getattr(scan, name).shape == (len(scan), 3)


def test_no_returns_beyond_max_range(wall, b1):
    cfg = LidarConfig(max_range=8.0, range_noise_sd=0.05, mount=(0.0, 0.0, H, 0.0))
    scan = Lidar(wall, cfg).scan(np.zeros(3), None, np.random.default_rng(2))
    r, _, el = angles(scan.points)
    assert len(scan) > 0 and r.max() <= 8.0
    # the wall is 9.85 m away: not one wall return; the ground is seen out to 8 m only
    assert not np.any(scan.semantic == Semantic.WALL)
    assert np.all(H / np.sin(-el) <= 8.0 + 0.3)
    scan = Lidar(b1, LidarConfig()).scan(np.array([-9.0, -1.375, 0.0]), None, np.random.default_rng(2))
    assert np.linalg.norm(scan.points, axis=1).max() <= 100.0


def test_mount_and_world_frame(wall):
    # lidar yawed 90 deg left, 0.5 m left of the ego origin, with the ego at (1, 2) yawed 0:
    # the wall ahead of the ego lies to the lidar's right (-y) at 9.85 - 1 = 8.85 m
    cfg = LidarConfig(
        channels=1, min_deg=0.0, max_deg=0.0, azimuth_step_deg=1.0, range_noise_sd=0.0, mount=(0.0, 0.5, H, 90.0)
    )
    scan = Lidar(wall, cfg).scan(np.array([1.0, 2.0, 0.0]), None, np.random.default_rng(0))
    np.testing.assert_allclose(scan.points[:, 2], 0.0, atol=1e-5)  # a single horizontal plane
    right = np.isclose(np.degrees(np.arctan2(scan.points[:, 1], scan.points[:, 0])), -90.0, atol=1e-4)
    assert right.sum() == 1
    np.testing.assert_allclose(scan.points[right][0], [0.0, -(FACE_X - 1.0), 0.0], atol=1e-4)
    # world = R(90 deg) lidar + (1, 2.5, 1.5)
    p = scan.points.astype(float)
    np.testing.assert_allclose(scan.world, np.column_stack([1.0 - p[:, 1], 2.5 + p[:, 0], H + p[:, 2]]), atol=1e-4)
    np.testing.assert_allclose(scan.world[scan.semantic == Semantic.WALL, 0], FACE_X, atol=1e-4)


def test_pedestrian_labels(b1):
    state = Pedestrian(PedestrianSpec(waypoints=((-3.0, -1.375), (-2.0, -1.375)))).state(0.0)
    scan = Lidar(b1, LidarConfig()).scan(np.array([-9.0, -1.375, 0.0]), body_mesh([state]), np.random.default_rng(0))
    ped = scan.instance == 0
    assert ped.sum() > 20
    assert np.all(scan.semantic[ped] == Semantic.PEDESTRIAN)
    assert np.all(scan.object_id[ped] == len(b1.objects))
    assert np.all(scan.instance[~ped] == -1) and np.all(scan.object_id[~ped] < len(b1.objects))
    # the returns lie on the body: within its half width of the walking line, below 1.8 m
    w = scan.world[ped]
    assert np.all(np.abs(w[:, 0] + 3.0) < 0.3) and np.all(np.abs(w[:, 1] + 1.375) < 0.35)
    assert np.all((w[:, 2] > 0) & (w[:, 2] < 1.8))
    names = [o.name for o in b1.objects]
    frontal = scan.object_id == names.index("frontal")
    np.testing.assert_allclose(scan.world[frontal, 0], 5.5, atol=0.1)  # face of the frontal wall


def test_same_seed_same_scan_and_dropout(b1):
    lidar = Lidar(b1, LidarConfig())
    pose = np.array([-9.0, -1.375, 0.0])
    a, b = (lidar.scan(pose, None, np.random.default_rng(7)) for _ in range(2))
    for name in ("points", "world", "ring", "semantic", "object_id", "instance", "extrinsics"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    c = lidar.scan(pose, None, np.random.default_rng(8))
    assert len(c) == len(a) and not np.array_equal(c.points, a.points)
    np.testing.assert_array_equal(c.semantic, a.semantic)
    half = Lidar(b1, LidarConfig(dropout=0.5)).scan(pose, None, np.random.default_rng(7))
    assert len(half) / len(a) == pytest.approx(0.5, abs=0.03)
