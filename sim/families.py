"""Junction families: parametric generators of scenes, each member drawn from parameter ranges.

A family file (``scenes/<family>.toml``) is a :class:`FamilySpec`: which generator and the range of
every parameter. :func:`sample_member` draws one member, a :class:`sim.scene.SceneSpec` with a
:class:`sim.layout.Junction`, and the parameters it was drawn with; the same generator and seed
give the same member. Families:

* ``t_junction``: an approach and a crossing road, the far side closed by a wall at a distance
  and an angle (the paper's B1 generalised);
* ``l_junction``: the approach and one branch (left or right), the other side closed;
* ``cross``: a four-way crossing (B2 generalised);
* ``y_junction``: the approach and two branches at angles of 30-150 deg off it.

Every member has its own road widths, building setbacks, sidewalks, wall heights and materials,
driveways (wall gaps) and parked cars along the curbs.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .layout import Arm, FarWall, Junction, ParkedCar, WallOverride
from .scene import BUILTIN_MATERIALS, BUILTIN_SCENES, SceneSpec, builtin_scene
from .schema import ConfigError, FieldError, Schema, from_dict, load_toml, spec, to_dict

__all__ = ["FAMILIES", "BUILTIN_FAMILIES", "FamilySpec", "load_family", "builtin_family", "scene_sources", "sample_member",
           "scene_hash"]

FAMILIES = ("t_junction", "l_junction", "cross", "y_junction")
#: Family files shipped with the package (``scenes/<name>.toml``).
BUILTIN_FAMILIES = FAMILIES
_WALL_MATERIALS = ("concrete", "brick", "steel_panel", "steel_sheet", "glass", "metal", "wood")


@dataclass(frozen=True)
class FamilySpec(Schema):
    """The generator and the ranges (``[low, high]``, uniform) of a junction family.

    Widths are between wall faces (m). ``frontal_distance``: how much further the far wall
    stands than the crossing road's far edge (t_junction); ``frontal_angle_deg`` its turn;
    ``branch_angle_deg``: the branches' angles off the approach (y_junction); ``gap_share``:
    the chance that a wall has a driveway ``gap_width`` wide; ``parked_cars``: how many cars
    park along the curbs of roads whose carriageway is at least ``parking_min_width`` wide.
    """

    family: str = spec("t_junction", choices=FAMILIES)
    approach_width: tuple[float, float] = spec((3.0, 10.0), min=3.0, max=10.0)
    branch_width: tuple[float, float] = spec((3.0, 10.0), min=3.0, max=10.0)
    approach_length: tuple[float, float] = spec((30.0, 40.0), min=10.0, max=200.0)
    branch_length: tuple[float, float] = spec((25.0, 35.0), min=10.0, max=200.0)
    setback: tuple[float, float] = spec((0.0, 2.0), min=0.0, max=10.0)
    sidewalk_width: tuple[float, float] = spec((0.5, 1.2), min=0.0, max=3.0)
    wall_height: tuple[float, float] = spec((2.5, 6.0), min=0.5, max=30.0)
    frontal_distance: tuple[float, float] = spec((0.0, 3.0), min=0.0, max=30.0)
    frontal_angle_deg: tuple[float, float] = spec((-30.0, 30.0), min=-45.0, max=45.0)
    branch_angle_deg: tuple[float, float] = spec((30.0, 150.0), min=20.0, max=160.0)
    gap_share: float = spec(0.3, min=0.0, max=1.0)
    gap_width: tuple[float, float] = spec((2.5, 4.0), min=0.5, max=20.0)
    parked_cars: tuple[int, int] = spec((0, 3), min=0, max=12)
    parking_min_width: float = spec(5.5, min=3.0, max=20.0)
    wall_materials: tuple[str, ...] = spec(_WALL_MATERIALS, min_length=1)

    def _check(self) -> None:
        for name in ("approach_width", "branch_width", "approach_length", "branch_length", "setback", "sidewalk_width",
                     "wall_height", "frontal_distance", "frontal_angle_deg", "branch_angle_deg", "gap_width", "parked_cars"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise FieldError(name, f"expected [low, high] with low <= high, got [{lo}, {hi}]")
        unknown = [m for m in self.wall_materials if m not in BUILTIN_MATERIALS]
        if unknown:
            raise FieldError("wall_materials", f"unknown material {unknown[0]!r}; known: {', '.join(sorted(BUILTIN_MATERIALS))}")


def load_family(path: str | Path) -> FamilySpec:
    """A family file (TOML)."""
    return from_dict(FamilySpec, load_toml(path), source=str(path))


def builtin_family(name: str) -> FamilySpec:
    """A family shipped with the package, by name (``t_junction``, ``l_junction``, ``cross``, ``y_junction``)."""
    if name not in BUILTIN_FAMILIES:
        raise ConfigError(f"unknown family {name!r}; built-in families: {', '.join(BUILTIN_FAMILIES)}"
                         f" (the testbeds {', '.join(BUILTIN_SCENES)} are scene files)")
    return load_family(builtin_scene(f"{name}.toml"))


def scene_sources(scenes: Sequence[str | Path] | None = None, families: Sequence[str] = ()) -> dict[str, SceneSpec | FamilySpec]:
    """What scenarios are drawn from, by name: the scene files (the built-in B1 and B2 when
    ``scenes`` is None and no family is given) and the ``families`` (built-in names or family
    files, keyed by their file's stem). Two sources of one name are an error."""
    from .meshing import load_scenes

    sources: dict[str, SceneSpec | FamilySpec] = {} if families and not scenes else dict(load_scenes(scenes))
    for name in families:
        family = load_family(name) if name.endswith(".toml") else builtin_family(name)
        key = Path(name).stem if name.endswith(".toml") else name
        if key in sources:
            raise ConfigError(f"{name}: a second scene or family named {key!r}")
        sources[key] = family
    return sources


def scene_hash(scene: SceneSpec) -> str:
    """A short hash of a scene's full specification."""
    return hashlib.sha256(json.dumps(to_dict(scene), sort_keys=True).encode()).hexdigest()[:12]


def _u(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(*bounds))


def _arms(f: FamilySpec, rng: np.random.Generator, params: dict) -> tuple[tuple[float, ...], FarWall | None]:
    """The arms' angles and the far wall of one member (its widths and the like drawn by the caller)."""
    if f.family == "t_junction":
        return (180.0, 90.0, 270.0), None
    if f.family == "l_junction":
        params["branch_side"] = "left" if rng.random() < 0.5 else "right"
        return (180.0, 90.0 if params["branch_side"] == "left" else 270.0), None
    if f.family == "cross":
        return (180.0, 90.0, 0.0, 270.0), None
    # the branches leave at angles off the approach direction (0 deg: straight on)
    left, right = _u(rng, f.branch_angle_deg), _u(rng, f.branch_angle_deg)
    params["branch_angles_deg"] = [left, right]
    return (180.0, left, -right), None


def sample_member(f: FamilySpec, rng: np.random.Generator, name: str | None = None, tries: int = 100) -> tuple[SceneSpec, dict]:
    """One member of a family and the parameters it was drawn with (JSON-friendly).

    Draws whose geometry is impossible (arms whose buildings would overlap) are drawn again, up
    to ``tries`` times.
    """
    last = None
    for _ in range(tries):
        params: dict = {"family": f.family}
        angles, far = _arms(f, rng, params)
        w0 = _u(rng, f.approach_width)
        wb = _u(rng, f.branch_width)
        sidewalk = _u(rng, f.sidewalk_width)
        arms = []
        for k, angle in enumerate(angles):
            width = w0 if k == 0 or f.family == "cross" and angle == 0.0 else wb
            length = _u(rng, f.approach_length if k == 0 else f.branch_length)
            arms.append(Arm(angle, width, length, _u(rng, f.setback), _u(rng, f.setback)))
        if f.family == "t_junction":
            far = FarWall(wb / 2 + _u(rng, f.frontal_distance), _u(rng, f.frontal_angle_deg))
        params |= {"approach_width": w0, "branch_width": wb, "sidewalk_width": sidewalk,
                   "arms": [[a.angle_deg, a.width, a.length, a.setback_left, a.setback_right] for a in arms]}
        if far is not None:
            params["far_wall"] = [far.distance, far.angle_deg]
        try:
            base = Junction(arms=tuple(arms), far_wall=far, sidewalk_width=sidewalk, wall_height=_u(rng, f.wall_height),
                            wall_material=str(rng.choice(f.wall_materials)))
        except FieldError as exc:
            last = exc
            continue
        overrides = {}
        for wall in base.wall_lines():
            length = float(np.linalg.norm(np.subtract(wall.b, wall.a)))
            gaps = ()
            if length > 8.0 and rng.random() < f.gap_share:
                g = _u(rng, f.gap_width)
                a = float(rng.uniform(2.0, length - g - 2.0))
                gaps = ((a, a + g),)
            overrides[wall.name] = WallOverride(material=str(rng.choice(f.wall_materials)), gaps=gaps)
        parked = _parked(f, base, rng)
        params |= {"wall_height": base.wall_height, "gaps": {k: list(map(list, o.gaps)) for k, o in overrides.items() if o.gaps},
                   "materials": {k: o.material for k, o in overrides.items()},
                   "parked_cars": [[c.arm, c.side, c.distance] for c in parked]}
        junction = Junction(arms=base.arms, far_wall=far, sidewalk_width=sidewalk, wall_height=base.wall_height,
                            wall_material=base.wall_material, walls=overrides, parked=parked)
        scene = SceneSpec(name="", junction=junction)
        label = name or f"{f.family}-{scene_hash(scene)}"
        return SceneSpec(name=label, junction=junction), params
    raise ValueError(f"family {f.family!r}: no possible geometry in {tries} draws; the last: {last}")


def _parked(f: FamilySpec, j: Junction, rng: np.random.Generator) -> tuple[ParkedCar, ...]:
    """Cars along the curbs of wide enough roads, at least a car length apart on each side."""
    lo, hi = f.parked_cars
    wanted = int(rng.integers(lo, hi + 1))
    cars: list[ParkedCar] = []
    for _ in range(4 * wanted):
        if len(cars) == wanted:
            break
        k = int(rng.integers(len(j.arms)))
        arm = j.arms[k]
        if arm.width - 2 * j.sidewalk_width < f.parking_min_width:
            continue
        side = "left" if rng.random() < 0.5 else "right"
        # clear of the junction itself: past the other roads' mouths
        start = max(a.width for a in j.arms) / 2 + 6.0
        if arm.length - 3.0 <= start:
            continue
        d = float(rng.uniform(start, arm.length - 3.0))
        if any(c.arm == k and c.side == side and abs(c.distance - d) < 5.5 for c in cars):
            continue
        cars.append(ParkedCar(arm=k, side=side, distance=d))
    return tuple(cars)

