"""The seeded sampler of the paper's scenarios.

:func:`sample_scenario` draws one from the configurations of the paper's dataset (supp. Table 2:
LOS approach / LOS leave / NLOS left / NLOS right, 1-3 pedestrians, layouts B1 and B2, or any
scene) with ego speeds following supp. Fig. 1; scenario ``i`` of seed ``s`` depends on ``(s, i)``
only. :class:`SamplerConfig` also carries the conflict kind that :mod:`sim.conflict_sampler`
draws instead. World frame, metres, seconds; speeds in km/h at the configuration boundary.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import partial
from typing import Callable

import numpy as np

from .actors import EgoSpec, Pedestrian, PedestrianSpec
from .conflict import ConflictConfig
from .driver import drive, obstacle_times, reach_time, speed_limit
from .freespace import FreeSpace, Unplaceable, ego_footprint
from .jitter import JitterConfig, jitter_scene
from .plan import PAPER_CONFIGURATIONS
from .route import Route
from .scenario import EGO_KINDS, ScenarioError, ScenarioSpec, check_scenario, radar_xy
from .scene import SceneSpec, layout_name
from .meshing import build_scene
from .schema import FieldError, Schema, spec

__all__ = ["SamplerConfig", "sample_scenario", "demo_scenario", "draw_roles"]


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
    ego_turn_radius: float = spec(4.0, gt=0.0, max=50.0)
    ego_lateral_accel: float = spec(2.5, gt=0.0, max=10.0)
    ego_brake: float = spec(1.5, gt=0.0, max=20.0)
    ego_accel: float = spec(1.0, gt=0.0, max=10.0)
    ego_yield_brake: float = spec(3.0, gt=0.0, max=10.0)
    pedestrian_radius: float = spec(0.3, gt=0.0, max=1.0)
    pedestrians: int | None = spec(None, min=1, max=10)
    max_tries: int = spec(50, min=1, max=100_000)
    jitter: JitterConfig = spec(factory=JitterConfig)
    conflict: ConflictConfig | None = None

    def _check(self) -> None:
        if self.ego_speed_min_kmh > self.ego_speed_max_kmh:
            raise FieldError("ego_speed_max_kmh", f"expected at least ego_speed_min_kmh ({self.ego_speed_min_kmh}), "
                             f"got {self.ego_speed_max_kmh}")


def _truncated_normal(rng: np.random.Generator, mean: float, sd: float, lo: float, hi: float) -> float:
    """A normal draw conditioned on ``[lo, hi]`` (by rejection; the bounds hold a fair share)."""
    if sd == 0 or lo == hi:
        return float(np.clip(mean, lo, hi))
    for _ in range(10_000):
        x = rng.normal(mean, sd)
        if lo <= x <= hi:
            return float(x)
    raise ValueError(f"cannot draw a speed in [{lo}, {hi}] km/h from N({mean}, {sd}^2)")


@dataclass
class _Ego:
    """The ego of one attempt: its spec, route, where it starts (rear axle, m from the junction
    centre along the approach) and when its radar reaches the junction (s; None when static)."""

    spec: EgoSpec
    route: Route
    start: float
    reach: float | None
    cruise: float


def _ego(fs: FreeSpace, kind: str, cfg: SamplerConfig, rng: np.random.Generator) -> _Ego:
    """A static ego waiting before the junction, or one driving in along the approach lane and
    out by an open arm: straight on where the road continues (or turning right), else turning left or
    right; it starts at its cruise speed where cruising brings its radar to the junction after
    ``ego_reach_fraction`` of the duration, and brakes for the turn (lateral acceleration limit)."""
    base = EgoSpec(waypoints=((0.0, 0.0), (1.0, 0.0)))
    front, car_w = base.radar_mount[0], base.width
    mouth = fs.mouth(0)
    cruise = 0.0
    if kind == "dynamic":
        cruise = _truncated_normal(rng, cfg.ego_speed_mean_kmh, cfg.ego_speed_sd_kmh, cfg.ego_speed_min_kmh, cfg.ego_speed_max_kmh) / 3.6
    lateral = float(rng.uniform(-0.3, 0.3))
    if cruise == 0.0:
        d = mouth + float(rng.uniform(*cfg.ego_static_distance))
        for lane in fs.lanes(0, True, car_w):
            heading = (lane.end - lane.start) / np.linalg.norm(lane.end - lane.start)
            p = lane.end - d * heading + lateral * np.array([-heading[1], heading[0]])
            pose = np.array([[*p, math.atan2(heading[1], heading[0])]])
            if fs.on_road(ego_footprint(pose, base.length, car_w, front))[0]:
                break
        else:
            raise Unplaceable(f"no lane position {d:.1f} m before the junction is clear for the parked ego")
        spec_ = dataclasses.replace(base, waypoints=(tuple(p), tuple(p + heading)), speed_knots=((0.0, 0.0),))
        return _Ego(spec_, Route.from_waypoints(np.asarray(spec_.waypoints)), d, None, 0.0)
    exits = fs.exits(0, base.length, car_w)
    if not exits:
        raise Unplaceable("no open arm to drive out of the junction by")
    straight = [k for k in exits if abs(fs.turn_angle(0, k)) < math.radians(30)]
    rights = [k for k in exits if fs.turn_angle(0, k) <= -math.radians(30)]
    if straight and (rng.random() < 0.6 or not rights):
        exit_arm = straight[0]
    else:
        turns = rights if straight else [k for k in exits if k not in straight]
        exit_arm = turns[int(rng.integers(len(turns)))]
    reach_goal = float(rng.uniform(*cfg.ego_reach_fraction)) * cfg.duration
    start = mouth + front + cruise * reach_goal
    far = max(start, mouth + front + 1.0)
    # the approach lane that passes the parked cars on the way in
    entry = next((lane for lane in fs.lanes(0, True, car_w, end=far) if fs.lane_clear(lane, car_w) >= far - mouth), None)
    if entry is None:
        raise Unplaceable("parked cars block every lane of the approach road")
    side = lateral * np.array([-(entry.end - entry.start)[1], (entry.end - entry.start)[0]]) / np.linalg.norm(entry.end - entry.start)
    points, radius, route = fs.turn_route(entry.start + side, entry, exit_arm, base, max(fs.arms[exit_arm].length,
                                  cruise * cfg.duration + 10.0), cfg.ego_turn_radius)
    limit = partial(speed_limit, route, cruise=cruise, turn_limit=cfg.ego_turn_speed_kmh / 3.6,
                    lateral_accel=cfg.ego_lateral_accel, brake=cfg.ego_brake, accel=cfg.ego_accel)
    knots = drive(route, limit, cfg.duration, cruise, cfg.ego_accel, cfg.ego_yield_brake, np.zeros((0, 1, 2)),
                  front, car_w / 2 + cfg.pedestrian_radius)
    reach = reach_time(knots, start - mouth - front, 3 * cfg.duration)
    spec_ = dataclasses.replace(base, waypoints=tuple(tuple(float(v) for v in p) for p in points), speed_knots=knots,
                                corner_radius=radius)
    return _Ego(spec_, route, start, reach, cruise)


def _side_arm(fs: FreeSpace, left: bool) -> int:
    """The side branch most nearly square to the approach on the left (else the right) side."""
    sides = [(k, fs.turn_angle(0, k)) for k in range(1, len(fs.arms))]
    want = [(k, a) for k, a in sides if (a > math.radians(30)) == left and abs(a) > math.radians(30)]
    pool = want or [(k, a) for k, a in sides if abs(a) > math.radians(30)]
    if not pool:
        raise Unplaceable("no side branch for a hidden pedestrian to come from")
    return min(pool, key=lambda ka: abs(abs(ka[1]) - math.pi / 2))[0]


def _opposite(fs: FreeSpace, k: int) -> int | None:
    u = np.asarray(fs.arms[k].direction)
    for j, arm in enumerate(fs.arms):
        if j != k and float(u @ np.asarray(arm.direction)) < -math.cos(math.radians(20)):
            return j
    return None


def _pedestrian(kind: str, fs: FreeSpace, ego: _Ego, emerge_window: tuple[float, float], cfg: SamplerConfig,
                rng: np.random.Generator) -> PedestrianSpec:
    """One pedestrian of the given role; hidden ones start hidden from the radar by the walls and
    reach the junction within ``emerge_window`` (s)."""
    speed = float(rng.uniform(*cfg.pedestrian_speed))
    phase = float(rng.uniform(0, 2 * math.pi))
    height = float(np.clip(rng.normal(1.72, 0.08), 1.5, 1.95))
    rcs = float(rng.normal(*cfg.pedestrian_rcs_dbsm))
    w0 = fs.arms[0].width
    start_time = 0.0
    # walking towards the ego, pedestrians keep to the ego's left half of its road: they pass the car
    inner = max(0.0, ego.spec.width / 2 + cfg.pedestrian_radius + 0.2 - fs.lane_offset(0, ego.spec.width))
    half = w0 / 2 - 0.5
    if inner > half:
        raise Unplaceable("the ego road is too narrow for a pedestrian to pass the car")
    if kind in ("nlos_left", "nlos_right"):
        k = _side_arm(fs, kind == "nlos_left")
        arm = fs.arms[k]
        lateral = float(rng.uniform(-1, 1)) * max(0.0, arm.width / 2 - 0.8)
        mouth = fs.mouth(k)
        # how deep into the branch the walk is clear of solids (a far wall at an angle cuts it short)
        deepest = mouth + fs.clear_length(fs.along(k, mouth, lateral), fs.along(k, arm.length - 1.0, lateral),
                                          cfg.pedestrian_radius + 0.05)
        # the nearest start the walls hide from the radar, and the earliest emergence it allows
        candidates = mouth + np.arange(0.25, deepest - mouth, 0.25)
        if not len(candidates):
            raise Unplaceable(f"a solid closes the branch a {kind} pedestrian would come from")
        hidden = fs.nlos(radar_xy(ego.spec, np.array(0.0)), np.stack([fs.along(k, d, lateral) for d in candidates]))
        if not hidden.any():
            raise Unplaceable(f"no start in the branch hides a {kind} pedestrian from the radar")
        first_hidden = float(candidates[np.argmax(hidden)]) + 0.3
        # stepping out later than drawn where the walls hide only deeper starts
        emerge = max(float(rng.uniform(*emerge_window)), (first_hidden - mouth) / speed)
        distance = mouth + speed * emerge
        if distance > deepest:
            # further than the branch: wait at its end so that the pedestrian still steps out on time
            start_time = (distance - deepest) / speed
            distance = deepest
        start = fs.along(k, distance, lateral)
        if not fs.nlos(radar_xy(ego.spec, np.array(0.0)), start[None])[0]:
            raise Unplaceable(f"a hidden pedestrian ({kind}) would start in the radar's line of sight")
        opposite = _opposite(fs, k)
        if opposite is not None and rng.random() < cfg.crossing_share:  # cross into the opposite branch
            far_end = fs.along(k, -(fs.arms[opposite].length - 1.0), lateral)
            route = (start, fs.walk_end(start, far_end, cfg.pedestrian_radius + 0.05))
        else:  # turn into the ego road, towards the ego
            u0 = np.asarray(fs.arms[0].direction)
            n0 = np.array([-u0[1], u0[0]])
            uk = np.asarray(arm.direction)
            lane = -float(rng.uniform(inner, half))
            # where the pedestrian's line crosses that lateral position of the ego road
            base = fs.along(k, 0.0, lateral)
            s = (lane - float((base - np.asarray(fs.arms[0].origin)) @ n0)) / float(uk @ n0)
            corner = base + s * uk
            end = fs.along(0, min(fs.arms[0].length - 1.0, ego.start + 10.0), lane)
            route = (start, corner, end)
        return PedestrianSpec(waypoints=tuple(tuple(float(v) for v in p) for p in route), speed=speed, start_time=start_time,
                              gait_phase=phase, height=height, rcs_dbsm=rcs)
    mouth = fs.mouth(0)
    ahead = ego.start - ego.spec.radar_mount[0]  # the ego's nose, m from the centre
    near = max(mouth + 1.0, ahead - float(rng.uniform(6.0, 9.0)))
    far = max(mouth + 0.5, near - float(rng.uniform(4.0, 8.0)))
    near = max(near, far + 1.0)
    if kind == "los_approach":
        lateral = -float(rng.uniform(inner, half))
        route = (fs.along(0, far, lateral), fs.along(0, min(fs.arms[0].length - 1.0, ego.start + 15.0), lateral))
    else:
        lateral = float(rng.uniform(-half, half))
        k = _side_arm(fs, lateral > 0)
        corner = fs.along(0, 0.0, lateral)
        branch_end = fs.along(k, fs.arms[k].length - 1.0, 0.0)
        route = (fs.along(0, near, lateral), corner, fs.walk_end(corner, branch_end, cfg.pedestrian_radius + 0.05))
    return PedestrianSpec(waypoints=tuple(tuple(float(v) for v in p) for p in route), speed=speed, gait_phase=phase,
                          height=height, rcs_dbsm=rcs)


def _pedestrians(kinds: list[str], fs: FreeSpace, ego: _Ego, emerge: tuple[float, float], cfg: SamplerConfig,
                 rng: np.random.Generator, tries: int = 10) -> tuple[PedestrianSpec, ...]:
    """The pedestrians of ``kinds``, each drawn again (up to ``tries`` times) while it would walk
    into one placed before it."""
    times = np.arange(0.0, cfg.duration + 0.05, 0.1)
    placed: list[PedestrianSpec] = []
    tracks: list[np.ndarray] = []
    for kind in kinds:
        for _ in range(tries):
            p = _pedestrian(kind, fs, ego, emerge, cfg, rng)
            track = Pedestrian(p).trajectory.state(times)[0]
            if all(np.linalg.norm(track - other, axis=1).min() >= 2 * cfg.pedestrian_radius + 0.1 for other in tracks):
                break
        else:
            raise Unplaceable(f"a {kind} pedestrian keeps walking into another")
        placed.append(p)
        tracks.append(track)
    return tuple(placed)


def _rows(scenes: dict[str, SceneSpec]) -> list[tuple[str, tuple[int, int, int, int], int]]:
    """Configuration rows of supp. Table 2 for the available scenes: a testbed layout (``B1``,
    ``B2``) takes its own rows, any other scene every row."""
    rows = []
    for name, scene in scenes.items():
        own = [r for r in PAPER_CONFIGURATIONS if r[0] == layout_name(scene)]
        rows += [(name, r[1:5], r[5]) for r in (own or PAPER_CONFIGURATIONS)]
    return rows


def _place(spec_: SceneSpec, kinds: list[str], ego_kind: str, cfg: SamplerConfig, rng: np.random.Generator) -> ScenarioSpec:
    """One attempt: the ego, then the pedestrians timed to it, then the ego's yielding to them."""
    fs = FreeSpace(build_scene(spec_))
    if not fs.arms:
        raise Unplaceable("the scene has no roads (a [layout] or [junction]) to place the ego on")
    ego = _ego(fs, ego_kind, cfg, rng)
    if ego.reach is None:
        emerge = cfg.emerge_time
    else:
        # hidden pedestrians step out shortly before the ego reaches the junction: the hazard
        b0, b1 = cfg.emerge_before_reach
        last = cfg.duration - 1.0
        emerge = (min(max(0.3, ego.reach - b1), last - 0.3), min(max(0.6, ego.reach - b0), last))
    peds = _pedestrians(kinds, fs, ego, emerge, cfg, rng)
    ego_spec = ego.spec
    if ego.reach is not None and peds:
        seen = obstacle_times(cfg.duration)
        tracks = np.stack([Pedestrian(p).trajectory.state(seen)[0] for p in peds])
        limit = partial(speed_limit, ego.route, cruise=ego.cruise, turn_limit=cfg.ego_turn_speed_kmh / 3.6,
                        lateral_accel=cfg.ego_lateral_accel, brake=cfg.ego_brake, accel=cfg.ego_accel)
        knots = drive(ego.route, limit, cfg.duration, ego.cruise, cfg.ego_accel, cfg.ego_yield_brake, tracks,
                      ego.spec.radar_mount[0], ego.spec.width / 2 + cfg.pedestrian_radius + 0.3)
        ego_spec = dataclasses.replace(ego.spec, speed_knots=knots)
    scenario = ScenarioSpec(scene=spec_, ego=ego_spec, pedestrians=peds, kinds=tuple(kinds), duration=cfg.duration)
    problem = check_scenario(scenario, fs, cfg.pedestrian_radius)
    if problem is not None:
        raise Unplaceable(problem)
    return scenario


_ROLES = ("los_approach", "los_leave", "nlos_left", "nlos_right")


def draw_roles(scenes: dict[str, SceneSpec], rng: np.random.Generator, layout: str | None = None,
               count: int | None = None) -> tuple[str, list[str]]:
    """A scene name and its pedestrians' roles: a configuration row of supp. Table 2, drawn in
    proportion to its count among the rows of the available scenes (only ``layout``'s, if given;
    a testbed takes its own rows, any other scene every row). With ``count``, that many roles
    are drawn one by one in the proportions the rows of the drawn scene hold them."""
    rows = _rows({layout: scenes[layout]} if layout is not None else scenes)
    if not rows:
        raise ValueError("no scenes to sample from")
    weights = np.array([r[2] for r in rows], dtype=float)
    name, roles, _ = rows[rng.choice(len(rows), p=weights / weights.sum())]
    if count is not None:
        share = np.sum([np.asarray(r[1]) * r[2] for r in rows if r[0] == name], axis=0).astype(float)
        roles = np.bincount(rng.choice(len(_ROLES), size=count, p=share / share.sum()), minlength=len(_ROLES))
    return name, [role for role, n in zip(_ROLES, roles) for _ in range(int(n))]


def sample_scenario(
    scenes: dict[str, SceneSpec], ego: str, cfg: SamplerConfig, rng: np.random.Generator, layout: str | None = None,
    rejected: Callable[[str], None] | None = None,
) -> ScenarioSpec:
    """Draw one physically valid scenario.

    Each attempt draws the scene and roles (:func:`draw_roles`), jitters the scene, places the
    ego (:func:`_ego`) and the pedestrians timed to it, lets the ego yield to them
    (:func:`sim.driver.drive`) and checks the whole duration (:func:`check_scenario`).

    Args:
        scenes: the scenes by name (the testbeds are ``"B1"``/``"B2"``).
        ego: one of :data:`EGO_KINDS`.
        rejected: told why each attempt that failed failed (for the sampler's statistics).
    Raises:
        ScenarioError: after ``cfg.max_tries`` attempts that each broke a constraint (naming the
            scene and the last constraint that failed).
    """
    if ego not in EGO_KINDS:
        raise ValueError(f"ego must be one of {EGO_KINDS}, got {ego!r}")
    if layout is not None and layout not in scenes:
        raise ValueError(f"the plan asks for layout {layout!r}, but the scenes are {sorted(scenes)}")
    last, name = "", ""
    for _ in range(cfg.max_tries):
        name, kinds = draw_roles(scenes, rng, layout, cfg.pedestrians)
        try:
            return _place(jitter_scene(scenes[name], cfg.jitter, rng), kinds, ego, cfg, rng)
        except Unplaceable as exc:
            last = str(exc)
        except FieldError as exc:  # the jitter made the geometry impossible (a road too narrow, say)
            last = f"the jittered scene is impossible: {exc}"
        if rejected is not None:
            rejected(last)
    raise ScenarioError(f"scene {name!r}: no valid ego-{ego} scenario in {cfg.max_tries} tries; the last one failed: {last}")


def demo_scenario(scene: SceneSpec, rng: np.random.Generator, ego_speed_kmh: float = 0.0) -> ScenarioSpec:
    """One hidden pedestrian coming from each side and one in line of sight; the ego waits (or
    drives at ``ego_speed_kmh``) on the approach road. Placed like :func:`sample_scenario`."""
    v = float(ego_speed_kmh)
    cfg = SamplerConfig(ego_speed_mean_kmh=v, ego_speed_sd_kmh=0.0, ego_speed_min_kmh=v, ego_speed_max_kmh=max(v, 0.1))
    last = ""
    for _ in range(cfg.max_tries):
        try:
            return _place(scene, ["nlos_left", "nlos_right", "los_leave"], "dynamic" if v > 0 else "static", cfg, rng)
        except Unplaceable as exc:
            last = str(exc)
    raise ScenarioError(f"scene {scene.name!r}: no valid demo scenario in {cfg.max_tries} tries; the last one failed: {last}")
