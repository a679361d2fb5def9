"""The scenario sampler and the split plan against the paper's dataset (supp. Table 2, Fig. 1, Sec. 5)."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from scipy.stats import truncnorm

from sim.scene import BUILTIN_MATERIALS

from sim.jitter import JitterConfig
from sim.plan import PlannedScenario, split_plan
from sim.sampler import SamplerConfig, draw_roles, sample_scenario
from sim.scenario import ScenarioSpec

# supp. Table 2 written out again: (layout, LOS approach, LOS leave, NLOS left, NLOS right) -> scenarios
TABLE2 = {
    ("B1", 0, 0, 0, 1): 10, ("B1", 0, 0, 1, 0): 11, ("B1", 0, 0, 0, 2): 11, ("B1", 0, 0, 1, 1): 8,
    ("B1", 0, 0, 2, 0): 12, ("B1", 0, 1, 0, 1): 4, ("B1", 0, 1, 1, 0): 3, ("B1", 1, 0, 0, 1): 3,
    ("B1", 1, 0, 1, 0): 4, ("B1", 0, 0, 1, 2): 6, ("B1", 0, 0, 2, 1): 8, ("B1", 0, 1, 0, 2): 4,
    ("B1", 0, 1, 2, 0): 4, ("B1", 1, 0, 0, 2): 4, ("B1", 1, 0, 2, 0): 3,
    ("B2", 0, 0, 0, 1): 11, ("B2", 0, 0, 2, 0): 10, ("B2", 0, 1, 0, 1): 2, ("B2", 1, 0, 0, 1): 2,
}
B1_WALLS = {"ego_left", "ego_right", "corner_left", "corner_right", "frontal"}
B2_WALLS = {"ego_left", "ego_right", "corner_left", "corner_right", "frontal_left", "frontal_right", "far_left", "far_right"}


@pytest.fixture(scope="module")
def scenes(b1, b2):
    return {"B1": b1.spec, "B2": b2.spec}


def _draws(scenes, ego, n, seed, cfg=None):
    cfg = cfg or SamplerConfig()
    return [sample_scenario(scenes, ego, cfg, np.random.default_rng([seed, i])) for i in range(n)]


def _row(s: ScenarioSpec):
    c = Counter(s.kinds)
    layout = "B1" if s.scene.layout.far_side == "wall" else "B2"
    return (layout, c["los_approach"], c["los_leave"], c["nlos_left"], c["nlos_right"])


# --- split plan ------------------------------------------------------------------------------------


PAPER = {("static", "train"): 44, ("static", "val"): 13, ("dynamic", "train"): 57, ("dynamic", "eval"): 10}


def test_paper_split():
    plan = split_plan()
    assert len(plan) == 124
    assert [p.index for p in plan] == list(range(124))
    assert Counter((p.ego, p.split) for p in plan) == PAPER
    # one of each group first, so that any plan of four or more trains and scores both conditions
    assert [(p.ego, p.split) for p in plan[:4]] == list(PAPER)


def test_scaled_split_keeps_the_proportions_exactly_at_multiples_of_124():
    groups = Counter((p.ego, p.split) for p in split_plan(248))
    assert groups == {g: 2 * n for g, n in PAPER.items()}


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 10, 37, 123, 125, 500, 5000])
def test_every_prefix_keeps_the_proportions(n):
    plan = split_plan(n)
    assert len(plan) == n
    assert [p.index for p in plan] == list(range(n))
    groups = Counter((p.ego, p.split) for p in plan)
    assert set(groups) <= set(PAPER)
    if n >= 4:
        assert set(groups) == set(PAPER)  # every group keeps at least one scenario
    for g, c in PAPER.items():
        # the opening one-of-each shifts a prefix by at most about one scenario per group
        assert abs(groups[g] - c / 124 * n) < 2, (n, g, groups[g])


def test_a_longer_plan_extends_a_shorter_one():
    for small, large in ((1, 2), (16, 17), (37, 500), (124, 125)):
        assert list(split_plan(large))[:small] == list(split_plan(small))
    assert list(split_plan(500, ("B1", "B2")))[:16] == list(split_plan(16, ("B1", "B2")))


def test_a_huge_plan_is_lazy():
    plan = split_plan(10**9)
    assert len(plan) == 10**9
    # the groups repeat every 124 scenarios
    ref = split_plan()[(10**9 - 1) % 124]
    assert (plan[-1].index, plan[-1].ego, plan[-1].split) == (10**9 - 1, ref.ego, ref.split)
    with pytest.raises(IndexError):
        plan[10**9]


def test_split_of_one_is_the_first_group():
    assert list(split_plan(1)) == [PlannedScenario(0, "static", "train")]


def test_empty_split_is_an_error():
    with pytest.raises(ValueError):
        split_plan(0)


@pytest.mark.parametrize("n", [16, 40, None])
def test_held_out_layouts_are_each_held_out_in_every_held_out_group(n):
    plan = split_plan(n, ("B1", "B2"))
    assert [(p.ego, p.split) for p in plan] == [(p.ego, p.split) for p in split_plan(n)]
    for ego, split in (("static", "val"), ("dynamic", "eval")):
        layouts = Counter(p.layout for p in plan if (p.ego, p.split) == (ego, split))
        assert layouts["B1"] >= 1 and layouts["B2"] >= 1 and None not in layouts
        # after one each, in the proportions of supp. Table 2 (B1 95 : B2 25)
        held = sum(layouts.values())
        assert abs(layouts["B2"] - (1 + 24 / 118 * (held - 2))) < 1.5, layouts
    assert all(p.layout is None for p in plan if p.split == "train")


def test_sixteen_scenarios_hold_out_both_layouts_in_both_conditions():
    held = sorted((p.ego, p.layout) for p in split_plan(16, ("B1", "B2")) if p.split != "train")
    assert held == [("dynamic", "B1"), ("dynamic", "B2"), ("static", "B1"), ("static", "B2")]


def test_a_planned_layout_is_the_sampled_one(b1, b2):
    scenes = {"B1": b1.spec, "B2": b2.spec}
    for layout in ("B1", "B2"):
        for i in range(20):
            s = sample_scenario(scenes, "dynamic", SamplerConfig(), np.random.default_rng([7, i]), layout=layout)
            assert _row(s)[0] == layout
    with pytest.raises(ValueError, match="layout"):
        sample_scenario({"B1": b1.spec}, "static", SamplerConfig(), np.random.default_rng(0), layout="B2")


# --- configurations ------------------------------------------------------------------------------------


def test_table2_as_written_in_the_source_sums_to_120():
    from sim.plan import PAPER_CONFIGURATIONS

    assert {r[:5]: r[5] for r in PAPER_CONFIGURATIONS} == TABLE2
    assert sum(TABLE2.values()) == 120


def _row_of(name, kinds):
    c = Counter(kinds)
    return (name, c["los_approach"], c["los_leave"], c["nlos_left"], c["nlos_right"])


def _check_frequencies(rows, table):
    n = len(rows)
    total = sum(table.values())
    got = Counter(rows)
    assert set(got) <= set(table), set(got) - set(table)
    for row, count in table.items():
        p = count / total
        sd = math.sqrt(n * p * (1 - p))
        assert abs(got[row] - n * p) <= 4 * sd, (row, got[row], n * p)


def test_configuration_frequencies_follow_table2(scenes):
    rows = [_row_of(*draw_roles(scenes, np.random.default_rng([11, i]))) for i in range(3000)]
    _check_frequencies(rows, TABLE2)


def test_only_b1_available_renormalises_to_b1_rows(b1):
    rows = [_row_of(*draw_roles({"B1": b1.spec}, np.random.default_rng([12, i]))) for i in range(3000)]
    assert {r[0] for r in rows} == {"B1"}
    _check_frequencies(rows, {k: v for k, v in TABLE2.items() if k[0] == "B1"})


def test_a_renamed_testbed_keeps_its_rows_and_another_scene_takes_every_row(b1):
    import dataclasses

    from sim.layout import Arm, Junction
    from sim.scene import SceneSpec

    # by layout, not by name: a renamed B1 draws B1's rows
    mine = dataclasses.replace(b1.spec, name="mine")
    rows = [_row_of(*draw_roles({"mine": mine}, np.random.default_rng([13, i]))) for i in range(3000)]
    _check_frequencies(rows, {("mine", *k[1:]): v for k, v in TABLE2.items() if k[0] == "B1"})
    j = SceneSpec(name="j", junction=Junction(arms=(Arm(180.0, 6.0), Arm(90.0, 6.0), Arm(270.0, 6.0))))
    every = Counter()
    for k, v in TABLE2.items():
        every[("j", *k[1:])] += v
    _check_frequencies([_row_of(*draw_roles({"j": j}, np.random.default_rng([14, i]))) for i in range(3000)], every)


def test_every_sampled_scenario_keeps_its_drawn_roles(scenes):
    for i in range(20):
        s = sample_scenario(scenes, "static", SamplerConfig(), np.random.default_rng([15, i]))
        assert len(s.pedestrians) == len(s.kinds) and _row_of("B1", s.kinds)[1:] in {k[1:] for k in TABLE2}


def test_bad_requests_are_errors(b1):
    with pytest.raises(ValueError, match="ego must be"):
        sample_scenario({"B1": b1.spec}, "parked", SamplerConfig(), np.random.default_rng(0))
    with pytest.raises(ValueError, match="no scenes"):
        sample_scenario({}, "static", SamplerConfig(), np.random.default_rng(0))


def test_seeded(scenes):
    cfg = SamplerConfig()
    for ego in ("static", "dynamic"):
        a = sample_scenario(scenes, ego, cfg, np.random.default_rng([3, 9]))
        b = sample_scenario(scenes, ego, cfg, np.random.default_rng([3, 9]))
        c = sample_scenario(scenes, ego, cfg, np.random.default_rng([3, 10]))
        assert a == b
        assert a != c


# --- ego speeds ------------------------------------------------------------------------------------

N_SPEED = 20000


def test_cruise_speeds_follow_the_truncated_normal_of_fig1():
    from sim.sampler import _truncated_normal

    cfg = SamplerConfig()
    rng = np.random.default_rng(21)
    cruise = np.array([_truncated_normal(rng, cfg.ego_speed_mean_kmh, cfg.ego_speed_sd_kmh, cfg.ego_speed_min_kmh,
                                         cfg.ego_speed_max_kmh) for _ in range(N_SPEED)])
    lo, hi, mu, sd = 5.0, 22.0, 10.78, 3.06
    dist = truncnorm((lo - mu) / sd, (hi - mu) / sd, loc=mu, scale=sd)
    m, s = dist.mean(), dist.std()
    assert 10.9 < m < 11.1 and 2.7 < s < 3.0  # truncation at 5 km/h shifts the figure's values
    assert abs(cruise.mean() - m) < 4 * s / math.sqrt(N_SPEED)
    assert abs(cruise.std() - s) < 4 * s / math.sqrt(2 * N_SPEED)
    assert cruise.max() <= 22.0 and cruise.min() >= 5.0
    # a normal truncated to [5, 22] km/h never gives exactly a bound; clipping would, ~3 % of the time
    assert not np.isclose(cruise, 5.0, rtol=0, atol=1e-9).any() and not np.isclose(cruise, 22.0, rtol=0, atol=1e-9).any()


def test_sampled_dynamic_egos_drive_at_their_cruise_speed(scenes):
    for i in range(30):
        s = sample_scenario(scenes, "dynamic", SamplerConfig(), np.random.default_rng([22, i]))
        t, v = np.array(s.ego.speed_knots).T
        assert t[0] == 0.0 and np.all(np.diff(t) > 0)
        assert 5.0 / 3.6 <= v[0] <= 22.0 / 3.6 + 1e-9 and np.all(v <= v[0] + 1e-9)  # starts at cruise, slows only


def test_ego_static_stands_still_before_the_junction(scenes):
    for i in range(40):
        s = sample_scenario(scenes, "static", SamplerConfig(), np.random.default_rng([23, i]))
        assert all(v == 0.0 for _, v in s.ego.speed_knots)
        x = s.ego.waypoints[0][0]
        assert -12.0 <= x <= -7.0  # ego_static_distance before the junction's near face (x = 0)


@pytest.mark.parametrize("kmh", [0.0, 50.0])
def test_ego_speeds_0_and_50_kmh_sample_and_simulate(scenes, kmh):
    from sim.simulator import SimulationConfig, Simulator

    cfg = SamplerConfig(ego_speed_mean_kmh=kmh, ego_speed_sd_kmh=0.0, ego_speed_min_kmh=kmh, ego_speed_max_kmh=max(kmh, 0.1))
    s = sample_scenario(scenes, "dynamic", cfg, np.random.default_rng(24))
    speeds = np.array(s.ego.speed_knots)[:, 1]
    if kmh == 0.0:
        assert np.all(speeds == 0.0)
    else:
        assert speeds.max() >= 0.95 * kmh / 3.6
    from sim.actors import Ego

    # the frame where the ego is nearest the junction: the walls are in range
    times = np.arange(0.0, s.duration, 0.1)
    t = float(times[np.argmin(np.abs(Ego(s.ego).pose(times)[:, 0]))])
    frame = Simulator(s, SimulationConfig(), seed=1).frame(t, np.random.default_rng(2))
    assert (frame.detections.label == 4).sum() > 0  # wall returns


# --- pedestrians ------------------------------------------------------------------------------------


def test_hidden_pedestrians_start_hidden_in_their_branch_and_walk_to_the_junction(scenes):
    from sim.raytrace import is_nlos
    from sim.meshing import build_scene

    seen = Counter()
    for ego in ("static", "dynamic"):
        for i in range(40):
            s = sample_scenario(scenes, ego, SamplerConfig(), np.random.default_rng([31, i]))
            scene = build_scene(s.scene)
            mx = s.ego.radar_mount[0]
            (ex, ey), (ex1, ey1) = s.ego.waypoints[0], s.ego.waypoints[1]
            h = math.atan2(ey1 - ey, ex1 - ex)
            radar = np.array([ex + mx * math.cos(h), ey + mx * math.sin(h)])
            half = s.scene.layout.road_width / 2
            for kind, ped in zip(s.kinds, s.pedestrians):
                if not kind.startswith("nlos"):
                    continue
                seen[kind] += 1
                (x0, y0), (x1, y1) = ped.waypoints[0], ped.waypoints[1]
                side = 1.0 if kind == "nlos_left" else -1.0  # left is +y
                assert y0 * side > half  # starts in its branch, out of the ego road
                assert abs(x1 - x0) < 1e-9 and (y1 - y0) * side < 0  # first walks straight towards the junction
                assert 0.0 <= x0 <= s.scene.layout.cross_road_width
                assert is_nlos(radar, np.array([[x0, y0]]), scene.reflectors)[0]
    assert seen["nlos_left"] > 10 and seen["nlos_right"] > 10


def test_los_pedestrians_start_in_the_ego_road_ahead_of_the_ego(scenes):
    seen = Counter()
    for ego in ("static", "dynamic"):
        for i in range(120):
            s = sample_scenario(scenes, ego, SamplerConfig(), np.random.default_rng([33, i]))
            half = s.scene.layout.road_width / 2
            ego_x = s.ego.waypoints[0][0]
            for kind, ped in zip(s.kinds, s.pedestrians):
                if not kind.startswith("los"):
                    continue
                seen[kind] += 1
                x0, y0 = ped.waypoints[0]
                assert ego_x + s.ego.radar_mount[0] < x0 < 0.0, (kind, ego_x, x0)
                assert abs(y0) <= half - 0.5 + 1e-9
                x1, _ = ped.waypoints[1]
                if kind == "los_approach":
                    # walks towards and past the ego, or to the road's end if the ego starts beyond it
                    road_end = -s.scene.layout.approach_length + 1.0 - s.scene.layout.cross_road_width / 2 + 1e-6
                    assert x1 < x0 and (x1 < ego_x or x1 <= road_end + s.scene.layout.cross_road_width / 2)
                else:
                    assert x1 > x0  # walks away into the crossing road
    assert seen["los_approach"] > 3 and seen["los_leave"] > 3


# --- jitter ------------------------------------------------------------------------------------


# the scenes' wall material, unjittered
STEEL = BUILTIN_MATERIALS["steel_panel"]


def test_jitter_stays_within_the_configured_ranges(scenes):
    jit = JitterConfig()
    cfg = SamplerConfig()
    values = {"offset": [], "angle": [], "width": [], "reflection": [], "backscatter": []}
    for s in _draws(scenes, "static", 80, seed=41):
        lay = s.scene.layout
        base = scenes["B1" if lay.far_side == "wall" else "B2"]
        assert set(lay.walls) == (B1_WALLS if lay.far_side == "wall" else B2_WALLS)
        for name, w in lay.walls.items():
            old = base.layout.walls.get(name)
            assert abs(w.offset - (old.offset if old else 0.0)) <= jit.wall_offset
            assert abs(w.angle_deg - (old.angle_deg if old else 0.0)) <= jit.wall_angle_deg
            assert w.material == (old.material if old else None)  # the material choice is kept
            values["offset"].append(w.offset)
            values["angle"].append(w.angle_deg)
        for f in ("road_width", "cross_road_width", "far_road_width"):
            d = getattr(lay, f) - getattr(base.layout, f)
            assert abs(d) <= jit.road_width
            values["width"].append(d)
        steel = s.scene.materials["steel_panel"]
        assert abs(steel.reflection - STEEL.reflection) <= jit.reflection + 1e-12
        assert abs(steel.backscatter_db - STEEL.backscatter_db) <= jit.backscatter_db
        values["reflection"].append(steel.reflection - STEEL.reflection)
        values["backscatter"].append(steel.backscatter_db - STEEL.backscatter_db)
        assert steel.backscatter_exponent == STEEL.backscatter_exponent
        assert (lay.approach_length, lay.branch_length) == (base.layout.approach_length, base.layout.branch_length)
    # the values actually vary over most of their range
    for key, half in (("offset", jit.wall_offset), ("angle", jit.wall_angle_deg), ("width", jit.road_width),
                      ("reflection", jit.reflection), ("backscatter", jit.backscatter_db)):
        v = np.array(values[key])
        assert np.ptp(v) > 1.6 * half, key
        assert abs(v.mean()) < 0.15 * half, key
    assert cfg.jitter == jit


def test_zero_jitter_keeps_the_scene(scenes):
    zero = JitterConfig(wall_offset=0.0, wall_angle_deg=0.0, road_width=0.0, reflection=0.0, backscatter_db=0.0)
    cfg = SamplerConfig(jitter=zero)
    for s in _draws(scenes, "dynamic", 20, seed=42, cfg=cfg):
        lay = s.scene.layout
        base = scenes["B1" if lay.far_side == "wall" else "B2"]
        for w in lay.walls.values():
            assert w.offset == 0.0 and w.angle_deg == 0.0
        for f in ("road_width", "cross_road_width", "far_road_width"):
            assert getattr(lay, f) == getattr(base.layout, f)
        steel = s.scene.materials["steel_panel"]
        assert (steel.reflection, steel.backscatter_db) == (STEEL.reflection, STEEL.backscatter_db)
