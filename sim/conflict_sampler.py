"""Placing conflict scenarios (:mod:`sim.conflict`) on a junction: the ego's course, the conflict
pedestrian timed to it as the protocol does, the parked cars and background pedestrians, and the
whole-duration check. :func:`sample_conflict` draws one; scenario ``i`` of seed ``s`` depends on
``(s, i)`` only. World frame, metres, seconds.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from .actors import EgoSpec, PedestrianSpec
from .conflict import PROTOCOL, TURN_SPEED_RANGE, Conflict, ConflictConfig, bumper_crossing, contact_time, walk_time
from .freespace import FreeSpace, Unplaceable
from .geometry import left_normal
from .jitter import jitter_scene
from .layout import ParkedCar
from .route import Route
from .scenario import ScenarioError, ScenarioSpec, check_scenario, radar_xy
from .scene import SceneSpec
from .meshing import build_scene
from .schema import FieldError

if TYPE_CHECKING:
    from .sampler import SamplerConfig

__all__ = ["sample_conflict"]


class _Unsuitable(Exception):
    """The scene cannot hold this kind at all (no through road, no side street): draw another."""


def _through_pairs(fs: FreeSpace) -> list[tuple[int, int]]:
    """(entry, exit) arms the ego drives straight through by (a turn of less than 25 deg)."""
    return [(i, j) for i in range(len(fs.arms)) for j in range(len(fs.arms))
            if i != j and abs(fs.turn_angle(i, j)) < math.radians(25)]


def _side_arms(fs: FreeSpace, entry: int, exit_: int) -> list[tuple[int, str]]:
    """The other arms of a straight route and the ego's side they lie on (``near``: right)."""
    out = []
    for k in range(len(fs.arms)):
        if k in (entry, exit_):
            continue
        a = fs.turn_angle(entry, k)
        if abs(a) > math.radians(30):
            out.append((k, "far" if a > 0 else "near"))
    return out


@dataclass
class _Course:
    """The ego's route (rear-axle reference, from far back, its waypoints and corner radius) and
    the conflict pedestrian's line: it walks along ``direction`` through ``point``, straight or,
    with a ``corner``, first along ``sidewalk`` (unit) to that corner (the turning case);
    ``parked``: cars the kind adds to the scene."""

    route: Route
    waypoints: list[np.ndarray]
    corner_radius: float
    point: np.ndarray
    direction: np.ndarray
    parked: tuple[ParkedCar, ...] = ()
    corner: np.ndarray | None = None
    sidewalk: np.ndarray | None = None

    def lead(self, q: np.ndarray, length: float) -> list[np.ndarray]:
        """The pedestrian's waypoints before the impact point ``q``, ``length`` m of path from it."""
        if self.corner is None:
            return [q - length * self.direction]
        # on the crossing's straight part, past the rounding of the corner (0.8 m radius, 90 deg)
        if float((q - self.corner) @ self.direction) < 1.0:
            raise Unplaceable("the impact point lies behind the pedestrian's crossing start")
        along = length - float(np.linalg.norm(q - self.corner))
        if along < 0.5:
            raise Unplaceable("the crossing is longer than the pedestrian's path")
        return [self.corner + along * self.sidewalk, self.corner]


def _straight_course(fs: FreeSpace, kind: str, ego: EgoSpec, far: float, rng: np.random.Generator) -> _Course:
    """A straight drive through the junction with a pedestrian coming out of a side street."""

    want = {"cpna": ("near",), "cpfa": ("far",), "corner": ("near", "far")}[kind]
    options = [(i, j, k, side) for i, j in _through_pairs(fs) for k, side in _side_arms(fs, i, j) if side in want]
    if not options:
        raise _Unsuitable(f"no straight road through the junction with a side street on the {' or '.join(want)} side for {kind}")
    # the approach (arm 0) first where it is a through road, as the paper's ego drives in by it;
    # a far wall at an angle may close one end of a through road, so every option is tried
    order = rng.permutation(len(options))
    order = sorted(order, key=lambda m: options[m][0] != 0)
    for m in order:
        entry, exit_, k, _ = options[m]
        lane = fs.lanes(entry, True, ego.width, end=far)[0]
        heading = (lane.end - lane.start) / np.linalg.norm(lane.end - lane.start)
        start = lane.start + float(rng.uniform(-0.3, 0.3)) * left_normal(heading)
        try:
            points, radius, route = fs.turn_route(start, lane, exit_, ego, fs.arms[exit_].length, 4.0)
            break
        except Unplaceable:
            continue
    else:
        raise _Unsuitable(f"every straight road through the junction with a side street on the {' or '.join(want)} side "
                          "is closed (a far wall or a parked car)")
    arm = fs.arms[k]
    # in the half of the side street nearer the ego's approach: the corner building there hides it
    toward = 1.0 if float(left_normal(np.asarray(arm.direction)) @ np.asarray(fs.arms[entry].direction)) > 0 else -1.0
    lateral = toward * float(rng.uniform(0.0, 1.0)) * max(0.0, arm.width / 2 - 0.6)
    return _Course(route, points, radius, fs.along(k, fs.mouth(k), lateral), -np.asarray(arm.direction))


def _parked_course(fs: FreeSpace, spec_: SceneSpec, ego: EgoSpec, far: float, rng: np.random.Generator) -> _Course:
    """CPNCO: two parked cars on the ego's nearside on its approach, the child's path 1 m in front
    of the first; the ego drives 1 m from their side."""
    lay = spec_.junction
    if lay is None:
        raise _Unsuitable("cpnco parks its obstruction cars on a [junction] layout (a junction family); this scene has none")
    pairs = [i for i, _ in _through_pairs(fs)]
    entry = 0 if 0 in pairs or not pairs else pairs[int(rng.integers(len(pairs)))]
    arm, mouth = fs.arms[entry], fs.mouth(entry)
    small = (float(rng.uniform(4.1, 4.4)), float(rng.uniform(1.75, 1.90)))
    large = (float(rng.uniform(4.3, 4.7)), float(rng.uniform(1.75, 1.90)))
    gap = 1.0
    room = arm.length - 1.0 - (2 * gap + small[0] + large[0])
    first = mouth + ego.length + 6.0  # the path: far enough from the junction for the run to end before it
    if room < first:
        raise _Unsuitable(f"the approach is too short for cpnco's parked cars ({arm.length:.1f} m)")
    path = float(rng.uniform(first, min(room, first + 15.0)))
    cars = (ParkedCar(arm=entry, side="left", distance=path + gap + small[0] / 2, length=small[0], width=small[1]),
            ParkedCar(arm=entry, side="left", distance=path + 2 * gap + small[0] + large[0] / 2, length=large[0], width=large[1]))
    # the inbound ego's right is the arm's left; the cars' inner side, then J = 1 m to the ego's side
    inner = arm.width / 2 - lay.sidewalk_width - 0.2 - max(small[1], large[1])
    offset = inner - 1.0 - ego.width / 2
    if ego.width / 2 - offset > arm.width / 2 - 0.2:
        raise _Unsuitable(f"the approach is too narrow ({arm.width:.1f} m) for cpnco's cars and the ego 1 m beside them")
    lane = fs.lane(entry, True, ego.width, start=mouth, end=far, offset=offset)
    # the member's own cars on this road that stand in the ego's way park elsewhere
    lo, hi = offset - ego.width / 2 - 0.3, offset + ego.width / 2 + 0.3

    def clear(c: ParkedCar) -> bool:
        mid = (1.0 if c.side == "left" else -1.0) * (arm.width / 2 - lay.sidewalk_width - 0.2 - c.width / 2)
        return c.arm != entry or mid + c.width / 2 < lo or mid - c.width / 2 > hi
    route = Route.from_waypoints(np.array([lane.start, lane.end]))
    u = np.asarray(arm.direction)
    own = tuple(c for c in lay.parked if clear(c) and not any(_clash(c, a) for a in cars))
    return _Course(route, [lane.start, lane.end], 0.0, np.asarray(arm.origin) + path * u, -left_normal(u), parked=own + cars)


def _turning_course(fs: FreeSpace, ego: EgoSpec, speed: float, cfg: ConflictConfig, far: float,
                    rng: np.random.Generator) -> _Course:
    """CPTA: the ego turns from the approach into a branch at its set speed; the pedestrian walks
    the branch's sidewalk beside the corner building towards the junction and crosses the branch."""

    exits = [k for k in fs.exits(0, ego.length, ego.width) if abs(fs.turn_angle(0, k)) > math.radians(30)]
    if not exits:
        raise _Unsuitable("no branch to turn into from the approach")
    radius = max(4.0, speed**2 / cfg.turn_lateral_accel)
    lane = fs.lanes(0, True, ego.width, end=far)[0]
    for k in rng.permutation(exits):
        try:
            points, r, route = fs.turn_route(lane.start, lane, int(k), ego, fs.arms[k].length, radius)
            break
        except Unplaceable:
            continue
    else:
        raise _Unsuitable(f"no turn from the approach fits the car through the junction at a {radius:.1f} m radius")
    k = int(k)
    if speed > 0 and speed**2 * float(np.abs(route.turn).max(initial=0.0)) > cfg.turn_lateral_accel * 1.001:
        raise _Unsuitable(f"the junction is too tight to turn at {speed * 3.6:.0f} km/h "
                           f"(more than {cfg.turn_lateral_accel} m/s^2 of lateral acceleration)")
    arm = fs.arms[k]
    u = np.asarray(arm.direction)
    n = left_normal(u)
    # the branch's side that faces the approach: the corner building there hides the pedestrian
    toward = 1.0 if float(n @ np.asarray(fs.arms[0].direction)) > 0 else -1.0
    side = toward * (arm.width / 2 - 0.6)
    cross = fs.mouth(k) + float(rng.uniform(1.0, 4.0))
    return _Course(route, points, r, fs.along(k, cross, 0.0), -toward * n, corner=fs.along(k, cross, side), sidewalk=u)


def _background(fs: FreeSpace, duration: float, cfg: SamplerConfig, rng: np.random.Generator) -> PedestrianSpec:
    """A pedestrian walking along the sidewalk of a random arm, towards or away from the junction."""
    k = int(rng.integers(len(fs.arms)))
    arm = fs.arms[k]
    lateral = float(rng.choice([-1.0, 1.0])) * (arm.width / 2 - max(arm.sidewalk / 2, 0.4))
    speed = float(rng.uniform(*cfg.pedestrian_speed))
    lo, hi = fs.mouth(k) + 1.0, arm.length - 1.0
    if hi - lo < 2.0:
        raise Unplaceable("an arm too short for a background pedestrian")
    a = float(rng.uniform(lo, hi))
    b = float(np.clip(a + rng.choice([-1.0, 1.0]) * speed * duration, lo, hi))
    start = fs.along(k, a, lateral)
    end = fs.walk_end(start, fs.along(k, b, lateral), cfg.pedestrian_radius + 0.05)
    if fs.in_solid(start[None], cfg.pedestrian_radius + 0.05)[0] or np.linalg.norm(end - start) < 1.0:
        raise Unplaceable("a background pedestrian has no sidewalk to walk")
    return PedestrianSpec(waypoints=(tuple(map(float, start)), tuple(map(float, end))), speed=speed,
                          gait_phase=float(rng.uniform(0, 2 * math.pi)), height=float(np.clip(rng.normal(1.72, 0.08), 1.5, 1.95)),
                          rcs_dbsm=float(rng.normal(*cfg.pedestrian_rcs_dbsm)))


@dataclass(frozen=True)
class _Impact:
    """Where the conflict pedestrian meets the ego's bumper: route arc length ``s`` (rear axle,
    m), the world point ``point``, the side ``sigma`` (+1: the pedestrian comes from the ego's
    left), the offset ``h`` from the bumper's centre (m) and the walk's ``across`` the route
    (|sin| of the crossing angle)."""

    s: float
    point: np.ndarray
    sigma: float
    h: float
    across: float


def _impact(course: _Course, ego: EgoSpec, fraction: float) -> _Impact:
    """The impact point at ``fraction`` of the bumper's width, counted from the pedestrian's
    entry side (the protocol's impact position)."""
    front = ego.radar_mount[0]
    h = ego.width * (fraction - 0.5)  # past the centre line, along the walk
    s0 = bumper_crossing(course.route, front, 0.0, course.point, course.direction)
    if s0 is None:
        raise Unplaceable("the pedestrian's path does not cross the ego's route")
    _, hd, _ = course.route.evaluate(np.array(s0))
    heading = np.array([math.cos(float(hd)), math.sin(float(hd))])
    # the bumper point the pedestrian meets: on its entry side, so left of the centre line when
    # it walks to the ego's left
    sigma = 1.0 if float(course.direction @ left_normal(heading)) > 0 else -1.0
    s_c = bumper_crossing(course.route, front, sigma * h, course.point, course.direction)
    if s_c is None:
        raise Unplaceable("the impact point is off the ego's route")
    pos, hd, _ = course.route.evaluate(np.array(s_c))
    heading = np.array([math.cos(float(hd)), math.sin(float(hd))])
    across = abs(float(course.direction @ left_normal(heading)))
    if across < 0.3:
        raise Unplaceable("the pedestrian's path runs nearly along the ego's route")
    return _Impact(s_c, pos + front * heading + sigma * h * left_normal(heading), sigma, h, across)


def _walker(fs: FreeSpace, course: _Course, impact: _Impact, turning: bool, ttc: float, cfg: SamplerConfig,
            rng: np.random.Generator) -> tuple[PedestrianSpec, float]:
    """The conflict pedestrian, timed to reach the impact point at ``max(ttc, its walk time)``,
    and that time (s)."""
    cc: ConflictConfig = cfg.conflict
    proto = PROTOCOL[cc.kind]
    q, h = impact.point, impact.h
    offset = proto.start_offset if proto.start_offset is not None else float(rng.uniform(*cc.corner_start))
    walk_len = offset if proto.side == "turn" else (offset + h) / impact.across
    if turning and cc.kind == "corner":
        walk_len = offset + h + float(rng.uniform(0.0, 5.0))  # along the sidewalk, then across
    if walk_len <= 0.5:
        raise Unplaceable("the pedestrian would start at its impact point")
    lead = course.lead(q, walk_len)
    end = fs.walk_end(q, q + 40.0 * course.direction, cfg.pedestrian_radius + 0.05)
    waypoints = [*lead, q + 0.5 * course.direction] if np.linalg.norm(end - q) < 0.5 else [*lead, end]
    speed = (proto.speed_kmh / 3.6) if proto.speed_kmh is not None else float(rng.uniform(*cfg.pedestrian_speed))
    child = proto.child
    height = float(rng.uniform(1.10, 1.30)) if child else float(np.clip(rng.normal(1.72, 0.08), 1.5, 1.95))
    # a body's RCS scales with its silhouette, height squared
    rcs = float(rng.normal(*cfg.pedestrian_rcs_dbsm)) + 20 * math.log10(height / 1.72) * child
    route = Route.from_waypoints(np.asarray(waypoints), 0.8)
    s_q = route.total_length - float(np.linalg.norm(np.asarray(waypoints[-1]) - q))
    if s_q < 0.5:
        raise Unplaceable("the pedestrian's rounded path misses its impact point")
    t_walk = walk_time(s_q, speed, proto.accel_distance)
    t_c = max(ttc, t_walk)
    ped = PedestrianSpec(waypoints=tuple(tuple(float(c) for c in p) for p in waypoints), speed=speed, start_time=t_c - t_walk,
                         gait_phase=float(rng.uniform(0, 2 * math.pi)), height=height, rcs_dbsm=rcs,
                         accel_distance=proto.accel_distance)
    return ped, t_c


def _driving(ego: EgoSpec, course: _Course, impact: _Impact, ped: PedestrianSpec, t_c: float, v: float,
             cfg: SamplerConfig) -> tuple[EgoSpec, float, float]:
    """The ego driving at ``v`` (m/s) to reach the impact at ``t_c``; with the time the bodies
    touch and the scenario's duration, which ends just before (s)."""
    start_s = impact.s - v * t_c
    if start_s < 0:
        raise Unplaceable("the ego's route is too short for its start")
    first = _first_waypoint(course, start_s)
    ego = dataclasses.replace(ego, waypoints=tuple(tuple(float(c) for c in p) for p in [first, *course.waypoints[1:]]),
                              speed_knots=((0.0, v),), corner_radius=course.corner_radius)
    front = ego.radar_mount[0]
    shift = bumper_crossing(Route.from_waypoints(np.asarray(ego.waypoints), ego.corner_radius), front, impact.sigma * impact.h,
                            course.point, course.direction)
    if shift is None or abs(shift - v * t_c) > 0.05:
        raise Unplaceable("the ego's shortened route moved the impact")
    contact = contact_time(ego, ped, cfg.pedestrian_radius, t_c + 1.0)
    if contact is None or contact < 1.0:
        raise Unplaceable("the bodies would not meet, or meet at once")
    return ego, contact, contact - 1e-3


def _standing(ego: EgoSpec, course: _Course, impact: _Impact, cc: ConflictConfig, rng: np.random.Generator) -> EgoSpec:
    """The ego standing on its course, ``standing_distance`` before the impact and before the turn."""
    arcs = np.flatnonzero(course.route.turn)
    stand = impact.s - float(rng.uniform(*cc.standing_distance))
    if len(arcs):
        stand = min(stand, float(course.route.start_s[arcs[0]]) - 1.0)
    if stand < 0:
        raise Unplaceable("no room for the standing ego before the pedestrian's path")
    p, hd, _ = course.route.evaluate(np.array(stand))
    hv = np.array([math.cos(float(hd)), math.sin(float(hd))])
    return dataclasses.replace(ego, waypoints=(tuple(map(float, p)), tuple(map(float, p + hv))), speed_knots=((0.0, 0.0),))


def _place(spec_: SceneSpec, speed_kmh: float, cfg: SamplerConfig, rng: np.random.Generator) -> ScenarioSpec:
    """One attempt at a conflict scenario on one (jittered) scene."""
    cc: ConflictConfig = cfg.conflict
    proto = PROTOCOL[cc.kind]
    fs = FreeSpace(build_scene(spec_))
    if not fs.arms:
        raise _Unsuitable("the scene has no roads (a [layout] or [junction]) to place the ego on")
    turning = proto.side == "turn" or (cc.kind == "corner" and not _through_pairs(fs))
    if not turning and not _through_pairs(fs) and cc.kind != "cpnco":
        raise _Unsuitable(f"the layout ends the ego's road; its conflict is the turning case (cpta), not {cc.kind}")
    ego = EgoSpec(waypoints=((0.0, 0.0), (1.0, 0.0)))
    v = speed_kmh / 3.6
    ttc = float(rng.uniform(*cc.ttc_start))
    # the ego starts far enough back for the longest time to collision a walk may need
    far = 60.0 + max(v, 2.0) * (cc.ttc_start[1] + 12.0)
    if cc.kind == "cpnco":
        course = _parked_course(fs, spec_, ego, far, rng)
        spec_ = dataclasses.replace(spec_, junction=dataclasses.replace(spec_.junction, parked=course.parked))
        fs = FreeSpace(build_scene(spec_))
    elif turning:
        course = _turning_course(fs, ego, max(v, TURN_SPEED_RANGE[0] / 3.6), cc, far, rng)
    else:
        course = _straight_course(fs, cc.kind, ego, far, rng)
    fraction = cc.fraction(rng)
    impact = _impact(course, ego, fraction)
    ped, t_c = _walker(fs, course, impact, turning, ttc, cfg, rng)
    if v > 0:
        ego, contact, duration = _driving(ego, course, impact, ped, t_c, v, cfg)
    else:
        ego, contact, duration = _standing(ego, course, impact, cc, rng), None, t_c
    # the paper's corner case starts hidden; the protocol's kinds start where the protocol says
    if cc.kind == "corner" and not fs.nlos(radar_xy(ego, np.array(0.0)), np.asarray(ped.waypoints[0])[None])[0]:
        raise Unplaceable(f"the {cc.kind} pedestrian would start in the radar's line of sight")
    peds, kinds = [ped], [cc.kind]
    for _ in range(int(rng.integers(cc.background[0], cc.background[1] + 1))):
        peds.append(_retry(lambda: _background(fs, duration, cfg, rng)))
        kinds.append("background")
    q = impact.point
    conflict = Conflict(kind=cc.kind, pedestrian=0, time=t_c, point=(float(q[0]), float(q[1])), fraction=fraction,
                        contact_time=contact, ego_speed_kmh=speed_kmh)
    scenario = ScenarioSpec(scene=spec_, ego=ego, pedestrians=tuple(peds), kinds=tuple(kinds), duration=duration, conflict=conflict)
    problem = check_scenario(scenario, fs, cfg.pedestrian_radius)
    if problem is not None:
        raise Unplaceable(problem)
    return scenario


def _retry(draw: Callable[[], PedestrianSpec], tries: int = 10) -> PedestrianSpec:
    """``draw()`` again while it fails, up to ``tries`` times (then its last failure stands)."""
    for _ in range(tries - 1):
        try:
            return draw()
        except Unplaceable:
            pass
    return draw()


def _first_waypoint(course: _Course, s: float) -> np.ndarray:
    """The route's point at arc length ``s`` (m), on its first straight piece."""
    first_len = float(np.linalg.norm(course.waypoints[1] - course.waypoints[0]))
    if s >= first_len - 1.0:
        raise Unplaceable("the ego would start past its route's first leg")
    pos, _, _ = course.route.evaluate(np.array(s))
    return pos


def _clash(a: ParkedCar, b: ParkedCar) -> bool:
    """Whether two parked cars stand closer than a metre along the same curb."""
    return a.arm == b.arm and a.side == b.side and abs(a.distance - b.distance) < (a.length + b.length) / 2 + 1.0


def sample_conflict(scenes: dict[str, SceneSpec], speed_kmh: float, cfg: SamplerConfig, rng: np.random.Generator,
                    rejected: Callable[[str], None] | None = None, window: Callable | None = None) -> ScenarioSpec:
    """Draw one physically valid conflict scenario of ``cfg.conflict``'s kind at the ego speed
    ``speed_kmh`` on one of ``scenes`` (drawn uniformly, jittered like :func:`sim.sampler.sample_scenario`).

    ``window``: with ``cfg.conflict.nlos_lead_s``, a function of a placed scenario giving the
    limit that rules its NLOS window out (a string) or its :class:`sim.window.Window`
    (:func:`sim.window.window_check`); only scenarios whose lead lies in the range are kept.
    ``rejected`` is told why each attempt failed.

    Raises:
        ScenarioError: after ``cfg.max_tries`` attempts, or at once where no scene can hold the
            kind (naming why; with ``nlos_lead_s``, which limits ruled the window out and the
            largest lead found).
    """

    cc = cfg.conflict
    if cc is None:
        raise ValueError("the sampler configuration has no [conflict] table")
    if cc.nlos_lead_s is not None and window is None:
        raise ValueError("nlos_lead_s needs the window check of the simulation (sim.window.window_check)")
    names = sorted(scenes)
    unsuitable: dict[str, str] = {}
    limits: dict[str, int] = {}
    best = float("nan")
    last = ""
    tries = 0
    for tries in range(1, cfg.max_tries + 1):
        pool = [n for n in names if n not in unsuitable]
        if not pool:
            tries -= 1
            break
        name = pool[int(rng.integers(len(pool)))]
        try:
            scenario = _place(jitter_scene(scenes[name], cfg.jitter, rng), speed_kmh, cfg, rng)
            if cc.nlos_lead_s is None:
                return scenario
            found = window(scenario)
            if isinstance(found, str):
                raise Unplaceable(f"no NLOS window can exist: {found}")
            lo, hi = cc.nlos_lead_s
            if not math.isnan(found.lead):
                best = found.lead if math.isnan(best) else max(best, found.lead)
            if lo <= found.lead <= hi:
                return scenario
            raise Unplaceable("the pedestrian is never NLOS-observed while hidden" if math.isnan(found.lead)
                               else f"an NLOS lead of {found.lead:.1f} s, outside [{lo:g}, {hi:g}] s")
        except _Unsuitable as exc:
            unsuitable[name] = last = str(exc)
        except Unplaceable as exc:
            last = str(exc)
        except FieldError as exc:
            last = f"the jittered scene is impossible: {exc}"
        if last.startswith("no NLOS window can exist: "):
            key = last.removeprefix("no NLOS window can exist: ")
            limits[key] = limits.get(key, 0) + 1
        if rejected is not None:
            rejected(last)
    where = ", ".join(names)
    why = f"the last one failed: {last}"
    if cc.nlos_lead_s is not None:
        ruled = ", ".join(f"{k} {n}" for k, n in sorted(limits.items(), key=lambda kv: -kv[1])) or "none"
        why += (f"; the NLOS window was ruled out by {ruled} (of {tries} tries); the largest lead found: "
                + ("none observed" if math.isnan(best) else f"{best:.1f} s"))
    if unsuitable and len(unsuitable) == len(names):
        why += " (every scene was ruled out for this kind)"
    raise ScenarioError(f"scenes {where}: no valid {cc.kind} scenario at {speed_kmh:g} km/h "
                        f"{'with an NLOS lead in [%g, %g] s ' % cc.nlos_lead_s if cc.nlos_lead_s else ''}"
                        f"in {tries} tries; {why}")
