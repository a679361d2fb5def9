"""The free-space model against hand geometry: solids, lanes, exits, the road and the NLOS rule."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from shapely.geometry import Point

from sim.freespace import FreeSpace, ego_footprint
from sim.layout import Arm, Junction, ParkedCar, WallOverride
from sim.scene import ObjectSpec, SceneSpec, WallSpec
from sim.meshing import build_scene


@pytest.fixture(scope="module")
def fs_b1(b1):
    return FreeSpace(b1)


def test_the_testbed_walls_are_the_solids(fs_b1):
    assert set(fs_b1.solid_names) == {"ego_left", "ego_right", "corner_left", "corner_right", "frontal"}
    # corner_left: the box x in [-0.3, 0], y from 2.75 to 26.45
    assert fs_b1.in_solid(np.array([[-0.15, 10.0], [-0.15, 26.4], [0.05, 10.0], [-0.15, 2.7]])).tolist() == [True, True, False, False]
    # a pedestrian of radius 0.3 touches it from 0.29 m away, not from 0.31
    assert fs_b1.in_solid(np.array([[0.29, 10.0], [0.31, 10.0]]), 0.3).tolist() == [True, False]


def test_lanes_run_on_the_right_a_quarter_road_from_the_centre(fs_b1):
    # approach (towards +x): y = -5.5 / 4; the right branch outward (towards -y): x = 2.75 - 1.375
    lane = fs_b1.lane(0, True, 1.8)
    np.testing.assert_allclose(lane.start, [-27.4, -1.375]) and np.testing.assert_allclose(lane.end, [2.75, -1.375])
    right = fs_b1.lane(2, False, 1.8)
    np.testing.assert_allclose(right.start, [1.375, 0.0]) and np.testing.assert_allclose(right.end[0], 1.375)
    left = fs_b1.lane(1, False, 1.8)
    np.testing.assert_allclose(left.start, [4.125, 0.0])
    np.testing.assert_allclose(fs_b1.corner(lane, right), [1.375, -1.375])
    assert fs_b1.corner(lane, fs_b1.lane(0, False, 1.8)) is None  # parallel


def test_a_narrow_road_keeps_the_car_clear_of_the_walls():
    fs = FreeSpace(build_scene(SceneSpec(name="n", junction=Junction(arms=(Arm(180, 3.0, 20), Arm(90, 6, 20)), sidewalk_width=0.4))))
    # 3 m between the walls: a quarter road (0.75) is too far right for a 1.8 m car with 0.2 m clearance
    assert fs.lane_offset(0, 1.8) == pytest.approx(1.5 - 0.9 - 0.2)


def test_exits_follow_the_open_arms(b1, b2, fs_b1):
    assert [round(np.degrees(fs_b1.turn_angle(0, k))) for k in range(3)] == [180, 90, -90]
    assert fs_b1.exits(0, 4.5, 1.8) == [1, 2]
    assert FreeSpace(b2).exits(0, 4.5, 1.8) == [1, 2, 3]
    # an explicit wall across the right branch closes it
    closed = dataclasses.replace(b1.spec, walls=(WallSpec(name="closure", start=(-0.3, -8.0), end=(5.8, -8.0)),))
    assert FreeSpace(build_scene(closed)).exits(0, 4.5, 1.8) == [1]


def test_clear_length_by_hand(fs_b1):
    # from the approach road's centre towards the frontal wall (the cross road spans x = 0 to 5.5):
    # a disc of 0.5 m touches the face after 10 m, so it moves freely the step before that
    assert fs_b1.clear_length(np.array([-5.0, 0.0]), np.array([20.0, 0.0]), 0.5) == pytest.approx(9.75)
    assert fs_b1.clear_length(np.array([-5.0, 0.0]), np.array([-1.0, 0.0]), 0.5) == pytest.approx(4.0)


def test_a_parked_car_in_the_exit_lane_leaves_the_arm_an_exit_by_the_other_lane():
    j = Junction(arms=(Arm(180, 7, 30), Arm(90, 7, 25)), parked=(ParkedCar(1, "right", 12.0),))
    fs = FreeSpace(build_scene(SceneSpec(name="p", junction=j)))
    right = fs.lane(1, False, 1.8, end=25.0)
    assert fs.lane_clear(right, 1.8) < 12.0  # the right-hand lane runs into the car
    assert fs.exits(0, 4.5, 1.8) == [1]
    assert any(fs.lane_clear(lane, 1.8) == pytest.approx(25.0) for lane in fs.lanes(1, False, 1.8, 25.0))


def test_a_far_wall_across_the_branches_closes_them():
    # the T's far wall 2 m past the branch: no lane leaves the junction for 6 m past a car length
    j = Junction(arms=(Arm(180, 6, 30), Arm(90, 6, 25), Arm(270, 6, 25)))
    walls = (WallSpec(name="block_l", start=(-1.0, 6.0), end=(5.0, 6.0)), WallSpec(name="block_r", start=(-1.0, -6.0), end=(5.0, -6.0)))
    fs = FreeSpace(build_scene(SceneSpec(name="b", junction=j, walls=walls)))
    assert fs.exits(0, 4.5, 1.8) == []


def test_parked_cars_and_boxes_are_solids_off_the_road(b1):
    spec = dataclasses.replace(b1.spec, objects=(ObjectSpec(name="bollard", position=(-10.0, 2.0, 0.0), size=(0.3, 0.3, 1.0)),
                                                   ObjectSpec(name="sign", position=(-12.0, 2.0, 2.5), size=(0.5, 0.5, 0.5))))
    fs = FreeSpace(build_scene(spec))
    assert "bollard" in fs.solid_names and "sign" not in fs.solid_names  # above head height: walked under
    assert fs.in_solid(np.array([[-10.0, 2.0]]))[0] and not fs.road.contains(Point(-10.0, 2.0))
    j = Junction(arms=(Arm(180, 8, 30), Arm(90, 6, 20), Arm(270, 6, 20)), parked=(ParkedCar(0, "left", 15.0),))
    fs = FreeSpace(build_scene(SceneSpec(name="p", junction=j)))
    assert fs.in_solid(np.array([[-15.0, -2.0]]))[0] and not fs.in_solid(np.array([[-15.0, 2.0]]))[0]


def test_the_ego_footprint_by_hand():
    foot = ego_footprint(np.array([1.0, 2.0, np.pi / 2]), 4.5, 1.8, 3.6)
    # heading +y: from 0.9 m behind to 3.6 m ahead of the rear axle, 0.9 m to each side
    np.testing.assert_allclose(foot, [[1.9, 1.1], [1.9, 5.6], [0.1, 5.6], [0.1, 1.1]], atol=1e-12)


def test_the_road_holds_the_car_in_its_lane_but_not_in_a_wall(fs_b1):
    ok = ego_footprint(np.array([[-10.0, -1.375, 0.0], [-60.0, -1.375, 0.0]]), 4.5, 1.8, 3.6)  # beyond the scene: open road
    assert fs_b1.on_road(ok).all()
    into_wall = ego_footprint(np.array([[-10.0, -2.2, 0.0]]), 4.5, 1.8, 3.6)  # its right side in ego_right (y < -2.75)
    assert not fs_b1.on_road(into_wall)[0] and fs_b1.hits_solid(into_wall)[0]


def test_the_nlos_rule_is_the_papers(fs_b1):
    radar = np.array([-8.0, -1.4])
    # behind corner_left in the left branch: hidden; straight ahead in the junction: seen
    assert fs_b1.nlos(radar, np.array([[2.0, 10.0], [2.0, 0.0]])).tolist() == [True, False]


def test_a_rotated_frontal_wall_narrows_the_branch_road(b1):
    turned = dataclasses.replace(b1.spec, layout=dataclasses.replace(b1.spec.layout, walls={"frontal": WallOverride(angle_deg=8.0)}))
    fs = FreeSpace(build_scene(turned))
    # turned about (5.5, 0) by 8 deg: at y = 20 the face is at x = 5.5 - 20 tan 8 = 2.69 m
    assert fs.in_solid(np.array([[2.9, 20.0]]))[0] and not FreeSpace(build_scene(b1.spec)).in_solid(np.array([[2.9, 20.0]]))[0]
