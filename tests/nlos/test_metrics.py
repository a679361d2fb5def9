"""Point and surface metrics on hand-made cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nlos.metrics import confusion, point_metrics, surface_metrics


def test_point_metrics_by_hand():
    true = np.array([0, 0, 1, 1, 1, 3, -1])
    pred = np.array([0, 1, 1, 1, 0, 3, 2])
    cm = confusion(pred, true, 6)
    assert cm.sum() == 6  # the unknown label is ignored
    r = point_metrics(cm)
    assert r["accuracy"] == pytest.approx(4 / 6)
    # class 0: P 1/2, R 1/2; class 1: P 2/3, R 2/3; class 3: P 1, R 1
    assert r["per_class"]["0"]["f1"] == pytest.approx(0.5)
    assert r["per_class"]["1"]["f1"] == pytest.approx(2 / 3)
    assert r["per_class"]["3"]["f1"] == pytest.approx(1.0)
    assert r["macro_f1"] == pytest.approx((0.5 + 2 / 3 + 1.0) / 3)
    assert r["per_class"]["2"]["support"] == 0 and r["per_class"]["2"]["precision"] == 0.0


def test_surface_metrics_by_hand():
    prob = np.array([[0.9, 0.8, 0.1, 0.0]])
    target = np.array([[1.0, 0.2, 0.7, 0.0]])
    r = surface_metrics(prob, target)
    # predicted {0, 1}, true {0, 2}: intersection 1, union 3
    assert r["surface_iou"] == pytest.approx(1 / 3)
    assert r["surface_dice"] == pytest.approx(2 * 1 / 4)
    assert r["surface_mae"] == pytest.approx((0.1 + 0.6 + 0.6 + 0.0) / 4)


def test_hungarian_matching_is_one_to_one_within_the_gate():
    from nlos.metrics import match

    est = np.array([[0.0, 0.0], [0.5, 0.0], [10.0, 10.0]])
    gt = np.array([[0.4, 0.0], [0.0, 0.1]])
    ei, gi, d = match(est, gt, gate=1.0)
    # the optimal assignment pairs (0 -> 1) and (1 -> 0): total 0.1 + 0.1, not the greedy 0.4 + ...
    assert sorted(zip(ei.tolist(), gi.tolist())) == [(0, 1), (1, 0)]
    assert d.sum() == pytest.approx(0.2)
    # the far estimate stays unmatched; a tight gate leaves everything unmatched
    assert 2 not in ei
    assert len(match(est, gt, gate=0.05)[0]) == 0


def test_localization_score_splits_los_and_nlos_and_counts_false_positives():
    from nlos.metrics import LocalizationScore

    score = LocalizationScore(gate=2.0)
    # frame 1: a LOS pedestrian found 0.3 m off, a hidden one found 1.0 m off, one false alarm
    score.add(np.array([[1.3, 0.0], [5.0, 6.0], [20.0, 0.0]]), np.array([[1.0, 0.0], [5.0, 5.0]]),
              nlos=np.array([False, True]), evaluable=np.array([True, True]))
    # frame 2: the hidden pedestrian is missed; a second one the radar cannot see is found but
    # counts neither as a hit nor as a false positive
    score.add(np.array([[30.0, 3.0]]), np.array([[5.0, 5.0], [30.0, 3.2]]),
              nlos=np.array([True, True]), evaluable=np.array([True, False]))
    r = score.result()
    assert r["los_error_m"] == pytest.approx(0.3) and r["nlos_error_m"] == pytest.approx(1.0)
    assert r["los_recall"] == 1.0 and r["nlos_recall"] == 0.5
    assert r["false_positives_per_frame"] == pytest.approx(0.5)


def test_reflector_errors_by_hand():
    from nlos.metrics import reflector_errors

    walls = np.array([[6.0, -10.0, 6.0, 10.0]])
    cluster = np.array([[9.0, 3.0]])  # the ray y = x / 3 meets the wall at (6, 2)
    # predicted reflector 0.2 m further along the ray, tilted by 10 degrees
    point = np.array([[6.0, 2.0]]) + 0.2 * cluster / np.linalg.norm(cluster)
    a = np.radians(10.0)
    normal = np.array([[-np.cos(a), np.sin(a)]])
    rpe, rae = reflector_errors(point, normal, cluster, walls)
    assert rpe[0] == pytest.approx(0.2) and rae[0] == pytest.approx(10.0)
    # a ray that misses every wall gives NaN
    rpe, _ = reflector_errors(point, normal, np.array([[3.0, 0.0]]), walls)
    assert np.isnan(rpe[0])


def test_early_detection_by_hand():
    from nlos.metrics import EarlyDetection

    early = EarlyDetection()
    # (time, observed, nlos, direct, located) per frame
    frames = {
        # steps out: hidden and located at 1.0 s, directly observed from 1.8 s -> 0.8 s early
        "a": [(0.5, False, True, False, False), (1.0, True, True, False, True), (1.8, True, False, True, True)],
        # steps out but is only located once seen directly (partly out, still NLOS by the rule) -> -0.5 s
        "b": [(2.0, True, True, False, False), (2.5, True, False, True, True), (3.0, True, True, True, True)],
        # seen directly first, walks into hiding and is located there: not a stepping-out pedestrian
        "c": [(0.0, True, False, True, True), (4.0, True, True, False, True)],
        # steps out, never located while hidden: no event
        "d": [(1.0, True, True, False, False), (2.0, True, False, True, True)],
    }
    for key, rows in frames.items():
        for row in rows:
            early.add(key, *row)
    r = early.result()
    assert r["early_detection_s"] == pytest.approx((0.8 - 0.5) / 2)
    assert (r["pedestrians"], r["stepping_out"]) == (2, 3)


def test_ratio_interval_against_an_enumerated_bootstrap():
    from itertools import product

    from nlos.metrics import ratio_interval

    # two clusters: (sum 1, 1 item) and (sum 3, 1 item); the resampled ratio is 1, 2 or 3 with
    # probabilities 1/4, 1/2, 1/4, so the 95 % percentile interval is [1, 3]
    lo, hi = ratio_interval([1.0, 3.0], [1.0, 1.0])
    assert (lo, hi) == (1.0, 3.0)
    # three equal-size clusters 0, 0, 1: the exact resampling distribution of the mean
    means = np.array([np.mean(c) for c in product([0.0, 0.0, 1.0], repeat=3)])
    lo, hi = ratio_interval([0.0, 0.0, 1.0], [1.0, 1.0, 1.0], resamples=20000)
    exact = np.quantile(means, [0.025, 0.975], method="inverted_cdf")  # (0, 1): P(mean = 1) = 1/27 > 2.5 %
    assert (lo, hi) == tuple(exact)
    # clusters weigh by their size: a ratio of sums, not a mean of ratios
    lo, hi = ratio_interval([10.0, 10.0], [10.0, 10.0])
    assert lo == hi == 1.0


def test_ratio_interval_needs_two_clusters():
    from nlos.metrics import ratio_interval

    assert all(np.isnan(ratio_interval([2.0], [1.0])))
    assert all(np.isnan(ratio_interval([], [])))


def test_localization_score_counts_pedestrians_and_resamples_them_whole():
    from nlos.metrics import LocalizationScore

    score = LocalizationScore(gate=2.0)
    # pedestrian "a" is found in both of its frames (0.2 m, 0.4 m off), "b" in none of its two
    for group in ("s1", "s2"):
        off = 0.2 if group == "s1" else 0.4
        score.add(np.array([[1.0 + off, 0.0]]), np.array([[1.0, 0.0], [9.0, 9.0]]), nlos=np.array([True, True]),
                  evaluable=np.array([True, True]), ids=["a", "b"], group=group)
    r = score.result()
    assert r["nlos_pedestrian_frames"] == 4 and r["nlos_pedestrians"] == 2 and r["los_pedestrians"] == 0
    assert r["nlos_recall"] == 0.5 and r["groups"] == 2
    # resampling pedestrians whole: the recall is 0, 1/2 or 1 (never 1/4 or 3/4 as frames would give)
    assert r["ci95"]["nlos_recall"] == (0.0, 1.0)
    # only "a" was ever hit: one cluster, no error interval
    assert all(np.isnan(r["ci95"]["nlos_error_m"]))
    assert r["ci95"]["false_positives_per_frame"] == (0.0, 0.0)


def test_an_instance_is_supported_by_its_own_selected_points_only():
    from nlos.metrics import supported

    instance = np.array([0, 0, 0, 1, 1, -1, -1, -1, 2])
    mask = np.array([1, 1, 0, 1, 1, 1, 1, 1, 1], dtype=bool)
    # 0 owns two selected points (a third is masked), 1 two, 2 one; unowned points (-1) count for no one
    assert supported(instance, mask, 4, 2).tolist() == [True, True, False, False]
    assert supported(instance, mask, 3, 1).tolist() == [True, True, True]


def test_the_wilson_interval_of_a_small_sample_matches_the_formula():
    from nlos.metrics import wilson_interval

    z = 1.959963984540054
    for k, n in [(0, 5), (7, 25), (5, 5)]:
        p = k / n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        np.testing.assert_allclose(wilson_interval(k, n), (centre - half, centre + half), atol=1e-9)
    assert wilson_interval(0, 5)[1] == pytest.approx(0.4345, abs=1e-4)  # LOS-only's 0/5
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def test_the_exact_mcnemar_test_on_a_worked_example():
    from nlos.metrics import mcnemar_exact

    # 10 discordant pairs, 1 against 9: p = 2 (C(10,0) + C(10,1)) / 2^10
    assert mcnemar_exact(1, 9) == pytest.approx(22 / 1024)
    assert mcnemar_exact(9, 1) == pytest.approx(22 / 1024)
    assert mcnemar_exact(5, 5) == pytest.approx(1.0)
    assert mcnemar_exact(0, 0) == 1.0


def test_the_poisson_interval_holds_the_tabulated_exact_limits():
    from nlos.metrics import poisson_interval

    # Garwood's exact 95 % limits of a count: 0 -> [0, 3.689], 1 -> [0.0253, 5.572], 10 -> [4.795, 18.39]
    for count, (lo, hi) in [(0, (0.0, 3.6889)), (1, (0.02532, 5.5716)), (10, (4.7954, 18.390))]:
        got = poisson_interval(count, 1.0)
        assert got[0] == pytest.approx(lo, abs=2e-4) and got[1] == pytest.approx(hi, abs=2e-3)
    # per 100 km: no false braking in 250 km bounds the rate at 1.48 per 100 km
    assert 100 * poisson_interval(0, 250.0)[1] == pytest.approx(3.6889 / 2.5, abs=1e-3)
    assert all(math.isnan(v) for v in poisson_interval(3, 0.0))
