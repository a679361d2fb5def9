"""Whole frames: determinism, every class present, mirror geometry and Doppler of static points."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.actors import EgoSpec, PedestrianSpec
from sim.geometry import mirror
from sim.plot import radar_to_world
from sim.labels import Label
from sim.raytrace import is_nlos
from sim.sampler import demo_scenario
from sim.scenario import ScenarioSpec
from sim.simulator import SimulationConfig, Simulator


@pytest.fixture(scope="module")
def b1_static(b1):
    return Simulator(demo_scenario(b1.spec, np.random.default_rng(0)), SimulationConfig(), seed=0)


def test_same_seed_same_frame_other_seed_other_noise(b1_static):
    a = b1_static.frame(3.0, np.random.default_rng(11))
    b = b1_static.frame(3.0, np.random.default_rng(11))
    c = b1_static.frame(3.0, np.random.default_rng(12))
    for f in dataclasses.fields(a.detections):
        assert np.array_equal(getattr(a.detections, f.name), getattr(b.detections, f.name), equal_nan=True)
    # the geometry does not depend on the noise, the detections do
    assert np.array_equal(a.returns.length, c.returns.length)
    assert not np.array_equal(a.detections.points, c.detections.points)


# B2 has no frontal wall facing the ego road, so static 3rd-order returns are rare there
@pytest.mark.parametrize("name,classes", [("b1", 6), ("b2", 5)])
def test_demo_scenarios_produce_every_class(name, classes, request):
    scene = request.getfixturevalue(name)
    seen = np.zeros(6, dtype=int)
    for seed in range(2):
        sim = Simulator(demo_scenario(scene.spec, np.random.default_rng(seed)), SimulationConfig(), seed=seed)
        for t in (2.0, 5.0, 8.0):
            f = sim.frame(t, np.random.default_rng([seed, int(t)]))
            seen += np.bincount(f.detections.label, minlength=6)
            # points are inside the radar's field of view and range
            r = np.hypot(f.detections.points[:, 0], f.detections.points[:, 1])
            assert np.all(r < sim.config.radar.max_range + 0.5)
    assert np.all(seen[:classes] > 0), seen


def test_ground_truth_nlos_follows_the_paper_rule(b1_static, b1):
    for t in (0.0, 2.0, 5.0):
        f = b1_static.frame(t, np.random.default_rng(0))
        expected = is_nlos(f.radar_pose[:2], f.pedestrians.position, b1.reflectors)
        assert f.pedestrians.nlos.tolist() == expected.tolist()
    # the demo starts with both branch pedestrians hidden and the one in the ego road visible
    assert b1_static.frame(0.0, np.random.default_rng(0)).pedestrians.nlos.tolist() == [True, True, False]


def test_third_bounce_points_sit_at_the_mirror_image_of_the_pedestrian(b1):
    # one pedestrian hidden in the left branch, standing still; ego static
    ped = PedestrianSpec(waypoints=((2.5, 6.5), (2.5, 6.6)), speed=0.1, start_time=100.0, rcs_dbsm=6.0)
    ego = EgoSpec(waypoints=((-9.0, -1.0), (0.0, -1.0)))
    sim = Simulator(ScenarioSpec(scene=b1.spec, ego=ego, pedestrians=(ped,)), SimulationConfig(), seed=0)
    frontal = [i for i in range(len(b1.reflectors)) if b1.objects[b1.reflectors.object_id[i]].name == "frontal"
               and np.allclose(b1.reflectors.normal[i], [-1, 0])][0]
    errors = []
    for k in range(10):
        f = sim.frame(0.0, np.random.default_rng(k))
        d = f.detections
        sym = (d.label == Label.THIRD) & (d.chain_reflector[:, 0] == frontal) & (d.chain_reflector[:, 2] == frontal)
        world = radar_to_world(d.points[sym, :2].astype(float), f.radar_pose)
        image = mirror(d.scatterer_position[sym, :2].astype(float), b1.reflectors.p0[frontal], b1.reflectors.normal[frontal])
        # the 2D radar sees the 3D scatterer at its slant range: allow for height and resolution
        errors += np.linalg.norm(world - image, axis=1).tolist()
    assert len(errors) >= 6
    assert np.median(errors) < 0.3


def test_static_points_carry_the_ego_motion_doppler(b1):
    speed = 11.0 / 3.6
    ego = EgoSpec(waypoints=((-25.0, -1.0), (20.0, -1.0)), speed_knots=((0.0, speed),))
    sim = Simulator(ScenarioSpec(scene=b1.spec, ego=ego), SimulationConfig(), seed=0)
    f = sim.frame(2.0, np.random.default_rng(0))
    d = f.detections
    surf = d.label == Label.FIRST_SURFACE
    assert surf.sum() > 20
    az = np.arctan2(d.points[surf, 1], d.points[surf, 0])
    # a static point seen at azimuth az closes at v cos(az): Doppler = -1/2 dL/dt = v cos(az)
    expected = speed * np.cos(az)
    assert np.median(np.abs(d.points[surf, 2] - expected)) < sim.config.radar.doppler_resolution


def test_odometry_is_not_the_true_pose_when_driving(b1):
    from sim.actors import odometry

    ego = EgoSpec(waypoints=((-25.0, -1.0), (20.0, -1.0)), speed_knots=((0.0, 3.0),))
    sim = Simulator(ScenarioSpec(scene=b1.spec, ego=ego), SimulationConfig(), seed=0)
    times = sim.frame_times()
    assert len(times) == 100 and math.isclose(times[1] - times[0], 0.1)
    odo = odometry(sim.ego, times, sim.config.odometry, np.random.default_rng(0))
    true = sim.ego.pose(times)
    err = np.linalg.norm(odo[:, :2] - true[:, :2], axis=1)
    assert err[0] == 0 and err[-1] > 1e-3


def test_micro_doppler_of_limbs_and_turning_ego_match_finite_differences(b1):
    from sim.paths import Kind

    peds = (
        PedestrianSpec(waypoints=((2.0, 9.0), (2.0, -9.0)), speed=1.6),
        PedestrianSpec(waypoints=((-3.0, -1.5), (3.0, 1.0)), speed=1.1, gait_phase=1.0),
    )
    # the ego is in the middle of its right turn at t = 1.5 s: the radar moves and rotates
    ego = EgoSpec(waypoints=((-6.0, -1.4), (1.4, -1.4), (1.4, -20.0)), speed_knots=((0.0, 3.0),), corner_radius=4.0)
    sim = Simulator(ScenarioSpec(scene=b1.spec, ego=ego, pedestrians=peds), SimulationConfig(), seed=0)

    def at(t):
        radar, _, v = sim.ego.radar_state(t)
        sc, occ = sim.scatterers(t, radar)
        bodies = sc.take(np.nonzero(sc.kind == Kind.PEDESTRIAN)[0])
        ret = sim.tracer.returns(radar, v, bodies, max_order=3, dynamic=occ)
        return {(int(j), tuple(c)): (L, rr) for j, c, L, rr in zip(ret.scatterer, ret.chain_reflector.tolist(), ret.length, ret.range_rate)}

    t, h = 1.5, 1e-5
    now, plus, minus = at(t), at(t + h), at(t - h)
    speeds = []
    for key, (_, rate) in now.items():
        if key in plus and key in minus:
            fd = (plus[key][0] - minus[key][0]) / (2 * h) / 2
            assert rate == pytest.approx(fd, abs=1e-5), key
            speeds.append(rate)
    assert len(speeds) > 50
    # limbs spread the Doppler well beyond a single rigid body's
    assert np.ptp(speeds) > 1.0


def test_pedestrian_points_name_their_pedestrian_object(b1):
    peds = (PedestrianSpec(waypoints=((-3.0, 1.0), (3.0, 1.0)), speed=1.2),
            PedestrianSpec(waypoints=((2.0, -1.5), (-3.0, -1.5)), speed=1.0))
    ego = EgoSpec(waypoints=((-9.0, -1.0), (0.0, -1.0)))
    sim = Simulator(ScenarioSpec(scene=b1.spec, ego=ego, pedestrians=peds), SimulationConfig(), seed=0)
    d = sim.frame(1.0, np.random.default_rng(0)).detections
    n_obj = len(b1.objects)
    on_ped = d.instance >= 0
    assert set(d.instance[on_ped].tolist()) == {0, 1}
    for row, i, label in zip(d.chain_object[on_ped], d.instance[on_ped], d.label[on_ped]):
        assert n_obj + i in row.tolist()
        # pedestrian chains get pedestrian classes (or none beyond order 3)
        assert label in (Label.NONE, Label.FIRST, Label.SECOND, Label.THIRD)


@pytest.mark.parametrize("t", [-5.0, -1e-6, 1e6, math.nan])
def test_a_frame_outside_the_scenario_is_refused(b1_static, t):
    with pytest.raises(ValueError, match=r"t: expected a time in \[0, "):
        b1_static.frame(t, np.random.default_rng(0))
    # the scenario's last frame and the closed loop's overshoot by less than a frame are fine
    last = b1_static.scenario.duration
    assert b1_static.frame(last, np.random.default_rng(0)).time == last
