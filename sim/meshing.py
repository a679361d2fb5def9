"""Building a scene: from a validated :class:`~sim.scene.SceneSpec` to its :class:`~sim.scene.Scene`.

Layouts, walls and objects become vertical prisms and meshes; their visible faces become the
planar reflector segments (faces inside another solid or hidden against a coplanar one are cut
away), their footprints the solids that actors must keep out of. World frame: the scene's own,
metres, z up.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

import numpy as np

from .geometry import convex_clip, cross2
from .layout import PARKED_CAR_MATERIAL, Junction, TJunction, WallOverride
from .scene import BUILTIN_MATERIALS, BUILTIN_SCENES, ObjectSpec, Reflectors, Scene, SceneObject, SceneSpec, Solids, WallSpec, builtin_scene
from .schema import ConfigError, from_dict, load_toml

if TYPE_CHECKING:  # trimesh takes half a second to import: only mesh files need it
    import trimesh

__all__ = ["build_scene", "load_scene", "load_scenes"]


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


def _pieces(length: float, gaps: tuple[tuple[float, float], ...], where: str) -> list[tuple[float, float]]:
    """Intervals of ``[0, length]`` left after removing the gaps; a gap past the wall's end, or
    gaps that leave nothing, are a :class:`ConfigError` naming ``where``."""
    for g0, g1 in gaps:
        if g1 > length + 1e-9:
            raise ConfigError(f"{where}: expected gaps within the wall's {length:.3f} m, got [{g0}, {g1}]")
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
    pieces = [(a, b) for a, b in pieces if b - a > 1e-6]
    if not pieces:
        raise ConfigError(f"{where}: the gaps leave nothing of the {length:.3f} m wall")
    return pieces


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
        for s0, s1 in _pieces(length, ov.gaps, f"{b.source}: field '{field}.walls.{wall.name}.gaps'"):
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
    for s0, s1 in _pieces(length, wall.gaps, f"{b.source}: wall {wall.name!r} field 'gaps'"):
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


def load_scene(path: str | Path) -> Scene:
    """Read, validate and build a scene file (TOML)."""
    path = Path(path)
    spec_ = from_dict(SceneSpec, load_toml(path), source=str(path))
    return build_scene(spec_, source=str(path))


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
