"""The ego's driver model against hand kinematics: turn speeds, the braking envelopes, yielding."""

from __future__ import annotations

import math
from functools import partial

import numpy as np
import pytest

from sim.driver import drive, obstacle_times, reach_time, speed_limit, turn_speed
from sim.route import Route, SpeedProfile


def test_turn_speed_is_the_lateral_acceleration_limit():
    # a 10 m radius at 2 m/s^2 allows sqrt(20) m/s; a straight (or a tighter cap) keeps the cap
    assert turn_speed(0.1, 20.0, 2.0) == pytest.approx(math.sqrt(20.0))
    assert turn_speed(0.1, 3.0, 2.0) == 3.0
    assert turn_speed(0.0, 7.0, 2.0) == 7.0


def test_speed_limit_brakes_for_the_corner_and_for_the_routes_end():
    route = Route.from_waypoints(np.array([[0.0, 0.0], [50.0, 0.0], [50.0, 50.0]]), corner_radius=10.0)
    arc_start = float(route.start_s[1])  # the corner's arc begins 40 m along
    s = np.array([0.0, arc_start - 20.0, arc_start + 1.0, route.total_length - 8.0, route.total_length])
    v = speed_limit(route, s, cruise=12.0, turn_limit=30.0, lateral_accel=2.0, brake=4.0, accel=1.0)
    vt = math.sqrt(2.0 / 0.1)
    assert v[0] == pytest.approx(12.0)
    assert v[1] == pytest.approx(min(12.0, math.sqrt(vt**2 + 2 * 4.0 * 20.0)))
    assert v[2] == pytest.approx(vt)
    # 8 m before the end: sqrt(2 * 4 * 8) = 8 m/s, and a stop at the end
    assert v[3] == pytest.approx(8.0) and v[4] == 0.0


def _straight(length: float = 200.0) -> Route:
    return Route.from_waypoints(np.array([[0.0, 0.0], [length, 0.0]]))


def _limit(route: Route, cruise: float):
    return partial(speed_limit, route, cruise=cruise, turn_limit=cruise, lateral_accel=2.0, brake=4.0, accel=1.0)


def test_a_free_straight_is_driven_at_cruise_speed():
    route = _straight()
    knots = drive(route, _limit(route, 10.0), 6.0, 10.0, 1.0, 6.0, np.zeros((0, 1, 2)), 3.6, 1.2)
    profile = SpeedProfile(*np.asarray(knots).T)
    assert profile.distance(np.array([6.0]))[0] == pytest.approx(60.0, rel=1e-6)
    assert reach_time(knots, 30.0, 10.0) == pytest.approx(3.0, abs=0.01)


def test_the_driver_stops_short_of_a_person_standing_in_its_lane():
    route = _straight()
    duration = 10.0
    person = np.broadcast_to(np.array([40.0, 0.3]), (1, len(obstacle_times(duration)), 2))
    knots = drive(route, _limit(route, 10.0), duration, 10.0, 1.0, 6.0, person, 3.6, 1.2)
    stopped = SpeedProfile(*np.asarray(knots).T).distance(np.array([duration]))[0]
    # the nose (3.6 m ahead of the reference) halts before the person, within the 1 m margin and a step
    assert 40.0 - 1.0 - 0.3 - 1.0 <= stopped + 3.6 <= 40.0 - 0.3
    assert knots[-1][1] == pytest.approx(0.0, abs=1e-9)


def test_a_person_beside_the_corridor_does_not_stop_the_car():
    route = _straight()
    duration = 6.0
    person = np.broadcast_to(np.array([40.0, 3.0]), (1, len(obstacle_times(duration)), 2))
    knots = drive(route, _limit(route, 10.0), duration, 10.0, 1.0, 6.0, person, 3.6, 1.2)
    assert min(v for _, v in knots) == pytest.approx(10.0)
