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
This module holds the definitions and the timing; :mod:`sim.conflict_sampler` places them.

World frame, metres, seconds; speeds in km/h at the configuration boundary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .actors import Ego, EgoSpec, Pedestrian, PedestrianSpec
from .geometry import left_normal
from .route import Route
from .schema import FieldError, Schema, spec

__all__ = ["CONFLICT_KINDS", "CROSSING_KINDS", "SPEED_RANGE", "TURN_SPEED_RANGE", "DEFAULT_SPEED_KMH", "ConflictConfig",
           "Conflict", "Protocol", "PROTOCOL", "bumper_crossing", "walk_time", "contact_time"]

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
    ego_speed_kmh: float = spec(30.0, min=0.0, max=SPEED_RANGE[1], unit="km/h")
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


# --- geometry and timing (pure functions) --------------------------------------------------------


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
        return pos + front * h + lateral * left_normal(h)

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
