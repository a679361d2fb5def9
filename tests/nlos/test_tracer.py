"""The physics-guided tracer on hand-built frames."""

from __future__ import annotations

import numpy as np
import pytest

from nlos.bev import BevConfig
from nlos.surface import local_tangents, splat_surface
from nlos.tracer import (SOURCE_DIRECT, SOURCE_MIRRORED, Estimates, TracerConfig, merge, standing_relabel, trace,
                         trace_with_walls)
from sim.labels import Label
from sim.sampler import demo_scenario
from sim.simulator import SimulationConfig, Simulator

WALLS = np.array([[6.0, -10.0, 6.0, 10.0]])
NORMALS = np.array([[-1.0, 0.0]])


def _frame(rng, peds_hidden, peds_direct, spread=0.05, n=8):
    """Points of 3rd-bounce clusters at the mirror images (across x = 6) and 1st-bounce clusters."""
    pts, lab = [], []
    for p in peds_hidden:
        pts.append(np.array([12.0 - p[0], p[1]]) + spread * rng.standard_normal((n, 2)))
        lab += [3] * n
    for p in peds_direct:
        pts.append(np.asarray(p) + spread * rng.standard_normal((n, 2)))
        lab += [1] * n
    return np.vstack(pts), np.array(lab)


def test_mirrored_cluster_behind_a_known_wall_recovers_the_pedestrian():
    rng = np.random.default_rng(0)
    xy, lab = _frame(rng, [(3.0, 4.0)], [])
    est = trace_with_walls(xy, lab, WALLS, NORMALS)
    assert est.source.tolist() == [SOURCE_MIRRORED]
    # the error is only the mean of the cluster's own scatter
    m = xy.mean(0)
    expected = [12.0 - m[0], m[1]]  # the cluster centre mirrored across x = 6
    np.testing.assert_allclose(est.position[0], expected, atol=1e-9)
    assert np.linalg.norm(est.position[0] - [3.0, 4.0]) < 0.05
    np.testing.assert_allclose(est.reflector_normal[0], [-1.0, 0.0])
    assert est.reflector_point[0, 0] == pytest.approx(6.0)


def test_mirrored_cluster_with_a_surface_map_finds_the_wall():
    bev = BevConfig(resolution=0.1)
    y = np.linspace(-8, 10, 181)
    wall = np.column_stack([np.full_like(y, 6.0), y])
    surface = splat_surface(wall, local_tangents(wall, 0.8), bev, 0.6, 0.15)
    rng = np.random.default_rng(1)
    for ped in [(3.0, 4.0), (2.2, -5.0), (4.5, 7.0)]:
        xy, lab = _frame(rng, [ped], [], spread=0.02)
        est = trace(xy, lab, surface, bev)
        assert len(est) == 1 and est.source[0] == SOURCE_MIRRORED
        assert np.linalg.norm(est.position[0] - ped) < 0.1
        assert abs(est.reflector_point[0, 0] - 6.0) < 0.05
        assert abs(abs(est.reflector_normal[0, 0]) - 1.0) < 1e-3


def test_direct_and_mirrored_duplicates_merge_and_direct_wins():
    rng = np.random.default_rng(2)
    ped = (3.0, 4.0)
    xy, lab = _frame(rng, [ped], [(3.3, 4.2)])
    est = trace_with_walls(xy, lab, WALLS, NORMALS, TracerConfig(merge_radius=0.8))
    assert len(est) == 1 and est.source[0] == SOURCE_DIRECT
    direct_centre = xy[lab == 1].mean(0)
    np.testing.assert_allclose(est.position[0], direct_centre, atol=1e-9)
    assert est.support[0] == 16
    # far apart they stay two estimates
    xy, lab = _frame(rng, [ped], [(0.0, -4.0)])
    assert len(trace_with_walls(xy, lab, WALLS, NORMALS)) == 2


def test_merge_averages_mirrored_candidates_by_support():
    e = Estimates(np.array([[0.0, 0.0], [0.4, 0.0]]), np.array([3, 3]), np.zeros((2, 2)), np.zeros((2, 2)),
                  np.zeros((2, 2)), np.array([3, 1]))
    m = merge(e, 0.5)
    np.testing.assert_allclose(m.position, [[0.1, 0.0]])


def test_empty_input_gives_no_estimate():
    bev = BevConfig()
    empty = np.zeros((0, 2))
    assert len(trace(empty, np.zeros(0, dtype=int), np.zeros(bev.shape), bev)) == 0
    assert len(trace_with_walls(empty, np.zeros(0, dtype=int), WALLS, NORMALS)) == 0
    # 3rd-bounce points but no surface anywhere: nothing to mirror across
    rng = np.random.default_rng(3)
    xy, lab = _frame(rng, [(3.0, 4.0)], [])
    assert len(trace(xy, lab, np.zeros(bev.shape), bev)) == 0
    # too few points for a cluster
    assert len(trace_with_walls(xy[:2], lab[:2], WALLS, NORMALS)) == 0


def test_standing_relabel_moves_only_wall_classes_that_move_at_a_standing_radar():
    lab = np.array([0, 1, 2, 3, 4, 4, 5, 5])
    dop = np.array([0.9, 0.9, 0.9, 0.9, 0.9, -0.1, -0.5, 0.15])
    cfg = TracerConfig(still_doppler=0.2, still_speed=0.05)
    assert standing_relabel(lab, dop, 0.0, cfg).tolist() == [0, 1, 2, 3, 1, 4, 3, 5]
    # a driving radar, no odometry, no Doppler or the rule off: the classes stay
    for args in ((dop, 0.5, cfg), (dop, None, cfg), (None, 0.0, cfg), (dop, 0.0, TracerConfig(still_doppler=0.0))):
        assert standing_relabel(lab, *args).tolist() == lab.tolist()
    assert lab.tolist() == [0, 1, 2, 3, 4, 4, 5, 5]  # the input is not changed


def test_a_hidden_walker_called_a_wall_ghost_is_mirrored_at_a_standing_radar():
    rng = np.random.default_rng(3)
    xy, lab = _frame(rng, [(3.0, 4.0)], [])
    ghost = np.full(len(lab), 5)  # the model took the walker's 3rd-bounce points for a wall ghost
    dop = np.full(len(lab), -0.6)
    assert len(trace_with_walls(xy, ghost, WALLS, NORMALS, doppler=dop, radar_speed=None)) == 0
    est = trace_with_walls(xy, ghost, WALLS, NORMALS, doppler=dop, radar_speed=0.0)
    assert est.source.tolist() == [SOURCE_MIRRORED]
    np.testing.assert_allclose(est.position, trace_with_walls(xy, lab, WALLS, NORMALS).position)


def test_every_static_path_reads_zero_doppler_at_a_standing_radar(b1):
    # the premise of the standing-radar rule, on simulated frames: a standing ego, walkers moving
    sim = Simulator(demo_scenario(b1.spec, np.random.default_rng(4)), SimulationConfig(), seed=4)
    assert sim.ego.is_static
    doppler, moving = [], []
    for t in (1.0, 3.0, 5.0):
        d = sim.frame(t, np.random.default_rng(int(t))).detections
        wall = np.isin(d.label, [Label.FIRST_SURFACE, Label.THIRD_SURFACE])
        doppler.append(d.points[wall, 2])
        moving.append(d.points[np.isin(d.label, [Label.FIRST, Label.THIRD]), 2])
    doppler, moving = np.concatenate(doppler), np.concatenate(moving)
    assert len(doppler) > 50 and len(moving) > 20
    # a cell reports the Doppler of its strongest contributor, so a wall cell only moves where a
    # walker's return shares it
    assert np.mean(np.abs(doppler) <= TracerConfig().still_doppler) > 0.98
    assert np.mean(np.abs(moving) > TracerConfig().still_doppler) > 0.5
