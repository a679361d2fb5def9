"""Conflict scenarios: a pedestrian on a collision course with an ego that holds its speed.

After the Euro NCAP AEB VRU test protocol (2023, v4.5.1), placed on our junctions:

* ``cpnco``: a child (5 km/h, from 4 m, impact 50 %) runs out 1 m in front of the first of two
  parked cars that stand 1 m from the ego's nearside, 1 m apart;
* ``cpna``: an adult (5 km/h, from 4 m, impact 25 % or 75 %) comes from behind the building
  corner of a side street on the nearside;
* ``cpfa``: an adult (8 km/h, from 6 m, acceleration over 1.5 m, impact 50 %) comes from a side
  street on the farside;
* ``corner``: the paper's corner case: a pedestrian hidden in a side street on either side at
  the start (any speed of the sampler's range, start offset and impact fraction drawn) crosses
  the ego's road; where the layout ends the ego's road, it crosses the road the ego turns into;
* ``cpta``: the turning case, where the layout ends the ego's road (B1, L- and most
  Y-junctions): the ego turns at 10-20 km/h and an adult (5 km/h, 9.5 m along its path) crosses
  the road it turns into, coming from behind the corner building.

Crossing kinds drive straight through the junction (along the through road of a T with the
pedestrian coming out of the stem, straight on at a cross or at B2, whose far road continues);
a far wall at an angle that closes a through road rules that road out. Timing as the protocol does it:
without braking, the pedestrian reaches the lateral offset ``H = W (p - 0.5)`` past the ego's
centre line when the ego's front bumper reaches its path (``W`` the ego's width, ``p`` the impact
fraction, counted from the side the pedestrian comes from); the ego starts at a time to collision
of at least 4 s. An open-loop scenario ends just before the bodies would touch; a standing ego
(0 km/h) waits with its nose a few metres short of the pedestrian's path and the scenario ends
when the pedestrian reaches its impact offset. The conflict is recorded in
:attr:`sim.scenario.ScenarioSpec.conflict`, so a closed loop can run the same scenario on.

World frame, metres, seconds; speeds in km/h at the configuration boundary.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from .actors import Ego, EgoSpec, Pedestrian, PedestrianSpec
from .layout import ParkedCar
from .route import Route
from .schema import FieldError, Schema, spec

if TYPE_CHECKING:
    from .freespace import FreeSpace
    from .scenario import SamplerConfig, ScenarioSpec
    from .scene import SceneSpec

__all__ = ["CONFLICT_KINDS", "CROSSING_KINDS", "SPEED_RANGE", "TURN_SPEED_RANGE", "DEFAULT_SPEED_KMH", "ConflictConfig",
           "Conflict", "Protocol", "PROTOCOL", "sample_conflict", "bumper_crossing", "walk_time", "contact_time"]

#: Conflict kinds (see the module docstring).
CONFLICT_KINDS = ("cpnco", "cpna", "cpfa", "corner", "cpta")
#: Kinds where the ego drives straight through the junction.
CROSSING_KINDS = ("cpna", "cpfa", "corner")
#: Speeds (km/h) the protocol tests: the crossing cases and the turning case.
SPEED_RANGE = (10.0, 60.0)
TURN_SPEED_RANGE = (10.0, 20.0)
#: A kind's speed (km/h) where none is given.
DEFAULT_SPEED_KMH = {"cpta": 15.0}


@dataclass(frozen=True)
class Protocol:
    """What the protocol fixes for one kind: where the pedestrian comes from (``near``/``far``
    side, ``any``, or ``turn``: across the road the ego turns into), its speed (km/h; None: the
    sampler's range), start offset E from the ego's centre line (m; for ``cpta`` the length of
    its path to the collision point; None: drawn), acceleration distance G (m), the impact
    fractions it is tested at (None: drawn) and whether it is a child."""

    side: str
    speed_kmh: float | None
    start_offset: float | None
    accel_distance: float
    fractions: tuple[float, ...] | None
    child: bool = False


PROTOCOL = {
    "cpnco": Protocol("near", 5.0, 4.0, 1.0, (0.5,), child=True),
    "cpna": Protocol("near", 5.0, 4.0, 1.0, (0.25, 0.75)),
    "cpfa": Protocol("far", 8.0, 6.0, 1.5, (0.5,)),
    "corner": Protocol("any", None, None, 1.0, None),
    "cpta": Protocol("turn", 5.0, 9.5, 1.0, (0.5,)),
}


@dataclass(frozen=True)
class ConflictConfig(Schema):
    """How conflict scenarios are drawn.

    ``ego_speed_kmh``: the set speed (0: a standing ego; else 10-60 km/h, the turning case
    10-20); ``impact_fraction``: ``[low, high]`` to draw from instead of the kind's own (the
    corner case draws from it, by default ``[0.1, 0.9]``); ``ttc_start``: the time to collision
    (s) the ego starts at (longer where the pedestrian's walk needs it); ``standing_distance``:
    a standing ego's nose to the pedestrian's path (m); ``corner_start``: the corner case's start
    offset from the ego's centre line (m); ``background``: how many other pedestrians walk the
    sidewalks; ``turn_lateral_accel``: the most lateral acceleration (m/s^2) the turning case
    takes at its constant speed (the turn radius follows); ``nlos_lead_s``: ``[low, high]`` keeps
    only scenarios whose conflict pedestrian is NLOS-observed that long (s) before it emerges
    (:mod:`sim.window`: a pre-check by geometry and link budget, then the simulated frames).
    """

    kind: str = spec("corner", choices=CONFLICT_KINDS)
    ego_speed_kmh: float = spec(30.0, min=0.0, max=SPEED_RANGE[1])
    impact_fraction: tuple[float, float] | None = spec(None, min=0.0, max=1.0)
    ttc_start: tuple[float, float] = spec((4.0, 5.0), min=4.0, max=60.0)
    standing_distance: tuple[float, float] = spec((4.0, 10.0), min=1.0, max=50.0)
    corner_start: tuple[float, float] = spec((3.0, 8.0), min=1.0, max=30.0)
    background: tuple[int, int] = spec((0, 2), min=0, max=8)
    turn_lateral_accel: float = spec(4.0, gt=0.0, max=10.0)
    nlos_lead_s: tuple[float, float] | None = spec(None, min=0.0, max=60.0)

    def _check(self) -> None:
        lo, hi = TURN_SPEED_RANGE if self.kind == "cpta" else SPEED_RANGE
        v = self.ego_speed_kmh
        if v != 0 and not lo <= v <= hi:
            raise FieldError("ego_speed_kmh", f"expected 0 (standing) or a speed in [{lo:g}, {hi:g}] km/h for {self.kind!r}, got {v!r}")
        for name in ("impact_fraction", "ttc_start", "standing_distance", "corner_start", "background", "nlos_lead_s"):
            pair = getattr(self, name)
            if pair is not None and pair[0] > pair[1]:
                raise FieldError(name, f"expected [low, high] with low <= high, got [{pair[0]}, {pair[1]}]")

    def fraction(self, rng: np.random.Generator) -> float:
        """The impact fraction of one scenario."""
        own = PROTOCOL[self.kind].fractions
        if self.impact_fraction is not None:
            return float(rng.uniform(*self.impact_fraction))
        if own is None:
            return float(rng.uniform(0.1, 0.9))
        return float(own[int(rng.integers(len(own)))])


@dataclass(frozen=True)
class Conflict(Schema):
    """The conflict of a scenario: its ``kind``, the conflict pedestrian's index, the would-be
    impact (``time`` s, ``point`` world m, at ``fraction`` of the ego's width), when the bodies
    would first touch without braking (``contact_time`` s; None for a standing ego) and the ego's
    set speed (km/h)."""

    kind: str = spec("corner", choices=CONFLICT_KINDS)
    pedestrian: int = spec(0, min=0)
    time: float = spec(0.0, min=0.0)
    point: tuple[float, float] = (0.0, 0.0)
    fraction: float = spec(0.5, min=0.0, max=1.0)
    contact_time: float | None = spec(None, min=0.0)
    ego_speed_kmh: float = spec(0.0, min=0.0, max=SPEED_RANGE[1])


class _Unplaceable(Exception):
    """One attempt broke a constraint (its message says which); the sampler tries again."""


class _Unsuitable(Exception):
    """The scene cannot hold this kind at all (no through road, no side street): draw another."""


# --- geometry and timing (pure functions) --------------------------------------------------------


def _left(u: np.ndarray) -> np.ndarray:
    return np.stack([-u[..., 1], u[..., 0]], -1)


def bumper_crossing(route: Route, front: float, lateral: float, point: np.ndarray, direction: np.ndarray,
                    step: float = 0.05) -> float | None:
    """Arc length (m, rear-axle reference) at which the point of the front bumper ``lateral`` metres
    left of the centre line (``front`` m ahead of the reference) reaches the line through ``point``
    along ``direction`` (2,), where it does so nearest ``point`` (a turning route may cross the
    line's far extension too, on the road it comes from); None if it never does."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    point = np.asarray(point, float)

    def bumper(s: np.ndarray) -> np.ndarray:
        pos, heading, _ = route.evaluate(s)
        h = np.stack([np.cos(heading), np.sin(heading)], -1)
        return pos + front * h + lateral * _left(h)

    def side(s: np.ndarray) -> np.ndarray:
        rel = bumper(s) - point
        return d[0] * rel[..., 1] - d[1] * rel[..., 0]

    s = np.append(np.arange(0.0, route.total_length, step), route.total_length)
    f = side(s)
    change = np.flatnonzero((f[:-1] == 0) | (np.sign(f[:-1]) != np.sign(f[1:])))
    best, best_gap = None, np.inf
    for c in change:
        lo, hi, flo = s[c], s[c + 1], f[c]
        for _ in range(50):  # bisection: the bracket holds one crossing
            mid = 0.5 * (lo + hi)
            fm = float(side(np.array(mid)))
            if np.sign(fm) == np.sign(flo) and fm != 0:
                lo, flo = mid, fm
            else:
                hi = mid
        at = 0.5 * (lo + hi)
        gap = float(np.linalg.norm(bumper(np.array(at)) - point))
        if gap < best_gap:
            best, best_gap = at, gap
    return best


def walk_time(distance: float, speed: float, accel_distance: float) -> float:
    """Seconds (s) a pedestrian starting from standstill needs for ``distance`` (m) when it
    accelerates uniformly to ``speed`` (m/s) over ``accel_distance`` (m), then walks."""
    if accel_distance <= 0:
        return distance / speed
    if distance <= accel_distance:
        return math.sqrt(4 * distance * accel_distance) / speed
    return 2 * accel_distance / speed + (distance - accel_distance) / speed


def contact_time(ego: EgoSpec, pedestrian: PedestrianSpec, radius: float, horizon: float, step: float = 0.005) -> float | None:
    """The first time (s, to ``step``) within ``horizon`` that the pedestrian's disc of ``radius``
    touches the ego's body, or None."""
    from .freespace import ego_footprint, touches

    t = np.arange(0.0, horizon + step / 2, step)
    t = t[t <= horizon]
    foot = ego_footprint(Ego(ego).pose(t), ego.length, ego.width, ego.radar_mount[0])
    hit = touches(foot, Pedestrian(pedestrian).trajectory.state(t)[0], radius)
    return float(t[np.argmax(hit)]) if hit.any() else None


# --- placement -------------------------------------------------------------------------------------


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
            raise _Unplaceable("the impact point lies behind the pedestrian's crossing start")
        along = length - float(np.linalg.norm(q - self.corner))
        if along < 0.5:
            raise _Unplaceable("the crossing is longer than the pedestrian's path")
        return [self.corner + along * self.sidewalk, self.corner]


def _straight_course(fs: FreeSpace, kind: str, ego: EgoSpec, far: float, rng: np.random.Generator) -> _Course:
    """A straight drive through the junction with a pedestrian coming out of a side street."""
    from .scenario import _turn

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
        start = lane.start + float(rng.uniform(-0.3, 0.3)) * _left(heading)
        try:
            points, radius, route = _turn(fs, start, lane, exit_, ego, fs.arms[exit_].length, 4.0)
            break
        except _Unplaceable:
            continue
    else:
        raise _Unsuitable(f"every straight road through the junction with a side street on the {' or '.join(want)} side "
                          "is closed (a far wall or a parked car)")
    arm = fs.arms[k]
    # in the half of the side street nearer the ego's approach: the corner building there hides it
    toward = 1.0 if float(_left(np.asarray(arm.direction)) @ np.asarray(fs.arms[entry].direction)) > 0 else -1.0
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
    return _Course(route, [lane.start, lane.end], 0.0, np.asarray(arm.origin) + path * u, -_left(u), parked=own + cars)


def _turning_course(fs: FreeSpace, ego: EgoSpec, speed: float, cfg: ConflictConfig, far: float,
                    rng: np.random.Generator) -> _Course:
    """CPTA: the ego turns from the approach into a branch at its set speed; the pedestrian walks
    the branch's sidewalk beside the corner building towards the junction and crosses the branch."""
    from .scenario import _turn

    exits = [k for k in fs.exits(0, ego.length, ego.width) if abs(fs.turn_angle(0, k)) > math.radians(30)]
    if not exits:
        raise _Unsuitable("no branch to turn into from the approach")
    radius = max(4.0, speed**2 / cfg.turn_lateral_accel)
    lane = fs.lanes(0, True, ego.width, end=far)[0]
    for k in rng.permutation(exits):
        try:
            points, r, route = _turn(fs, lane.start, lane, int(k), ego, fs.arms[k].length, radius)
            break
        except _Unplaceable:
            continue
    else:
        raise _Unsuitable(f"no turn from the approach fits the car through the junction at a {radius:.1f} m radius")
    k = int(k)
    if speed > 0 and speed**2 * float(np.abs(route.turn).max(initial=0.0)) > cfg.turn_lateral_accel * 1.001:
        raise _Unsuitable(f"the junction is too tight to turn at {speed * 3.6:.0f} km/h "
                           f"(more than {cfg.turn_lateral_accel} m/s^2 of lateral acceleration)")
    arm = fs.arms[k]
    u = np.asarray(arm.direction)
    n = _left(u)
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
        raise _Unplaceable("an arm too short for a background pedestrian")
    a = float(rng.uniform(lo, hi))
    b = float(np.clip(a + rng.choice([-1.0, 1.0]) * speed * duration, lo, hi))
    start = fs.along(k, a, lateral)
    end = fs.walk_end(start, fs.along(k, b, lateral), cfg.pedestrian_radius + 0.05)
    if fs.in_solid(start[None], cfg.pedestrian_radius + 0.05)[0] or np.linalg.norm(end - start) < 1.0:
        raise _Unplaceable("a background pedestrian has no sidewalk to walk")
    return PedestrianSpec(waypoints=(tuple(map(float, start)), tuple(map(float, end))), speed=speed,
                          gait_phase=float(rng.uniform(0, 2 * math.pi)), height=float(np.clip(rng.normal(1.72, 0.08), 1.5, 1.95)),
                          rcs_dbsm=float(rng.normal(*cfg.pedestrian_rcs_dbsm)))


def _place(spec_: SceneSpec, speed_kmh: float, cfg: SamplerConfig, rng: np.random.Generator) -> ScenarioSpec:
    """One attempt at a conflict scenario on one (jittered) scene."""
    from .freespace import FreeSpace
    from .scenario import ScenarioSpec, _radar_xy, check_scenario
    from .scene import build_scene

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
        junction = dataclasses.replace(spec_.junction, parked=course.parked)
        spec_ = dataclasses.replace(spec_, junction=junction)
        fs = FreeSpace(build_scene(spec_))
    elif turning:
        course = _turning_course(fs, ego, max(v, TURN_SPEED_RANGE[0] / 3.6), cc, far, rng)
    else:
        course = _straight_course(fs, cc.kind, ego, far, rng)
    fraction = cc.fraction(rng)
    width, front = ego.width, ego.radar_mount[0]
    h = width * (fraction - 0.5)  # past the centre line, along the walk
    # the bumper point the pedestrian meets: on its entry side, so left of the centre line when
    # it walks to the ego's left
    s0 = bumper_crossing(course.route, front, 0.0, course.point, course.direction)
    if s0 is None:
        raise _Unplaceable("the pedestrian's path does not cross the ego's route")
    _, hd, _ = course.route.evaluate(np.array(s0))
    heading = np.array([math.cos(float(hd)), math.sin(float(hd))])
    sigma = 1.0 if float(course.direction @ _left(heading)) > 0 else -1.0
    s_c = bumper_crossing(course.route, front, sigma * h, course.point, course.direction)
    if s_c is None:
        raise _Unplaceable("the impact point is off the ego's route")
    pos, hd, _ = course.route.evaluate(np.array(s_c))
    heading = np.array([math.cos(float(hd)), math.sin(float(hd))])
    q = pos + front * heading + sigma * h * _left(heading)
    across = abs(float(course.direction @ _left(heading)))
    if across < 0.3:
        raise _Unplaceable("the pedestrian's path runs nearly along the ego's route")
    offset = proto.start_offset if proto.start_offset is not None else float(rng.uniform(*cc.corner_start))
    walk_len = offset if proto.side == "turn" else (offset + h) / across
    if turning and cc.kind == "corner":
        walk_len = offset + h + float(rng.uniform(0.0, 5.0))  # along the sidewalk, then across
    if walk_len <= 0.5:
        raise _Unplaceable("the pedestrian would start at its impact point")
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
        raise _Unplaceable("the pedestrian's rounded path misses its impact point")
    t_walk = walk_time(s_q, speed, proto.accel_distance)
    t_c = max(ttc, t_walk)
    ped = PedestrianSpec(waypoints=tuple(tuple(float(c) for c in p) for p in waypoints), speed=speed, start_time=t_c - t_walk,
                         gait_phase=float(rng.uniform(0, 2 * math.pi)), height=height, rcs_dbsm=rcs,
                         accel_distance=proto.accel_distance)
    if v > 0:
        start_s = s_c - v * t_c
        if start_s < 0:
            raise _Unplaceable("the ego's route is too short for its start")
        first = _first_waypoint(course, start_s)
        ego = dataclasses.replace(ego, waypoints=tuple(tuple(float(c) for c in p) for p in [first, *course.waypoints[1:]]),
                                  speed_knots=((0.0, v),), corner_radius=course.corner_radius)
        shift = bumper_crossing(Route.from_waypoints(np.asarray(ego.waypoints), ego.corner_radius), front, sigma * h, course.point,
                                course.direction)
        if shift is None or abs(shift - v * t_c) > 0.05:
            raise _Unplaceable("the ego's shortened route moved the impact")
        contact = contact_time(ego, ped, cfg.pedestrian_radius, t_c + 1.0)
        if contact is None or contact < 1.0:
            raise _Unplaceable("the bodies would not meet, or meet at once")
        duration = contact - 1e-3
    else:
        arcs = np.flatnonzero(course.route.turn)
        stand = s_c - float(rng.uniform(*cc.standing_distance))
        if len(arcs):
            stand = min(stand, float(course.route.start_s[arcs[0]]) - 1.0)
        if stand < 0:
            raise _Unplaceable("no room for the standing ego before the pedestrian's path")
        p, hd, _ = course.route.evaluate(np.array(stand))
        hv = np.array([math.cos(float(hd)), math.sin(float(hd))])
        ego = dataclasses.replace(ego, waypoints=(tuple(map(float, p)), tuple(map(float, p + hv))), speed_knots=((0.0, 0.0),))
        contact, duration = None, t_c
    # the paper's corner case starts hidden; the protocol's kinds start where the protocol says
    if cc.kind == "corner" and not fs.nlos(_radar_xy(ego, np.array(0.0)), np.asarray(waypoints[0])[None])[0]:
        raise _Unplaceable(f"the {cc.kind} pedestrian would start in the radar's line of sight")
    peds, kinds = [ped], [cc.kind]
    for _ in range(int(rng.integers(cc.background[0], cc.background[1] + 1))):
        peds.append(_retry(lambda: _background(fs, duration, cfg, rng)))
        kinds.append("background")
    conflict = Conflict(kind=cc.kind, pedestrian=0, time=t_c, point=(float(q[0]), float(q[1])), fraction=fraction,
                        contact_time=contact, ego_speed_kmh=speed_kmh)
    scenario = ScenarioSpec(scene=spec_, ego=ego, pedestrians=tuple(peds), kinds=tuple(kinds), duration=duration, conflict=conflict)
    problem = check_scenario(scenario, fs, cfg.pedestrian_radius)
    if problem is not None:
        raise _Unplaceable(problem)
    return scenario


def _retry(draw: Callable[[], PedestrianSpec], tries: int = 10) -> PedestrianSpec:
    """``draw()`` again while it fails, up to ``tries`` times (then its last failure stands)."""
    for _ in range(tries - 1):
        try:
            return draw()
        except _Unplaceable:
            pass
    return draw()


def _first_waypoint(course: _Course, s: float) -> np.ndarray:
    """The route's point at arc length ``s`` (m), on its first straight piece."""
    first_len = float(np.linalg.norm(course.waypoints[1] - course.waypoints[0]))
    if s >= first_len - 1.0:
        raise _Unplaceable("the ego would start past its route's first leg")
    pos, _, _ = course.route.evaluate(np.array(s))
    return pos


def _clash(a: ParkedCar, b: ParkedCar) -> bool:
    """Whether two parked cars stand closer than a metre along the same curb."""
    return a.arm == b.arm and a.side == b.side and abs(a.distance - b.distance) < (a.length + b.length) / 2 + 1.0


def sample_conflict(scenes: dict[str, SceneSpec], speed_kmh: float, cfg: SamplerConfig, rng: np.random.Generator,
                    rejected: Callable[[str], None] | None = None, window: Callable | None = None) -> ScenarioSpec:
    """Draw one physically valid conflict scenario of ``cfg.conflict``'s kind at the ego speed
    ``speed_kmh`` on one of ``scenes`` (drawn uniformly, jittered like :func:`sim.scenario.sample_scenario`).

    ``window``: with ``cfg.conflict.nlos_lead_s``, a function of a placed scenario giving the
    limit that rules its NLOS window out (a string) or its :class:`sim.window.Window`
    (:func:`sim.window.window_check`); only scenarios whose lead lies in the range are kept.
    ``rejected`` is told why each attempt failed.

    Raises:
        ScenarioError: after ``cfg.max_tries`` attempts, or at once where no scene can hold the
            kind (naming why; with ``nlos_lead_s``, which limits ruled the window out and the
            largest lead found).
    """
    from .scenario import ScenarioError, _jitter_scene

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
            scenario = _place(_jitter_scene(scenes[name], cfg.jitter, rng), speed_kmh, cfg, rng)
            if cc.nlos_lead_s is None:
                return scenario
            found = window(scenario)
            if isinstance(found, str):
                raise _Unplaceable(f"no NLOS window can exist: {found}")
            lo, hi = cc.nlos_lead_s
            if not math.isnan(found.lead):
                best = found.lead if math.isnan(best) else max(best, found.lead)
            if lo <= found.lead <= hi:
                return scenario
            raise _Unplaceable("the pedestrian is never NLOS-observed while hidden" if math.isnan(found.lead)
                               else f"an NLOS lead of {found.lead:.1f} s, outside [{lo:g}, {hi:g}] s")
        except _Unsuitable as exc:
            unsuitable[name] = last = str(exc)
        except _Unplaceable as exc:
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
