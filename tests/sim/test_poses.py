"""Mounts, sensor poses, ego-motion compensation and velocities from poses, against hand geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.poses import Mount, compensate, pose_matrix, pose_velocity, sensor_poses


def test_exact_odometry_maps_a_static_wall_point_of_k_frames_onto_one_place():
    # an ego driving a curve; the radar sits 3.6 m ahead of the rear axle, 0.3 m to the left
    t = np.arange(6) * 0.1
    ego = np.column_stack([-10 + 3.0 * t, 0.4 * t**2, 0.15 * t])
    poses = sensor_poses(ego, Mount(3.6, 0.3, yaw=0.05))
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


def test_the_sensor_pose_of_a_rotated_ego():
    ego = np.array([[1.0, 2.0, math.pi / 2]])
    pose = sensor_poses(ego, Mount(3.0, 0.5, yaw=0.1))[0]
    # facing +y, 3 m forward is +y, 0.5 m left is -x
    np.testing.assert_allclose(pose, [1.0 - 0.5, 2.0 + 3.0, math.pi / 2 + 0.1])


def test_the_velocity_uses_the_frame_times_across_a_dropped_frame():
    time = np.array([0.0, 0.1, 0.3])  # frame 2 comes after a dropped one
    yaw = np.pi / 2  # driving along +y, so the velocity is along the radar's own +x
    poses = np.column_stack([np.zeros(3), 2.0 * time, np.full(3, yaw)])
    np.testing.assert_allclose(pose_velocity(poses, 2, time), [2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pose_velocity(poses, 0, time), [2.0, 0.0], atol=1e-12)
    assert pose_velocity(poses[:1], 0, time[:1]).tolist() == [0.0, 0.0]


def test_a_configuration_mount_is_read_in_degrees_and_kept_in_radians():
    m = Mount.from_config([3.6, 0.2, 0.6, 90.0])
    assert (m.x, m.y, m.z, m.yaw, m.pitch) == (3.6, 0.2, 0.6, pytest.approx(math.pi / 2), 0.0)
    assert Mount.from_config([1.8, 0.0, 1.4, 0.0, 5.0]).pitch == pytest.approx(math.radians(5.0))
    np.testing.assert_allclose(m.planar, [3.6, 0.2, math.pi / 2])


def test_the_pose_matrix_moves_a_sensor_point_as_sensor_poses_does():
    ego = np.array([4.0, -1.0, 0.7])
    mount = Mount(3.6, 0.3, 0.5, yaw=-0.2)
    world = pose_matrix(ego) @ pose_matrix(mount.planar, mount.z) @ np.array([2.0, 1.0, 0.0, 1.0])
    pose = sensor_poses(ego, mount)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    np.testing.assert_allclose(world[:2], pose[:2] + [2.0 * c - 1.0 * s, 2.0 * s + 1.0 * c], atol=1e-12)
    assert world[2] == pytest.approx(0.5)


def test_the_radar_of_a_simulated_ego_sits_at_its_mount():
    from sim.actors import Ego, EgoSpec

    spec = EgoSpec(waypoints=((0.0, 0.0), (0.0, 10.0)), speed_knots=((0.0, 2.0),), radar_mount=(3.6, 0.4, 0.6, 15.0))
    ego = Ego(spec)
    position, yaw, _ = ego.radar_state(1.0)
    expected = sensor_poses(ego.pose(np.array(1.0)), spec.mount)
    np.testing.assert_allclose([position[0], position[1], yaw], expected, atol=1e-12)
    assert position[2] == 0.6
