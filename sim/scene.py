"""Declarative scenes: T-junction layouts, explicit walls, extra objects and external meshes.

A scene file (TOML) is validated into a :class:`SceneSpec`; :func:`build_scene` turns it into a
:class:`Scene`: one triangle soup with per-triangle object and material ids (for Embree, the
camera and the lidar) plus the planar reflector segments (for the image-source radar tracer, the
labels and the NLOS rule). World frame: the scene's own, metres, z up. For the built-in
``t_junction`` layout the origin lies where the ego road's centre line meets the near face of
the crossing road; the ego drives along +x towards it, +y is left.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

import numpy as np

from .geometry import convex_clip, cross2
from .layout import PARKED_CAR_MATERIAL, T_JUNCTION_WALLS, Junction, TJunction, WallOverride
from .schema import ConfigError, FieldError, Schema, from_dict, load_toml, spec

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
    "load_scene",
    "build_scene",
    "BUILTIN_SCENES",
    "builtin_scene",
    "layout_name",
    "load_scenes",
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
    start: tuple[float, float]
    end: tuple[float, float]
    thickness: float = spec(0.3, gt=0.0, max=5.0)
    height: float = spec(3.0, gt=0.0, max=50.0)
    base: float = spec(0.0, min=-10.0, max=50.0)
    material: str = "concrete"
    gaps: tuple[tuple[float, float], ...] = spec((), min=0.0)

    def _check(self) -> None:
        if math.dist(self.start, self.end) < 1e-3:
            raise FieldError("end", "expected a wall at least 1 mm long (start and end coincide)")
        for i, (a, b) in enumerate(self.gaps):
            if not a < b:
                raise FieldError(f"gaps[{i}]", f"expected [from, to] with from < to, got [{a}, {b}]")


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
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    size: tuple[float, float, float] = spec((1.0, 1.0, 1.0), gt=0.0)
    yaw_deg: float = spec(0.0, min=-360.0, max=360.0)
    path: str = ""
    scale: float = spec(1.0, gt=0.0)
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


def load_scene(path: str | Path) -> Scene:
    """Read, validate and build a scene file (TOML)."""
    path = Path(path)
    spec_ = from_dict(SceneSpec, load_toml(path), source=str(path))
    return build_scene(spec_, source=str(path))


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


def load_scenes(paths: Iterable[str | Path] | None = None) -> dict[str, SceneSpec]:
    """Scene files by scene name (the built-in testbeds B1 and B2 without ``paths``); the
    scenario sampler needs roads, so each must have a ``[layout]`` or a ``[junction]``."""
    scenes: dict[str, SceneSpec] = {}
    for path in paths if paths is not None else [builtin_scene(n) for n in BUILTIN_SCENES]:
        spec_ = load_scene(path).spec
        if spec_.layout is None and spec_.junction is None:
            raise ConfigError(f"{path}: field 'layout': the scenario sampler needs roads, a [layout] or a [junction]")
        if spec_.name in scenes:
            raise ConfigError(f"{path}: a second scene named {spec_.name!r}; every scene needs its own name")
        scenes[spec_.name] = spec_
    return scenes


# --- building -------------------------------------------------------------------------------


@dataclass
class _Prism:
    """A vertical prism (convex footprint, counter-clockwise) belonging to an object."""

    object_id: int
    footprint: np.ndarray
    z0: float
    z1: float
    faces: bool = True  # its sides are reflectors (mesh prisms get theirs from the facets)


@dataclass
class _Builder:
    source: str
    material_index: dict[str, int]
    objects: list[SceneObject] = dataclasses.field(default_factory=list)
    vertices: list[np.ndarray] = dataclasses.field(default_factory=list)
    faces: list[np.ndarray] = dataclasses.field(default_factory=list)
    face_object: list[np.ndarray] = dataclasses.field(default_factory=list)
    prisms: list[_Prism] = dataclasses.field(default_factory=list)
    facets: list[tuple] = dataclasses.field(default_factory=list)
    curbs: list[np.ndarray] = dataclasses.field(default_factory=list)
    n_vertices: int = 0

    def add_object(self, name: str, kind: str, material: str) -> int:
        self.objects.append(SceneObject(name, kind, self.material_index[material]))
        return len(self.objects) - 1

    def add_mesh(self, object_id: int, vertices: np.ndarray, faces: np.ndarray) -> None:
        self.vertices.append(np.asarray(vertices, dtype=np.float64))
        self.faces.append(np.asarray(faces, dtype=np.int64) + self.n_vertices)
        self.face_object.append(np.full(len(faces), object_id, dtype=np.int32))
        self.n_vertices += len(vertices)

    def add_box(self, object_id: int, footprint: np.ndarray, z0: float, z1: float, reflective: bool) -> None:
        """A vertical box from a counter-clockwise 4-corner footprint."""
        bottom = np.column_stack([footprint, np.full(4, z0)])
        top = np.column_stack([footprint, np.full(4, z1)])
        verts = np.vstack([bottom, top])
        faces = [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7]]
        for i in range(4):
            j = (i + 1) % 4
            faces += [[i, j, 4 + j], [i, 4 + j, 4 + i]]
        self.add_mesh(object_id, verts, np.array(faces))
        if reflective:
            self.prisms.append(_Prism(object_id, footprint, z0, z1))


def _oriented_box(a: np.ndarray, b: np.ndarray, width: float, side: float) -> np.ndarray:
    """Counter-clockwise footprint of a box along ``a->b`` extending ``width`` to one side.

    ``side=+1`` extends to the left of ``a->b``, ``-1`` to the right, ``0`` centred.
    """
    d = (b - a) / np.linalg.norm(b - a)
    left = np.array([-d[1], d[0]])
    lo = {1.0: 0.0, -1.0: -width, 0.0: -width / 2}[float(side)]
    hi = lo + width
    return np.array([a + lo * left, b + lo * left, b + hi * left, a + hi * left])


def _pieces(length: float, gaps: tuple[tuple[float, float], ...]) -> list[tuple[float, float]]:
    """Intervals of ``[0, length]`` left after removing the gaps."""
    pieces = [(0.0, length)]
    for g0, g1 in gaps:
        out = []
        for a, b in pieces:
            if g1 <= a or g0 >= b:
                out.append((a, b))
                continue
            if g0 > a:
                out.append((a, g0))
            if g1 < b:
                out.append((g1, b))
        pieces = out
    return [(a, b) for a, b in pieces if b - a > 1e-6]


def _build_layout(b: _Builder, lay: TJunction | Junction, field: str) -> None:
    """The layout's walls (with their overrides), sidewalks, curbs and parked cars; ``field``
    names the layout in error messages."""
    for wall in lay.wall_lines():
        ov = lay.walls.get(wall.name, WallOverride())
        a, e, n = (np.array(v, dtype=float) for v in (wall.a, wall.b, wall.n))
        a, e = a - ov.offset * n, e - ov.offset * n
        d = (e - a) / np.linalg.norm(e - a)
        a, e = a + ov.trim_start * d, e - ov.trim_end * d
        if np.dot(e - a, d) <= 1e-3:
            raise ConfigError(f"{b.source}: field '{field}.walls.{wall.name}': trims leave no wall")
        if ov.angle_deg:
            mid = (a + e) / 2
            ang = math.radians(ov.angle_deg)
            rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
            a, e, n = mid + rot @ (a - mid), mid + rot @ (e - mid), rot @ n
        height = ov.height or lay.wall_height
        thick = ov.thickness or lay.wall_thickness
        material = ov.material or lay.wall_material
        oid = b.add_object(wall.name, "wall", material)
        length = float(np.linalg.norm(e - a))
        d = (e - a) / length
        # the box lies on the side of the face away from the road
        side = -1.0 if cross2(d, n) > 0 else 1.0
        for s0, s1 in _pieces(length, ov.gaps):
            b.add_box(oid, _ccw(_oriented_box(a + s0 * d, a + s1 * d, thick, side)), 0.0, height, True)
        if lay.sidewalk_width > 0 and lay.curb_height > 0:
            sid = b.add_object(f"{wall.name}_sidewalk", "sidewalk", "paving")
            e_walk = e + wall.walk * d
            foot = _ccw(_oriented_box(a, e_walk, lay.sidewalk_width, -side))
            b.add_box(sid, foot, 0.0, lay.curb_height, False)
            b.curbs.append(np.array([a + lay.sidewalk_width * n, e_walk + lay.sidewalk_width * n]))
    for name, foot, height in lay.parked_boxes():
        b.add_box(b.add_object(name, "object", PARKED_CAR_MATERIAL), _ccw(foot), 0.0, height, True)


def _ccw(poly: np.ndarray) -> np.ndarray:
    area = np.sum(cross2(poly, np.roll(poly, -1, axis=0)))
    return poly if area > 0 else poly[::-1].copy()


def _build_wall(b: _Builder, wall: WallSpec) -> None:
    oid = b.add_object(wall.name, "wall", wall.material)
    a, e = np.array(wall.start, float), np.array(wall.end, float)
    length = float(np.linalg.norm(e - a))
    d = (e - a) / length
    for s0, s1 in _pieces(length, wall.gaps):
        foot = _ccw(_oriented_box(a + s0 * d, a + s1 * d, wall.thickness, 0.0))
        b.add_box(oid, foot, wall.base, wall.base + wall.height, True)


def _build_object(b: _Builder, obj: ObjectSpec, scene_dir: Path, index: int) -> None:
    oid = b.add_object(obj.name, obj.kind, obj.material)
    yaw = math.radians(obj.yaw_deg)
    pos = np.array(obj.position, float)
    if obj.shape == "box":
        length, width, height = obj.size
        c, s = math.cos(yaw), math.sin(yaw)
        half = np.array([[-length / 2, -width / 2], [length / 2, -width / 2], [length / 2, width / 2], [-length / 2, width / 2]])
        foot = half @ np.array([[c, s], [-s, c]]) + pos[:2]
        b.add_box(oid, foot, pos[2], pos[2] + height, True)
        return
    path = Path(obj.path)
    if not path.is_absolute():
        path = scene_dir / path
    where = f"{b.source}: field 'objects[{index}].path'"
    import trimesh

    if not path.exists():
        raise ConfigError(f"{where}: mesh file {path} not found")
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise ConfigError(f"{where}: cannot read mesh {path}: {exc}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ConfigError(f"{where}: {path} holds no triangles")
    mesh = loaded.copy()
    mesh.merge_vertices()
    transform = trimesh.transformations.rotation_matrix(yaw, [0, 0, 1])
    transform[:3, :3] *= obj.scale
    transform[:3, 3] = pos
    mesh.apply_transform(transform)
    b.add_mesh(oid, mesh.vertices, mesh.faces)
    _mesh_reflectors(b, oid, mesh)


def _mesh_reflectors(b: _Builder, oid: int, mesh: "trimesh.Trimesh") -> None:
    """Vertical planar facets of a mesh become reflectors; a convex prism also clips others."""
    from scipy.spatial import ConvexHull

    normals = mesh.face_normals
    groups = [list(g) for g in mesh.facets]
    grouped = set(i for g in groups for i in g)
    groups += [[i] for i in range(len(mesh.faces)) if i not in grouped]
    two_sided = not mesh.is_watertight
    for g in groups:
        n3 = normals[g[0]]
        if abs(n3[2]) > 1e-6:
            continue
        n = n3[:2] / np.linalg.norm(n3[:2])
        verts = mesh.vertices[np.unique(mesh.faces[g])]
        tangent = np.array([-n[1], n[0]])
        s = verts[:, :2] @ tangent
        offset = float(np.mean(verts[:, :2] @ n))
        p0 = offset * n + s.min() * tangent
        p1 = offset * n + s.max() * tangent
        z0, z1 = float(verts[:, 2].min()), float(verts[:, 2].max())
        b.facets.append((oid, p0, p1, n, z0, z1))
        if two_sided:
            b.facets.append((oid, p1, p0, -n, z0, z1))
    vertical_or_flat = np.all((np.abs(normals[:, 2]) < 1e-6) | (np.abs(normals[:, 2]) > 1 - 1e-6))
    if mesh.is_watertight and mesh.is_convex and vertical_or_flat:
        xy = mesh.vertices[:, :2]
        hull = ConvexHull(xy)  # vertices come counter-clockwise in 2D
        z = mesh.vertices[:, 2]
        b.prisms.append(_Prism(oid, xy[hull.vertices], float(z.min()), float(z.max()), faces=False))


def _collect_faces(b: _Builder) -> list[tuple]:
    """Candidate reflectors: prism side faces (outward normals) and mesh facets."""
    faces = list(b.facets)
    for prism in (p for p in b.prisms if p.faces):
        poly = prism.footprint
        for i in range(len(poly)):
            p, q = poly[i], poly[(i + 1) % len(poly)]
            edge = q - p
            normal = np.array([edge[1], -edge[0]]) / np.linalg.norm(edge)
            faces.append((prism.object_id, p, q, normal, prism.z0, prism.z1))
    return faces


def _visible_parts(faces: list[tuple], prisms: list[_Prism], eps: float = 1e-9) -> list[tuple]:
    """Remove the parts of faces that lie inside or against other prisms (hidden faces).

    A face lying on a prism's boundary with the same outward normal (two objects sharing a face
    plane) is kept once, by the object with the lower id.
    """
    box_lo = np.array([p.footprint.min(axis=0) for p in prisms]).reshape(-1, 2) - eps
    box_hi = np.array([p.footprint.max(axis=0) for p in prisms]).reshape(-1, 2) + eps
    out = []
    for oid, p, q, n, z0, z1 in faces:
        intervals = [(0.0, 1.0)]
        # only prisms whose bounding boxes touch the face's can clip it
        near = np.all((box_lo <= np.maximum(p, q)) & (box_hi >= np.minimum(p, q)), axis=1)
        for i in np.nonzero(near)[0]:
            prism = prisms[i]
            if prism.z0 > z0 + eps or prism.z1 < z1 - eps:
                continue
            if prism.object_id == oid:
                continue
            poly = prism.footprint
            clip = convex_clip(p, q, poly, eps)
            if clip is None or clip[1] - clip[0] < 1e-9:
                continue
            if _coplanar_same_side(p, n, poly, eps) and oid < prism.object_id:
                continue
            intervals = _subtract(intervals, clip)
        length = float(np.linalg.norm(q - p))
        for a, c in intervals:
            if (c - a) * length > 1e-3:
                out.append((oid, p + a * (q - p), p + c * (q - p), n, z0, z1))
    return out


def _coplanar_same_side(p: np.ndarray, n: np.ndarray, poly: np.ndarray, eps: float) -> bool:
    for i in range(len(poly)):
        a, c = poly[i], poly[(i + 1) % len(poly)]
        edge = c - a
        outward = np.array([edge[1], -edge[0]]) / np.linalg.norm(edge)
        if outward @ n > 1 - 1e-9 and abs(outward @ (p - a)) < 10 * eps:
            return True
    return False


def _subtract(intervals: list[tuple[float, float]], cut: tuple[float, float]) -> list[tuple[float, float]]:
    out = []
    for a, b in intervals:
        if cut[1] <= a or cut[0] >= b:
            out.append((a, b))
            continue
        if cut[0] > a:
            out.append((a, cut[0]))
        if cut[1] < b:
            out.append((cut[1], b))
    return out


def _solids(prisms: list[_Prism]) -> Solids:
    """Every footprint edge of every prism, with the prism's vertical extent."""
    polys = [p.footprint for p in prisms]
    count = [len(f) for f in polys]
    return Solids(
        a=np.concatenate(polys + [np.zeros((0, 2))]),
        b=np.concatenate([np.roll(f, -1, axis=0) for f in polys] + [np.zeros((0, 2))]),
        zmin=np.repeat([p.z0 for p in prisms], count).astype(np.float64),
        zmax=np.repeat([p.z1 for p in prisms], count).astype(np.float64),
    )


def build_scene(spec_: SceneSpec, source: str = "<scene>") -> Scene:
    """Build meshes, ids and reflectors from a validated :class:`SceneSpec`."""
    materials = {**BUILTIN_MATERIALS, **spec_.materials}
    names = tuple(materials)
    b = _Builder(source=source, material_index={n: i for i, n in enumerate(names)})
    if spec_.layout is not None:
        _build_layout(b, spec_.layout, "layout")
    if spec_.junction is not None:
        _build_layout(b, spec_.junction, "junction")
    for wall in spec_.walls:
        _build_wall(b, wall)
    scene_dir = Path(source).parent
    for i, obj in enumerate(spec_.objects):
        _build_object(b, obj, scene_dir, i)

    struct_vertices = np.vstack(b.vertices)
    lo, hi = struct_vertices[:, :2].min(axis=0), struct_vertices[:, :2].max(axis=0)
    bounds = np.array([lo[0], lo[1], hi[0], hi[1]])
    m = spec_.ground_margin
    ground_id = b.add_object("road", "road", "asphalt")
    gx0, gy0, gx1, gy1 = lo[0] - m, lo[1] - m, hi[0] + m, hi[1] + m
    b.add_mesh(
        ground_id,
        np.array([[gx0, gy0, 0.0], [gx1, gy0, 0.0], [gx1, gy1, 0.0], [gx0, gy1, 0.0]]),
        np.array([[0, 1, 2], [0, 2, 3]]),
    )

    faces = _visible_parts(_collect_faces(b), b.prisms)
    refl = Reflectors(
        p0=np.array([f[1] for f in faces], dtype=np.float64).reshape(-1, 2),
        p1=np.array([f[2] for f in faces], dtype=np.float64).reshape(-1, 2),
        normal=np.array([f[3] for f in faces], dtype=np.float64).reshape(-1, 2),
        zmin=np.array([f[4] for f in faces], dtype=np.float64),
        zmax=np.array([f[5] for f in faces], dtype=np.float64),
        object_id=np.array([f[0] for f in faces], dtype=np.int32),
        material_id=np.array([b.objects[f[0]].material_id for f in faces], dtype=np.int32),
    )
    solids = _solids(b.prisms)
    face_object = np.concatenate(b.face_object)
    obj_material = np.array([o.material_id for o in b.objects], dtype=np.int32)
    params = np.array(
        [[mat.reflection, 10 ** (mat.backscatter_db / 10), mat.backscatter_exponent] for mat in materials.values()]
    )
    curb_height = spec_.layout.curb_height if spec_.layout is not None else 0.0
    return Scene(
        name=spec_.name,
        source=source,
        spec=spec_,
        vertices=np.vstack(b.vertices),
        faces=np.vstack(b.faces).astype(np.int32),
        face_object=face_object,
        face_material=obj_material[face_object],
        objects=tuple(b.objects),
        materials=names,
        material_specs=tuple(materials.values()),
        material_params=params,
        reflectors=refl,
        solids=solids,
        curbs=np.array(b.curbs, dtype=np.float64).reshape(-1, 2, 2),
        curb_height=curb_height,
        bounds=bounds,
    )
