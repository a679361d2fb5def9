"""Checks of sim.actors: pedestrian kinematics, body mesh, ego motion and wheel odometry.

Velocities are checked against central finite differences of positions, distances and geometry
against values worked out by hand in the comments.
"""

import dataclasses
import math

import numpy as np
import pytest

from sim.actors import (
    PART_NAMES,
    Ego,
    EgoSpec,
    OdometryConfig,
    Pedestrian,
    PedestrianSpec,
    body_mesh,
    odometry,
    scatter_points,
)

H = 1e-5  # finite-difference step (s)
IDX = {name: i for i, name in enumerate(PART_NAMES)}

# 5 m along +x, then left to +y; fillet radius 0.8 m: the arc runs from s = 4.2 m to
# s = 4.2 + 0.8 * pi / 2 m. Walking 1.3 m/s from t = 0.5 s.
CORNER = PedestrianSpec(waypoints=((0.0, 0.0), (5.0, 0.0), (5.0, 5.0)), speed=1.3, start_time=0.5,
                        gait_phase=0.4, corner_radius=0.8)
T_ARC_MID = 0.5 + (4.2 + 0.8 * math.pi / 4) / 1.3
T_STRAIGHT = 0.5 + 2.0 / 1.3  # 2 m along the first leg
T_STANDING = 0.3


def fd(f, t, h=H):
    return (f(t + h) - f(t - h)) / (2 * h)


# --- pedestrian kinematics --------------------------------------------------------------------


@pytest.mark.parametrize("t", [T_STRAIGHT, T_ARC_MID, T_STANDING, 0.0 + 2 * H], ids=["straight", "corner", "standing", "t0"])
def test_part_velocity_and_axis_rate_match_finite_differences(t):
    ped = Pedestrian(CORNER)
    body = ped.state(t)
    np.testing.assert_allclose(body.velocity, fd(lambda x: ped.state(x).centre, t), atol=1e-6)
    np.testing.assert_allclose(body.axis_rate, fd(lambda x: ped.state(x).axis, t), atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(body.axis, axis=1), 1.0, atol=1e-12)
    if t < CORNER.start_time:
        np.testing.assert_allclose(body.velocity, 0.0)
        np.testing.assert_allclose(body.axis_rate, 0.0)


def test_corner_case_really_turns():
    # guard for the test above: at T_ARC_MID the walker is on the fillet, heading 45 deg
    body = Pedestrian(CORNER).state(T_ARC_MID)
    assert body.heading == pytest.approx(math.pi / 4, abs=1e-5)
    assert body.axis_rate.any()
    # the torso moves at the walking speed along the heading (up to the small vertical bob)
    # (tolerance: SpeedProfile.constant ramps up over 1 us, so the walker lags by ~1e-6 m)
    np.testing.assert_allclose(body.velocity[IDX["torso"], :2], 1.3 * np.array([math.sqrt(0.5)] * 2), atol=1e-5)


@pytest.mark.parametrize("t", [T_STRAIGHT, T_ARC_MID, T_STANDING])
@pytest.mark.parametrize("per_part", [1, 4])
def test_scatter_point_velocities_match_finite_differences(t, per_part):
    ped = Pedestrian(CORNER)

    def points(x):
        return scatter_points(ped.state(x), ped.rcs, per_part)[0]

    pos, vel, rcs, part, clearance = scatter_points(ped.state(t), ped.rcs, per_part)
    assert pos.shape == vel.shape == (10 * per_part, 3)
    np.testing.assert_allclose(vel, fd(points, t), atol=1e-6)
    np.testing.assert_array_equal(part, np.repeat(np.arange(10), per_part))
    assert rcs.sum() == pytest.approx(ped.rcs.sum())
    assert ped.rcs.sum() == pytest.approx(10 ** (CORNER.rcs_dbsm / 10))
    assert np.all(clearance > 0)


def test_scatter_points_fill_their_part_boxes():
    ped = Pedestrian(CORNER)
    body = ped.state(T_STRAIGHT)
    pos, _, _, part, _ = scatter_points(body, ped.rcs, 12)
    rel = pos - body.centre[part]
    # the part's own axes: along its length, across the body, and the front normal
    lateral = np.array([-np.sin(body.heading), np.cos(body.heading), 0.0])
    front = np.cross(body.axis, lateral)
    along = np.einsum("ij,ij->i", rel, body.axis[part])
    across = rel @ lateral
    ahead = np.einsum("ij,ij->i", rel, front[part])
    np.testing.assert_allclose(rel, along[:, None] * body.axis[part] + across[:, None] * lateral
                               + ahead[:, None] * front[part], atol=1e-12)
    assert np.all(np.abs(along) <= 0.4 * body.length[part] + 1e-12)
    assert np.all(np.abs(across) <= 0.5 * body.width[part] + 1e-12)
    assert np.all(np.abs(ahead) <= 0.5 * body.depth[part] + 1e-12)
    # spread through the box, not piled on the axis
    assert np.std(across / body.width[part]) > 0.2 and np.std(ahead / body.depth[part]) > 0.2


def gait_cycle(speed=1.4, n=240, phase=0.0):
    spec = PedestrianSpec(waypoints=((0.0, 0.0), (100.0, 0.0)), speed=speed, gait_phase=phase)
    ped = Pedestrian(spec)
    period = ped.stride / speed
    t = 3.0 + np.linspace(0.0, period, n, endpoint=False)
    return ped, period, t, [ped.state(x) for x in t]


def test_limbs_swing_faster_than_the_torso():
    ped, period, t, bodies = gait_cycle(1.4)
    # the cycle length (1.5 m at 1.4 m/s) is a plausible human stride
    assert 1.2 < ped.stride < 1.8
    torso_speed = np.array([np.linalg.norm(b.velocity[IDX["torso"]]) for b in bodies])
    assert np.all(np.abs(torso_speed - 1.4) < 0.05 * 1.4)
    for side in ("l", "r"):
        i = IDX[f"shin_{side}"]
        foot_v = np.array([b.velocity[i] + 0.5 * b.length[i] * b.axis_rate[i] for b in bodies])
        foot_speed = np.linalg.norm(foot_v, axis=1)
        shin_speed = np.array([np.linalg.norm(b.velocity[i]) for b in bodies])
        # micro-Doppler: the swinging foot reaches well above the walking speed ...
        assert foot_speed.max() > 1.8 * 1.4
        assert shin_speed.max() > 1.3 * 1.4
        # ... and the stance foot comes almost to rest
        assert foot_speed.min() < 0.5 * 1.4


def test_left_and_right_limbs_in_anti_phase():
    ped, period, t, bodies = gait_cycle(1.4, n=240)
    half = len(t) // 2

    def rel(name):  # part centre relative to the torso, (n, 3)
        return np.array([b.centre[IDX[name]] - b.centre[IDX["torso"]] for b in bodies])

    for part in ("thigh", "shin", "upper_arm", "forearm"):
        left, right = rel(f"{part}_l"), rel(f"{part}_r")
        # forward swing has a real amplitude (>= 3 cm peak to peak)
        assert np.ptp(left[:, 0]) > 0.03, part
        # the right limb repeats the left one half a gait cycle later (walking along +x, so
        # forward = x, vertical = z; lateral y mirrored)
        np.testing.assert_allclose(np.roll(left, -half, axis=0)[:, [0, 2]], right[:, [0, 2]], atol=1e-9)
        np.testing.assert_allclose(left[:, 1], -right[:, 1], atol=1e-12)
    # thighs: exactly opposite forward swings
    l, r = rel("thigh_l")[:, 0], rel("thigh_r")[:, 0]
    assert np.corrcoef(l, r)[0, 1] < -0.99
    # arms swing against the leg of the same side
    assert np.corrcoef(rel("upper_arm_l")[:, 0], rel("thigh_l")[:, 0])[0, 1] < -0.9


def test_torso_follows_route_at_spec_speed():
    # straight route along (3, 4) / 5 from (2, -1); 1.2 m/s from t = 1.5 s
    spec = PedestrianSpec(waypoints=((2.0, -1.0), (32.0, 39.0)), speed=1.2, start_time=1.5)
    ped = Pedestrian(spec)
    for T in (0.0, 1.0, 1.5, 4.0, 6.0, 20.0):
        d = 1.2 * max(0.0, T - 1.5)
        expected = np.array([2.0 + 0.6 * d, -1.0 + 0.8 * d])
        body = ped.state(T)
        np.testing.assert_allclose(body.centre[IDX["torso"], :2], expected, atol=1e-5)
        np.testing.assert_allclose(body.centre[IDX["head"], :2], expected, atol=1e-5)
        assert body.heading == pytest.approx(math.atan2(4, 3), abs=1e-12)


def test_pose_is_continuous_when_setting_off_and_arriving():
    """No part may jump when the walker starts (or stops): finite differences must stay bounded.

    Over 2e-4 s no body part moving at human speeds (< 10 m/s) can travel more than 2 mm.
    """
    spec = PedestrianSpec(waypoints=((0.0, 0.0), (3.0, 0.0)), speed=1.3, start_time=1.0, gait_phase=0.7)
    ped = Pedestrian(spec)
    t_arrive = 1.0 + 3.0 / 1.3
    jumps = {}
    for event, t in (("start", 1.0), ("arrival", t_arrive)):
        jump = np.linalg.norm(ped.state(t + 1e-4).centre - ped.state(t - 1e-4).centre, axis=1)
        jumps[event] = {n: round(float(j), 4) for n, j in zip(PART_NAMES, jump) if j >= 2e-3}
    assert jumps == {"start": {}, "arrival": {}}, f"parts jumping (m in 0.2 ms): {jumps}"


@pytest.mark.parametrize("height", [1.0, 1.75, 2.2])
def test_parts_are_where_a_human_has_them(height):
    spec = PedestrianSpec(waypoints=((0.0, 0.0), (100.0, 0.0)), speed=1.5, height=height, gait_phase=1.1)
    ped = Pedestrian(spec)
    period = ped.stride / 1.5
    for t in np.concatenate([[0.0], 2.0 + np.linspace(0, period, 25)]):
        b = ped.state(t)
        z = b.centre[:, 2]
        for s in ("l", "r"):
            assert z[IDX["head"]] > z[IDX["torso"]] > z[IDX[f"thigh_{s}"]] > z[IDX[f"shin_{s}"]]
            assert z[IDX[f"upper_arm_{s}"]] > z[IDX[f"forearm_{s}"]] > z[IDX[f"shin_{s}"]]
            assert z[IDX[f"upper_arm_{s}"]] > z[IDX[f"thigh_{s}"]]
        head_top = z[IDX["head"]] + 0.5 * b.length[IDX["head"]]
        assert abs(head_top - height) < 0.15 * height
        assert np.all(z >= 0)
        pts = scatter_points(b, ped.rcs, 6)[0]
        assert np.all(pts[:, 2] >= 0)
        # lateral: left parts on the left (+y while walking along +x)
        for name in ("upper_arm", "thigh"):
            assert b.centre[IDX[f"{name}_l"], 1] > 0 > b.centre[IDX[f"{name}_r"], 1]


def test_body_mesh_boxes():
    a = Pedestrian(CORNER)
    b = Pedestrian(PedestrianSpec(waypoints=((0.0, 0.0), (-3.0, 7.0)), speed=1.0, height=1.6))
    states = [a.state(T_ARC_MID), b.state(2.3)]
    verts, faces, part = body_mesh(states)
    assert verts.shape == (8 * 20, 3)
    assert faces.shape == (12 * 20, 3)
    np.testing.assert_array_equal(part, np.repeat(np.arange(20), 12))
    centre = np.concatenate([s.centre for s in states])
    axis = np.concatenate([s.axis for s in states])
    length = np.concatenate([s.length for s in states])
    width = np.concatenate([s.width for s in states])
    depth = np.concatenate([s.depth for s in states])
    for p in range(20):
        v = verts[8 * p : 8 * p + 8]
        f = faces[12 * p : 12 * p + 12]
        # each box's triangles use exactly its own 8 vertices
        assert set(f.ravel()) == set(range(8 * p, 8 * p + 8))
        # the part centre is the mean of its box's vertices
        np.testing.assert_allclose(v.mean(0), centre[p], atol=1e-12)
        # measured along the part's own axes (axis, walking-lateral, and the third direction
        # orthogonal to both), the 8 vertices sit at all sign combinations of half the
        # length, width and depth: the box spans exactly the part
        heading = states[p // 10].heading
        lateral = np.array([-math.sin(heading), math.cos(heading), 0.0])
        assert abs(np.dot(lateral, axis[p])) < 1e-12  # limbs swing in the sagittal plane
        third = np.cross(axis[p], lateral)
        rel = v - centre[p]
        coords = np.column_stack([rel @ axis[p] / length[p], rel @ lateral / width[p], rel @ third / depth[p]])
        np.testing.assert_allclose(np.abs(coords), 0.5, atol=1e-12)
        assert len({tuple(np.sign(c).astype(int)) for c in coords}) == 8
        # triangles face outwards and tile the box surface
        tri = verts[f]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        outward = np.einsum("ij,ij->i", normal, tri.mean(1) - centre[p])
        assert np.all(outward > 0)
        area = 0.5 * np.linalg.norm(normal, axis=1).sum()
        expected = 2 * (length[p] * width[p] + length[p] * depth[p] + width[p] * depth[p])
        assert area == pytest.approx(expected, rel=1e-9)
    v, f, pi = body_mesh([])
    assert v.shape == (0, 3) and f.shape == (0, 3) and pi.shape == (0,)


# --- ego --------------------------------------------------------------------------------------

NO_NOISE = OdometryConfig(speed_scale_sd=0.0, speed_noise_sd=0.0, yaw_rate_noise_sd=0.0,
                          yaw_rate_bias_sd=0.0, yaw_rate_bias_walk=0.0)


def test_static_ego_has_constant_pose_and_zero_radar_velocity():
    heading = math.atan2(2.0, 5.0)
    spec = EgoSpec(waypoints=((3.0, 4.0), (8.0, 6.0), (8.0, 20.0)), speed_knots=((0.0, 0.0), (5.0, 0.0)))
    ego = Ego(spec)
    assert ego.is_static
    t = np.linspace(0.0, 30.0, 31)
    np.testing.assert_allclose(ego.pose(t), np.tile([3.0, 4.0, heading], (31, 1)), atol=1e-12)
    for x in (0.0, 7.7, 30.0):
        pos, yaw, vel = ego.radar_state(x)
        # mount 3.6 m ahead of the rear axle, 0.6 m up
        np.testing.assert_allclose(pos, [3.0 + 3.6 * math.cos(heading), 4.0 + 3.6 * math.sin(heading), 0.6], atol=1e-12)
        assert yaw == pytest.approx(heading)
        np.testing.assert_array_equal(vel, 0.0)


def test_driving_ego_distance():
    spec = EgoSpec(waypoints=((1.0, 2.0), (201.0, 2.0)), speed_knots=((0.0, 0.0), (2.0, 4.0), (10.0, 4.0)))
    ego = Ego(spec)
    assert not ego.is_static
    # 2 m/s^2 for 2 s: d = t^2 up to 4 m at t = 2; then 4 m/s: d = 4 + 4 (t - 2)
    t = np.array([0.0, 1.0, 2.0, 6.0, 10.0, 12.0])
    expected = np.array([0.0, 1.0, 4.0, 20.0, 36.0, 44.0])
    pose = ego.pose(t)
    np.testing.assert_allclose(pose[:, 0] - 1.0, expected, atol=1e-12)
    np.testing.assert_allclose(pose[:, 1], 2.0, atol=1e-12)
    np.testing.assert_allclose(pose[:, 2], 0.0, atol=1e-12)


def test_a_driven_ego_moves_as_one_built_with_those_speeds():
    spec = EgoSpec(waypoints=((0.0, 0.0), (30.0, 0.0), (30.0, -40.0)), speed_knots=((0.0, 5.0),), corner_radius=6.0)
    knots = ((0.0, 5.0), (1.0, 3.0), (1.5, 0.0), (4.0, 0.0))
    driven, rebuilt = Ego(spec).driven(knots), Ego(dataclasses.replace(spec, speed_knots=knots))
    t = np.linspace(0.0, 6.0, 61)
    np.testing.assert_array_equal(driven.pose(t), rebuilt.pose(t))
    for x in (0.3, 1.2, 5.0):
        for a, b in zip(driven.radar_state(x), rebuilt.radar_state(x)):
            np.testing.assert_array_equal(a, b)
    assert driven.is_static == rebuilt.is_static is False
    assert Ego(spec).driven(((0.0, 0.0),)).is_static


RIGHT_TURN = EgoSpec(waypoints=((0.0, 0.0), (30.0, 0.0), (30.0, -40.0)), speed_knots=((0.0, 5.0),),
                     corner_radius=6.0, radar_mount=(3.6, 0.8, 0.6, 10.0))
# the fillet: 24 m of straight, then a 6 m radius quarter arc (3 pi m), then 34 m of straight
T_TURN_MID = (24.0 + 1.5 * math.pi) / 5.0


def test_right_turn_ends_heading_minus_90():
    ego = Ego(RIGHT_TURN)
    t_end = (24.0 + 3 * math.pi + 34.0) / 5.0
    pose = ego.pose(np.array([0.0, T_TURN_MID, t_end + 1.0, 100.0]))
    np.testing.assert_allclose(pose[0], [0.0, 0.0, 0.0], atol=1e-12)
    assert pose[1, 2] == pytest.approx(-math.pi / 4, abs=1e-9)
    # arc centre by hand: (24, -6); its middle is at 45 deg below-right of it
    np.testing.assert_allclose(pose[1, :2], [24.0 + 6 * math.sqrt(0.5), -6.0 + 6 * math.sqrt(0.5)], atol=1e-9)
    np.testing.assert_allclose(pose[2:], [[30.0, -40.0, -math.pi / 2]] * 2, atol=1e-9)


@pytest.mark.parametrize("t", [1.0, 3.0, T_TURN_MID - 0.4, T_TURN_MID, T_TURN_MID + 0.5, 9.0])
def test_radar_velocity_matches_finite_differences(t):
    ego = Ego(RIGHT_TURN)
    _, yaw, vel = ego.radar_state(t)
    np.testing.assert_allclose(vel, fd(lambda x: ego.radar_state(x)[0], t), atol=1e-6)
    assert yaw == pytest.approx(float(ego.pose(np.array(t))[2]) + math.radians(10.0))


def test_radar_on_the_outside_of_a_turn_moves_faster():
    ego = Ego(RIGHT_TURN)
    _, _, vel = ego.radar_state(T_TURN_MID)
    # rear axle: 5 m/s on a 6 m radius turning right (yaw rate -5/6 rad/s). The radar sits
    # 3.6 m ahead and 0.8 m to the left (outside): in the ego frame its velocity is
    # (v + v * 0.8 / 6, -v * 3.6 / 6) = (5.6667, -3.0)
    v, r = 5.0, 6.0
    expected = v * math.hypot(1 + 0.8 / r, 3.6 / r)
    assert np.linalg.norm(vel) == pytest.approx(expected, rel=1e-9)
    assert np.linalg.norm(vel) > v + 1.0
    # on the straight it moves with the axle
    _, _, vel = ego.radar_state(1.0)
    np.testing.assert_allclose(vel, [5.0, 0.0, 0.0], atol=1e-12)


# --- odometry ---------------------------------------------------------------------------------

# accelerate to 4 m/s, right turn on a 6 m fillet between t = 3.25 s and t ~ 5.61 s
ODO_EGO = EgoSpec(waypoints=((0.0, 0.0), (15.0, 0.0), (15.0, -30.0)),
                  speed_knots=((0.0, 0.0), (2.0, 4.0), (10.0, 4.0)), corner_radius=6.0)


def test_noise_free_odometry_reproduces_true_pose():
    ego = Ego(ODO_EGO)
    t = np.linspace(0.0, 10.0, 201)
    true = ego.pose(t)
    assert true[-1, 2] == pytest.approx(-math.pi / 2)  # the turn is included
    odo = odometry(ego, t, NO_NOISE, np.random.default_rng(0))
    err = np.linalg.norm(odo[:, :2] - true[:, :2], axis=1)
    assert err.max() < 0.01, f"position error {err.max():.4f} m at t = {t[err.argmax()]:.2f} s"
    assert np.abs(odo[:, 2] - true[:, 2]).max() < 1e-3


def test_noisy_odometry_drifts_with_time():
    ego = Ego(ODO_EGO)
    t = np.array([1.0, 10.0])
    true = ego.pose(t)
    errs = []
    for seed in range(16):
        odo = odometry(ego, t, OdometryConfig(), np.random.default_rng(seed))
        errs.append(np.linalg.norm(odo[:, :2] - true[:, :2], axis=1))
    errs = np.array(errs).mean(0)
    assert errs[1] > 3 * errs[0]
    assert errs[1] > 0.01  # default noise does something noticeable after 10 s


def test_odometry_seeding():
    ego = Ego(ODO_EGO)
    t = np.linspace(0.0, 8.0, 50)
    a = odometry(ego, t, OdometryConfig(), np.random.default_rng(7))
    b = odometry(ego, t, OdometryConfig(), np.random.default_rng(7))
    c = odometry(ego, t, OdometryConfig(), np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a[1:], c[1:])
    np.testing.assert_array_equal(a[0], ego.pose(np.array(0.0)))  # starts at the true pose


def test_static_ego_odometry_is_exact_start_pose():
    heading = math.atan2(-3.0, 4.0)
    ego = Ego(EgoSpec(waypoints=((-2.0, 5.0), (2.0, 2.0)), speed_knots=((0.0, 0.0),)))
    t = np.linspace(0.0, 20.0, 41)
    cfg = OdometryConfig(speed_noise_sd=0.5, yaw_rate_noise_sd=0.1, yaw_rate_bias_sd=0.1)
    odo = odometry(ego, t, cfg, np.random.default_rng(3))
    start = ego.pose(np.array(0.0))
    np.testing.assert_allclose(start, [-2.0, 5.0, heading], atol=1e-15)
    np.testing.assert_array_equal(odo, np.tile(start, (41, 1)))
    assert odometry(ego, np.zeros(0), cfg, np.random.default_rng(3)).shape == (0, 3)
