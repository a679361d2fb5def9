"""The radar's signal chain on hand-made returns: resolution, merging, thresholds, noise, RCS."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.detection import KIND_NOISE, _cfar, detect
from sim.radar import ClutterConfig, RadarConfig
from sim.labels import Label
from sim.paths import Kind, Returns


def quiet(**kw) -> RadarConfig:
    """The default radar without false alarms and CFAR, each return in its own range bin only."""
    kw.setdefault("clutter", ClutterConfig(false_alarms=0.0))
    kw.setdefault("cfar_ratio_db", 0.0)
    kw.setdefault("range_spread", False)
    return RadarConfig(**kw)


def returns(rng_m, az_deg, range_rate=0.0, rcs=1.0, label=Label.FIRST, kind=Kind.PEDESTRIAN, instance=0):
    """Direct returns at ranges (m) and azimuths (deg, radar at the origin looking along +x)."""
    rng_m, az = np.atleast_1d(np.asarray(rng_m, float)), np.radians(np.atleast_1d(np.asarray(az_deg, float)))
    n = len(rng_m)
    u = np.column_stack([np.cos(az), np.sin(az), np.zeros(n)])
    C = 3
    return Returns(
        scatterer=np.arange(n),
        kind=np.full(n, kind, dtype=np.int8),
        order=np.ones(n, dtype=np.int8),
        label=np.broadcast_to(np.asarray(label, dtype=np.int8), (n,)).copy(),
        chain_object=np.full((n, C), -1),
        chain_reflector=np.full((n, C), -1),
        chain_point=np.full((n, C, 3), np.nan),
        length=2 * rng_m,
        range_rate=np.broadcast_to(np.asarray(range_rate, float), (n,)).copy(),
        out_length=rng_m,
        in_length=rng_m,
        depart=u,
        arrive=u,
        rcs=np.broadcast_to(np.asarray(rcs, float), (n,)).copy(),
        gain=np.ones(n),
        instance=np.full(n, instance),
        scatterer_position=u * rng_m[:, None],
    )


def run(ret, cfg, seed=0):
    return detect(ret, np.zeros(3), 0.0, cfg, np.random.default_rng(seed))


def test_single_return_lands_where_expected_with_its_doppler():
    cfg = quiet()
    det = run(returns(10.0, 20.0, range_rate=-1.5, rcs=1.0), cfg)
    assert len(det) == 1
    x, y, v, rcs, snr = det.points[0]
    assert math.hypot(x - 10 * math.cos(math.radians(20)), y - 10 * math.sin(math.radians(20))) < 0.02
    assert v == pytest.approx(1.5, abs=0.02)  # Doppler = -1/2 dL/dt: approaching is positive
    assert det.label[0] == Label.FIRST and det.instance[0] == 0 and det.n_merged[0] == 1


def test_reported_rcs_is_unbiased_for_direct_returns():
    cfg = quiet()
    sigma = 1.0
    # close enough that the exponential fluctuation never drops a frame below the threshold
    rcs = [10 ** (run(returns(4.0, -15.0, rcs=sigma), cfg, seed).points[0, 3] / 10) for seed in range(600)]
    # Swerling I fluctuation has mean 1: the radar's inversion recovers the mean RCS
    assert np.mean(rcs) == pytest.approx(sigma, rel=0.1)


def test_snr_follows_fourth_power_of_range():
    cfg = quiet(clutter=ClutterConfig(false_alarms=0.0, pedestrian_dof=50))
    near = np.mean([run(returns(5.0, 0.0), cfg, s).points[0, 4] for s in range(50)])
    far = np.mean([run(returns(10.0, 0.0), cfg, s).points[0, 4] for s in range(50)])
    assert near - far == pytest.approx(40 * math.log10(2), abs=0.3)


def test_same_cell_merges_into_one_point_with_dominant_label():
    cfg = quiet()
    # two returns 2 cm apart in range, same Doppler and angle: one resolution cell
    ret = returns([6.03, 6.05], [5.0, 5.2], rcs=[1.0, 0.05], label=[Label.FIRST, Label.SECOND])
    det = run(ret, cfg)
    assert len(det) == 1
    assert det.label[0] == Label.FIRST and det.n_merged[0] == 2
    # separated by three range bins: two points
    det2 = run(returns([6.03, 6.25], [5.0, 5.2], rcs=[1.0, 0.05], label=[Label.FIRST, Label.SECOND]), cfg)
    assert sorted(det2.label.tolist()) == [Label.FIRST, Label.SECOND]


def test_threshold_field_of_view_and_range_limit():
    cfg = quiet()
    weak = run(returns(15.0, 0.0, rcs=1e-9), cfg)
    wide = run(returns(5.0, 70.0), cfg)
    far = run(returns(18.5, 0.0), cfg)
    assert len(weak) == 0 and len(wide) == 0 and len(far) == 0


def test_doppler_folds_into_the_unambiguous_interval():
    cfg = quiet()
    vmax = cfg.max_doppler
    det = run(returns(7.0, 0.0, range_rate=-(vmax + 1.0)), cfg)
    assert det.points[0, 2] == pytest.approx(-vmax + 1.0, abs=0.05)


def test_at_most_max_angle_peaks_per_range_doppler_cell():
    cfg = quiet(max_angle_peaks=2, angle_dynamic_range_db=60.0, clutter=ClutterConfig(false_alarms=0.0, pedestrian_dof=50))
    # after the two-way antenna pattern (cos^2 each way) the strengths are 0.56, 0.2 and 1.1
    ret = returns([9.0, 9.0, 9.0], [-30.0, 0.0, 30.0], rcs=[1.0, 0.2, 2.0], label=[1, 2, 3])
    det = run(ret, cfg)
    assert sorted(det.label.tolist()) == [1, 3]


def test_false_alarms_are_unlabelled_noise_at_the_configured_rate():
    cfg = RadarConfig(clutter=ClutterConfig(false_alarms=6.0))
    counts, kinds, labels = [], [], []
    empty = returns(5.0, 0.0, rcs=1e-12)
    for seed in range(300):
        det = run(empty, cfg, seed)
        counts.append(len(det))
        kinds += det.kind.tolist()
        labels += det.label.tolist()
    assert np.mean(counts) == pytest.approx(6.0, rel=0.1)
    assert set(kinds) == {KIND_NOISE} and set(labels) == {Label.NONE}


def test_measurement_noise_shrinks_with_snr():
    cfg = quiet(clutter=ClutterConfig(false_alarms=0.0, pedestrian_dof=50))

    def spread(rcs):
        pts = np.array([run(returns(12.0, 10.0, rcs=rcs), cfg, s).points[0, :2] for s in range(200)])
        return np.std(np.hypot(pts[:, 0], pts[:, 1]))

    assert spread(0.02) > 3 * spread(1.0)


def test_same_seed_same_bytes_other_seed_other_noise():
    cfg = RadarConfig()
    ret = returns(np.linspace(3, 15, 30), np.linspace(-40, 40, 30))
    a, b, c = run(ret, cfg, 5), run(ret, cfg, 5), run(ret, cfg, 6)
    for f in dataclasses.fields(a):
        assert np.array_equal(getattr(a, f.name), getattr(b, f.name), equal_nan=True)
    assert not np.array_equal(a.points, c.points)


def test_angle_peaks_buried_below_the_dynamic_range_are_dropped():
    cfg = quiet(max_angle_peaks=3, angle_dynamic_range_db=10.0, clutter=ClutterConfig(false_alarms=0.0, pedestrian_dof=50))
    # strengths 1, 0.5 (3 dB down) and 0.02 (17 dB down) in one range-Doppler cell
    det = run(returns([9.0, 9.0, 9.0], [0.0, -30.0, 30.0], rcs=[1.0, 0.5 / 0.5625, 0.02 / 0.5625], label=[1, 2, 3]), cfg)
    assert sorted(det.label.tolist()) == [1, 2]


def test_strong_returns_light_the_range_window_main_lobe():
    # no fluctuation (many degrees of freedom), so each SNR is what the radar equation says
    cfg = quiet(range_spread=True, range_window="blackman", clutter=ClutterConfig(false_alarms=0.0, pedestrian_dof=10**6))
    # a return on a bin centre: the neighbours 1 and 2 bins away get 0.354 and 0.0091 of its power
    # (Blackman main lobe), so with a 13 dB threshold 40 dB lights 5 bins, 20 dB 3 and 14 dB 1
    r = (140 + 0.5) * cfg.range_resolution
    for snr_db, expected in ((40.0, 5), (20.0, 3), (14.0, 1)):
        rcs = 10 ** (snr_db / 10) * r**4 / cfg.snr_constant
        det = run(returns(r, 0.0, rcs=rcs), cfg)
        assert len(det) == expected, snr_db
        ranges = np.sort(np.hypot(det.points[:, 0], det.points[:, 1]))
        assert np.all(np.abs(ranges - r) < (expected // 2 + 0.2) * cfg.range_resolution)


@pytest.mark.parametrize("mode, edge_cells", [("ca", 0), ("go", 0), ("so", 2)])
def test_cfar_modes_at_the_ends_of_an_extended_wall(mode, edge_cells):
    cfg = quiet(cfar_ratio_db=6.0, cfar_guard=1, cfar_train=4, cfar_mode=mode,
                clutter=ClutterConfig(false_alarms=0.0, surface_dof=10**6, pedestrian_dof=10**6))
    dr = cfg.range_resolution
    bins = 100 + np.arange(40)
    r = np.concatenate([(bins + 0.5) * dr, [(200 + 0.5) * dr]])
    rcs = 100.0 * r**4 / cfg.snr_constant  # every cell at 20 dB
    det = run(returns(r, np.zeros(len(r)), rcs=rcs, label=[Label.FIRST_SURFACE] * 40 + [Label.FIRST]), cfg)
    # a wall cell needs 4 x (1 + side mean) <= 100, so a side holding any wall cell masks it; only
    # the smallest-of rule looks at one side alone: the two cells at each end whose outer training
    # cells (2 to 5 bins out) are all off the wall pass
    kept = np.sort(np.round(np.hypot(det.points[:, 0], det.points[:, 1])[det.label == Label.FIRST_SURFACE] / dr - 0.5))
    expected = np.concatenate([bins[:edge_cells], bins[40 - edge_cells:]]) if edge_cells else np.zeros(0)
    assert kept.tolist() == expected.tolist()
    assert np.sum(det.label == Label.FIRST) == 1


@pytest.mark.parametrize("mode", ["ca", "so", "go"])
def test_cfar_matches_a_cell_by_cell_computation(mode):
    cfg = quiet(cfar_ratio_db=3.0, cfar_guard=2, cfar_train=3, cfar_mode=mode)
    rng = np.random.default_rng(7)
    nd, na = 16, 4
    # sparse cells over a few range bins (below zero too: a window's lobe reaches past bin 0),
    # several angle cells per range-Doppler cell, as detect builds them: sorted by key
    keys = np.unique(rng.integers(-3 * nd * na, 30 * nd * na, 300))
    power = rng.exponential(5.0, len(keys))
    rd = keys // na
    got = _cfar(rd, power, nd, cfg)
    rd_power = {k: power[rd == k].sum() for k in np.unique(rd)}
    for i, k in enumerate(rd):
        sides = [sum(rd_power.get(k + sign * o * nd, 0.0) for o in range(3, 6)) / 3 for sign in (-1, 1)]
        train = {"ca": sum(sides) / 2, "so": min(sides), "go": max(sides)}[mode]
        assert got[i] == (rd_power[k] >= 10 ** 0.3 * (1 + train)), (i, k)
    assert got.any() and not got.all()
    assert _cfar(np.zeros(0, dtype=np.int64), np.zeros(0), nd, cfg).shape == (0,)


def test_cell_averaging_cfar_masks_extended_clutter_but_not_an_isolated_target():
    cfg = quiet(cfar_ratio_db=6.0, cfar_mode="ca", cfar_guard=1, cfar_train=4,
                clutter=ClutterConfig(false_alarms=0.0, surface_dof=10**6, pedestrian_dof=10**6))
    dr = cfg.range_resolution
    # a uniform wall filling 40 consecutive range bins, all at 20 dB, and a 20 dB target alone
    wall_r = (100 + np.arange(40) + 0.5) * dr
    target_r = (200 + 0.5) * dr
    r = np.concatenate([wall_r, [target_r]])
    rcs = 100.0 * r**4 / cfg.snr_constant
    az = np.zeros(len(r))
    det = run(returns(r, az, rcs=rcs, label=[Label.FIRST_SURFACE] * 40 + [Label.FIRST]), cfg)
    # inside the wall the 8 training cells average 100 x the noise, so a cell needs 4 x (1 + 100);
    # even at the wall's ends half the training cells hold wall (4 x (1 + 50) > 100): the wall
    # vanishes, while the lone target (4 x 1 < 100) stays
    assert det.label.tolist() == [Label.FIRST]
    off = quiet(clutter=ClutterConfig(false_alarms=0.0, surface_dof=10**6, pedestrian_dof=10**6))
    assert np.sum(run(returns(r, az, rcs=rcs, label=[Label.FIRST_SURFACE] * 40 + [Label.FIRST]), off).label == 4) == 40
