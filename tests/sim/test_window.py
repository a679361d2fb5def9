"""The NLOS window: line of sight, NLOS observation and their times, against hand-worked cases
and the detections' own provenance."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.actors import EgoSpec, PedestrianSpec
from sim.conflict import ConflictConfig
from sim.generate import GenerationConfig, simulate_scenario
from sim.plan import PlannedScenario
from sim.sampler import SamplerConfig
from sim.scenario import ScenarioSpec
from sim.simulator import SimulationConfig, Simulator
from sim.window import lead_summary, leads, nlos_observed, observation_times, reflected_paths


def test_nlos_observed_reads_instance_and_order_per_frame():
    offsets = np.array([0, 3, 3, 5])
    instance = np.array([0, 1, -1, 1, 0])
    order = np.array([2, 1, 3, 3, 1])
    got = nlos_observed(offsets, instance, order, 2)
    # frame 0: pedestrian 0 by a bounce, pedestrian 1 only directly; frame 1 empty; frame 2: 1 by a bounce
    assert got.tolist() == [[True, False], [False, False], [False, True]]


def test_observation_times_by_hand():
    time = np.arange(6) * 0.1
    los = np.array([[0, 0, 1], [0, 0, 1], [0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0]], dtype=bool)
    observed = np.array([[0, 0, 1], [1, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0, 0]], dtype=bool)
    first, emerge = observation_times(time, los, observed)
    # 0: seen through a wall at 0.1 s, emerges at 0.3 s; 1: observed but never in sight; 2: in
    # sight from the start, so nothing before its emergence
    assert first[0] == pytest.approx(0.1) and emerge[0] == pytest.approx(0.3)
    assert first[1] == pytest.approx(0.3) and np.isnan(emerge[1])
    assert np.isnan(first[2]) and emerge[2] == 0.0
    lead = leads(first, emerge, 0.6)
    assert lead[0] == pytest.approx(0.2) and lead[1] == pytest.approx(0.3) and np.isnan(lead[2])
    summary = lead_summary(lead)
    assert summary["count"] == 3 and summary["observed"] == 2 and summary["never_observed"] == pytest.approx(1 / 3)
    assert summary["median"] == pytest.approx(0.25) and summary["p10"] == pytest.approx(0.21)


def test_line_of_sight_behind_a_corner_in_view_and_behind_the_radar(b1):
    # B1: the ego road runs along -x to the crossing road at x = 0; buildings fill the corners
    ego = EgoSpec(waypoints=((-9.0, -1.0), (-8.0, -1.0)))
    peds = (PedestrianSpec(waypoints=((2.0, 9.0), (2.0, 10.0)), speed=0.5, start_time=100.0),   # hidden in the left branch
            PedestrianSpec(waypoints=((-1.0, 0.0), (-1.0, 1.0)), speed=0.5, start_time=100.0),  # on the road ahead
            PedestrianSpec(waypoints=((-12.0, 0.0), (-12.0, 1.0)), speed=0.5, start_time=100.0))  # behind the radar
    sim = Simulator(ScenarioSpec(scene=b1.spec, ego=ego, pedestrians=peds, duration=1.0), SimulationConfig(), seed=0)
    frame = sim.frame(0.0, np.random.default_rng(0))
    assert frame.pedestrians.los.tolist() == [False, True, False]
    assert frame.pedestrians.nlos.tolist()[:2] == [True, False]


@pytest.fixture(scope="module")
def conflict_file(b1):
    cfg = GenerationConfig(sampler=SamplerConfig(conflict=ConflictConfig(kind="cpta", ego_speed_kmh=10.0)), camera_enabled=False)
    return simulate_scenario(PlannedScenario(0, "dynamic", "eval"), {"B1": b1.spec}, cfg, seed=0)


def test_nlos_observed_flags_follow_the_detections_provenance(conflict_file):
    meta, a = conflict_file
    off, inst, chain = a["radar_offsets"], a["radar_instance"], a["radar_chain_reflector"]
    n_ped = a["ped_position"].shape[1]
    # independently: a point of pedestrian i whose chain holds a reflector
    bounced = (chain >= 0).any(axis=1)
    expected = np.zeros((len(off) - 1, n_ped), dtype=bool)
    for k in range(len(off) - 1):
        rows = slice(off[k], off[k + 1])
        for i in range(n_ped):
            expected[k, i] = bool(np.any((inst[rows] == i) & bounced[rows]))
    assert np.array_equal(a["ped_nlos_observed"], expected)
    assert expected[:, 0].sum() >= 3  # the case holds reflections of the hidden pedestrian
    hidden = a["ped_nlos_observed"][:, 0] & ~a["ped_los"][:, 0]
    assert a["ped_t_first_nlos"][0] == pytest.approx(a["time"][np.argmax(hidden)])
    c = meta["scenario"]["conflict"]
    assert a["ped_t_conflict"][0] == pytest.approx(c["time"]) and np.isnan(a["ped_t_conflict"][1:]).all()
    # the run ends before the would-be contact
    assert a["time"][-1] < c["contact_time"]


def test_reflected_paths_by_the_image_method_by_hand():
    from sim.scene import Reflectors

    # two facing walls: y = 5 (facing down) and y = -5 (facing up), both from x = -10 to 10
    refl = Reflectors(p0=np.array([[10.0, 5.0], [-10.0, -5.0]]), p1=np.array([[-10.0, 5.0], [10.0, -5.0]]),
                      normal=np.array([[0.0, -1.0], [0.0, 1.0]]), zmin=np.zeros(2), zmax=np.full(2, 3.0),
                      object_id=np.zeros(2, dtype=np.int64), material_id=np.zeros(2, dtype=np.int64))
    length, unit, gain = reflected_paths(np.array([[0.0, 0.0]]), np.array([[4.0, 0.0]]), refl, np.array([0.5, 0.25]))
    got = sorted(zip(length[0].round(6), gain[0]))
    # one bounce off either wall: the image (0, +-10), sqrt(4^2 + 10^2); two bounces: the image
    # across one wall then the other, (0, -+20): sqrt(4^2 + 20^2); a wall's own pair is no path
    assert got == [(round(math.sqrt(116), 6), 0.25), (round(math.sqrt(116), 6), 0.5),
                   (round(math.sqrt(416), 6), 0.125), (round(math.sqrt(416), 6), 0.125)]
    # the first bounce off the upper wall is at (2, 5), seen from the radar
    k = int(np.argmin(np.where(gain[0] == 0.5, length[0], np.inf)))
    assert np.allclose(unit[0, k], np.array([2.0, 5.0]) / math.sqrt(29))


def test_a_target_behind_a_reflector_has_no_path_through_it():
    from sim.scene import Reflectors

    refl = Reflectors(p0=np.array([[10.0, 5.0]]), p1=np.array([[-10.0, 5.0]]), normal=np.array([[0.0, -1.0]]),
                      zmin=np.zeros(1), zmax=np.full(1, 3.0), object_id=np.zeros(1, dtype=np.int64),
                      material_id=np.zeros(1, dtype=np.int64))
    length, _, _ = reflected_paths(np.array([[0.0, 0.0]]), np.array([[4.0, 8.0]]), refl, np.array([0.5]))
    assert np.isinf(length).all()  # the target is behind the one-sided face


@pytest.mark.slow
def test_the_precheck_never_rules_out_a_frame_the_simulation_sees(b1, b2):
    from sim.conflict_sampler import sample_conflict
    from sim.families import builtin_family, sample_member
    from sim.radar import radar_preset
    from sim.window import frame_limits, measure_window, sight, window_limit

    found = 0
    for i, (kind, speed) in enumerate([("corner", 0.0), ("cpta", 10.0), ("corner", 20.0), ("cpna", 30.0), ("cpnco", 20.0)]):
        cfg = SamplerConfig(conflict=ConflictConfig(kind=kind, ego_speed_kmh=speed))
        rng = np.random.default_rng(i)
        scenes = {"B1": b1.spec, "B2": b2.spec, "cross": sample_member(builtin_family("cross"), rng)[0]}
        scenario = sample_conflict(scenes, speed, cfg, rng)
        for preset in ("paper", "mrr"):
            sim = Simulator(scenario, SimulationConfig(radar=radar_preset(preset)), seed=i)
            seen = sight(sim, 0)
            codes = frame_limits(sim, 0, sim.frame_times())
            full = measure_window(sim, 0, lambda k: np.random.default_rng([i, k]), known=seen)
            pruned = measure_window(sim, 0, lambda k: np.random.default_rng([i, k]), known=seen, candidates=codes == 0)
            found += full.nlos_frames > 0
            # the pruned trace is a subset of the full one: the same count means no seen frame was ruled out
            assert pruned.nlos_frames == full.nlos_frames, (kind, speed, preset)
            assert np.isclose(pruned.lead, full.lead, equal_nan=True)
            assert pruned.traced <= full.traced
            if window_limit(sim, 0, known=seen) is not None:
                assert full.nlos_frames == 0, (kind, speed, preset)
    assert found >= 2  # the check was put to the test


def test_frame_limits_name_the_first_test_each_frame_fails(b1):
    from sim.conflict_sampler import sample_conflict
    from sim.window import LIMITS, frame_limits

    cfg = SamplerConfig(conflict=ConflictConfig(kind="cpta", ego_speed_kmh=10.0))
    scenario = sample_conflict({"B1": b1.spec}, 10.0, cfg, np.random.default_rng(0))
    sim = Simulator(scenario, SimulationConfig(), seed=0)
    times = sim.frame_times()
    codes = frame_limits(sim, 0, times)
    assert codes.shape == times.shape and set(np.unique(codes)) <= set(range(len(LIMITS) + 1))
    # a radar that reaches 1 m sees nothing by reflection: every frame fails the range test
    short = Simulator(scenario, SimulationConfig(radar=dataclasses.replace(SimulationConfig().radar, range_bins=14)), seed=0)
    assert (frame_limits(short, 0, times) == 1).all()
    # an impossible threshold fails every frame that passed the geometry at the SNR test
    deaf = Simulator(scenario, SimulationConfig(radar=dataclasses.replace(SimulationConfig().radar, detection_snr_db=100.0)), seed=0)
    deaf_codes = frame_limits(deaf, 0, times)
    assert (deaf_codes[codes == 0] == 3).all() and (deaf_codes != 0).all()
    assert (codes == 0).any()


def test_nlos_lead_keeps_only_scenarios_whose_file_holds_that_window(b1):
    cfg = GenerationConfig(sampler=SamplerConfig(conflict=ConflictConfig(kind="cpta", ego_speed_kmh=10.0, nlos_lead_s=(1.0, 8.0))),
                           camera_enabled=False)
    meta, a = simulate_scenario(PlannedScenario(3, "dynamic", "eval"), {"B1": b1.spec}, cfg, seed=1)
    i = meta["scenario"]["conflict"]["pedestrian"]
    lead = leads(a["ped_t_first_nlos"][i:i + 1], a["ped_t_emerge"][i:i + 1], a["time"][-1] + 0.1)[0]
    assert 1.0 <= lead <= 8.0
    assert isinstance(meta["sampling"]["rejected"], dict)


def test_an_impossible_window_names_the_limit_and_the_largest_lead(b2):
    from sim.scenario import ScenarioError

    cfg = GenerationConfig(sampler=SamplerConfig(max_tries=4, conflict=ConflictConfig(kind="corner", ego_speed_kmh=60.0,
                                                                                      nlos_lead_s=(3.0, 10.0))),
                           camera_enabled=False)
    with pytest.raises(ScenarioError) as info:
        simulate_scenario(PlannedScenario(0, "dynamic", "eval"), {"B2": b2.spec}, cfg, seed=0)
    msg = str(info.value)
    assert "with an NLOS lead in [3, 10] s" in msg and "ruled out by range" in msg and "the largest lead found" in msg


def test_sight_until_emerged_agrees_up_to_the_emergence(b1):
    from sim.conflict_sampler import sample_conflict
    from sim.window import sight

    cfg = SamplerConfig(conflict=ConflictConfig(kind="cpta", ego_speed_kmh=10.0))
    scenario = sample_conflict({"B1": b1.spec}, 10.0, cfg, np.random.default_rng(2))
    sim = Simulator(scenario, SimulationConfig(), seed=0)
    los, near = sight(sim, 0)
    short_los, short_near = sight(sim, 0, until_emerged=True)
    assert los.any()  # the pedestrian emerges, so the short run stops early
    e = int(np.argmax(los))
    assert np.array_equal(short_los[:e + 1], los[:e + 1]) and np.array_equal(short_near[:e], near[:e])
    assert short_los[e:].all() and int(np.argmax(short_los)) == e
