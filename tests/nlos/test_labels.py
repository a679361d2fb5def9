"""Ego-motion compensation and the pseudo ground-truth surface map, against hand geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nlos.bev import BevConfig
from nlos.labels import compensate, local_tangents, radar_poses, splat_surface


def test_exact_odometry_maps_a_static_wall_point_of_k_frames_onto_one_place():
    # an ego driving a curve; the radar sits 3.6 m ahead of the rear axle, 0.3 m to the left
    t = np.arange(6) * 0.1
    ego = np.column_stack([-10 + 3.0 * t, 0.4 * t**2, 0.15 * t])
    mount = np.array([3.6, 0.3, 0.05])
    poses = radar_poses(ego, mount)
    wall_point = np.array([2.0, 4.5])  # world
    # what each frame's radar sees of it (by hand: into each radar frame)
    seen = []
    for x, y, yaw in poses:
        c, s = math.cos(yaw), math.sin(yaw)
        d = wall_point - [x, y]
        seen.append([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    seen = np.array(seen)
    assert np.ptp(seen, axis=0).max() > 0.5  # the point moves in the radar frame
    current = len(t) - 1
    moved = np.array([compensate(seen[k : k + 1], poses[k], poses[current])[0] for k in range(len(t))])
    np.testing.assert_allclose(moved, np.repeat(seen[current : current + 1], len(t), 0), atol=1e-12)


def test_radar_pose_of_a_rotated_ego():
    ego = np.array([[1.0, 2.0, math.pi / 2]])
    pose = radar_poses(ego, np.array([3.0, 0.5, 0.1]))[0]
    # facing +y, 3 m forward is +y, 0.5 m left is -x
    np.testing.assert_allclose(pose, [1.0 - 0.5, 2.0 + 3.0, math.pi / 2 + 0.1])


def test_tangents_follow_a_line_of_points_and_isolated_points_face_the_radar():
    xy = np.column_stack([np.linspace(2, 6, 21), 3.0 + 0.5 * np.linspace(2, 6, 21)])
    tangent = local_tangents(xy, radius=0.8)
    direction = np.array([1.0, 0.5]) / math.hypot(1.0, 0.5)
    np.testing.assert_allclose(np.abs(tangent @ direction), 1.0, atol=1e-9)
    lone = local_tangents(np.array([[5.0, 0.0]]), radius=0.8)
    np.testing.assert_allclose(np.abs(lone[0]), [0.0, 1.0], atol=1e-12)


def _eq13(cell, xy, tangent, sp, sq):
    """Eq. 13 at one cell, by brute force over the points."""
    best = 0.0
    for p, t in zip(xy, tangent):
        d = np.asarray(cell) - p
        par, perp = d @ t, d @ np.array([-t[1], t[0]])
        best = max(best, math.exp(-0.5 * (par**2 / sp**2 + perp**2 / sq**2)))
    return best


def test_pseudo_ground_truth_is_elongated_along_a_straight_wall_not_across():
    bev = BevConfig(resolution=0.1)
    # surface points along a wall at x = 8 m (a line along y)
    y = np.linspace(-3, 3, 25)
    xy = np.column_stack([np.full_like(y, 8.0), y])
    tangent = local_tangents(xy, radius=0.8)
    m = splat_surface(xy, tangent, bev, sigma_parallel=0.6, sigma_perp=0.15)
    xs, ys = bev.centres()
    row = np.argmin(np.abs(xs - 8.0))
    col = np.argmin(np.abs(ys - 0.0))
    # along the wall the map stays high; across it it falls off like the narrow Gaussian
    assert m[row, np.abs(ys) < 3.0].min() > 0.9
    width_along = np.sum(m[row] > 0.5) * bev.resolution
    width_across = np.sum(m[:, col] > 0.5) * bev.resolution
    assert width_along > 6.0 and width_across < 0.5
    # cell values agree with Eq. 13 evaluated point by point
    for i, j in [(row, col), (row + 2, col), (row - 3, col + 4), (row, np.argmin(np.abs(ys - 3.5)))]:
        assert m[i, j] == pytest.approx(_eq13((xs[i], ys[j]), xy, tangent, 0.6, 0.15), abs=1e-5)


def test_radar_velocity_uses_the_frame_times_across_a_dropped_frame():
    from nlos.labels import radar_velocity

    time = np.array([0.0, 0.1, 0.3])  # frame 2 comes after a dropped one
    yaw = np.pi / 2  # driving along +y, so the velocity is along the radar's own +x
    poses = np.column_stack([np.zeros(3), 2.0 * time, np.full(3, yaw)])
    np.testing.assert_allclose(radar_velocity(poses, 2, time), [2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(radar_velocity(poses, 0, time), [2.0, 0.0], atol=1e-12)
    assert radar_velocity(poses[:1], 0, time[:1]).tolist() == [0.0, 0.0]
