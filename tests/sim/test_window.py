"""The NLOS window: line of sight, NLOS observation and their times, against hand-worked cases
and the detections' own provenance."""

from __future__ import annotations

import numpy as np
import pytest

from sim.actors import EgoSpec, PedestrianSpec
from sim.conflict import ConflictConfig
from sim.generate import GenerationConfig, simulate_scenario
from sim.scenario import PlannedScenario, SamplerConfig, ScenarioSpec
from sim.simulator import SimulationConfig, Simulator
from sim.window import lead_summary, leads, nlos_observed, observation_times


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
