"""The realism report on hand-built geometry: observable bins, coverage, concentration, shares."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.stats import PAPER, Recording, realism_report, surface_metrics

# a wall 2 m ahead of a radar at the origin looking along +x: x = 2, y from -6 to 6, facing the
# radar; 24 bins of 0.5 m centred at y = -5.75, -5.25, ..., 5.75
WALL = np.array([[2.0, -6.0, 2.0, 6.0]])
WALL_N = np.array([[-1.0, 0.0]])
POSE = np.array([0.0, 0.0, 0.0])
# max_range 5: |y| < sqrt(25 - 4) = 4.58; fov +/-60 deg: |y| <= 2 tan 60 = 3.46 (the tighter)
OBSERVABLE_5M = [-3.25, -2.75, -2.25, -1.75, -1.25, -0.75, -0.25, 0.25, 0.75, 1.25, 1.75, 2.25, 2.75, 3.25]


def _one(reflectors, normals, pts, max_range=5.0, fov=60.0, pose=POSE):
    return surface_metrics(reflectors, normals, pose[None], [np.asarray(pts, float).reshape(-1, 2)], max_range, fov)


def test_fov_limits_the_observable_bins():
    assert len(OBSERVABLE_5M) == 14
    # one point on each observable bin: full coverage, even spread
    cov, conc = _one(WALL, WALL_N, [[2.0, y] for y in OBSERVABLE_5M])
    assert cov == [1.0]
    assert conc == [pytest.approx(1 / 14)]
    # a point at y = 4.25 is 1 m from the last observable bin (3.25): unassigned
    cov, conc = _one(WALL, WALL_N, [[2.0, 4.25]])
    assert cov == [0.0] and conc == []
    # one at y = 3.7, on the unobservable bin 3.75 but 0.45 m from the observable 3.25, goes there
    cov, conc = _one(WALL, WALL_N, [[2.0, 3.7]])
    assert cov == [pytest.approx(1 / 14)] and conc == [1.0]


def test_range_limits_the_observable_bins():
    # max_range 3: |y| < sqrt(9 - 4) = 2.24, so |y| <= 1.75: 8 bins
    cov, conc = _one(WALL, WALL_N, [[2.0, 0.25], [2.0, 2.75]], max_range=3.0)  # 2.75: 1 m from bin 1.75
    assert cov == [pytest.approx(1 / 8)]
    assert conc == [pytest.approx(1.0)]


def test_coverage_and_concentration_by_hand():
    pts = [
        [2.0, 0.25], [1.8, 0.3], [2.0, 0.45],  # bin y = 0.25 (the last nearer to it than to 0.75)
        [2.0, -1.75],  # bin y = -1.75
        [2.6, 2.25],  # 0.6 m from the nearest bin: not assigned
        [5.0, 0.0],  # far behind the wall: not assigned
    ]
    cov, conc = _one(WALL, WALL_N, pts)
    assert cov == [pytest.approx(2 / 14)]
    assert conc == [pytest.approx((3 / 4) ** 2 + (1 / 4) ** 2)]


def test_a_wall_facing_away_has_no_observable_bins():
    cov, conc = _one(WALL, -WALL_N, [[2.0, 0.25]])
    assert cov == [] and conc == []


def test_a_frame_without_points_counts_zero_coverage():
    cov, conc = _one(WALL, WALL_N, np.zeros((0, 2)))
    assert cov == [0.0] and conc == []


def test_a_reflector_in_between_hides_bins():
    # a 1 m blocker at x = 1 from y = 0.2 to 1.2 hides the far bins whose ray crosses x = 1 at
    # y = yb / 1.99 in [0.2, 1.2]: yb = 0.75, 1.25, 1.75, 2.25; its own bins (1, 0.45) and (1, 0.95)
    # are observable: 14 - 4 + 2 = 12
    refl = np.vstack([WALL, [[1.0, 0.2, 1.0, 1.2]]])
    normals = np.vstack([WALL_N, [[-1.0, 0.0]]])
    pts = [[2.0, 0.25], [2.0, 0.25], [1.0, 0.45], [1.0, 0.95],
           [2.0, 1.25]]  # on a hidden bin: the nearest observable ones are 1 m away
    cov, conc = _one(refl, normals, pts)
    assert cov == [pytest.approx(3 / 12)]
    assert conc == [pytest.approx(0.5**2 + 0.25**2 + 0.25**2)]
    # without the blocker the hidden bin's point counts
    cov, _ = _one(WALL, WALL_N, [[2.0, 1.25]])
    assert cov == [pytest.approx(1 / 14)]


def test_frames_are_averaged_by_the_caller_and_poses_change():
    turned = np.array([0.0, 0.0, math.pi])  # looking away from the wall
    poses = np.array([POSE, POSE, turned])
    pts = [np.array([[2.0, 0.25]]), np.zeros((0, 2)), np.array([[2.0, 0.25]])]
    cov, conc = surface_metrics(WALL, WALL_N, poses, pts, 5.0, 60.0)
    assert cov == [pytest.approx(1 / 14), 0.0]  # the turned frame has no observable bin
    assert conc == [1.0]


def test_a_radar_turned_to_the_left():
    # a wall at y = 2 facing the radar, which looks along +y: the same 14 bins by symmetry
    refl = np.array([[-6.0, 2.0, 6.0, 2.0]])
    normals = np.array([[0.0, -1.0]])
    pose = np.array([0.0, 0.0, math.pi / 2])
    cov, conc = _one(refl, normals, [[0.25, 2.0], [-3.25, 2.0]], pose=pose)
    assert cov == [pytest.approx(2 / 14)]
    assert conc == [pytest.approx(0.5)]


# --- realism report ------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Hand:
    """A hand-made recording, as the report reads one (:class:`sim.stats.Recording`)."""

    ego: str | None
    labels: np.ndarray
    offsets: np.ndarray
    points: np.ndarray
    poses: np.ndarray
    reflectors: np.ndarray | None
    reflector_normal: np.ndarray | None
    max_range: float = 5.0
    fov_deg: float = 60.0

    def radar_trajectory(self) -> np.ndarray:
        return self.poses


def _recording(ego, labels_per_frame, points_per_frame, poses, reflectors, normals) -> Recording:
    counts = [len(lab) for lab in labels_per_frame]
    return _Hand(
        ego=ego,
        labels=np.concatenate([np.asarray(lab, dtype=np.int64) for lab in labels_per_frame]),
        offsets=np.array([0, *np.cumsum(counts)], dtype=np.int64),
        points=np.concatenate([np.asarray(p, float).reshape(-1, 2) for p in points_per_frame]),
        poses=np.asarray(poses, float),
        reflectors=reflectors,
        reflector_normal=normals,
    )


def _fakes():
    static = _recording(
        "static",
        [[0, 4, 1, 4], [4, 0, 2]],
        # a label-1 point on a bin of its own does not count as a surface hit
        [[[1.0, 1.0], [2.0, 0.25], [2.0, 2.75], [2.0, -1.75]], [[2.0, 0.25], [0.5, 0.5], [3.0, 3.0]]],
        [POSE, POSE],
        WALL, WALL_N,
    )
    # looking along +y at a wall y = 2: radar-frame (2, 0.25) is world (-0.25, 2), a bin centre
    dynamic = _recording(
        "dynamic",
        [[4, 0, 0, 5, 3]],
        [[[2.0, 0.25], [1.0, 0.0], [1.0, 0.5], [2.0, 1.25], [3.0, 0.0]]],
        [[0.0, 0.0, math.pi / 2]],
        np.array([[-6.0, 2.0, 6.0, 2.0]]), np.array([[0.0, -1.0]]),
    )
    return static, dynamic


def test_realism_report_by_hand():
    r = realism_report(_fakes())
    assert (r["scenarios"], r["frames"], r["points"]) == (2, 3, 12)
    assert r["points_per_frame"] == pytest.approx(12 / 3)
    assert r["points_per_frame_by_ego"] == {"static": pytest.approx(7 / 2), "dynamic": pytest.approx(5.0)}
    # labels: static 0,4,1,4,4,0,2 and dynamic 4,0,0,5,3
    expected = {"0": 4 / 12, "1": 1 / 12, "2": 1 / 12, "3": 1 / 12, "4": 4 / 12, "5": 1 / 12}
    assert r["class_share"] == {k: pytest.approx(v) for k, v in expected.items()}
    assert sum(r["class_share"].values()) == pytest.approx(1.0)
    assert r["clutter_ratio"] == {"static": pytest.approx(2 / 7), "dynamic": pytest.approx(2 / 5)}
    # static: frame 0 hits bins 0.25 and -1.75 (2 of 14), frame 1 bin 0.25 (1 of 14)
    assert r["surface_coverage"]["static"] == pytest.approx((2 / 14 + 1 / 14) / 2)
    assert r["surface_concentration"]["static"] == pytest.approx((0.5 + 1.0) / 2)
    # dynamic: the rotated point lands on one of the 14 bins of the y = 2 wall
    assert r["surface_coverage"]["dynamic"] == pytest.approx(1 / 14)
    assert r["surface_concentration"]["dynamic"] == pytest.approx(1.0)
    assert set(r) >= set(PAPER)


def test_realism_report_of_one_condition_only():
    static, _ = _fakes()
    r = realism_report([static])
    assert r["clutter_ratio"]["static"] == pytest.approx(2 / 7)
    assert math.isnan(r["clutter_ratio"]["dynamic"])
    assert math.isnan(r["surface_coverage"]["dynamic"]) and math.isnan(r["points_per_frame_by_ego"]["dynamic"])


def test_realism_report_of_nothing():
    r = realism_report([])
    assert (r["scenarios"], r["frames"], r["points"]) == (0, 0, 0)
    assert math.isnan(r["points_per_frame"])
    assert all(math.isnan(v) for v in r["class_share"].values())


def test_paper_figures_are_consistent():
    assert PAPER["points_per_frame"] == pytest.approx(227.55, abs=0.01)
    assert sum(PAPER["class_share"].values()) == pytest.approx(1.0, abs=1e-3)


def test_unknown_labels_and_walls_count_apart():
    static, _ = _fakes()
    unlabelled = dataclasses.replace(static, ego=None, labels=np.full_like(static.labels, -1), reflectors=None)
    r = realism_report([static, unlabelled])
    assert (r["points"], r["unlabelled_points"], r["frames"]) == (7, 7, 4)
    assert r["points_per_frame"] == pytest.approx(14 / 4)
    # the unlabelled recording leaves the shares and the per-ego figures as they were
    alone = realism_report([static])
    assert r["class_share"] == alone["class_share"]
    assert r["surface_coverage"]["static"] == alone["surface_coverage"]["static"]
    # a recording with an ego but no known labels still counts its points per frame
    blind = dataclasses.replace(unlabelled, ego="dynamic")
    assert realism_report([blind])["points_per_frame_by_ego"]["dynamic"] == pytest.approx(7 / 2)
