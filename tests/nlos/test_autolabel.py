"""The LiDAR-based labeller on a hand-built T-junction: each rule gives the expected class."""

from __future__ import annotations

import numpy as np
import pytest

from nlos.autolabel import AutolabelConfig, extract_walls, is_nlos, label_frame, segment_distance
from sim.poses import Mount

# radar at the origin looking along +x: side walls y = +/-2.75 up to x = 3, frontal wall x = 6
WALLS = np.array([[-10.0, 2.75, 3.0, 2.75], [-10.0, -2.75, 3.0, -2.75], [6.0, -10.0, 6.0, 10.0]])


def test_each_rule_gives_its_class():
    ped_los = np.array([3.0, -1.0])
    ped_hidden = np.array([4.5, 5.0])  # behind the left wall's end, seen only through the frontal wall
    xy = np.array([
        [6.0, 0.5],      # on the frontal wall, first wall on its ray: 1st-bounce surface
        [2.0, 2.75],     # on the left wall: 1st-bounce surface
        [10.0, 2.75],    # behind the frontal wall; mirrored to (2, 2.75) on the left wall: 3rd surface
        [9.0, 0.0],      # behind the frontal wall; mirrored to (3, 0), near no wall: none
        [3.05, -1.0],    # on the visible pedestrian: 1st bounce
        [7.5, 5.0],      # the hidden pedestrian's mirror image across x = 6: 3rd bounce
        [1.0, 0.5],      # static, near nothing: none
    ])
    doppler = np.array([0.0, 0.0, 0.0, 0.0, 1.2, 0.9, 0.0])
    labels = label_frame(xy, doppler, np.zeros(2), WALLS, np.array([ped_los, ped_hidden]))
    assert labels.tolist() == [4, 4, 5, 0, 1, 3, 0]
    assert is_nlos(np.array([ped_los, ped_hidden]), WALLS).tolist() == [False, True]


def test_a_surface_point_hidden_behind_another_wall_is_not_labelled():
    # a point near the frontal wall but seen through the left wall: occluded, so not 1st surface
    xy = np.array([[5.9, 3.2]])
    walls = np.vstack([WALLS, [[4.0, 2.0, 4.0, 5.0]]])  # a wall between the radar and the point
    # behind the added wall instead: mirrored across x = 4 it lands at (2.1, 3.2), 0.45 m from the
    # left wall, so the rule calls it a 3rd-bounce surface point
    assert label_frame(xy, np.zeros(1), np.zeros(2), walls, np.zeros((0, 2)))[0] == 5


def test_second_bounce_appears_beyond_the_pedestrian():
    # a pedestrian in front of the left wall: radar -> wall -> pedestrian -> radar returns at half
    # the sum of the direct and the reflected path, along the direct direction
    ped = np.array([2.0, 1.5])
    direct = np.linalg.norm(ped)
    image = np.array([0.0, 5.5])  # the radar mirrored across y = 2.75
    via = np.linalg.norm(ped - image)
    apparent = ped / direct * (direct + via) / 2
    labels = label_frame(apparent[None], np.array([1.0]), np.zeros(2), WALLS, ped[None])
    assert labels[0] == 2


def test_moving_points_are_not_surfaces():
    xy = np.array([[6.0, 0.5]])
    assert label_frame(xy, np.array([2.0]), np.zeros(2), WALLS, np.zeros((0, 2)))[0] == 0
    # with the ego moving at 3 m/s the same static wall point has Doppler 3 cos(az)
    v = np.array([3.0, 0.0])
    dop = np.array([3.0 * 6.0 / np.hypot(6.0, 0.5)])
    assert label_frame(xy, dop, v, WALLS, np.zeros((0, 2)))[0] == 4


def test_walls_are_extracted_from_lidar_lines_and_a_corner():
    rng = np.random.default_rng(0)
    # an L-shaped corner (two walls) and a separate straight wall, 5 cm noise, several heights
    a = np.column_stack([np.linspace(0, 8, 200), np.full(200, 3.0)])
    b = np.column_stack([np.full(150, 8.0), np.linspace(3, 9, 150)])
    c = np.column_stack([np.linspace(-5, 5, 200), np.full(200, -4.0)])
    xy = np.vstack([a, b, c]) + 0.02 * rng.standard_normal((550, 2))
    lidar = np.column_stack([xy, rng.uniform(-0.2, 1.0, len(xy))])
    walls = extract_walls(lidar, AutolabelConfig())
    assert len(walls) == 3
    # every true wall has an extracted segment along it
    for seg in ([0, 3, 8, 3], [8, 3, 8, 9], [-5, -4, 5, -4]):
        ends = np.array(seg, dtype=float).reshape(2, 2)
        d = segment_distance(ends, walls).min(axis=1)
        assert np.all(d < 0.15), (seg, d)
    # points above the lidar height window are ignored
    assert len(extract_walls(np.column_stack([xy, np.full(len(xy), 3.0)]))) == 0


def test_segment_distance_by_hand():
    d = segment_distance(np.array([[0.0, 1.0], [5.0, 0.0], [-3.0, 4.0]]), np.array([[0.0, 0.0, 4.0, 0.0]]))
    assert d[:, 0] == pytest.approx([1.0, 1.0, 5.0])


def test_label_sequence_labels_the_frames_with_a_scan():
    from nlos.autolabel import label_sequence
    from nlos.datasets import Recording

    rng = np.random.default_rng(1)
    # lidar points along each wall at several heights, radar frame
    scan = np.vstack([np.column_stack([w[:2] + t[:, None] * (w[2:] - w[:2]), rng.uniform(0.0, 1.0, len(t))])
                      for w in WALLS for t in [np.linspace(0, 1, 400)]])
    xy = np.array([[6.0, 0.5], [2.0, 2.75], [3.05, -1.0]])
    pts = np.column_stack([np.vstack([xy, xy]), np.r_[0.0, 0.0, 1.2, 0.0, 0.0, 1.2], np.zeros(6)])
    seq = Recording(name="hand", ego="static", split="train", layout="B1", time=np.array([0.0, 0.1]),
                   offsets=np.array([0, 3, 6]), points=pts, labels=np.zeros(6, dtype=np.int64), odometry=None,
                   pose=np.zeros((2, 3)), radar_mount=Mount(), ped_position=np.array([[[3.0, -1.0]], [[3.0, -1.0]]]),
                   lidar_offsets=np.array([0, len(scan), len(scan)]), lidar_points=scan)
    labels, labelled = label_sequence(seq)
    assert labels.tolist() == [4, 4, 1, -1, -1, -1]
    assert labelled.tolist() == [True] * 3 + [False] * 3
    with pytest.raises(ValueError, match="hand: the sequence has no lidar"):
        label_sequence(Recording(**{**seq.__dict__, "lidar_offsets": None, "lidar_points": None}))


def test_points_of_a_mounted_radar_in_the_car_frame_are_labelled_from_that_radar():
    from nlos.autolabel import label_sequence
    from nlos.datasets import Recording
    from sim.geometry import to_world

    # the scene of test_each_rule_gives_its_class, seen by a radar mounted at (3.7, 0.66), 30 deg
    # left, with every point, wall, lidar return and pedestrian given in the car frame
    mount = np.array([3.7, 0.66, np.radians(30.0)])
    rng = np.random.default_rng(2)
    scan = np.vstack([np.column_stack([w[:2] + t[:, None] * (w[2:] - w[:2]), rng.uniform(0.0, 1.0, len(t))])
                      for w in WALLS for t in [np.linspace(0, 1, 600)]])
    scan[:, :2] = to_world(scan[:, :2], mount[:2], mount[2])
    xy = np.array([[6.0, 0.5], [2.0, 2.75], [10.0, 2.75], [3.05, -1.0], [7.5, 5.0]])
    peds = to_world(np.array([[3.0, -1.0], [4.5, 5.0]]), mount[:2], mount[2])
    pts = np.column_stack([to_world(xy, mount[:2], mount[2]), [0.0, 0.0, 0.0, 1.2, 0.9], np.zeros(5)])
    seq = Recording(name="car", ego=None, split=None, layout=None, time=np.array([0.0]), offsets=np.array([0, 5]),
                   points=pts, labels=np.zeros(5, dtype=np.int64), odometry=None, pose=None,
                   radar_mount=Mount(), ped_position=peds[None], lidar_offsets=np.array([0, len(scan)]),
                   lidar_points=scan, extra={"sensor": np.ones(5, dtype=np.int64),
                                             "sensor_mounts": np.array([[0.0, 0.0, 0.0], mount])})
    # row 0, a radar at the car's origin, would miss the hidden pedestrian's 3rd bounce
    labels, _ = label_sequence(seq)
    assert labels.tolist() == [4, 4, 5, 1, 3]


def test_a_turning_car_moves_its_mounted_radar():
    from nlos.autolabel import label_sequence
    from nlos.datasets import Recording

    # the car turns on the spot at 0.5 rad/s; its radar, 3.7 m ahead of the rear axle, moves
    # sideways at 1.85 m/s, so a wall point abeam of the radar approaches it at 1.85 m/s
    t = np.linspace(-10.0, 10.0, 800)
    scan = np.column_stack([t, np.full_like(t, 2.75), np.linspace(0.0, 1.0, len(t))])
    pts = np.array([[3.7, 2.75, 0.5 * 3.7, 0.0]] * 2)
    seq = Recording(name="turn", ego="dynamic", split=None, layout=None, time=np.array([0.0, 0.1]),
                   offsets=np.array([0, 1, 2]), points=pts, labels=np.zeros(2, dtype=np.int64), odometry=None,
                   pose=np.array([[0.0, 0.0, -0.05], [0.0, 0.0, 0.0]]), radar_mount=Mount(),
                   lidar_offsets=np.array([0, 0, len(scan)]), lidar_points=scan,
                   extra={"sensor": np.zeros(2, dtype=np.int64), "sensor_mounts": np.array([[3.7, 0.0, 0.0]])})
    labels, labelled = label_sequence(seq)
    assert labelled.tolist() == [False, True] and labels[1] == 4
