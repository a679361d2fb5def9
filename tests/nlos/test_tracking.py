"""The tracker on hand-built scenes, track metrics by hand, and time to collision solved by hand."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from nlos.metrics import LocalizationScore, TrackScore, recall_lift
from nlos.tracer import SOURCE_DIRECT, SOURCE_MIRRORED
from nlos.tracking import (NO_UPDATE, Footprint, Tracker, TrackerConfig, constant_velocity, kalman_update, mahalanobis,
                           time_to_collision, warning)
from sim.geometry import to_local
from sim.route import Route, SpeedProfile, Trajectory
from sim.schema import ConfigError

DT = 0.1
STILL = np.zeros(3)  # a radar at the world origin looking along +x


def run(tracker: Tracker, frames: list[tuple[np.ndarray, np.ndarray]], poses=None) -> list:
    """Feed (positions (e, 2), sources (e,)) per frame at 10 Hz; the TrackFrames."""
    return [tracker.step(k * DT, STILL if poses is None else poses[k], z, s) for k, (z, s) in enumerate(frames)]


def crossing(rng: np.random.Generator, n: int = 100, sigma: float = 0.2):
    """Two walkers crossing at right angles at (10, 0) after 5 s (1.41 m/s each); truths (n, 2, 2)."""
    t = np.arange(n) * DT
    a = np.column_stack([5 + t, -5 + t])
    b = np.column_stack([5 + t, 5 - t])
    truth = np.stack([a, b], 1)
    z = truth + sigma * rng.standard_normal(truth.shape)
    return truth, [(z[k], np.full(2, SOURCE_DIRECT)) for k in range(n)]


def track_ids_of(out: list, truth: np.ndarray, i: int) -> set[int]:
    """IDs of the confirmed track nearest walker ``i`` from frame 3 on, wherever the two walkers
    are more than 1 m apart (at the crossing itself "nearest" means nothing)."""
    ids = set()
    for k in range(3, len(out)):
        if np.linalg.norm(truth[k, 0] - truth[k, 1]) > 1.0:
            live = np.flatnonzero(out[k].confirmed)
            ids.add(int(out[k].ids[live[np.argmin(np.linalg.norm(out[k].position[live] - truth[k, i], axis=1))]]))
    return ids


def test_crossing_targets_keep_their_ids():
    truth, frames = crossing(np.random.default_rng(7))
    out = run(Tracker(), frames)
    for f in out[3:]:
        assert f.confirmed.sum() == 2
    ids_a, ids_b = track_ids_of(out, truth, 0), track_ids_of(out, truth, 1)
    assert len(ids_a) == 1 and len(ids_b) == 1 and ids_a != ids_b
    # and the filter follows them: velocity near (1, -1) and (1, 1) m/s at the end
    last = out[-1]
    va = last.velocity[last.ids == ids_a.pop()][0]
    assert np.allclose(va, [1.0, 1.0], atol=0.3)


def test_crossing_seen_from_a_moving_radar_in_the_odometry_frame():
    """The estimates arrive in each frame's radar frame; the tracker places them with the pose."""
    truth, _ = crossing(np.random.default_rng(3))
    n = len(truth)
    poses = np.column_stack([np.arange(n) * DT * 0.8 - 6, np.linspace(0.0, -1.0, n), np.linspace(0.0, 0.3, n)])  # driving and turning
    rng = np.random.default_rng(4)
    frames = [(to_local(truth[k], poses[k, :2], poses[k, 2]) + 0.2 * rng.standard_normal((2, 2)), np.full(2, SOURCE_DIRECT))
              for k in range(n)]
    tracker = Tracker()
    out = run(tracker, frames, poses)
    ids = track_ids_of(out, truth, 0)
    assert len(ids) == 1 and len(track_ids_of(out, truth, 1)) == 1
    err = np.linalg.norm(out[-1].position[out[-1].ids == ids.pop()][0] - truth[-1, 0])
    assert err < 0.4


def test_a_target_seen_only_through_mirrored_estimates_is_tracked():
    rng = np.random.default_rng(11)
    n = 60
    t = np.arange(n) * DT
    truth = np.column_stack([12.0 - 0.2 * t, 6.0 - 1.2 * t])  # a hidden walker coming out of a side road
    sigma = TrackerConfig().sigma_mirrored  # mirror noise as the filter models it
    frames = [(truth[k : k + 1] + sigma * rng.standard_normal((1, 2)), np.array([SOURCE_MIRRORED])) for k in range(n)]
    out = run(Tracker(), frames)
    assert all(f.confirmed.sum() == 1 and len(f) == 1 for f in out[2:])
    assert len({int(f.ids[0]) for f in out}) == 1
    assert out[-1].source[0] == SOURCE_MIRRORED
    tracked = np.array([np.linalg.norm(f.position[0] - truth[k]) for k, f in enumerate(out)])
    raw = np.array([np.linalg.norm(z[0] - truth[k]) for k, (z, _) in enumerate(frames)])
    # once converged, the filter averages the mirror noise down well below a single estimate's
    assert tracked[20:].mean() < 0.6 * raw[20:].mean()
    assert tracked[20:].max() < 2 * sigma


def test_mirrored_estimates_weigh_less_than_direct_ones():
    cfg = TrackerConfig()
    x = np.zeros((2, 4))
    p = np.tile(np.diag([0.25, 0.25, 1.0, 1.0]), (2, 1, 1))
    z = np.ones((2, 2))
    xu, pu = kalman_update(x, p, z, cfg.measurement_variance(np.array([SOURCE_DIRECT, SOURCE_MIRRORED])))
    # scalar Kalman gain 0.25 / (0.25 + r) per axis
    sd, sm = cfg.sigma_direct, cfg.sigma_mirrored
    assert sm > sd
    assert xu[0, 0] == pytest.approx(0.25 / (0.25 + sd**2))
    assert xu[1, 0] == pytest.approx(0.25 / (0.25 + sm**2))
    assert pu[0, 0, 0] == pytest.approx(0.25 * sd**2 / (0.25 + sd**2))
    assert np.allclose(pu, pu.transpose(0, 2, 1))


def test_constant_velocity_model_and_mahalanobis_by_hand():
    f, q = constant_velocity(0.5, 2.0)
    assert np.allclose(f @ np.array([1.0, 2.0, 3.0, -4.0]), [2.5, 0.0, 3.0, -4.0])
    assert q[0, 0] == pytest.approx(2.0 * 0.125 / 3) and q[0, 2] == pytest.approx(2.0 * 0.125) and q[2, 2] == pytest.approx(1.0)
    cov = np.array([[[1.0, 0.5], [0.5, 2.0]]])
    d2 = mahalanobis(np.zeros((1, 2)), cov, np.array([[1.0, 1.0], [2.0, 0.0]]), np.array([1.0, 0.0]))
    s1 = cov[0] + np.eye(2)
    assert d2[0, 0] == pytest.approx(np.array([1.0, 1.0]) @ np.linalg.solve(s1, [1.0, 1.0]))
    assert d2[0, 1] == pytest.approx(np.array([2.0, 0.0]) @ np.linalg.solve(cov[0], [2.0, 0.0]))


def test_a_single_false_alarm_never_becomes_confirmed():
    cfg = TrackerConfig()
    target = np.array([[8.0, 1.0]])
    alarm = np.array([[4.0, -6.0]])
    frames = [(target, np.array([SOURCE_DIRECT]))] * 10
    frames[4] = (np.concatenate([target, alarm]), np.array([SOURCE_DIRECT, SOURCE_MIRRORED]))
    tracker = Tracker(cfg)
    out = run(tracker, frames)
    alarm_id = [t for t in tracker.track_ids if np.allclose(tracker.history(t)[0, 1:3], alarm[0])]
    assert len(alarm_id) == 1
    seen = [k for k, f in enumerate(out) if alarm_id[0] in f.ids]
    # born at frame 4, gone once M = 2 of its first N = 3 frames are out of reach
    assert seen == [4, 5]
    assert not any(f.confirmed[f.ids == alarm_id[0]].any() for f in out)


def test_reported_tracks_are_the_confirmed_ones_and_the_tentative_ones_updated_now():
    # a walker seen from frame 0, then through a gap of two frames; a false alarm at frame 4 only
    cfg = TrackerConfig()
    walker = [np.array([[8.0 + 0.1 * k, 1.0]]) for k in range(10)]
    alarm = np.array([[4.0, -6.0]])
    frames = [(w, np.array([SOURCE_DIRECT])) for w in walker]
    frames[4] = (np.concatenate([walker[4], alarm]), np.array([SOURCE_DIRECT, SOURCE_MIRRORED]))
    frames[6] = frames[7] = (np.zeros((0, 2)), np.zeros(0, dtype=np.int64))
    out = run(Tracker(cfg), frames)
    reported = [to_set(f.position[f.reported]) for f in out]
    # the walker's first frame is reported before confirmation (as the raw estimate would be) ...
    assert not out[0].confirmed.any() and reported[0] == {(8.0, 1.0)}
    # ... the confirmed track coasts through the gap, and the alarm shows in its own frame only
    assert all(len(reported[k]) == 1 for k in (6, 7)) and len(reported[4]) == 2 and len(reported[5]) == 1
    assert (4.0, -6.0) not in reported[5] and out[5].ids.size == 2  # alive, tentative, not reported


def to_set(points: np.ndarray) -> set[tuple[float, float]]:
    return {(round(float(x), 6), round(float(y), 6)) for x, y in points}


def test_birth_needs_m_of_n_hits():
    cfg = TrackerConfig(confirm_hits=3, confirm_window=4)
    z = (np.array([[6.0, 0.0]]), np.array([SOURCE_DIRECT]))
    none = (np.zeros((0, 2)), np.zeros(0, dtype=np.int64))
    out = run(Tracker(cfg), [z, none, z, z, z])
    assert [bool(f.confirmed.any()) for f in out] == [False, False, False, True, True]
    out = run(Tracker(cfg), [z, none, none, z])  # 2 of 4 at most: dropped after the second miss
    assert [len(f) for f in out[:3]] == [1, 1, 0]


def test_death_after_k_misses():
    cfg = TrackerConfig(max_misses=4)
    z = (np.array([[6.0, 0.0]]), np.array([SOURCE_DIRECT]))
    none = (np.zeros((0, 2)), np.zeros(0, dtype=np.int64))
    tracker = Tracker(cfg)
    out = run(tracker, [z] * 5 + [none] * 6)
    assert [len(f) for f in out] == [1] * 5 + [1, 1, 1, 0, 0, 0]
    assert list(out[7].misses) == [3] and not out[7].updated[0] and out[7].source[0] == SOURCE_DIRECT
    hist = tracker.history(tracker.track_ids[0])
    assert len(hist) == 8 and list(hist[5:, 5]) == [NO_UPDATE] * 3
    # K counts consecutive misses: a hit in between starts the count again
    out = run(Tracker(cfg), [z] * 3 + [none] * 3 + [z] + [none] * 4)
    assert [len(f) for f in out] == [1] * 10 + [0]


def test_a_track_leaving_the_field_of_view_ends():
    cfg = TrackerConfig(max_range=10.0)
    frames = [(np.array([[8.0 + 0.5 * k, 0.0]]), np.array([SOURCE_DIRECT])) for k in range(6)]
    out = run(Tracker(cfg), frames)
    # past 10 m the estimate is out of view: its own track ends at once, no track starts beyond
    assert [len(f) for f in out] == [1, 1, 1, 1, 1, 0]


def test_tracking_is_deterministic():
    def once():
        _, frames = crossing(np.random.default_rng(5))
        tracker = Tracker()
        out = run(tracker, frames)
        return [f.state for f in out], [tracker.history(t) for t in tracker.track_ids]

    (s1, h1), (s2, h2) = once(), once()
    assert all(np.array_equal(a, b) for a, b in zip(s1, s2)) and all(np.array_equal(a, b) for a, b in zip(h1, h2))


def test_config_is_validated():
    with pytest.raises(ConfigError, match="confirm_hits"):
        TrackerConfig(confirm_hits=4, confirm_window=3)
    with pytest.raises(ConfigError, match="gate_probability"):
        TrackerConfig(gate_probability=1.0)
    assert TrackerConfig().gate == pytest.approx(-2 * math.log(0.01))  # chi-square, 2 dof, in closed form


# --- metrics ----------------------------------------------------------------------------------


def test_track_score_counts_switches_and_fragmentations_by_hand():
    """Pedestrian A at (0, 0), B at (10, 0); scripted tracks per frame (key, position)."""
    a, b = np.array([0.0, 0.0]), np.array([10.0, 0.0])
    script = [
        # frame: tracks, A evaluable, B evaluable
        ([(1, a), (7, b)], True, True),
        ([(1, a), (7, b)], True, True),
        ([(7, b)], True, True),                        # A missed: its stretch is interrupted
        ([(1, a + 0.1), (7, b)], True, True),          # A resumes on 1: fragmentation 1
        ([(2, a), (7, b)], True, True),                # A on 2: switch 1
        ([(2, a + [0.9, 0.0]), (3, a), (7, b)], True, True),  # 3 is closer, A stays on 2 (continuity); 3 is a false track
        ([(7, b)], False, True),                       # A not observed: no interruption
        ([(2, a), (7, b)], True, True),                # A back on 2: nothing
        ([(2, a), (8, b + 0.5)], True, False),         # B on 8 while unobserved: switch 2
        ([(2, a)], True, True),                        # B missed
        ([(2, a), (7, b)], True, True),                # B back on 7: switch 3, fragmentation 2
    ]
    score = TrackScore(gate=1.0)
    for tracks, ea, eb in script:
        keys = [k for k, _ in tracks]
        pos = np.array([p for _, p in tracks])
        score.add(keys, pos, np.stack([a, b]), np.array([ea, eb]), ["A", "B"])
    r = score.result()
    assert r["id_switches"] == 3
    assert r["fragmentations"] == 2
    assert r["misses"] == 2  # A in frame 2, B in frame 9
    assert r["matches"] == 9 + 9  # evaluable 10 times each, one miss each
    assert r["pedestrians"] == 2 and r["tracks_matched"] == 4  # 1, 2, 7, 8; never 3


def test_recall_lift_compares_like_with_like():
    truth = np.array([[5.0, 0.0]])
    frame, tracked = LocalizationScore(2.0), LocalizationScore(2.0)
    for k in range(4):
        frame.add(truth + 0.5 if k % 2 else np.zeros((0, 2)), truth, np.array([True]), np.array([True]))
        tracked.add(truth + 0.4, truth, np.array([True]), np.array([True]))
    lift = recall_lift(frame.result(), tracked.result())
    assert lift["nlos_recall_frame"] == 0.5 and lift["nlos_recall_tracked"] == 1.0 and lift["nlos_recall_lift"] == 0.5
    assert lift["nlos_error_change_m"] == pytest.approx(0.4 * math.sqrt(2) - 0.5 * math.sqrt(2))
    assert lift["error_unchanged"]


# --- time to collision ------------------------------------------------------------------------

V_EGO = 5.0
FOOT = Footprint(length=4.5, width=1.8, rear_overhang=1.0)  # front edge 3.5 m ahead of the route point


def straight_ego() -> Trajectory:
    """From (0, 0) along +x at 5 m/s."""
    return Trajectory(Route.from_waypoints(np.array([[0.0, 0.0], [200.0, 0.0]])), SpeedProfile.constant(V_EGO))


def test_ttc_front_hit_equals_the_analytic_value():
    # pedestrian at x = 20 crossing at 1.2 m/s from y = -3: in the car's lane (|y| <= 0.9 + 0.3)
    # when the front edge, at 3.5 + 5 t, reaches 20 - 0.3: t = 16.2 / 5 = 3.24 s, y = 0.888
    ttc = time_to_collision(straight_ego(), 0.0, np.array([[20.0, -3.0]]), np.array([[0.0, 1.2]]), FOOT, radius=0.3)
    assert ttc[0] == pytest.approx(3.24, abs=1e-3)


def test_ttc_corner_hit_equals_the_analytic_value():
    # coming from y = 5 at -1.2 m/s the pedestrian is still beside the lane (y = 1.112) when the
    # front reaches it: first contact on the front-left corner (3.5 + 5 t, 0.9), where
    # (16.5 - 5 t)^2 + (4.1 - 1.2 t)^2 = 0.3^2: the smaller root
    a, b, c = 25 + 1.44, -2 * (16.5 * 5 + 4.1 * 1.2), 16.5**2 + 4.1**2 - 0.09
    t = (-b - math.sqrt(b * b - 4 * a * c)) / (2 * a)
    assert 16.5 - 5 * t > 0 and 4.1 - 1.2 * t > 0  # the corner's quadrant indeed
    ttc = time_to_collision(straight_ego(), 0.0, np.array([[20.0, 5.0]]), np.array([[0.0, -1.2]]), FOOT, radius=0.3)
    assert ttc[0] == pytest.approx(t, abs=1e-3)


def test_ttc_is_vectorized_over_tracks_and_infinite_without_contact():
    pos = np.array([[20.0, -3.0], [20.0, 5.0], [20.0, 4.0], [2.0, 0.5], [60.0, 0.0]])
    vel = np.array([[0.0, 1.2], [0.0, -1.2], [5.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    ttc = time_to_collision(straight_ego(), 0.0, pos, vel, FOOT, radius=0.3, horizon=6.0)
    # walking alongside never meets; standing on the footprint is 0; 60 m ahead is out of the horizon
    assert ttc[0] == pytest.approx(3.24, abs=1e-3)
    assert np.isinf(ttc[2]) and ttc[3] == 0.0 and np.isinf(ttc[4])
    one = time_to_collision(straight_ego(), 0.0, pos[1:2], vel[1:2], FOOT, radius=0.3, horizon=6.0)
    assert ttc[1] == one[0]
    # the same encounter started 2 s later on the ego's clock: the ego is 10 m further
    later = time_to_collision(straight_ego(), 2.0, np.array([[30.0, -3.0]]), np.array([[0.0, 1.2]]), FOOT, radius=0.3)
    assert later[0] == pytest.approx(3.24, abs=1e-3)
    assert list(warning(ttc, 2.0)) == [False, False, False, True, False]


def test_ttc_follows_a_turning_route():
    # a right turn of radius 6 m: a pedestrian standing where the arc goes is hit, one on the
    # straight continuation is not
    route = Route.from_waypoints(np.array([[0.0, 0.0], [20.0, 0.0], [20.0, -30.0]]), corner_radius=6.0)
    ego = Trajectory(route, SpeedProfile.constant(V_EGO))
    pos, _, _ = route.evaluate(np.array([route.total_length * 0.6]))
    ttc = time_to_collision(ego, 0.0, np.vstack([pos, [[30.0, 0.0]]]), np.zeros((2, 2)), FOOT, horizon=10.0)
    assert np.isfinite(ttc[0]) and np.isinf(ttc[1])
    # the contact happens before the route point reaches the pedestrian, by at most the front overhang
    assert (route.total_length * 0.6 - 3.5 - 0.3) / V_EGO - 0.01 <= ttc[0] <= route.total_length * 0.6 / V_EGO


def test_footprint_is_validated():
    with pytest.raises(ConfigError, match="rear_overhang"):
        dataclasses.replace(FOOT, rear_overhang=5.0)


def test_a_pedestrian_the_ego_passes_keeps_its_track_until_out_of_range():
    # the radar drives along +x at 8 m/s past a walker standing 3 m to its left at x = 10: the
    # walker goes from ahead to beside and behind the radar while its estimates keep coming
    n = 30  # the walker stays within 20 m (max_range)
    poses = np.column_stack([8.0 * np.arange(n) * DT, np.zeros(n), np.zeros(n)])
    walker = np.array([10.0, 3.0])
    frames = [(to_local(walker[None], p[:2], p[2]), np.array([SOURCE_DIRECT])) for p in poses]
    out = run(Tracker(), frames, poses)
    assert all(f.reported.sum() == 1 for f in out[1:]) and len({int(f.ids[0]) for f in out}) == 1
    behind = [k for k, p in enumerate(poses) if p[0] > walker[0] + 3.0]  # more than 45 deg behind the radar
    narrow = run(Tracker(TrackerConfig(half_fov_deg=90.0)), frames, poses)
    assert behind and all(len(narrow[k]) == 0 for k in behind)
    # a walker beyond max_range ends its track in its birth frame
    far = run(Tracker(TrackerConfig(max_range=5.0)), frames[:3], poses[:3])
    assert all(len(f) == 0 for f in far)
