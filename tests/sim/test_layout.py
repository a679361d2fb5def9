"""The general junction layout: wall lines, road arms and parked cars, worked by hand."""

from __future__ import annotations

import numpy as np
import pytest

from sim.layout import Arm, FarWall, Junction, ParkedCar, TJunction, WallOverride
from sim.scene import SceneSpec
from sim.meshing import build_scene
from sim.schema import ConfigError, FieldError, from_dict


def _lines(j: Junction) -> dict[str, tuple]:
    return {w.name: (np.round(w.a, 6).tolist(), np.round(w.b, 6).tolist(), np.round(w.n, 6).tolist()) for w in j.wall_lines()}


def test_a_t_junction_without_far_wall_closes_its_far_side_straight():
    # arms 6 m wide (faces at +-3 m), 20 m long: the corners at (-3, +-3), the far side a line x = 3
    j = Junction(arms=(Arm(180, 6, 20), Arm(90, 6, 20), Arm(270, 6, 20)))
    lines = _lines(j)
    assert lines["a1_left"] == ([-3.0, 3.0], [-3.0, 20.0], [1.0, 0.0])  # near face of the left branch
    assert lines["a0_right"] == ([-3.0, 3.0], [-20.0, 3.0], [0.0, -1.0])  # the ego road's left wall
    assert lines["a0_left"] == ([-3.0, -3.0], [-20.0, -3.0], [0.0, 1.0])
    assert lines["a2_right"] == ([-3.0, -3.0], [-3.0, -20.0], [1.0, 0.0])
    assert lines["a2_a1"] == ([3.0, 20.0], [3.0, -20.0], [-1.0, 0.0])  # the far wall, facing the junction
    assert set(lines) == {"a1_left", "a0_right", "a0_left", "a2_right", "a2_a1"}


def test_setbacks_move_the_buildings_back():
    # the approach's left buildings 2 m further out: the corner of a0_left moves to y = -5
    j = Junction(arms=(Arm(180, 6, 20, setback_left=2.0), Arm(90, 6, 20), Arm(270, 6, 20)))
    assert _lines(j)["a0_left"] == ([-3.0, -5.0], [-20.0, -5.0], [0.0, 1.0])


def test_the_far_wall_stands_at_its_distance_turned_about_its_middle():
    j = Junction(arms=(Arm(180, 6, 20), Arm(90, 6, 20), Arm(270, 6, 20)), far_wall=FarWall(5.0, 0.0))
    assert _lines(j)["far"] == ([5.0, 20.0], [5.0, -20.0], [-1.0, 0.0])
    turned = Junction(arms=j.arms, far_wall=FarWall(5.0, 30.0))
    a, b, n = _lines(turned)["far"]
    # 30 deg counter-clockwise about (5, 0): (5, 20) -> (5 - 20 sin 30, 20 cos 30), the normal (-cos 30, -sin 30)
    np.testing.assert_allclose(a, [5.0 - 20 * np.sin(np.radians(30)), 20 * np.cos(np.radians(30))], atol=1e-6)
    np.testing.assert_allclose(b, [5.0 + 20 * np.sin(np.radians(30)), -20 * np.cos(np.radians(30))], atol=1e-6)
    np.testing.assert_allclose(n, [-np.cos(np.radians(30)), -np.sin(np.radians(30))], atol=1e-6)


def test_an_l_junction_has_an_inner_and_an_outer_corner():
    j = Junction(arms=(Arm(180, 6, 20), Arm(90, 6, 20)))
    lines = _lines(j)
    assert lines["a1_left"][0] == [-3.0, 3.0]  # inner corner
    assert lines["a0_left"][0] == [3.0, -3.0] and lines["a1_right"][0] == [3.0, -3.0]  # outer corner


def test_a_y_junction_corner_lies_on_both_edges():
    j = Junction(arms=(Arm(180, 6, 25), Arm(60, 6, 25), Arm(-60, 6, 25)))
    lines = {w.name: w for w in j.wall_lines()}
    corner = np.array(lines["a2_left"].a)  # between the two branches, on the bisector (+x)
    assert abs(corner[1]) < 1e-9
    # 3 m from each branch's centre line: x sin 60 = 3
    assert corner[0] == pytest.approx(3.0 / np.sin(np.radians(60)))


def test_road_arms_of_both_layouts():
    t = TJunction()
    arms = {a.name: a for a in t.road_arms()}
    assert set(arms) == {"approach", "left", "right"}
    assert arms["approach"].origin == (2.75, 0.0) and arms["approach"].direction == (-1.0, 0.0)
    assert arms["approach"].length == pytest.approx(2.75 + 27.4) and arms["left"].length == pytest.approx(2.75 + 23.7)
    assert arms["left"].carriageway == pytest.approx(5.5 - 1.5)
    assert {a.name for a in TJunction(far_side="open").road_arms()} == {"approach", "left", "right", "straight"}
    j = Junction(arms=(Arm(180, 6, 20), Arm(45, 7, 30)))
    a0, a1 = j.road_arms()
    assert (a0.name, a1.name) == ("approach", "arm1")
    np.testing.assert_allclose(a1.direction, [np.sqrt(0.5), np.sqrt(0.5)])
    assert (a1.width, a1.length) == (7.0, 30.0)


def test_parked_cars_stand_against_their_curb():
    # arm 0 points along -x; its left (looking outward) is -y; the curb at 4 - 0.75 = 3.25 m
    j = Junction(arms=(Arm(180, 8, 30), Arm(90, 6, 20), Arm(270, 6, 20)), parked=(ParkedCar(0, "left", 15.0),))
    ((name, foot, height),) = j.parked_boxes()
    assert name == "parked_car_0" and height == 1.5
    np.testing.assert_allclose(foot[:, 0].min(), -17.25) and np.testing.assert_allclose(foot[:, 0].max(), -12.75)
    # the car's outer side 0.2 m inside the curb: y from -3.05 to -1.25
    np.testing.assert_allclose([foot[:, 1].min(), foot[:, 1].max()], [-3.05, -1.25], atol=1e-9)
    scene = build_scene(SceneSpec(name="p", junction=j))
    assert "parked_car_0" in [o.name for o in scene.objects]
    car = [o.name for o in scene.objects].index("parked_car_0")
    assert np.sum(scene.reflectors.object_id == car) == 4  # four sides reflect


@pytest.mark.parametrize(("data", "field", "fragment"), [
    ({"arms": [{"angle_deg": 180}, {"angle_deg": 190}]}, "junction.arms", "at least 20 deg apart"),
    ({"arms": [{"angle_deg": 180}, {"angle_deg": 90}, {"angle_deg": 270}, {"angle_deg": 0}], "far_wall": {}}, "junction.far_wall",
     "180 deg or more"),
    ({"arms": [{"angle_deg": 180}, {"angle_deg": 90}], "walls": {"frontal": {}}}, "junction.walls.frontal", "unknown wall"),
    ({"arms": [{"angle_deg": 180}, {"angle_deg": 90}], "parked": [{"arm": 3}]}, "junction.parked[0].arm", "below 2"),
    ({"arms": [{"angle_deg": 180, "width": 3.0}, {"angle_deg": 90}], "sidewalk_width": 1.0}, "junction.arms[0].width",
     "more than 2 m of road"),
    ({"arms": [{"angle_deg": 180, "width": 10}, {"angle_deg": 155, "width": 10, "length": 10}]}, "junction.arms", "too close"),
])
def test_impossible_junctions_name_the_field(data, field, fragment):
    with pytest.raises(ConfigError) as info:
        from_dict(SceneSpec, {"name": "x", "junction": data}, source="x.toml")
    assert f"x.toml: field '{field}'" in str(info.value) and fragment in str(info.value)


def test_a_scene_has_one_layout():
    with pytest.raises(FieldError, match="either"):
        SceneSpec(name="x", layout=TJunction(), junction=Junction())


def test_wall_overrides_apply_to_junction_walls():
    j = Junction(arms=(Arm(180, 6, 20), Arm(90, 6, 20), Arm(270, 6, 20)),
                 walls={"a2_a1": WallOverride(gaps=((10.0, 14.0),), material="brick")})
    scene = build_scene(SceneSpec(name="g", junction=j))
    far = [o.name for o in scene.objects].index("a2_a1")
    faces = scene.reflectors.segments[(scene.reflectors.object_id == far) & (scene.reflectors.normal[:, 0] < -0.99)]
    # the road side of the far wall (from y = 20 down to -20) in two pieces around the driveway at 10-14 m
    assert len(faces) == 2 and sorted(np.round(np.abs(faces[:, 3] - faces[:, 1]), 6).tolist()) == [10.0, 26.0]
    assert scene.materials[scene.objects[far].material_id] == "brick"
