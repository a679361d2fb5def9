"""Parametric road layouts: the paper's T-junction testbed and a general junction of straight arms.

A layout gives three things: the road-facing face lines of its walls (``wall_lines``, which
``sim.scene`` turns into boxes, sidewalks and curbs), its road arms (``road_arms``, which
:mod:`sim.freespace` turns into lanes and drivable area) and its parked cars (``parked_boxes``).
World frame, metres, z up.

* :class:`TJunction`: the testbed (B1 frontal wall, B2 open far side); origin where the ego road's
  centre line meets the near face of the crossing road, the ego road along -x.
* :class:`Junction`: any number of arms leaving a centre at the origin; buildings fill the
  corners between consecutive arms (walls along the arms' edges, set back), a far wall may close
  the widest side, parked cars stand along the curbs. :mod:`sim.families` samples these.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geometry import cross2
from .schema import FieldError, Schema, spec

__all__ = ["WallOverride", "T_JUNCTION_WALLS", "TJunction", "Arm", "FarWall", "ParkedCar", "Junction", "WallLine",
           "RoadArm", "PARKED_CAR_MATERIAL"]

#: The material of parked cars (a built-in material of ``sim.scene``).
PARKED_CAR_MATERIAL = "car_paint"


@dataclass(frozen=True)
class WallOverride(Schema):
    """Changes to one wall of a layout.

    ``offset`` moves the road-facing face along its normal, away from the road when positive;
    ``angle_deg`` rotates the wall about the middle of that face (counter-clockwise);
    ``trim_start``/``trim_end`` shorten (positive) or lengthen (negative) the wall at its ends;
    ``gaps`` are openings as ``[from, to]`` distances along the wall from its start.
    """

    offset: float = spec(0.0, min=-2.0, max=20.0)
    angle_deg: float = spec(0.0, min=-45.0, max=45.0)
    trim_start: float = spec(0.0, min=-20.0, max=50.0)
    trim_end: float = spec(0.0, min=-20.0, max=50.0)
    height: float | None = spec(None, gt=0.0, max=50.0)
    thickness: float | None = spec(None, gt=0.0, max=5.0)
    material: str | None = None
    gaps: tuple[tuple[float, float], ...] = spec((), min=0.0)

    def _check(self) -> None:
        for i, (a, b) in enumerate(self.gaps):
            if not a < b:
                raise FieldError(f"gaps[{i}]", f"expected [from, to] with from < to, got [{a}, {b}]")


@dataclass(frozen=True)
class WallLine:
    """The road-facing face of one layout wall before its overrides: from ``a`` to ``b`` (2,),
    ``n`` the unit normal towards the road, ``walk`` how far its sidewalk continues past ``b``."""

    name: str
    a: tuple[float, float]
    b: tuple[float, float]
    n: tuple[float, float]
    walk: float = 0.0


@dataclass(frozen=True)
class RoadArm:
    """One road leaving a junction, as the lanes see it.

    ``origin`` (2,): the junction centre on the arm's centre line; ``direction`` (2,): unit, away
    from the junction; ``length``: from the origin to the arm's end (m); ``width``: between the
    wall faces (m), the ``sidewalk`` (m) on each side included. The first arm of a layout is the
    ego's approach.
    """

    name: str
    origin: tuple[float, float]
    direction: tuple[float, float]
    length: float
    width: float
    sidewalk: float

    @property
    def carriageway(self) -> float:
        """Width between the curbs (m)."""
        return self.width - 2 * self.sidewalk


#: Wall names of the t_junction layout, each running from ``start`` to ``end`` as documented.
T_JUNCTION_WALLS = (
    "ego_left",  # along the ego road, left; start at the road's beginning, end at the junction
    "ego_right",
    "corner_left",  # near face of the crossing road, left branch; start at the ego road
    "corner_right",
    "frontal",  # far face of the crossing road (far_side = "wall"); start at the right end
    "frontal_left",  # far_side = "open": far face, left of the opposite road; start at the road
    "frontal_right",
    "far_left",  # far_side = "open": walls of the opposite road; start at the junction
    "far_right",
)


@dataclass(frozen=True)
class _Buildings(Schema):
    """What every junction layout shares: its walls' defaults (m), the sidewalks along them and
    the per-wall overrides by wall name."""

    wall_height: float = spec(3.0, gt=0.0, max=50.0)
    wall_thickness: float = spec(0.3, gt=0.0, max=5.0)
    wall_material: str = "concrete"
    sidewalk_width: float = spec(0.75, min=0.0, max=5.0)
    curb_height: float = spec(0.12, min=0.0, max=0.5)
    walls: dict[str, WallOverride] = spec(factory=dict)


@dataclass(frozen=True)
class TJunction(_Buildings):
    """The paper's T-junction testbed (about 53.5 m x 33.5 m, 5.5 m roads).

    ``far_side = "wall"`` is layout B1 (a frontal wall closes the crossing road's far side);
    ``"open"`` is B2 (an opposite road continues straight on). Widths are between wall faces.
    """

    far_side: str = spec("wall", choices=("wall", "open"))
    road_width: float = spec(5.5, min=2.0, max=30.0)
    cross_road_width: float = spec(5.5, min=2.0, max=30.0)
    far_road_width: float = spec(5.5, min=2.0, max=30.0)
    approach_length: float = spec(27.4, min=2.0, max=500.0)
    branch_length: float = spec(23.7, min=1.0, max=500.0)
    far_road_length: float = spec(12.0, min=1.0, max=500.0)

    def _check(self) -> None:
        allowed = set(self._wall_names())
        for name in self.walls:
            if name not in allowed:
                raise FieldError(
                    f"walls.{name}",
                    f"unknown wall for far_side = {self.far_side!r}; allowed walls: {', '.join(sorted(allowed))}",
                )

    def _wall_names(self) -> tuple[str, ...]:
        common = ("ego_left", "ego_right", "corner_left", "corner_right")
        if self.far_side == "wall":
            return common + ("frontal",)
        return common + ("frontal_left", "frontal_right", "far_left", "far_right")

    @property
    def half_extent(self) -> float:
        """Half the testbed's width along y, from the ego road centre to a branch end (m)."""
        return self.road_width / 2 + self.branch_length

    def wall_lines(self) -> list[WallLine]:
        w, wc, wf, t = self.road_width, self.cross_road_width, self.far_road_width, self.wall_thickness
        y_end = self.half_extent
        walls = [
            WallLine("ego_left", (-self.approach_length, w / 2), (-t, w / 2), (0, -1), walk=t + self.sidewalk_width),
            WallLine("ego_right", (-self.approach_length, -w / 2), (-t, -w / 2), (0, 1), walk=t + self.sidewalk_width),
            WallLine("corner_left", (0, w / 2), (0, y_end), (1, 0)),
            WallLine("corner_right", (0, -w / 2), (0, -y_end), (1, 0)),
        ]
        if self.far_side == "wall":
            walls.append(WallLine("frontal", (wc, -y_end), (wc, y_end), (-1, 0)))
        else:
            walls += [
                WallLine("frontal_left", (wc, wf / 2), (wc, y_end), (-1, 0)),
                WallLine("frontal_right", (wc, -wf / 2), (wc, -y_end), (-1, 0)),
                WallLine("far_left", (wc + t, wf / 2), (wc + self.far_road_length, wf / 2), (0, -1)),
                WallLine("far_right", (wc + t, -wf / 2), (wc + self.far_road_length, -wf / 2), (0, 1)),
            ]
        return walls

    def road_arms(self) -> tuple[RoadArm, ...]:
        wc, sw = self.cross_road_width, self.sidewalk_width
        centre = (wc / 2, 0.0)
        arms = [
            RoadArm("approach", centre, (-1.0, 0.0), wc / 2 + self.approach_length, self.road_width, sw),
            RoadArm("left", centre, (0.0, 1.0), self.half_extent, wc, sw),
            RoadArm("right", centre, (0.0, -1.0), self.half_extent, wc, sw),
        ]
        if self.far_side == "open":
            arms.append(RoadArm("straight", centre, (1.0, 0.0), wc / 2 + self.far_road_length, self.far_road_width, sw))
        return tuple(arms)

    def parked_boxes(self) -> list[tuple[str, np.ndarray, float]]:
        return []


@dataclass(frozen=True)
class Arm(Schema):
    """One road of a :class:`Junction`: its direction from the centre (deg, counter-clockwise
    from +x; the first arm is the ego's approach), width between the wall faces and length from
    the centre (m), and how much further back (m) the buildings stand on its left and right
    (looking away from the junction)."""

    angle_deg: float = spec(180.0, min=-360.0, max=360.0)
    width: float = spec(5.5, min=2.0, max=30.0)
    length: float = spec(30.0, min=2.0, max=500.0)
    setback_left: float = spec(0.0, min=0.0, max=20.0)
    setback_right: float = spec(0.0, min=0.0, max=20.0)


@dataclass(frozen=True)
class FarWall(Schema):
    """A straight wall closing the junction's widest side (180 deg or more between two arms), as
    the T-junction's frontal wall: its face ``distance`` (m) from the centre along that side's
    bisector, turned by ``angle_deg`` about its middle."""

    distance: float = spec(2.75, min=0.5, max=100.0)
    angle_deg: float = spec(0.0, min=-45.0, max=45.0)


@dataclass(frozen=True)
class ParkedCar(Schema):
    """A parked car (a box) in arm ``arm`` against its ``side`` curb, ``distance`` (m) from the
    centre to the car's middle, sized length x width x height (m)."""

    arm: int = spec(0, min=0, max=16)
    side: str = spec("left", choices=("left", "right"))
    distance: float = spec(12.0, min=0.0, max=500.0)
    length: float = spec(4.5, gt=0.0, max=20.0)
    width: float = spec(1.8, gt=0.0, max=5.0)
    height: float = spec(1.5, gt=0.0, max=5.0)


def _unit(angle_deg: float) -> np.ndarray:
    a = math.radians(angle_deg)
    return np.array([math.cos(a), math.sin(a)])


def _left(u: np.ndarray) -> np.ndarray:
    return np.array([-u[1], u[0]])


def _towards_centre(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The unit normal of the line ``a -> b`` on the side of the origin (the junction centre)."""
    n = _left((b - a) / np.linalg.norm(b - a))
    return n if n @ (-(a + b)) >= 0 else -n


def _intersect(p: np.ndarray, u: np.ndarray, q: np.ndarray, v: np.ndarray) -> np.ndarray | None:
    """Where the lines ``p + s u`` and ``q + t v`` cross (None: parallel)."""
    den = cross2(u, v)
    if abs(den) < 1e-9:
        return None
    return p + float(cross2(q - p, v) / den) * u


@dataclass(frozen=True)
class Junction(_Buildings):
    """Straight arms meeting at the origin, buildings between them (see the module docstring).

    Walls are named ``a{i}_left`` / ``a{i}_right`` (along arm ``i``'s left or right edge, looking
    away from the centre; they start at the building corner), ``far`` (the far wall) and
    ``a{i}_a{j}`` (the straight wall between two collinear edges); ``walls`` overrides them as for
    the T-junction. Widths are between wall faces, sidewalks included.
    """

    arms: tuple[Arm, ...] = spec((Arm(180.0), Arm(90.0), Arm(270.0)), min_length=2)
    far_wall: FarWall | None = None
    parked: tuple[ParkedCar, ...] = ()

    def _check(self) -> None:
        order = self._order()
        gaps = self._gaps(order)
        if min(gaps) < 20.0:
            raise FieldError("arms", f"expected arms at least 20 deg apart, got {min(gaps):.1f} deg between two")
        widest = max(gaps)
        if self.far_wall is not None and widest < 180.0 - 1e-6:
            raise FieldError("far_wall", f"a far wall closes a side of 180 deg or more between two arms; the widest is {widest:.1f}")
        for k, arm in enumerate(self.arms):
            if 2 * self.sidewalk_width >= arm.width - 2.0:
                raise FieldError(f"arms[{k}].width", f"expected more than 2 m of road between the sidewalks, got {arm.width} m")
        lines = self._lines()
        allowed = {w.name for w in lines}
        for name in self.walls:
            if name not in allowed:
                raise FieldError(f"walls.{name}", f"unknown wall; this junction's walls: {', '.join(sorted(allowed))}")
        for k, car in enumerate(self.parked):
            if car.arm >= len(self.arms):
                raise FieldError(f"parked[{k}].arm", f"expected an arm index below {len(self.arms)}, got {car.arm}")
            if car.distance + car.length / 2 > self.arms[car.arm].length:
                raise FieldError(f"parked[{k}].distance", "the car reaches past the end of its arm")

    def _order(self) -> list[int]:
        return sorted(range(len(self.arms)), key=lambda k: self.arms[k].angle_deg % 360.0)

    def _gaps(self, order: list[int]) -> list[float]:
        """Counter-clockwise angles (deg) from each arm of ``order`` to the next."""
        angles = [self.arms[k].angle_deg % 360.0 for k in order]
        return [((angles[(m + 1) % len(angles)] - angles[m]) % 360.0) or 360.0 for m in range(len(angles))]

    def _wall_names(self) -> tuple[str, ...]:
        return tuple(w.name for w in self._lines())

    def _lines(self) -> list[WallLine]:
        order = self._order()
        gaps = self._gaps(order)
        widest = int(np.argmax(gaps))
        lines: list[WallLine] = []
        for m, i in enumerate(order):
            j = order[(m + 1) % len(order)]
            ai, aj = self.arms[i], self.arms[j]
            ui, uj = _unit(ai.angle_deg), _unit(aj.angle_deg)
            # the corner's sides: arm i's left edge and arm j's right edge (looking outward)
            pi = (ai.width / 2 + ai.setback_left) * _left(ui)
            pj = -(aj.width / 2 + aj.setback_right) * _left(uj)
            end_i, end_j = pi + ai.length * ui, pj + aj.length * uj
            ni, nj = -_left(ui), _left(uj)  # towards each road
            if self.far_wall is not None and m == widest:
                lines.append(self._far(end_i, end_j, ui, uj))
                continue
            corner = _intersect(pi, ui, pj, uj)
            if corner is None:
                # parallel edges (180 deg apart): one straight wall, with a step if they are offset
                if abs(cross2(uj, pj - pi)) < 1e-6:
                    lines.append(WallLine(f"a{i}_a{j}", tuple(end_j), tuple(end_i), tuple(ni)))
                else:
                    lines += [WallLine(f"a{i}_left", tuple(pi), tuple(end_i), tuple(ni)),
                              WallLine(f"a{j}_right", tuple(pj), tuple(end_j), tuple(nj)),
                              WallLine(f"a{i}_a{j}", tuple(pj), tuple(pi), tuple(_towards_centre(pj, pi)))]
                continue
            si, sj = float((corner - pi) @ ui), float((corner - pj) @ uj)
            if gaps[m] < 180.0 and (si >= ai.length or sj >= aj.length):
                raise FieldError("arms", f"arms {i} and {j} are too close for their widths: their buildings' corner lies beyond an arm's end")
            lines += [WallLine(f"a{i}_left", tuple(corner), tuple(end_i), tuple(ni)),
                      WallLine(f"a{j}_right", tuple(corner), tuple(end_j), tuple(nj))]
        return lines

    def _far(self, end_i: np.ndarray, end_j: np.ndarray, ui: np.ndarray, uj: np.ndarray) -> WallLine:
        """The far wall: the line through both arms' outer edge ends, moved to its distance from
        the centre along the side's bisector and turned about its middle."""
        n = _towards_centre(end_j, end_i)
        shift = self.far_wall.distance - float(-(n @ end_j))
        a, b = end_j - shift * n, end_i - shift * n
        ang = math.radians(self.far_wall.angle_deg)
        rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
        mid = (a + b) / 2
        return WallLine("far", tuple(mid + rot @ (a - mid)), tuple(mid + rot @ (b - mid)), tuple(rot @ n))

    def wall_lines(self) -> list[WallLine]:
        return self._lines()

    def road_arms(self) -> tuple[RoadArm, ...]:
        names = ["approach"] + [f"arm{k}" for k in range(1, len(self.arms))]
        return tuple(RoadArm(names[k], (0.0, 0.0), tuple(_unit(a.angle_deg)), a.length, a.width, self.sidewalk_width)
                     for k, a in enumerate(self.arms))

    def parked_boxes(self) -> list[tuple[str, np.ndarray, float]]:
        """Each parked car as ``(name, counter-clockwise footprint (4, 2), height)``."""
        boxes = []
        for k, car in enumerate(self.parked):
            arm = self.arms[car.arm]
            u = _unit(arm.angle_deg)
            left = _left(u)
            side = 1.0 if car.side == "left" else -1.0
            # against the curb: the car's outer side 0.2 m inside the carriageway
            lateral = side * (arm.width / 2 - self.sidewalk_width - 0.2 - car.width / 2)
            centre = car.distance * u + lateral * left
            hl, hw = car.length / 2, car.width / 2
            corners = np.array([centre - hl * u - hw * left, centre + hl * u - hw * left,
                                centre + hl * u + hw * left, centre - hl * u + hw * left])
            boxes.append((f"parked_car_{k}", corners, car.height))
        return boxes
