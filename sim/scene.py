"""Declarative scenes: T-junction layouts, explicit walls, extra objects and external meshes.

A scene file (TOML) is validated into a :class:`SceneSpec`; :func:`sim.meshing.build_scene`
turns it into a :class:`Scene`: one triangle soup with per-triangle object and material ids (for Embree, the
camera and the lidar) plus the planar reflector segments (for the image-source radar tracer, the
labels and the NLOS rule). World frame: the scene's own, metres, z up. For the built-in
``t_junction`` layout the origin lies where the ego road's centre line meets the near face of
the crossing road; the ego drives along +x towards it, +y is left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .geometry import WORLD_EXTENT
from .layout import T_JUNCTION_WALLS, Junction, TJunction, WallOverride
from .schema import FieldError, Schema, spec

if TYPE_CHECKING:  # trimesh takes half a second to import: only mesh files need it
    import trimesh

__all__ = [
    "Material",
    "WallOverride",
    "TJunction",
    "Junction",
    "T_JUNCTION_WALLS",
    "WallSpec",
    "ObjectSpec",
    "SceneSpec",
    "SceneObject",
    "Reflectors",
    "Solids",
    "Scene",
    "BUILTIN_SCENES",
    "builtin_scene",
    "layout_name",
    "OBJECT_KINDS",
]

#: Object kinds; ``wall`` and ``object`` reflect (and give surface labels), the rest are ground.
OBJECT_KINDS = ("wall", "object", "sidewalk", "road")
_REFLECTIVE_KINDS = ("wall", "object")


#: Procedural camera textures a material can use.
TEXTURES = ("plain", "brick", "concrete", "asphalt", "paving", "corrugated")


@dataclass(frozen=True)
class Material(Schema):
    """Radar and camera properties of a surface.

    Radar (77 GHz): ``reflection`` is the specular power reflection coefficient |Gamma|^2 (0-1);
    ``backscatter_db`` the diffuse backscatter coefficient sigma0 at normal incidence (dB, m^2 of
    RCS per m^2 of surface); the bistatic diffuse pattern is
    ``sigma0 * cos(theta_in)**(n/2) * cos(theta_out)**(n/2)`` with ``n = backscatter_exponent``.
    Camera: linear RGB albedo ``colour`` (0-1) and a procedural ``texture``.
    """

    reflection: float = spec(0.35, min=0.0, max=1.0)
    backscatter_db: float = spec(-20.0, min=-80.0, max=10.0)
    backscatter_exponent: float = spec(2.0, min=0.0, max=20.0)
    colour: tuple[float, float, float] = spec((0.6, 0.6, 0.6), min=0.0, max=1.0)
    texture: str = spec("plain", choices=TEXTURES)


BUILTIN_MATERIALS: dict[str, Material] = {
    "concrete": Material(0.35, -20.0, 2.0, (0.62, 0.61, 0.58), "concrete"),
    "brick": Material(0.25, -17.0, 1.5, (0.55, 0.27, 0.20), "brick"),
    "metal": Material(0.95, -30.0, 4.0, (0.70, 0.72, 0.75), "plain"),
    "glass": Material(0.60, -35.0, 6.0, (0.35, 0.45, 0.50), "plain"),
    "wood": Material(0.15, -22.0, 2.0, (0.50, 0.35, 0.20), "plain"),
    "asphalt": Material(0.05, -30.0, 1.0, (0.22, 0.22, 0.23), "asphalt"),
    "paving": Material(0.30, -20.0, 2.0, (0.70, 0.68, 0.65), "paving"),
    # painted corrugated steel site panels, the testbed walls: the corrugation makes them far
    # rougher than smooth steel at 77 GHz (strong, narrow backscatter; half the power specular)
    "steel_panel": Material(0.45, -2.0, 8.0, (0.72, 0.76, 0.80), "corrugated"),
    # flat steel sheet (the frontal walls of the testbed): a better mirror than the corrugated panels
    "steel_sheet": Material(0.80, -2.0, 8.0, (0.80, 0.82, 0.84), "plain"),
    # painted car bodies (parked cars): curved sheet metal, strongly reflective
    "car_paint": Material(0.70, -10.0, 4.0, (0.16, 0.22, 0.36), "plain"),
}


@dataclass(frozen=True)
class WallSpec(Schema):
    """An explicit straight wall: a box around the centre line ``start -> end`` (world, m)."""

    name: str
    start: tuple[float, float] = spec(min=-WORLD_EXTENT, max=WORLD_EXTENT)
    end: tuple[float, float] = spec(min=-WORLD_EXTENT, max=WORLD_EXTENT)
    thickness: float = spec(0.3, gt=0.0, max=5.0)
    height: float = spec(3.0, gt=0.0, max=50.0)
    base: float = spec(0.0, min=-10.0, max=50.0)
    material: str = "concrete"
    gaps: tuple[tuple[float, float], ...] = spec((), min=0.0)

    def _check(self) -> None:
        length = math.dist(self.start, self.end)
        if length < 1e-3:
            raise FieldError("end", "expected a wall at least 1 mm long (start and end coincide)")
        for i, (a, b) in enumerate(self.gaps):
            if not a < b:
                raise FieldError(f"gaps[{i}]", f"expected [from, to] with from < to, got [{a}, {b}]")
            if b > length:
                raise FieldError(f"gaps[{i}]", f"expected a gap within the wall's {length:.3f} m, got [{a}, {b}]")
        if self.gaps and _covered(self.gaps, length):
            raise FieldError("gaps", f"the gaps leave nothing of the {length:.3f} m wall")


def _covered(gaps: tuple[tuple[float, float], ...], length: float) -> bool:
    """Whether the gaps together cover all of ``[0, length]`` (to a millimetre)."""
    reach = 0.0
    for a, b in sorted(gaps):
        if a > reach + 1e-3:
            return False
        reach = max(reach, b)
    return reach >= length - 1e-3


@dataclass(frozen=True)
class ObjectSpec(Schema):
    """An extra static object: an oriented box, or a mesh file (OBJ/PLY/GLB/STL) read by trimesh.

    Box: ``position`` is the centre of its base, ``size`` its (length, width, height) before the
    rotation ``yaw_deg`` about z. Mesh: vertices are scaled by ``scale``, rotated by ``yaw_deg``
    and moved by ``position``; a relative ``path`` is relative to the scene file. ``kind`` chooses
    the labels its reflections get (``wall`` or ``object``).
    """

    name: str
    shape: str = spec("box", choices=("box", "mesh"))
    position: tuple[float, float, float] = spec((0.0, 0.0, 0.0), min=-WORLD_EXTENT, max=WORLD_EXTENT)
    size: tuple[float, float, float] = spec((1.0, 1.0, 1.0), gt=0.0, max=1000.0)
    yaw_deg: float = spec(0.0, min=-360.0, max=360.0)
    path: str = ""
    scale: float = spec(1.0, gt=0.0, max=1000.0)
    material: str = "concrete"
    kind: str = spec("object", choices=_REFLECTIVE_KINDS)

    def _check(self) -> None:
        if self.shape == "mesh" and not self.path:
            raise FieldError("path", "expected a mesh file path for shape = 'mesh'")
        if self.shape == "box" and self.path:
            raise FieldError("path", "only meshes take a path; use shape = 'mesh'")


@dataclass(frozen=True)
class SceneSpec(Schema):
    """A scene file: an optional parametric layout plus explicit walls and objects."""

    name: str
    layout: TJunction | None = None
    junction: Junction | None = None
    materials: dict[str, Material] = spec(factory=dict)
    walls: tuple[WallSpec, ...] = ()
    objects: tuple[ObjectSpec, ...] = ()
    ground_margin: float = spec(5.0, min=0.0, max=1000.0)

    def _check(self) -> None:
        if self.layout is None and self.junction is None and not self.walls and not self.objects:
            raise FieldError("layout", "a scene needs a layout, a junction, walls or objects")
        if self.layout is not None and self.junction is not None:
            raise FieldError("junction", "a scene has one layout: either [layout] (the T-junction testbed) or [junction]")
        known = set(BUILTIN_MATERIALS) | set(self.materials)
        uses = []
        for field, lay in (("layout", self.layout), ("junction", self.junction)):
            if lay is not None:
                uses.append((f"{field}.wall_material", lay.wall_material))
                uses += [(f"{field}.walls.{n}.material", o.material) for n, o in lay.walls.items() if o.material]
        uses += [(f"walls[{i}].material", w.material) for i, w in enumerate(self.walls)]
        uses += [(f"objects[{i}].material", o.material) for i, o in enumerate(self.objects)]
        for path, name in uses:
            if name not in known:
                raise FieldError(path, f"unknown material {name!r}; known materials: {', '.join(sorted(known))}")
        names = [w.name for w in self.walls] + [o.name for o in self.objects]
        for lay in (self.layout, self.junction):
            if lay is not None:
                names += list(lay._wall_names()) + [name for name, _, _ in lay.parked_boxes()]
        seen = set()
        for n in names:
            if n in seen:
                raise FieldError("walls", f"object name {n!r} is used twice")
            seen.add(n)


@dataclass(frozen=True)
class SceneObject:
    """One named object of a built scene."""

    name: str
    kind: str
    material_id: int


@dataclass(frozen=True)
class Reflectors:
    """Planar one-sided reflectors (vertical faces) as segments in the world xy plane.

    Attributes:
        p0, p1: (n, 2) segment end points, metres.
        normal: (n, 2) unit normal of the reflecting side.
        zmin, zmax: (n,) vertical extent of the face, metres.
        object_id, material_id: (n,) int indices into ``Scene.objects`` / ``Scene.materials``.
    """

    p0: np.ndarray
    p1: np.ndarray
    normal: np.ndarray
    zmin: np.ndarray
    zmax: np.ndarray
    object_id: np.ndarray
    material_id: np.ndarray

    def __len__(self) -> int:
        return len(self.p0)

    @property
    def segments(self) -> np.ndarray:
        """(n, 4) rows ``[x0, y0, x1, y1]``."""
        return np.concatenate([self.p0, self.p1], axis=1)

    @property
    def length(self) -> np.ndarray:
        return np.linalg.norm(self.p1 - self.p0, axis=1)


@dataclass(frozen=True)
class Solids:
    """The scene's closed vertical prisms (walls, boxes, convex meshes) as footprint edges.

    A ray that crosses an edge at a height between its prism's ``zmin`` and ``zmax`` enters or
    leaves the prism, so it hits the prism's mesh; the tracer uses this to discard reflector
    sequences that cannot be seen (:mod:`sim.beams`).

    Attributes:
        a, b: (e, 2) end points of every footprint edge, metres, world frame.
        zmin, zmax: (e,) vertical extent of the edge's prism, metres.
    """

    a: np.ndarray
    b: np.ndarray
    zmin: np.ndarray
    zmax: np.ndarray

    def __len__(self) -> int:
        return len(self.a)


@dataclass(frozen=True)
class Scene:
    """A built scene.

    Attributes:
        vertices: (V, 3) float64, world, metres. faces: (F, 3) int32.
        face_object, face_material: (F,) int32 per-triangle ids.
        objects: the named objects; materials: names, with ``material_specs`` their
            :class:`Material` and ``material_params`` (M, 3) rows
            ``[reflection, backscatter (linear), backscatter_exponent]``.
        reflectors: the reflecting faces. solids: the closed prisms that block rays.
        curbs: (k, 2, 2) road-facing sidewalk edges.
        bounds: ``[xmin, ymin, xmax, ymax]`` of the structures (ground excluded).
    """

    name: str
    source: str
    spec: SceneSpec
    vertices: np.ndarray
    faces: np.ndarray
    face_object: np.ndarray
    face_material: np.ndarray
    objects: tuple[SceneObject, ...]
    materials: tuple[str, ...]
    material_specs: tuple[Material, ...]
    material_params: np.ndarray
    reflectors: Reflectors
    solids: Solids
    curbs: np.ndarray
    curb_height: float
    bounds: np.ndarray

    def object_kind_ids(self) -> np.ndarray:
        """(n_objects,) index of each object's kind in :data:`OBJECT_KINDS`."""
        return np.array([OBJECT_KINDS.index(o.kind) for o in self.objects], dtype=np.int32)

    def mesh(self) -> "trimesh.Trimesh":
        """The whole scene as one trimesh (no processing, ids aligned with ``faces``)."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


#: Files of the built-in scenes: the paper's testbeds B1 and B2.
BUILTIN_SCENES = ("b1.toml", "b2.toml")


def builtin_scene(name: str) -> Path:
    """Path of a built-in scene file such as ``"b1.toml"``: package data of the installed
    package (in a source checkout, ``sim/scenes`` is the top-level ``scenes/`` folder)."""
    return Path(str(resources.files("sim") / "scenes" / name))


def layout_name(spec: SceneSpec) -> str:
    """The paper's name of a testbed layout, ``"B1"`` (frontal wall) or ``"B2"`` (open far side);
    a scene of any other layout goes by its own name."""
    if spec.layout is not None:
        return "B1" if spec.layout.far_side == "wall" else "B2"
    return spec.name
