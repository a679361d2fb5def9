"""Where things may be: solids, road, lanes and walkable area of a built scene (shapely, 2D).

One model of the road geometry serves the scenario sampler, the route builder, the NLOS rule
and the checks: nothing else re-derives lanes or footprints from layout fields.

* **solids**: the footprint of every wall and object that reaches between the ground and head
  height, from the scene's own triangles (boxes and meshes alike);
* **arms**: the layout's roads (:class:`sim.layout.RoadArm`); lanes run on the right, a quarter
  of the road's width from its centre line (narrow roads: as far right as the car fits);
* **road**: the arms between their wall faces (continued past the scene's end as open road),
  minus the solids: where the ego may be (the low curbs of the testbed's sidewalks are driven
  over);
* **walkable**: anywhere clear of the solids (:meth:`FreeSpace.in_solid` with the body's
  radius): pedestrians walk on the sidewalks and cross or walk along the roads.

World frame, metres. Importing this module loads shapely; ``import sim`` does not.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely
from shapely.geometry import Polygon

from .geometry import cross2
from .layout import RoadArm
from .raytrace import is_nlos
from .route import Route
from .scene import Scene

if TYPE_CHECKING:
    from .actors import EgoSpec

__all__ = ["FreeSpace", "Lane", "Unplaceable", "ego_footprint", "touches", "CLEARANCE", "HEAD_HEIGHT"]

#: Objects reaching below this height (m) are solids to a walking pedestrian.
HEAD_HEIGHT = 2.0
#: Objects lower than this (m) are stepped over: curbs, sidewalk slabs.
STEP_HEIGHT = 0.2
#: Distance (m) the ego keeps from walls and objects at its side.
CLEARANCE = 0.2
#: How far (m) roads continue past the modelled arms: a driving ego may start or end beyond the
#: scene's walls, on open road.
ROAD_BEYOND = 500.0
#: Lane offsets a driver tries, as fractions of the right-hand lane's offset from the centre line.
LANE_SHIFTS = (1.0, 0.5, 0.0, -0.5, -1.0)
#: Clear lane (m) past the junction and a car length that makes an arm an exit for the ego.
EXIT_ROOM = 6.0


class Unplaceable(Exception):
    """A placement this free space cannot hold (its message says which constraint failed): the
    samplers catch it and draw again."""


def ego_footprint(pose: np.ndarray, length: float, width: float, front: float) -> np.ndarray:
    """Corners (..., 4, 2) of the ego's body at poses ``[x, y, yaw]`` (..., 3): the rear-axle
    reference at ``x, y``, the body from ``front - length`` to ``front`` (m) along the heading."""
    pose = np.asarray(pose, dtype=np.float64)
    local = np.array([[front - length, -width / 2], [front, -width / 2], [front, width / 2], [front - length, width / 2]])
    c, s = np.cos(pose[..., 2])[..., None], np.sin(pose[..., 2])[..., None]
    x, y = local[:, 0], local[:, 1]
    return np.stack([pose[..., :1] + c * x - s * y, pose[..., 1:2] + s * x + c * y], -1)


def touches(polygons: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    """Whether discs of ``radius`` (m) at ``points`` (..., 2) touch the ``polygons`` (..., k, 2)
    (closer than ``radius``, or inside), broadcast against each other: a pedestrian's body against
    the ego car's footprint (:func:`ego_footprint`)."""
    polys = shapely.polygons(np.asarray(polygons, dtype=np.float64))
    return shapely.distance(polys, shapely.points(np.asarray(points, dtype=np.float64))) < radius


@dataclass(frozen=True)
class Lane:
    """A driving lane along an arm: from ``start`` to ``end`` (2,), towards the junction when
    ``inbound``."""

    arm: int
    inbound: bool
    start: np.ndarray
    end: np.ndarray


class FreeSpace:
    """The 2D free-space model of one built scene (see the module docstring)."""

    def __init__(self, scene: Scene):
        self.scene = scene
        lay = scene.spec.layout or scene.spec.junction
        self.arms: tuple[RoadArm, ...] = lay.road_arms() if lay is not None else ()
        self.solids, self.solid_names = _solid_footprints(scene)
        self._solids_union = shapely.union_all(self.solids) if self.solids else Polygon()
        rects = [self._arm_polygon(a, a.width, ROAD_BEYOND) for a in self.arms]
        self.road = shapely.union_all(rects).difference(self._solids_union) if rects else Polygon()
        shapely.prepare(self._solids_union)
        shapely.prepare(self.road)

    @staticmethod
    def _arm_polygon(arm: RoadArm, width: float, beyond: float = 0.0) -> Polygon:
        o, u = np.asarray(arm.origin), np.asarray(arm.direction)
        n = np.array([-u[1], u[0]]) * width / 2
        end = o + (arm.length + beyond) * u
        return Polygon([o - n, end - n, end + n, o + n])

    # --- lanes and routes ---------------------------------------------------------------------

    def lane_offset(self, arm: int, car_width: float) -> float:
        """Distance (m) of the lanes' centre lines from the arm's centre line."""
        a = self.arms[arm]
        return max(0.0, min(a.width / 4, a.width / 2 - car_width / 2 - CLEARANCE))

    def lane(self, arm: int, inbound: bool, car_width: float, start: float = 0.0, end: float | None = None,
             offset: float | None = None) -> Lane:
        """The lane of ``arm`` (right-hand traffic) between distances ``start`` and ``end`` (m)
        from the junction centre (``end`` None: the arm's end); inbound lanes run towards it.
        ``offset``: distance (m) right of the centre line, seen in the driving direction (None:
        :meth:`lane_offset`; negative: left of it)."""
        a = self.arms[arm]
        o, u = np.asarray(a.origin), np.asarray(a.direction)
        left = np.array([-u[1], u[0]])
        # driving outward the right side is -left; driving inward it is +left
        side = (left if inbound else -left) * (self.lane_offset(arm, car_width) if offset is None else offset)
        p0 = o + start * u + side
        p1 = o + (a.length if end is None else end) * u + side
        return Lane(arm, inbound, p1 if inbound else p0, p0 if inbound else p1)

    def lanes(self, arm: int, inbound: bool, car_width: float, end: float | None = None) -> list[Lane]:
        """The lanes of ``arm`` a driver tries in turn (from the junction centre to ``end``): the
        right-hand lane, then further left (:data:`LANE_SHIFTS`), as a parked car or a tight
        junction makes a driver use the whole road."""
        offset = self.lane_offset(arm, car_width)
        return [self.lane(arm, inbound, car_width, start=0.0, end=end, offset=f * offset) for f in LANE_SHIFTS]

    def corner(self, entry: Lane, exit: Lane) -> np.ndarray | None:
        """Where the entry lane's line meets the exit lane's line (None: they are collinear or
        parallel, a straight crossing)."""
        u = entry.end - entry.start
        v = exit.end - exit.start
        den = u[0] * v[1] - u[1] * v[0]
        if abs(den) < 1e-9 * np.linalg.norm(u) * np.linalg.norm(v):
            return None
        t = ((exit.start - entry.start)[0] * v[1] - (exit.start - entry.start)[1] * v[0]) / den
        return entry.start + t * u

    def turn_angle(self, entry: int, exit: int) -> float:
        """Signed heading change (rad, left positive) from driving in along ``entry`` to out along ``exit``."""
        heading_in = np.arctan2(*-np.asarray(self.arms[entry].direction)[::-1])
        heading_out = np.arctan2(*np.asarray(self.arms[exit].direction)[::-1])
        return float(np.angle(np.exp(1j * (heading_out - heading_in))))

    def mouth(self, arm: int) -> float:
        """Distance (m) from the junction centre along ``arm`` to where the other roads end."""
        u = np.asarray(self.arms[arm].direction)
        reach = 0.0
        for j, other in enumerate(self.arms):
            s = abs(float(cross2(u, np.asarray(other.direction))))
            if j != arm and s > 0.1:
                reach = max(reach, other.width / 2 / s)
        return min(reach, self.arms[arm].length / 2)

    def along(self, arm: int, distance: float, lateral: float) -> np.ndarray:
        """The point (2,) ``distance`` (m) from the junction centre along ``arm``, ``lateral`` (m) to its left."""
        a = self.arms[arm]
        u = np.asarray(a.direction)
        return np.asarray(a.origin) + distance * u + lateral * np.array([-u[1], u[0]])

    def walk_end(self, start: np.ndarray, end: np.ndarray, radius: float) -> np.ndarray:
        """Where a disc of ``radius`` (m) walking from ``start`` towards ``end`` (2,) stops: ``end``,
        or short of the first solid (:meth:`clear_length`)."""
        length = float(np.linalg.norm(end - start))
        clear = self.clear_length(start, end, radius)
        return end if clear >= length else start + (end - start) * clear / length

    def clear_length(self, start: np.ndarray, end: np.ndarray, radius: float, step: float = 0.25) -> float:
        """How far (m) a disc of ``radius`` moves from ``start`` towards ``end`` (2,) before it
        touches a solid (the whole distance when it never does), to ``step``."""
        start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
        length = float(np.linalg.norm(end - start))
        d = np.append(np.arange(0.0, length, step), length)
        hit = self.in_solid(start + d[:, None] / max(length, 1e-12) * (end - start), radius)
        return float(max(d[np.argmax(hit)] - step, 0.0) if hit.any() else length)

    def lane_clear(self, lane: Lane, car_width: float) -> float:
        """How far (m) along ``lane`` a car of ``car_width`` drives before its side clearance
        touches a solid."""
        return self.clear_length(lane.start, lane.end, car_width / 2 + CLEARANCE / 2)

    def exits(self, entry: int, car_length: float, car_width: float) -> list[int]:
        """Arms the ego can leave the junction by from ``entry``: not a U-turn, and their lane
        clear of solids over the car's width for at least ``EXIT_ROOM`` past the junction plus a
        car length (a closed branch is not an exit; a far wall or a parked car further along only
        shortens the route)."""
        out = []
        for k in range(len(self.arms)):
            if k == entry or abs(self.turn_angle(entry, k)) > math.radians(150):
                continue
            need = self.mouth(k) + car_length + EXIT_ROOM
            if any(self.lane_clear(lane, car_width) >= need for lane in self.lanes(k, False, car_width, max(need, self.arms[k].length))):
                out.append(k)
        return out

    # --- checks -------------------------------------------------------------------------------

    def swept_ok(self, route, s0: float, s1: float, length: float, width: float, front: float) -> bool:
        """Whether a car (rear-axle reference, body from ``front - length`` to ``front`` m) driving
        ``route`` (:class:`sim.route.Route`) from arc length ``s0`` to ``s1`` stays on the road and
        its nose (the radar) out of every solid."""
        s = np.arange(max(0.0, s0), min(route.total_length, s1), 0.25)
        pos, heading, _ = route.evaluate(s)
        pose = np.column_stack([pos, heading])
        nose = pos + front * np.column_stack([np.cos(heading), np.sin(heading)])
        return bool(self.on_road(ego_footprint(pose, length, width, front)).all() and not self.in_solid(nose).any())

    def turn_route(self, start: np.ndarray, entry: Lane, exit_arm: int, car: EgoSpec, exit_length: float,
                   radius: float) -> tuple[list[np.ndarray], float, Route]:
        """The ego's route from ``start`` along the entry lane and out by ``exit_arm``: waypoints,
        corner radius (m) and route. Raises :class:`Unplaceable` when no exit lane fits. The exit lane and radius are the most lane-like that the car's
        swept body fits into the junction with: the right-hand lane, then further left (using the
        whole road, as a driver does in a tight junction), with the corner radius tried larger and
        smaller."""
        for exit in self.lanes(exit_arm, False, car.width, end=exit_length):
            # a far wall or a parked car along the exit lane ends the route a metre before the nose meets it
            end = self.lane_clear(exit, car.width) - car.radar_mount[0] - 1.0
            if end < self.mouth(exit_arm) + car.length:
                continue
            if end < exit_length:
                exit = dataclasses.replace(exit, end=exit.start + (exit.end - exit.start) * end / exit_length)
            corner = self.corner(entry, exit)
            if corner is None:
                points = [start, exit.end]
                route = Route.from_waypoints(np.asarray(points))
                if self.swept_ok(route, 0.0, route.total_length, car.length, car.width, car.radar_mount[0]):
                    return points, 0.0, route
                continue
            points = [start, corner, exit.end]
            for r in (radius, 1.5 * radius, 2.0 * radius, 0.75 * radius):
                route = Route.from_waypoints(np.asarray(points), r)
                arc = float(np.linalg.norm(corner - start))
                if self.swept_ok(route, arc - r - 6.0, arc + 3 * r + 8.0, car.length, car.width, car.radar_mount[0]):
                    return points, r, route
        raise Unplaceable(f"no turn into arm {exit_arm} fits the car through the junction")

    def in_solid(self, points: np.ndarray, radius: float = 0.0) -> np.ndarray:
        """(n,) whether discs of ``radius`` (m) at points (n, 2) touch a solid."""
        pts = shapely.points(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        if radius > 0:
            return shapely.dwithin(self._solids_union, pts, radius)
        return shapely.intersects(self._solids_union, pts)

    def on_road(self, polygons: np.ndarray) -> np.ndarray:
        """(n,) whether polygons (n, k, 2) lie inside the road (and so clear of every solid)."""
        polys = shapely.polygons(np.asarray(polygons, dtype=np.float64))
        return shapely.contains(self.road, polys) if not self.road.is_empty else np.zeros(len(polys), dtype=bool)

    def hits_solid(self, polygons: np.ndarray) -> np.ndarray:
        """(n,) whether polygons (n, k, 2) overlap a solid."""
        return shapely.intersects(self._solids_union, shapely.polygons(np.asarray(polygons, dtype=np.float64)))

    def nlos(self, radar_xy: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(n,) the paper's NLOS rule on the scene's reflectors: the straight line from the
        radar to each point crosses a wall."""
        return is_nlos(np.asarray(radar_xy, float)[:2], np.asarray(points, float).reshape(-1, 2), self.scene.reflectors)


def _solid_footprints(scene: Scene) -> tuple[list[Polygon], list[str]]:
    """Each wall's and object's footprint: the union of its triangles' projections to the ground
    (vertical triangles as thin slivers), where the object spans the pedestrians' heights."""
    kinds = scene.object_kind_ids()
    solid_kind = np.array([k in ("wall", "object") for k in ("wall", "object", "sidewalk", "road")])
    tri = scene.vertices[scene.faces]  # F x 3 x 3
    polys, names = [], []
    for oid in np.flatnonzero(solid_kind[kinds]):
        t = tri[scene.face_object == oid]
        if not len(t) or t[..., 2].max() < STEP_HEIGHT or t[..., 2].min() > HEAD_HEIGHT:
            continue
        xy = t[..., :2]
        area = 0.5 * np.abs((xy[:, 1, 0] - xy[:, 0, 0]) * (xy[:, 2, 1] - xy[:, 0, 1])
                            - (xy[:, 2, 0] - xy[:, 0, 0]) * (xy[:, 1, 1] - xy[:, 0, 1]))
        flat = area > 1e-9
        # vertical triangles add nothing to a footprint that flat ones cover (boxes); alone (an open
        # mesh of vertical panels) they are thin slivers
        parts = list(shapely.polygons(xy[flat])) if flat.any() else list(shapely.buffer(shapely.linestrings(xy), 0.02))
        shape = shapely.union_all(parts)
        if not shape.is_empty:
            polys.append(shape)
            names.append(scene.objects[oid].name)
    return polys, names
