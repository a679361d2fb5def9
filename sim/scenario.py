"""Scenarios: who moves where in a scene, for how long, and a seeded sampler of them.

A :class:`ScenarioSpec` is the complete, explicit description of one run (the jittered scene,
the ego route and speed profile, the pedestrians' routes and speeds, the duration); the simulator
needs nothing else besides a seed. :func:`sample_scenario` draws one from the configurations of
the paper's dataset (supp. Table 2: LOS approach / LOS leave / NLOS left / NLOS right, 1-3
pedestrians, layouts B1 and B2) with ego speeds following supp. Fig. 1; scenario ``i`` of seed
``s`` depends on ``(s, i)`` only. :func:`split_plan` lays out the paper's split.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .actors import EgoSpec, PedestrianSpec
from .route import SpeedProfile
from .scene import Material, SceneSpec, TJunction, WallOverride, BUILTIN_MATERIALS
from .schema import Schema, spec

__all__ = [
    "ScenarioSpec",
    "JitterConfig",
    "SamplerConfig",
    "PAPER_CONFIGURATIONS",
    "PAPER_SPLIT",
    "EGO_KINDS",
    "PlannedScenario",
    "Plan",
    "split_plan",
    "sample_scenario",
    "demo_scenario",
]


@dataclass(frozen=True)
class ScenarioSpec(Schema):
    """The scene, the ego vehicle, the pedestrians and the duration (s) of one scenario.

    ``kinds`` names each pedestrian's role (``los_approach``, ``los_leave``, ``nlos_left``,
    ``nlos_right``, or ``custom``).
    """

    scene: SceneSpec
    ego: EgoSpec
    pedestrians: tuple[PedestrianSpec, ...] = ()
    kinds: tuple[str, ...] = ()
    duration: float = spec(10.0, gt=0.0, max=3600.0)


#: supp. Table 2: (layout, LOS approach, LOS leave, NLOS left, NLOS right, scenarios).
PAPER_CONFIGURATIONS: tuple[tuple[str, int, int, int, int, int], ...] = (
    ("B1", 0, 0, 0, 1, 10),
    ("B1", 0, 0, 1, 0, 11),
    ("B1", 0, 0, 0, 2, 11),
    ("B1", 0, 0, 1, 1, 8),
    ("B1", 0, 0, 2, 0, 12),
    ("B1", 0, 1, 0, 1, 4),
    ("B1", 0, 1, 1, 0, 3),
    ("B1", 1, 0, 0, 1, 3),
    ("B1", 1, 0, 1, 0, 4),
    ("B1", 0, 0, 1, 2, 6),
    ("B1", 0, 0, 2, 1, 8),
    ("B1", 0, 1, 0, 2, 4),
    ("B1", 0, 1, 2, 0, 4),
    ("B1", 1, 0, 0, 2, 4),
    ("B1", 1, 0, 2, 0, 3),
    ("B2", 0, 0, 0, 1, 11),
    ("B2", 0, 0, 2, 0, 10),
    ("B2", 0, 1, 0, 1, 2),
    ("B2", 1, 0, 0, 1, 2),
)

#: Ego conditions: standing (``static``) or driving (``dynamic``).
EGO_KINDS = ("static", "dynamic")

#: The paper's split (Sec. 5): (ego condition, split name, scenarios).
PAPER_SPLIT: tuple[tuple[str, str, int], ...] = (
    ("static", "train", 44),
    ("static", "val", 13),
    ("dynamic", "train", 57),
    ("dynamic", "eval", 10),
)


@dataclass(frozen=True)
class JitterConfig(Schema):
    """Per-scenario scene variation: uniform in +/- these ranges (m, deg, absolute, dB)."""

    wall_offset: float = spec(0.25, min=0.0, max=5.0)
    wall_angle_deg: float = spec(0.5, min=0.0, max=30.0)
    road_width: float = spec(0.3, min=0.0, max=5.0)
    reflection: float = spec(0.08, min=0.0, max=1.0)
    backscatter_db: float = spec(2.0, min=0.0, max=30.0)


@dataclass(frozen=True)
class SamplerConfig(Schema):
    """How scenarios are drawn.

    Ego-dynamic cruise speeds follow a normal distribution truncated to ``[ego_speed_min_kmh,
    ego_speed_max_kmh]`` (supp. Fig. 1: mean 10.78 km/h, sd 3.06 km/h, at most 22 km/h).
    With a static ego (its rear axle ``ego_static_distance`` metres before the junction) hidden
    pedestrians reach the junction between ``emerge_time`` seconds; a dynamic ego drives up the
    approach road and brakes for its turn, and they step out between ``emerge_before_reach``
    seconds before it reaches the junction (and at least a second before the end). Pedestrian RCS is
    normal in dBsm with ``pedestrian_rcs_dbsm = (mean, sd)``. A hidden pedestrian crosses the
    junction into the opposite branch with probability ``crossing_share``; otherwise it turns into
    the ego road and approaches the ego (supp. 1: NLOS pedestrians approach from the branches).
    """

    duration: float = spec(10.0, gt=0.0, max=3600.0)
    ego_speed_mean_kmh: float = spec(10.78, min=0.0, max=200.0)
    ego_speed_sd_kmh: float = spec(3.06, min=0.0, max=100.0)
    ego_speed_min_kmh: float = spec(5.0, min=0.0, max=200.0)
    ego_speed_max_kmh: float = spec(22.0, min=0.1, max=200.0)
    pedestrian_speed: tuple[float, float] = spec((0.8, 1.8), min=0.1, max=4.0)
    pedestrian_rcs_dbsm: tuple[float, float] = spec((0.0, 1.5), min=-40.0, max=20.0)
    emerge_time: tuple[float, float] = spec((0.3, 2.5), min=0.0, max=3600.0)
    crossing_share: float = spec(0.3, min=0.0, max=1.0)
    ego_static_distance: tuple[float, float] = spec((7.0, 12.0), min=0.0, max=100.0)
    ego_reach_fraction: tuple[float, float] = spec((0.5, 0.85), min=0.0, max=10.0)
    emerge_before_reach: tuple[float, float] = spec((0.5, 4.0), min=0.0, max=3600.0)
    ego_turn_speed_kmh: float = spec(11.0, gt=0.0, max=100.0)
    ego_brake: float = spec(1.5, gt=0.0, max=20.0)
    jitter: JitterConfig = spec(factory=JitterConfig)


@dataclass(frozen=True)
class PlannedScenario:
    """One entry of a generation plan: ``ego`` one of :data:`EGO_KINDS`; ``layout`` the scene to
    use (None: drawn with the configurations of supp. Table 2)."""

    index: int
    ego: str
    split: str
    layout: str | None = None


def _interleave(quotas: np.ndarray, first_each: bool = True) -> np.ndarray:
    """A sequence of group indices holding each group ``quotas[g]`` times, ordered so that every
    prefix is within about one of the proportional share (largest deficit first); with
    ``first_each`` it opens with every group once, in order."""
    head = np.arange(len(quotas)) if first_each else np.zeros(0, dtype=np.int64)
    rest = quotas - (1 if first_each else 0)
    order, picked, n = list(head), np.zeros(len(quotas)), rest.sum()
    for k in range(int(n)):
        g = int(np.argmax(rest * (k + 1) / n - picked))
        picked[g] += 1
        order.append(g)
    return np.array(order, dtype=np.int64)


class Plan(Sequence):
    """The paper's split (Sec. 5) as a lazy sequence of :class:`PlannedScenario`.

    Scenario ``i`` depends on ``i`` alone, never on the total, so a longer plan extends a shorter
    one: a dataset grows by adding scenarios. The 124 groups of :data:`PAPER_SPLIT` repeat in an
    interleaved order (one of each group first, then the largest deficit), so any prefix holds
    every group in about the paper's proportions and every 124 exactly. ``held_out_layouts``
    plans the layout of each held-out scenario (``val``, ``eval``): each layout once, then in the
    proportions of supp. Table 2, counted within its group; training scenarios draw theirs.
    Entries are computed on demand: a plan of a billion scenarios costs nothing until iterated.
    """

    _GROUPS = _interleave(np.array([n for _, _, n in PAPER_SPLIT]))

    def __init__(self, total: int | None = None, held_out_layouts: tuple[str, ...] = ()):
        if total is not None and total < 1:
            raise ValueError(f"a plan needs at least one scenario, got {total}")
        self.total = len(self._GROUPS) if total is None else int(total)
        self.held_out_layouts = tuple(held_out_layouts)
        weights = np.array([sum(r[5] for r in PAPER_CONFIGURATIONS if r[0] == lay) for lay in self.held_out_layouts])
        self._layouts = _interleave(np.where(weights > 0, weights, 1)) if self.held_out_layouts else None
        # position of each pattern entry among the entries of its group: the j-th held-out of a group
        self._rank = np.zeros(len(self._GROUPS), dtype=np.int64)
        seen = np.zeros(len(PAPER_SPLIT), dtype=np.int64)
        for k, g in enumerate(self._GROUPS):
            self._rank[k] = seen[g]
            seen[g] += 1
        self._per_block = seen

    def __len__(self) -> int:
        return self.total

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(self.total))]
        if not -self.total <= i < self.total:
            raise IndexError(f"plan index {i} out of range for {self.total} scenarios")
        i %= self.total
        block, k = divmod(i, len(self._GROUPS))
        g = int(self._GROUPS[k])
        ego, split, _ = PAPER_SPLIT[g]
        layout = None
        if self._layouts is not None and split != "train":
            j = block * int(self._per_block[g]) + int(self._rank[k])
            layout = self.held_out_layouts[int(self._layouts[j % len(self._layouts)])]
        return PlannedScenario(i, ego, split, layout)

    def identity(self) -> dict:
        """What decides each entry (the total aside): plans with equal identities agree on every
        index they share."""
        return {"kind": "paper-interleaved", "held_out_layouts": list(self.held_out_layouts)}

    def __eq__(self, other) -> bool:
        if isinstance(other, Plan):
            return self.total == other.total and self.identity() == other.identity()
        return list(self) == list(other) if isinstance(other, Sequence) else NotImplemented

    def __repr__(self) -> str:
        return f"Plan(total={self.total}, held_out_layouts={self.held_out_layouts})"


def split_plan(total: int | None = None, held_out_layouts: tuple[str, ...] = ()) -> Plan:
    """The paper's split: 124 scenarios, or ``total`` in the same proportions (see :class:`Plan`)."""
    return Plan(total, held_out_layouts)


def _jitter_scene(base: SceneSpec, cfg: JitterConfig, rng: np.random.Generator) -> SceneSpec:
    """The same layout with wall offsets, angles, road widths and materials varied."""
    lay = base.layout
    overrides = {}
    for name in lay._wall_names():
        old = lay.walls.get(name, WallOverride())
        overrides[name] = dataclasses.replace(
            old,
            offset=old.offset + float(rng.uniform(-cfg.wall_offset, cfg.wall_offset)),
            angle_deg=old.angle_deg + float(rng.uniform(-cfg.wall_angle_deg, cfg.wall_angle_deg)),
        )
    widths = {f: getattr(lay, f) + float(rng.uniform(-cfg.road_width, cfg.road_width))
              for f in ("road_width", "cross_road_width", "far_road_width")}
    layout = dataclasses.replace(lay, walls=overrides, **widths)
    used = {lay.wall_material, *(o.material for o in lay.walls.values() if o.material)}
    materials = dict(base.materials)
    for name in sorted(used):
        m: Material = materials.get(name, BUILTIN_MATERIALS[name])
        materials[name] = dataclasses.replace(
            m,
            reflection=float(np.clip(m.reflection + rng.uniform(-cfg.reflection, cfg.reflection), 0.0, 1.0)),
            backscatter_db=m.backscatter_db + float(rng.uniform(-cfg.backscatter_db, cfg.backscatter_db)),
        )
    return dataclasses.replace(base, layout=layout, materials=materials)


def _truncated_normal(rng: np.random.Generator, mean: float, sd: float, lo: float, hi: float) -> float:
    """A normal draw conditioned on ``[lo, hi]`` (by rejection; the bounds hold a fair share)."""
    if sd == 0:
        return float(np.clip(mean, lo, hi))
    for _ in range(10_000):
        x = rng.normal(mean, sd)
        if lo <= x <= hi:
            return float(x)
    raise ValueError(f"cannot draw a speed in [{lo}, {hi}] km/h from N({mean}, {sd}^2)")


def _dynamic_ego(lay: TJunction, layout: str, lane: float, cfg: SamplerConfig, rng: np.random.Generator) -> tuple[EgoSpec, float]:
    """A driving ego and the time (s) its radar reaches the junction's near edge.

    It starts on the approach road at its cruise speed, where cruising would bring it to the
    junction after ``ego_reach_fraction`` of the duration (or at the road's beginning); in B1 it
    turns left or right at the junction, in B2 it turns right or goes straight on. Before a turn
    it brakes at ``ego_brake`` m/s^2 to at most ``ego_turn_speed_kmh``.
    """
    w, wc = lay.road_width, lay.cross_road_width
    cruise = _truncated_normal(rng, cfg.ego_speed_mean_kmh, cfg.ego_speed_sd_kmh, cfg.ego_speed_min_kmh, cfg.ego_speed_max_kmh) / 3.6
    mount_x = EgoSpec.__dataclass_fields__["radar_mount"].default[0]
    # start where cruising would bring the radar to the junction part-way through the scenario
    reach_goal = float(rng.uniform(*cfg.ego_reach_fraction)) * cfg.duration
    x0 = max(-lay.approach_length + 1.0, -mount_x - cruise * reach_goal)
    side = 0.0 if layout == "B2" and rng.random() >= 0.4 else (-1.0 if layout == "B2" or rng.random() < 0.5 else 1.0)
    if side == 0.0:
        route = ((x0, lane), (wc + lay.far_road_length - 1.0, lane))
        knots = ((0.0, cruise),)
    else:
        # drive on the right: a right turn takes the near lane of the crossing road, a left the far
        x_turn = (wc / 4 if side < 0 else 3 * wc / 4) + float(rng.uniform(-0.2, 0.2))
        route = ((x0, lane), (x_turn, lane), (x_turn, side * (lay.half_extent - 1.0)))
        slow = min(cruise, cfg.ego_turn_speed_kmh / 3.6)
        brake_dist = (cruise**2 - slow**2) / (2 * cfg.ego_brake)
        t_brake = max(0.0, (x_turn - 6.0 - brake_dist - x0) / cruise)
        knots = [(0.0, cruise)]
        if cruise > slow:
            if t_brake > 0:
                knots.append((t_brake, cruise))
            knots.append((t_brake + (cruise - slow) / cfg.ego_brake, slow))
        knots = tuple(knots)
    ego = EgoSpec(waypoints=route, speed_knots=knots, corner_radius=4.0)
    # when the radar (mount_x ahead of the rear axle) reaches x = 0
    times = np.linspace(0.0, 3 * cfg.duration, 3001)
    travelled = SpeedProfile(np.asarray(knots)[:, 0], np.asarray(knots)[:, 1]).distance(times)
    reach = float(np.interp(-x0 - mount_x, travelled, times))
    return ego, reach


def _pedestrian(
    kind: str, lay: TJunction, ego_x: float, emerge_window: tuple[float, float], cfg: SamplerConfig, rng: np.random.Generator
) -> PedestrianSpec:
    """One pedestrian of the given role; hidden ones reach the junction within ``emerge_window`` (s)."""
    w, wc = lay.road_width, lay.cross_road_width
    speed = float(rng.uniform(*cfg.pedestrian_speed))
    phase = float(rng.uniform(0, 2 * math.pi))
    height = float(np.clip(rng.normal(1.72, 0.08), 1.5, 1.95))
    rcs = float(rng.normal(*cfg.pedestrian_rcs_dbsm))
    if kind in ("nlos_left", "nlos_right"):
        side = 1.0 if kind == "nlos_left" else -1.0
        x = float(rng.uniform(0.8, wc - 0.8))
        emerge = float(rng.uniform(*emerge_window))
        # walk in from the branch and reach the junction's edge (|y| = w / 2) at ``emerge``
        start_dist = min(speed * emerge, lay.branch_length - 1.0)
        start = (x, side * (w / 2 + start_dist))
        if rng.random() < cfg.crossing_share:  # cross the junction into the opposite branch
            route = (start, (x, -side * (w / 2 + lay.branch_length - 1.0)))
        else:  # turn into the ego road, towards the ego
            lane = float(rng.uniform(0.4, w / 2 - 0.4)) * side
            route = (start, (x, lane), (ego_x - 10.0, lane))
        return PedestrianSpec(waypoints=route, speed=speed, gait_phase=phase, height=height, rcs_dbsm=rcs)
    lane = float(rng.uniform(-w / 2 + 0.5, w / 2 - 0.5))
    near = ego_x + float(rng.uniform(6.0, 9.0))
    far = min(-0.5, near + float(rng.uniform(4.0, 8.0)))
    near = min(near, far - 1.0)
    if kind == "los_approach":
        route = ((far, lane), (ego_x - 15.0, lane))
    else:
        route = ((near, lane), (wc / 2, lane), (wc / 2, math.copysign(lay.branch_length, lane)))
    return PedestrianSpec(waypoints=route, speed=speed, gait_phase=phase, height=height, rcs_dbsm=rcs)


def sample_scenario(
    scenes: dict[str, SceneSpec], ego: str, cfg: SamplerConfig, rng: np.random.Generator, layout: str | None = None
) -> ScenarioSpec:
    """Draw one scenario.

    Args:
        scenes: available layouts by name ``"B1"``/``"B2"`` (scenes without a t_junction layout
            cannot be sampled). The configuration row of supp. Table 2 is drawn in proportion to
            its count among the rows whose layout is available (only ``layout``'s, if given).
        ego: one of :data:`EGO_KINDS`.
    """
    if ego not in EGO_KINDS:
        raise ValueError(f"ego must be one of {EGO_KINDS}, got {ego!r}")
    if layout is not None and layout not in scenes:
        raise ValueError(f"the plan asks for layout {layout!r}, but the scenes are {sorted(scenes)}")
    rows = [r for r in PAPER_CONFIGURATIONS if r[0] in scenes and layout in (None, r[0])]
    if not rows:
        raise ValueError(f"no scene for the paper's layouts among {sorted(scenes)}")
    weights = np.array([r[5] for r in rows], dtype=float)
    layout_name, n_app, n_leave, n_left, n_right, _ = rows[rng.choice(len(rows), p=weights / weights.sum())]
    scene = _jitter_scene(scenes[layout_name], cfg.jitter, rng)
    lay = scene.layout
    w, wc = lay.road_width, lay.cross_road_width
    lane = -w / 4 + float(rng.uniform(-0.3, 0.3))
    emerge = cfg.emerge_time
    if ego == "static":
        ego_x = -float(rng.uniform(*cfg.ego_static_distance))
        ego_spec = EgoSpec(waypoints=((ego_x, lane), (ego_x + 1.0, lane)), speed_knots=((0.0, 0.0),))
    else:
        ego_spec, reach = _dynamic_ego(lay, layout_name, lane, cfg, rng)
        # hidden pedestrians step out shortly before the ego reaches the junction: the hazard
        b0, b1 = cfg.emerge_before_reach
        last = cfg.duration - 1.0
        emerge = (min(max(0.3, reach - b1), last - 0.3), min(max(0.6, reach - b0), last))
        ego_x = ego_spec.waypoints[0][0]
    kinds = ["los_approach"] * n_app + ["los_leave"] * n_leave + ["nlos_left"] * n_left + ["nlos_right"] * n_right
    peds = tuple(_pedestrian(k, lay, ego_x, emerge, cfg, rng) for k in kinds)
    return ScenarioSpec(scene=scene, ego=ego_spec, pedestrians=peds, kinds=tuple(kinds), duration=cfg.duration)


def demo_scenario(scene: SceneSpec, rng: np.random.Generator, ego_speed_kmh: float = 0.0) -> ScenarioSpec:
    """A T-junction scenario with one hidden pedestrian in each branch and one in line of sight.

    The ego waits (or drives at ``ego_speed_kmh``: straight on in B2, turning right in B1) on the
    approach road; the hidden pedestrians walk out of the side branches across the junction.
    Speeds and start points come from ``rng``.
    """
    lay = scene.layout
    if lay is None:
        raise ValueError(f"scene {scene.name!r}: the demo scenario needs a t_junction layout")
    wc, w = lay.cross_road_width, lay.road_width
    speed = rng.uniform(0.8, 1.8, 3)
    left_x, right_x = rng.uniform(0.3, 0.7) * wc, rng.uniform(0.3, 0.7) * wc
    phases = rng.uniform(0, 2 * np.pi, 3)
    peds = (
        PedestrianSpec(waypoints=((left_x, w / 2 + 9.0), (left_x, -w / 2 - 8.0)), speed=float(speed[0]), gait_phase=float(phases[0])),
        PedestrianSpec(waypoints=((right_x, -w / 2 - 11.0), (right_x, w / 2 + 8.0)), speed=float(speed[1]), gait_phase=float(phases[1])),
        PedestrianSpec(waypoints=((-7.0, w / 4), (3.0, w / 4)), speed=float(speed[2]), gait_phase=float(phases[2])),
    )
    v = ego_speed_kmh / 3.6
    if v == 0:
        # close enough to the junction that reflections off the far side stay within 17.92 m
        ego = EgoSpec(waypoints=((-9.0, -w / 4), (0.0, -w / 4)), speed_knots=((0.0, 0.0),))
    else:
        start = (-lay.approach_length + 4.0, -w / 4)
        if lay.far_side == "open":  # B2: straight on into the opposite road
            route = (start, (wc + lay.far_road_length - 2.0, -w / 4))
        else:  # B1: the frontal wall closes the road, turn right into the right branch
            route = (start, (wc / 4, -w / 4), (wc / 4, -lay.half_extent + 2.0))
        ego = EgoSpec(waypoints=route, speed_knots=((0.0, v),), corner_radius=4.0)
    kinds = ("nlos_left", "nlos_right", "los_leave")
    return ScenarioSpec(scene=scene, ego=ego, pedestrians=peds, kinds=kinds, duration=10.0)
