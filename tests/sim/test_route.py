"""Checks of sim.route against hand geometry and finite differences.

Expected values are worked out in the comments from the corner geometry, never taken from the
route's own internals (except to locate piece boundaries where continuity is checked).
"""

import math

import numpy as np
import pytest

from sim.route import Route, SpeedProfile, Trajectory

R = 2.0
# Left turn: along +x from (0, 0) to the corner (10, 0), then along +y to (10, 8).
LEFT = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0]])
# Right turn: along +x to (10, 0), then along -y to (10, -8).
RIGHT = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, -8.0]])


def rotated(points, angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.asarray(points) @ np.array([[c, -s], [s, c]]).T


def boundaries(route):
    """Arc lengths where one piece ends and the next begins."""
    return np.asarray(route.start_s)[1:]


# --- Route: a rounded 90 degree corner --------------------------------------------------------


@pytest.mark.parametrize("points", [LEFT, RIGHT], ids=["left", "right"])
def test_total_length_of_rounded_corner(points):
    route = Route.from_waypoints(points, R)
    # The fillet of a 90 deg corner touches each leg r * tan(45 deg) = r from the corner:
    # first straight 10 - 2 = 8, second straight 8 - 2 = 6, quarter arc 2 * pi / 2 = pi.
    expected = (10.0 - R * math.tan(math.pi / 4)) + (8.0 - R * math.tan(math.pi / 4)) + R * math.pi / 2
    assert route.total_length == pytest.approx(14.0 + math.pi, abs=1e-12)
    assert route.total_length == pytest.approx(expected, abs=1e-12)


def test_without_radius_length_is_polyline_length():
    route = Route.from_waypoints(LEFT, 0.0)
    assert route.total_length == pytest.approx(18.0, abs=1e-12)
    pos, heading, k = route.evaluate(np.array([0.0, 10.0 - 1e-9, 10.0 + 1e-9, 18.0]))
    np.testing.assert_allclose(pos, [[0, 0], [10, 0], [10, 0], [10, 8]], atol=1e-8)
    np.testing.assert_allclose(heading, [0, 0, math.pi / 2, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(k, 0.0)


@pytest.mark.parametrize("points", [LEFT, RIGHT], ids=["left", "right"])
def test_endpoints_and_continuity_across_pieces(points):
    route = Route.from_waypoints(points, R)
    pos, _, _ = route.evaluate(np.array([0.0, route.total_length, route.total_length + 5.0, -3.0]))
    np.testing.assert_allclose(pos[0], points[0], atol=1e-12)
    np.testing.assert_allclose(pos[1], points[-1], atol=1e-9)
    np.testing.assert_allclose(pos[2], points[-1], atol=1e-9)  # clamped beyond the end
    np.testing.assert_allclose(pos[3], points[0], atol=1e-12)  # clamped before the start
    b = boundaries(route)
    assert len(b) == 2  # line, arc, line
    # tangent points computed by hand: (8, 0) and (10, +-2)
    np.testing.assert_allclose(b, [8.0, 8.0 + math.pi], atol=1e-12)
    sign = 1.0 if points[-1, 1] > 0 else -1.0
    eps = 1e-9
    before, hb, _ = route.evaluate(b - eps)
    after, ha, _ = route.evaluate(b + eps)
    np.testing.assert_allclose(before, after, atol=1e-8)
    np.testing.assert_allclose(after, [[8.0, 0.0], [10.0, sign * 2.0]], atol=1e-8)
    np.testing.assert_allclose(hb, ha, atol=1e-8)


@pytest.mark.parametrize("points, turn", [(LEFT, +1.0), (RIGHT, -1.0)], ids=["left", "right"])
def test_heading_turns_by_90_degrees(points, turn):
    route = Route.from_waypoints(points, R)
    _, heading, _ = route.evaluate(np.array([0.0, route.total_length]))
    assert heading[0] == pytest.approx(0.0, abs=1e-12)
    assert heading[1] - heading[0] == pytest.approx(turn * math.pi / 2, abs=1e-12)


@pytest.mark.parametrize("points, turn", [(LEFT, +1.0), (RIGHT, -1.0)], ids=["left", "right"])
def test_arc_middle_is_at_radius_from_hand_centre(points, turn):
    route = Route.from_waypoints(points, R)
    # The arc runs from the tangent point (8, 0) and its centre lies r to the side of the
    # turn: (8, +2) for a left turn, (8, -2) for a right turn.
    centre = np.array([8.0, turn * R])
    s_mid = 8.0 + R * math.pi / 4
    pos, heading, k = route.evaluate(np.array(s_mid))
    assert np.linalg.norm(pos - centre) == pytest.approx(R, abs=1e-12)
    # the middle of the arc lies on the bisector of the corner, i.e. at 45 deg from the centre
    np.testing.assert_allclose(pos, centre + R * np.array([math.sqrt(0.5), -turn * math.sqrt(0.5)]), atol=1e-12)
    assert heading == pytest.approx(turn * math.pi / 4, abs=1e-12)
    # signed curvature: +1/r to the left, -1/r to the right
    assert k == pytest.approx(turn / R, abs=1e-12)
    # and every arc point, not just the middle, is r from the centre
    s = np.linspace(8.0, 8.0 + R * math.pi / 2, 50)
    pts, _, ks = route.evaluate(s)
    np.testing.assert_allclose(np.linalg.norm(pts - centre, axis=1), R, atol=1e-12)
    # the straight pieces have zero curvature
    _, _, k_lines = route.evaluate(np.array([1.0, 7.9, 12.0, route.total_length]))
    np.testing.assert_allclose(k_lines, 0.0)


@pytest.mark.parametrize("angle_deg", [0.0, 45.0, 100.0, 180.0, -100.0])
@pytest.mark.parametrize("points, turn", [(LEFT, +1.0), (RIGHT, -1.0)], ids=["left", "right"])
def test_heading_is_continuous_for_any_orientation(points, turn, angle_deg):
    """The heading along the route is continuous (no 2 pi jumps), so it turns by exactly +-90 deg.

    Rotating the whole corner must not change this; near +-180 deg the raw ``arctan2`` of the
    leg directions wraps, which must not leak into the heading along the curve.
    """
    route = Route.from_waypoints(rotated(points, math.radians(angle_deg)), R)
    s = np.linspace(0.0, route.total_length, 4001)
    _, heading, _ = route.evaluate(s)
    # consecutive samples are 0.005 m apart on a 2 m radius: heading steps <= 0.0025 rad
    assert np.abs(np.diff(heading)).max() < 0.01
    assert heading[-1] - heading[0] == pytest.approx(turn * math.pi / 2, abs=1e-9)


@pytest.mark.parametrize("points", [LEFT, RIGHT, rotated(LEFT, 2.0), rotated(RIGHT, -0.7)])
def test_unit_speed_along_route(points):
    route = Route.from_waypoints(points, R)
    s = np.linspace(0.0, route.total_length, 2001)
    h = 1e-6
    inner = s[1:-1]
    p_plus, _, _ = route.evaluate(inner + h)
    p_minus, _, _ = route.evaluate(inner - h)
    d = (p_plus - p_minus) / (2 * h)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-6)
    _, heading, _ = route.evaluate(inner)
    np.testing.assert_allclose(d, np.column_stack([np.cos(heading), np.sin(heading)]), atol=1e-6)
    # curvature = d(heading)/ds, checked away from the piece boundaries
    away = np.min(np.abs(inner[:, None] - boundaries(route)[None]), axis=1) > 1e-3
    _, h_plus, _ = route.evaluate(inner[away] + h)
    _, h_minus, _ = route.evaluate(inner[away] - h)
    _, _, k = route.evaluate(inner[away])
    np.testing.assert_allclose(np.angle(np.exp(1j * (h_plus - h_minus))) / (2 * h), k, atol=1e-5)


def test_radius_too_large_is_reduced_on_short_segment():
    # corner at (2, 0): the first leg is only 2 m long. Half the shorter leg (1 m) is the most a
    # 90 deg fillet may use, so r shrinks from 5 to 1 / tan(45 deg) = 1.
    pts = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 10.0]])
    route = Route.from_waypoints(pts, 5.0)
    # 1 m straight + quarter arc of radius 1 + 9 m straight
    assert route.total_length == pytest.approx(1.0 + math.pi / 2 + 9.0, abs=1e-12)
    s = np.linspace(0.0, route.total_length, 3001)
    pos, heading, k = route.evaluate(s)
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(heading))
    np.testing.assert_allclose(pos[0], pts[0], atol=1e-12)
    np.testing.assert_allclose(pos[-1], pts[-1], atol=1e-9)
    step = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    ds = s[1] - s[0]
    assert step.max() <= ds * (1 + 1e-9)  # no jumps
    assert heading[-1] - heading[0] == pytest.approx(math.pi / 2, abs=1e-12)
    assert np.abs(k).max() == pytest.approx(1.0, abs=1e-12)  # the reduced radius
    # arc centre by hand: tangent point (1, 0), centre 1 m to the left: (1, 1)
    on_arc = np.abs(k) > 0
    np.testing.assert_allclose(np.linalg.norm(pos[on_arc] - [1.0, 1.0], axis=1), 1.0, atol=1e-12)


def test_radius_reduced_between_two_close_corners():
    # a jog: +x, 1 m of +y, +x again. Both fillets share the 1 m middle leg, so each gets
    # 0.5 m of it: r = 0.5 (90 deg corners), and the middle straight vanishes.
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 1.0], [20.0, 1.0]])
    route = Route.from_waypoints(pts, 3.0)
    assert route.total_length == pytest.approx(9.5 + 2 * (0.5 * math.pi / 2) + 9.5, abs=1e-12)
    s = np.linspace(0.0, route.total_length, 4001)
    pos, heading, k = route.evaluate(s)
    np.testing.assert_allclose(pos[-1], pts[-1], atol=1e-9)
    assert np.linalg.norm(np.diff(pos, axis=0), axis=1).max() <= (s[1] - s[0]) * (1 + 1e-9)
    assert np.abs(np.diff(heading)).max() < 0.02
    assert heading[-1] == pytest.approx(0.0, abs=1e-12)
    assert np.abs(k).max() == pytest.approx(2.0, abs=1e-12)
    for b in boundaries(route):
        p1, h1, _ = route.evaluate(np.array(b - 1e-9))
        p2, h2, _ = route.evaluate(np.array(b + 1e-9))
        np.testing.assert_allclose(p1, p2, atol=1e-8)
        assert h1 == pytest.approx(h2, abs=1e-7)


# --- SpeedProfile -----------------------------------------------------------------------------


def trapezoid(y, x):
    return (np.trapezoid if hasattr(np, "trapezoid") else np.trapz)(y, x)


@pytest.mark.parametrize(
    "times, speeds",
    [
        ([0.0, 1.0, 3.0, 4.0], [0.0, 2.0, 2.0, 0.5]),
        ([0.5, 1.5, 3.0, 4.0], [1.0, 2.0, 0.0, 0.5]),  # constant 1 m/s before the first knot
        ([2.0], [1.5]),
    ],
)
def test_distance_is_integral_of_speed(times, speeds):
    prof = SpeedProfile(np.array(times), np.array(speeds))
    for t_end in [0.0, 0.3, 1.0, 2.2, 3.7, 5.0]:
        grid = np.linspace(0.0, t_end, 200001)
        expected = trapezoid(prof.speed(grid), grid) if t_end > 0 else 0.0
        assert float(prof.distance(np.array(t_end))) == pytest.approx(expected, abs=1e-6), t_end
    # vectorised call agrees with scalar calls
    ts = np.array([0.0, 0.3, 2.2, 5.0])
    np.testing.assert_allclose(prof.distance(ts), [float(prof.distance(np.array(t))) for t in ts])


def test_constant_profile_stands_until_start_time():
    prof = SpeedProfile.constant(1.4, start_time=2.0)
    t = np.array([0.0, 0.5, 1.0, 1.999])
    np.testing.assert_allclose(prof.speed(t), 0.0)
    np.testing.assert_allclose(prof.distance(t), 0.0)
    t = np.array([2.1, 3.0, 7.5])
    np.testing.assert_allclose(prof.speed(t), 1.4)
    np.testing.assert_allclose(prof.distance(t), 1.4 * (t - 2.0), atol=1e-5)
    # start at 0: moving from the first instant
    prof0 = SpeedProfile.constant(0.9)
    np.testing.assert_allclose(prof0.speed(np.array([0.0, 3.0])), 0.9)
    np.testing.assert_allclose(prof0.distance(np.array([0.0, 3.0])), [0.0, 2.7], atol=1e-12)


def test_acceleration_is_slope_of_speed():
    prof = SpeedProfile(np.array([0.0, 2.0, 10.0]), np.array([0.0, 4.0, 4.0]))
    t = np.array([0.5, 1.9, 3.0, 12.0])
    h = 1e-6
    fd = (prof.speed(t + h) - prof.speed(t - h)) / (2 * h)
    np.testing.assert_allclose(prof.acceleration(t), fd, atol=1e-6)
    np.testing.assert_allclose(prof.acceleration(t), [2.0, 2.0, 0.0, 0.0])


# --- Trajectory -------------------------------------------------------------------------------


def left_trajectory():
    route = Route.from_waypoints(np.array([[1.0, -2.0], [11.0, -2.0], [11.0, 6.0]]), R)
    prof = SpeedProfile(np.array([0.0, 2.0, 4.0, 6.0]), np.array([0.0, 3.0, 1.5, 2.5]))
    return Trajectory(route, prof)


def test_trajectory_velocity_and_yaw_rate_match_finite_differences():
    traj = left_trajectory()
    # route: 8 m line, pi m arc (radius 2, from s = 8), 6 m line
    t = np.linspace(0.05, 8.0, 160)
    s = traj.arc_length(t)
    near = (np.abs(s[:, None] - np.array([8.0, 8.0 + math.pi])[None]).min(1) < 1e-3) | (
        np.abs(t[:, None] - np.array([2.0, 4.0, 6.0])[None]).min(1) < 1e-3
    )
    t = t[~near & (s < traj.route.total_length - 1e-3)]
    on_arc = (traj.arc_length(t) > 8.0) & (traj.arc_length(t) < 8.0 + math.pi)
    assert on_arc.sum() >= 5 and (~on_arc).sum() >= 20
    h = 1e-6
    pos, heading, vel, yaw_rate = traj.state(t)
    p_plus, h_plus, _, _ = traj.state(t + h)
    p_minus, h_minus, _, _ = traj.state(t - h)
    np.testing.assert_allclose(vel, (p_plus - p_minus) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(yaw_rate, (h_plus - h_minus) / (2 * h), atol=1e-6)
    # on the arc the yaw rate is speed / r (left turn, positive)
    speed = np.linalg.norm(vel, axis=1)
    np.testing.assert_allclose(yaw_rate[on_arc], speed[on_arc] / R, atol=1e-12)
    np.testing.assert_allclose(yaw_rate[~on_arc], 0.0, atol=1e-12)
    np.testing.assert_allclose(speed, traj.speed.speed(t), atol=1e-12)


def test_trajectory_stops_at_route_end():
    traj = left_trajectory()
    # distance: 3 (0-2 s) + 4.5 (2-4 s) + 4 (4-6 s) + 2.5 / s after: the 14 + pi m route ends
    # at 11.5 + 2.5 * (t - 6) = 14 + pi  ->  t = 6 + (2.5 + pi) / 2.5
    t_end = 6.0 + (2.5 + math.pi) / 2.5
    assert float(traj.speed.distance(np.array(t_end))) == pytest.approx(14.0 + math.pi, abs=1e-9)
    t = np.array([t_end + 0.01, t_end + 1.0, 100.0])
    pos, heading, vel, yaw_rate = traj.state(t)
    np.testing.assert_allclose(pos, np.tile([11.0, 6.0], (3, 1)), atol=1e-9)
    np.testing.assert_allclose(heading, math.pi / 2, atol=1e-12)
    np.testing.assert_allclose(vel, 0.0)
    np.testing.assert_allclose(yaw_rate, 0.0)
    np.testing.assert_allclose(traj.moving_speed(t), 0.0)
    # still moving just before the end
    _, _, vel, _ = traj.state(np.array(t_end - 0.01))
    assert np.linalg.norm(vel) == pytest.approx(2.5)
    # and the position stays put: finite differences at the end are zero too
    p1, _, _, _ = traj.state(np.array(t_end + 0.5))
    p2, _, _, _ = traj.state(np.array(t_end + 0.5 + 1e-3))
    np.testing.assert_allclose(p1, p2, atol=1e-12)


# --- bad inputs -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "points",
    [
        [[0.0, 0.0]],  # one waypoint
        [[0.0, 0.0], [1.0, 1.0], [1.0, 1.0], [2.0, 0.0]],  # repeated waypoint
        [[3.0, 3.0], [3.0, 3.0]],
        [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]],  # not 2-D
    ],
)
def test_bad_waypoints_raise(points):
    with pytest.raises(ValueError):
        Route.from_waypoints(np.array(points), 1.0)


@pytest.mark.parametrize(
    "times, speeds",
    [
        ([0.0, 1.0, 1.0], [0.0, 1.0, 2.0]),  # repeated time
        ([0.0, 2.0, 1.0], [0.0, 1.0, 2.0]),  # decreasing time
        ([0.0, 1.0], [1.0, -0.5]),  # negative speed
        ([0.0, 1.0], [1.0]),  # mismatched
        ([-1.0, 1.0], [0.0, 2.0]),  # time starts at 0
        ([], []),
    ],
)
def test_bad_speed_profile_raises(times, speeds):
    with pytest.raises(ValueError):
        SpeedProfile(np.array(times, float), np.array(speeds, float))


@pytest.mark.parametrize("s", [0.0, 3.2, 9.9, 14.0, 1e3])
def test_the_tail_of_a_route_continues_it_from_any_arc_length(s):
    route = Route.from_waypoints(np.array([[0.0, 0.0], [8.0, 0.0], [8.0, 6.0], [2.0, 9.0]]), 2.0)
    tail = route.tail(s)
    start = min(s, route.total_length)
    assert tail.total_length == pytest.approx(route.total_length - start)
    u = np.linspace(0.0, tail.total_length, 37)
    for a, b in zip(tail.evaluate(u), route.evaluate(start + u)):
        np.testing.assert_allclose(a, b, atol=1e-9)
