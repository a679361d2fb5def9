"""Conflict scenarios: the protocol's timing and geometry checked by hand-worked numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.actors import Ego, EgoSpec, Pedestrian, PedestrianSpec
from sim.conflict import ConflictConfig, bumper_crossing, contact_time, walk_time
from sim.conflict_sampler import sample_conflict
from sim.layout import Arm, Junction
from sim.route import Route
from sim.jitter import JitterConfig
from sim.sampler import SamplerConfig
from sim.scenario import ScenarioError, ScenarioSpec
from sim.scene import SceneSpec
from sim.schema import ConfigError, FieldError, from_dict

STILL = JitterConfig(wall_offset=0.0, wall_angle_deg=0.0, road_width=0.0, reflection=0.0, backscatter_db=0.0)
#: A plain four-way crossing of 7 m roads, no setbacks, no driveways, no parked cars.
CROSS = SceneSpec(name="cross", junction=Junction(arms=(Arm(180, 7.0, 45), Arm(90, 7.0, 30), Arm(0, 7.0, 45), Arm(270, 7.0, 30)),
                                                  sidewalk_width=0.75))
#: An L-junction: the approach ends, the ego turns left.
ELL = SceneSpec(name="ell", junction=Junction(arms=(Arm(180, 7.0, 40), Arm(90, 7.0, 30)), sidewalk_width=0.75))


def _cfg(kind: str, speed: float, **kw) -> SamplerConfig:
    return SamplerConfig(jitter=STILL, conflict=ConflictConfig(kind=kind, ego_speed_kmh=speed, background=(0, 0), **kw))


def _ego_frame(s: ScenarioSpec, t: float) -> np.ndarray:
    """The conflict pedestrian's position (2,) in the ego frame (x forward from the rear axle, y left) at ``t``."""
    x, y, yaw = Ego(s.ego).pose(np.array(t))
    p = Pedestrian(s.pedestrians[s.conflict.pedestrian]).trajectory.state(np.array(t))[0]
    c, sn = math.cos(yaw), math.sin(yaw)
    return np.array([c * (p[0] - x) + sn * (p[1] - y), -sn * (p[0] - x) + c * (p[1] - y)])


def test_bumper_crossing_of_a_straight_route_by_hand():
    route = Route.from_waypoints(np.array([[0.0, 0.0], [100.0, 0.0]]))
    # the bumper (3.6 m ahead) reaches the line x = 20 when the rear axle is at 16.4 m, at any offset
    for lateral in (0.0, 0.45, -0.9):
        assert bumper_crossing(route, 3.6, lateral, np.array([20.0, 5.0]), np.array([0.0, -1.0])) == pytest.approx(16.4, abs=1e-9)
    # a slanted line x = 20 + y: the point 0.45 m left of the centre line meets it at x = 20.45
    assert bumper_crossing(route, 3.6, 0.45, np.array([20.0, 0.0]), np.array([1.0, 1.0])) == pytest.approx(16.85, abs=1e-9)
    assert bumper_crossing(route, 3.6, 0.0, np.array([200.0, 0.0]), np.array([0.0, 1.0])) is None


def test_bumper_crossing_takes_the_crossing_nearest_the_path_on_a_sharp_turn():
    # 20 m along +x, then a sharp 135 deg turn into (-1, 1); the pedestrian's line crosses that
    # branch 5 m in, square to it, and its extension also crosses the approach at x = -7.07
    route = Route.from_waypoints(np.array([[-20.0, 0.0], [0.0, 0.0], [-20.0, 20.0]]))
    point = 5.0 * np.array([-1.0, 1.0]) / math.sqrt(2)
    s = bumper_crossing(route, 0.0, 0.0, point, np.array([1.0, 1.0]))
    assert s == pytest.approx(25.0, abs=1e-6)


def test_walk_time_and_the_accelerating_pedestrian_agree_by_hand():
    v, g = 5 / 3.6, 1.0
    # 1 m at a constant acceleration v^2 / 2G takes 2G / v; the rest at v
    assert walk_time(4.45, v, g) == pytest.approx(2 * g / v + 3.45 / v)
    assert walk_time(0.25, v, g) == pytest.approx(math.sqrt(2 * 0.25 / (v**2 / (2 * g))))
    ped = Pedestrian(PedestrianSpec(waypoints=((0.0, 0.0), (10.0, 0.0)), speed=v, start_time=0.7, accel_distance=g))
    for d in (0.25, 1.0, 4.45):
        assert ped.trajectory.arc_length(np.array(0.7 + walk_time(d, v, g))) == pytest.approx(d, abs=1e-9)
    assert ped.trajectory.arc_length(np.array(0.69)) == 0.0
    # the speed ramps linearly in time up to v, then holds
    assert ped.trajectory.moving_speed(np.array(0.7 + g / v)) == pytest.approx(v / 2)
    assert ped.trajectory.moving_speed(np.array(5.0)) == pytest.approx(v)


@pytest.mark.parametrize("kind, fractions, side", [("cpna", (0.25, 0.75), -1.0), ("cpfa", (0.5,), 1.0), ("cpnco", (0.5,), -1.0)])
@pytest.mark.parametrize("speed", [10.0, 35.0, 60.0])
def test_without_braking_the_bodies_meet_at_the_impact_offset(kind, fractions, side, speed):
    s = sample_conflict({"cross": CROSS}, speed, _cfg(kind, speed), np.random.default_rng(int(speed)))
    c = s.conflict
    assert c.fraction in fractions
    front, width = s.ego.radar_mount[0], s.ego.width
    x, y = _ego_frame(s, c.time)
    # at the would-be impact the pedestrian stands at the bumper, W (p - 0.5) past the centre line
    # from the side it comes from (nearside: the ego's right, y < 0)
    assert x == pytest.approx(front, abs=0.1)
    assert y == pytest.approx(-side * width * (c.fraction - 0.5), abs=0.1)
    # it started E from the centre line on its side (protocol: 4 m nearside, 6 m farside)
    start = np.asarray(s.pedestrians[c.pedestrian].waypoints[0])
    heading = Ego(s.ego).pose(np.array(c.time))[2]
    lateral = -math.sin(heading) * (start[0] - Ego(s.ego).pose(np.array(c.time))[0]) + math.cos(heading) * (start[1] - Ego(s.ego).pose(np.array(c.time))[1])
    assert lateral == pytest.approx(side * (6.0 if kind == "cpfa" else 4.0), abs=0.05)
    # the ego started at least 4 s out at its set speed, and the run ends before the touch
    assert c.time >= 4.0 and s.ego.speed_knots == ((0.0, speed / 3.6),)
    assert c.contact_time is not None and s.duration < c.contact_time <= c.time
    assert contact_time(s.ego, s.pedestrians[c.pedestrian], 0.3, s.duration) is None


def test_cpnco_parks_two_cars_one_metre_from_the_ego_and_the_child_in_front_of_the_first():
    s = sample_conflict({"cross": CROSS}, 40.0, _cfg("cpnco", 40.0), np.random.default_rng(3))
    cars = s.scene.junction.parked_boxes()
    assert len(cars) == 2
    small, large = (np.asarray(b) for _, b, _ in cars)
    # the approach runs along -x towards the centre: the ego passes the large car, then the small one
    ego_y = Ego(s.ego).pose(np.array(0.0))[1]
    for box in (small, large):
        assert box[:, 1].max() == pytest.approx(ego_y - s.ego.width / 2 - 1.0, abs=1e-6) or \
            box[:, 1].max() < ego_y - s.ego.width / 2 - 1.0 + 1e-6
    assert min(small[:, 1].max(), large[:, 1].max()) <= ego_y - s.ego.width / 2 - 1.0 + 1e-6
    assert max(small[:, 1].max(), large[:, 1].max()) == pytest.approx(ego_y - s.ego.width / 2 - 1.0, abs=1e-6)
    assert 4.1 <= np.ptp(small[:, 0]) <= 4.4 and 4.3 <= np.ptp(large[:, 0]) <= 4.7
    assert small[:, 0].min() - large[:, 0].max() == pytest.approx(1.0, abs=1e-6) or \
        large[:, 0].min() - small[:, 0].max() == pytest.approx(1.0, abs=1e-6)
    # the child's path runs 1 m in front of the car nearer the junction, the smaller one
    path_x = s.conflict.point[0]
    assert small[:, 0].max() == pytest.approx(path_x - 1.0, abs=1e-6)
    assert s.pedestrians[0].height < 1.35


def test_a_standing_ego_waits_short_of_the_path_and_the_run_ends_at_the_impact_time():
    s = sample_conflict({"cross": CROSS}, 0.0, _cfg("corner", 0.0), np.random.default_rng(1))
    c = s.conflict
    assert c.contact_time is None and s.duration == pytest.approx(c.time)
    x, y = _ego_frame(s, c.time)
    assert 1.0 + s.ego.radar_mount[0] <= x <= 10.0 + s.ego.radar_mount[0] + 0.1


def test_the_turning_case_turns_the_ego_into_the_branch_the_pedestrian_crosses():
    s = sample_conflict({"ell": ELL}, 15.0, _cfg("cpta", 15.0), np.random.default_rng(0))
    c = s.conflict
    heading = Ego(s.ego).pose(np.array([0.0, c.time]))[:, 2]
    assert heading[1] - heading[0] > math.radians(30)  # turning left, into the branch
    x, y = _ego_frame(s, c.time)
    assert x == pytest.approx(s.ego.radar_mount[0], abs=0.1) and abs(y) < 0.1
    # 9.5 m of walk to the collision point, the corner of its path rounded
    ped = Pedestrian(s.pedestrians[c.pedestrian])
    walked = float(ped.trajectory.arc_length(np.array(c.time)))
    assert 9.0 <= walked <= 9.5 + 1e-6


def test_crossing_kinds_refuse_a_layout_that_ends_the_ego_road():
    with pytest.raises(ScenarioError, match="the turning case"):
        sample_conflict({"ell": ELL}, 30.0, _cfg("cpna", 30.0), np.random.default_rng(0))


@pytest.mark.parametrize("table, field", [
    ({"kind": "cpna", "ego_speed_kmh": 5.0}, "ego_speed_kmh"),
    ({"kind": "cpna", "ego_speed_kmh": 70.0}, "ego_speed_kmh"),
    ({"kind": "cpta", "ego_speed_kmh": 30.0}, "ego_speed_kmh"),
    ({"kind": "corner", "impact_fraction": [0.2, 1.5]}, "impact_fraction[1]"),
    ({"kind": "corner", "impact_fraction": [0.8, 0.2]}, "impact_fraction"),
    ({"kind": "cpxx"}, "kind"),
    ({"kind": "corner", "ttc_start": [3.0, 5.0]}, "ttc_start[0]"),
])
def test_bad_conflict_settings_name_the_field(table, field):
    with pytest.raises(ConfigError) as info:
        from_dict(SamplerConfig, {"conflict": table}, source="gen.toml", prefix="sampler")
    assert f"'sampler.conflict.{field}'" in str(info.value) or (isinstance(info.value, FieldError) and info.value.field == field)


def test_a_conflict_index_beyond_the_pedestrians_is_refused():
    from sim.conflict import Conflict

    ego = EgoSpec(waypoints=((0.0, 0.0), (1.0, 0.0)))
    with pytest.raises(FieldError, match="conflict.pedestrian"):
        ScenarioSpec(scene=CROSS, ego=ego, conflict=Conflict(pedestrian=0))
