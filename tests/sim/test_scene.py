"""Tests of the declarative scene builder (`sim.scene`).

Expected positions come from the TOML values (and the documented frame: origin where the ego
road's centre line meets the near face of the crossing road, ego along +x, +y left), or are
worked out by hand in the comments. Geometric checks cast rays against the built triangle mesh
with a small numpy Moller-Trumbore intersector written here, independent of the builder.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
import trimesh

from sim.schema import ConfigError
from sim.scene import Scene
from sim.meshing import load_scene

REPO = Path(__file__).resolve().parents[2]
B1 = REPO / "scenes" / "b1.toml"
B2 = REPO / "scenes" / "b2.toml"
PEER = REPO / "tests" / "fixtures" / "tjunction_peer_paths" / "scene.toml"
TOL = 1e-6


# --- helpers --------------------------------------------------------------------------------


def toml_layout(path: Path) -> dict:
    with path.open("rb") as fh:
        return tomllib.load(fh)["layout"]


def write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def rows(scene: Scene) -> list[dict]:
    """Reflectors as plain dicts with the object's name and the material's name."""
    r = scene.reflectors
    out = []
    for i in range(len(r)):
        out.append(
            dict(
                name=scene.objects[int(r.object_id[i])].name,
                p0=np.asarray(r.p0[i], float),
                p1=np.asarray(r.p1[i], float),
                n=np.asarray(r.normal[i], float),
                zmin=float(r.zmin[i]),
                zmax=float(r.zmax[i]),
                material=scene.materials[int(r.material_id[i])],
                length=float(np.linalg.norm(np.asarray(r.p1[i]) - np.asarray(r.p0[i]))),
            )
        )
    return out


def faces_on_line(scene: Scene, normal, axis: str, value: float, tol: float = 1e-4) -> list[dict]:
    """Reflectors with the given normal lying on the line ``x = value`` or ``y = value``.

    Each result gets ``lo``/``hi``: its extent along the other axis.
    """
    k = 0 if axis == "x" else 1
    other = 1 - k
    out = []
    for row in rows(scene):
        if not np.allclose(row["n"], normal, atol=1e-6):
            continue
        if abs(row["p0"][k] - value) > tol or abs(row["p1"][k] - value) > tol:
            continue
        lo, hi = sorted((row["p0"][other], row["p1"][other]))
        out.append({**row, "lo": lo, "hi": hi})
    return sorted(out, key=lambda r: r["lo"])


def spans(faces: list[dict]) -> list[tuple]:
    return [(f["name"], float(f["lo"]), float(f["hi"])) for f in faces]


def ray_distances(origins: np.ndarray, dirs: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """(R, T) distance along each ray to each triangle (Moller-Trumbore), inf where missed."""
    origins = np.asarray(origins, float).reshape(-1, 3)
    dirs = np.asarray(dirs, float).reshape(-1, 3)
    v0, v1, v2 = tris[:, 0], tris[:, 1], tris[:, 2]
    e1, e2 = v1 - v0, v2 - v0
    p = np.cross(dirs[:, None, :], e2[None, :, :])
    det = np.einsum("rtk,tk->rt", p, e1)
    ok = np.abs(det) > 1e-14
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origins[:, None, :] - v0[None, :, :]
    u = np.einsum("rtk,rtk->rt", s, p) * inv
    q = np.cross(s, e1[None, :, :])
    v = np.einsum("rtk,rk->rt", q, dirs) * inv
    t = np.einsum("rtk,tk->rt", q, e2) * inv
    eps = 1e-9
    hit = ok & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps) & (t > 1e-9)
    return np.where(hit, t, np.inf)


def triangles(scene: Scene) -> np.ndarray:
    return np.asarray(scene.vertices, float)[np.asarray(scene.faces)]


def solid_ids(scene: Scene) -> list[int]:
    """Objects that are closed solids (everything but the ground plane)."""
    return [i for i, o in enumerate(scene.objects) if o.kind != "road"]


# a generic direction (no symmetry with the axis-aligned or 10/30-degree test geometry)
_PARITY_DIR = np.array([0.3141, 0.2718, 0.9110]) / np.linalg.norm([0.3141, 0.2718, 0.9110])


def inside(scene: Scene, points: np.ndarray) -> np.ndarray:
    """(P, n_objects) bool: point strictly inside each object's closed surface (ray parity)."""
    points = np.asarray(points, float).reshape(-1, 3)
    dist = ray_distances(points, np.tile(_PARITY_DIR, (len(points), 1)), triangles(scene))
    hits = np.isfinite(dist).astype(np.int64)
    onehot = np.zeros((len(scene.faces), len(scene.objects)), dtype=np.int64)
    onehot[np.arange(len(scene.faces)), np.asarray(scene.face_object)] = 1
    return (hits @ onehot) % 2 == 1


def midpoints3(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    r = scene.reflectors
    mid = (np.asarray(r.p0) + np.asarray(r.p1)) / 2
    z = (np.asarray(r.zmin) + np.asarray(r.zmax)) / 2
    mid3 = np.column_stack([mid, z])
    n3 = np.column_stack([np.asarray(r.normal), np.zeros(len(r))])
    return mid3, n3


# --- scenes used by several tests -------------------------------------------------------------

OVR_BASE = """\
name = "ovr"
[layout]
far_side = "wall"
road_width = 6.0
cross_road_width = 8.0
approach_length = 20.0
branch_length = 15.0
wall_height = 4.0
wall_thickness = 0.5
sidewalk_width = 1.0
curb_height = 0.15
"""
# from OVR_BASE: ego faces at y = +-3, corner faces at x = 0, frontal face at x = 8,
# half extent = 6/2 + 15 = 18, so the frontal wall runs from y = -18 (start) to y = +18.


def _mixed_scene_text() -> str:
    # b1-like layout with a rotated, gapped frontal wall plus explicit walls, boxes and a mesh,
    # all placed behind the ego road's right wall (x in [-27.4, -0.3], y < -3.05) where it's free.
    return (
        OVR_BASE
        + """
[layout.walls.frontal]
angle_deg = 10.0
gaps = [[20.0, 25.0]]

[[walls]]
name = "w1"
start = [-18.0, -10.0]
end = [-8.0, -10.0]
thickness = 0.4
height = 3.0
gaps = [[4.0, 6.0]]

[[objects]]
name = "leaning"
position = [-13.0, -8.8, 0.0]
size = [2.0, 2.0, 3.0]

[[objects]]
name = "crate"
position = [-12.0, -15.0, 0.5]
size = [4.0, 2.0, 1.5]
yaw_deg = 30.0

[[objects]]
name = "meshbox"
shape = "mesh"
path = "meshes/box.ply"
position = [-20.0, -15.0, 1.0]
material = "metal"
"""
    )


@pytest.fixture(scope="module")
def mixed_scene(tmp_path_factory) -> Scene:
    d = tmp_path_factory.mktemp("mixed")
    (d / "meshes").mkdir()
    trimesh.creation.box(extents=(2.0, 1.0, 2.0)).export(d / "meshes" / "box.ply")
    return load_scene(write(d, _mixed_scene_text()))


@pytest.fixture(scope="module")
def b1() -> Scene:
    return load_scene(B1)


@pytest.fixture(scope="module")
def b2() -> Scene:
    return load_scene(B2)


@pytest.fixture(scope="module")
def peer() -> Scene:
    return load_scene(PEER)


GEOMETRY_SCENES = ["b1", "b2", "peer", "mixed_scene"]


# --- B1 / B2 layouts -------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["b1", "b2"])
def test_testbed_bounds(which, request):
    scene = request.getfixturevalue(which)
    path = B1 if which == "b1" else B2
    lay = toml_layout(path)
    half = lay["road_width"] / 2 + lay["branch_length"]
    # bounds from the structure vertices (ground excluded), independent of ``scene.bounds``
    struct = np.isin(scene.face_object, solid_ids(scene))
    v = np.asarray(scene.vertices)[np.unique(np.asarray(scene.faces)[struct])]
    lo, hi = v[:, :2].min(axis=0), v[:, :2].max(axis=0)
    np.testing.assert_allclose(scene.bounds, [lo[0], lo[1], hi[0], hi[1]], atol=1e-9)
    ext_x, ext_y = hi - lo
    # the paper's testbed is about 53.5 m (y) x 33.5 m (x)
    assert abs(ext_y - 53.5) <= 1.5
    assert ext_y == pytest.approx(2 * half, abs=1e-6)
    assert lo[0] == pytest.approx(-lay["approach_length"], abs=1e-6)
    if which == "b1":
        assert abs(ext_x - 33.5) <= 1.5
        # from the start of the ego road to the back of the frontal wall
        assert ext_x == pytest.approx(lay["approach_length"] + lay["cross_road_width"] + lay["wall_thickness"], abs=1e-6)
    else:
        # B2 adds the open opposite road beyond the crossing road
        assert hi[0] == pytest.approx(lay["cross_road_width"] + lay["far_road_length"], abs=1e-6)


@pytest.mark.parametrize("path", [B1, B2], ids=["b1", "b2"])
def test_roads_are_5_5_m_between_wall_faces(path):
    scene = load_scene(path)
    lay = toml_layout(path)
    w, wc, t, h = lay["road_width"], lay["cross_road_width"], lay["wall_thickness"], lay["wall_height"]
    half = w / 2 + lay["branch_length"]
    assert w == 5.5 and wc == 5.5

    # ego road walls, facing the road; on the same lines lie the corner walls' end faces
    left_line = faces_on_line(scene, (0, -1), "y", w / 2)
    right_line = faces_on_line(scene, (0, 1), "y", -w / 2)
    left = [f for f in left_line if f["hi"] <= 0 + TOL and f["lo"] < -t - TOL]
    right = [f for f in right_line if f["hi"] <= 0 + TOL and f["lo"] < -t - TOL]
    assert [f["name"] for f in left] == ["ego_left"]
    assert [f["name"] for f in right] == ["ego_right"]
    for f in left + right:
        assert f["lo"] == pytest.approx(-lay["approach_length"], abs=TOL)
        assert -t - TOL <= f["hi"] <= TOL  # reaches the corner wall (which is t thick)
        assert f["zmin"] == pytest.approx(0.0) and f["zmax"] == pytest.approx(h)
    assert left[0]["p0"][1] - right[0]["p0"][1] == pytest.approx(5.5, abs=TOL)
    # the wall line along the ego road is closed from the road's start up to the corner x = 0
    for line in (left_line, right_line):
        covered = [(f["lo"], f["hi"]) for f in line if f["hi"] <= TOL]
        assert covered[0][0] == pytest.approx(-lay["approach_length"], abs=TOL)
        assert covered[-1][1] == pytest.approx(0.0, abs=TOL)
        for (_, h0), (l1, _) in zip(covered, covered[1:]):
            assert l1 == pytest.approx(h0, abs=TOL)

    near = faces_on_line(scene, (1, 0), "x", 0.0)  # near face of the crossing road, facing +x
    assert sorted(f["name"] for f in near) == ["corner_left", "corner_right"]
    by = {f["name"]: f for f in near}
    assert by["corner_left"]["lo"] == pytest.approx(w / 2, abs=TOL)
    assert by["corner_left"]["hi"] == pytest.approx(half, abs=TOL)
    assert by["corner_right"]["lo"] == pytest.approx(-half, abs=TOL)
    assert by["corner_right"]["hi"] == pytest.approx(-w / 2, abs=TOL)

    far = faces_on_line(scene, (-1, 0), "x", wc)  # far face of the crossing road, facing -x
    assert far, "no far face of the crossing road"
    assert far[0]["p0"][0] - near[0]["p0"][0] == pytest.approx(5.5, abs=TOL)
    assert min(f["lo"] for f in far) == pytest.approx(-half, abs=TOL)
    assert max(f["hi"] for f in far) == pytest.approx(half, abs=TOL)


def test_b1_frontal_wall_closes_line_of_sight(b1):
    lay = toml_layout(B1)
    wc = lay["cross_road_width"]
    half = lay["road_width"] / 2 + lay["branch_length"]
    far = faces_on_line(b1, (-1, 0), "x", wc)
    crossing = [f for f in far if f["lo"] < 0 < f["hi"]]
    assert len(crossing) == 1
    f = crossing[0]
    assert f["name"] == "frontal" and f["material"] == "steel_sheet"
    assert f["lo"] == pytest.approx(-half, abs=TOL) and f["hi"] == pytest.approx(half, abs=TOL)
    # a ray down the ego road's centre line stops on the frontal wall at x = cross_road_width
    d = ray_distances([[-10.0, 0.0, 1.5]], [[1.0, 0.0, 0.0]], triangles(b1))[0]
    k = int(np.argmin(d))
    assert d[k] == pytest.approx(10.0 + wc, abs=1e-9)
    assert b1.objects[b1.face_object[k]].name == "frontal"


def test_b2_opposite_road_open_with_far_walls(b2):
    lay = toml_layout(B2)
    w, wc, wf, t = lay["road_width"], lay["cross_road_width"], lay["far_road_width"], lay["wall_thickness"]
    half = w / 2 + lay["branch_length"]
    # nothing crosses the ego road's centre line ahead of the ego
    for f in rows(b2):
        (x0, y0), (x1, y1) = f["p0"], f["p1"]
        if (y0 - 0.0) * (y1 - 0.0) <= 0 and max(x0, x1) > -lay["approach_length"] + TOL:
            pytest.fail(f"reflector of {f['name']} crosses y = 0 at {f['p0']} -> {f['p1']}")
    d = ray_distances([[-10.0, 0.0, 1.5]], [[1.0, 0.0, 0.0]], triangles(b2))[0]
    assert np.all(np.isinf(d)), "the straight-on road should be open"
    # no face at x = wc spans y = 0; the far face is split around the opposite road
    far = faces_on_line(b2, (-1, 0), "x", wc)
    assert not [f for f in far if f["lo"] < 0 < f["hi"]]
    by = {f["name"]: f for f in far}
    assert set(by) == {"frontal_left", "frontal_right"}
    assert by["frontal_left"]["lo"] == pytest.approx(wf / 2, abs=TOL)
    assert by["frontal_left"]["hi"] == pytest.approx(half, abs=TOL)
    assert by["frontal_right"]["lo"] == pytest.approx(-half, abs=TOL)
    assert by["frontal_right"]["hi"] == pytest.approx(-wf / 2, abs=TOL)
    assert by["frontal_left"]["material"] == by["frontal_right"]["material"] == "steel_sheet"
    # far-road walls: faces at y = +-wf/2 beyond the crossing road, 5.5 m apart
    fl_line = [f for f in faces_on_line(b2, (0, -1), "y", wf / 2) if f["lo"] >= wc - TOL]
    fr_line = [f for f in faces_on_line(b2, (0, 1), "y", -wf / 2) if f["lo"] >= wc - TOL]
    # (the frontal walls' end faces, x in [wc, wc + t], lie on the same lines)
    fl = [f for f in fl_line if f["hi"] > wc + t + TOL]
    fr = [f for f in fr_line if f["hi"] > wc + t + TOL]
    assert [f["name"] for f in fl] == ["far_left"]
    assert [f["name"] for f in fr] == ["far_right"]
    for f in fl + fr:
        assert wc - TOL <= f["lo"] <= wc + t + TOL  # starts at the frontal walls' boxes
        assert f["hi"] == pytest.approx(wc + lay["far_road_length"], abs=TOL)
    assert fl[0]["p0"][1] - fr[0]["p0"][1] == pytest.approx(5.5, abs=TOL)
    # the far road's wall lines are closed from the crossing road's far face onwards
    for line in (fl_line, fr_line):
        assert line[0]["lo"] == pytest.approx(wc, abs=TOL)
        for a, c in zip(line, line[1:]):
            assert c["lo"] == pytest.approx(a["hi"], abs=TOL)


# --- independent geometric checks of the built meshes -------------------------------------------


@pytest.mark.parametrize("which", GEOMETRY_SCENES)
def test_reflector_midpoints_lie_on_exposed_mesh_faces(which, request):
    scene = request.getfixturevalue(which)
    assert len(scene.reflectors) > 0
    mid3, n3 = midpoints3(scene)
    origins = mid3 + 1.0 * n3
    d = ray_distances(origins, -n3, triangles(scene))
    first = d.min(axis=1)
    k = d.argmin(axis=1)
    np.testing.assert_allclose(first, 1.0, atol=1e-6)
    # the triangle hit belongs to the reflector's own object
    np.testing.assert_array_equal(np.asarray(scene.face_object)[k], np.asarray(scene.reflectors.object_id))
    # cross-check with trimesh's own intersector on the scene mesh
    locs, index_ray, _ = scene.mesh().ray.intersects_location(origins, -n3, multiple_hits=False)
    assert sorted(index_ray.tolist()) == list(range(len(origins)))
    dist = np.linalg.norm(locs - origins[index_ray], axis=1)
    np.testing.assert_allclose(dist, 1.0, atol=1e-3)


@pytest.mark.parametrize("which", GEOMETRY_SCENES)
def test_no_reflector_inside_or_against_another_solid(which, request):
    scene = request.getfixturevalue(which)
    mid3, n3 = midpoints3(scene)
    oid = np.asarray(scene.reflectors.object_id)
    solids = solid_ids(scene)
    # the midpoint itself is not strictly inside any other object
    ins_mid = inside(scene, mid3)
    for r in range(len(mid3)):
        for o in solids:
            if o != oid[r]:
                assert not ins_mid[r, o], (r, scene.objects[oid[r]].name, scene.objects[o].name)
    # and the free side is free: 1 mm in front of every reflector is outside every solid, so no
    # face lies flush against another box (hidden faces were removed)
    ins_front = inside(scene, mid3 + 1e-3 * n3)[:, solids]
    bad = np.argwhere(ins_front)
    assert len(bad) == 0, [(scene.objects[oid[r]].name, scene.objects[solids[o]].name) for r, o in bad]


@pytest.mark.parametrize("which", GEOMETRY_SCENES)
def test_normals_unit_and_pointing_out_of_the_solid(which, request):
    scene = request.getfixturevalue(which)
    r = scene.reflectors
    np.testing.assert_allclose(np.linalg.norm(r.normal, axis=1), 1.0, atol=1e-12)
    # vertical faces: the normal is perpendicular to the segment
    seg = np.asarray(r.p1) - np.asarray(r.p0)
    np.testing.assert_allclose(np.sum(seg * r.normal, axis=1), 0.0, atol=1e-6)
    assert np.all(np.asarray(r.zmax) > np.asarray(r.zmin))
    mid3, n3 = midpoints3(scene)
    oid = np.asarray(r.object_id)
    behind = inside(scene, mid3 - 1e-2 * n3)
    ahead = inside(scene, mid3 + 1e-2 * n3)
    rr = np.arange(len(oid))
    assert np.all(behind[rr, oid]), "a point just behind a reflector should be inside its object"
    assert not np.any(ahead[rr, oid]), "a point just in front of a reflector should be outside its object"


# --- per-triangle ids -----------------------------------------------------------------------


@pytest.mark.parametrize("which", GEOMETRY_SCENES)
def test_per_triangle_ids_valid(which, request):
    scene = request.getfixturevalue(which)
    nf = len(scene.faces)
    assert scene.faces.shape == (nf, 3)
    assert scene.face_object.shape == (nf,) and scene.face_material.shape == (nf,)
    assert scene.face_object.min() >= 0 and scene.face_object.max() < len(scene.objects)
    assert scene.face_material.min() >= 0 and scene.face_material.max() < len(scene.materials)
    assert scene.faces.min() >= 0 and scene.faces.max() < len(scene.vertices)
    # every object owns triangles
    assert set(np.unique(scene.face_object).tolist()) == set(range(len(scene.objects)))
    assert scene.material_params.shape == (len(scene.materials), 3)
    r = scene.reflectors
    assert r.object_id.min() >= 0 and r.object_id.max() < len(scene.objects)
    assert r.material_id.min() >= 0 and r.material_id.max() < len(scene.materials)


def test_b1_materials_per_triangle(b1):
    lay = toml_layout(B1)
    wc, t = lay["cross_road_width"], lay["wall_thickness"]
    names = np.array([o.name for o in b1.objects])[b1.face_object]
    mats = np.array(b1.materials)[b1.face_material]
    frontal = names == "frontal"
    assert frontal.sum() >= 12  # a box has 12 triangles
    assert set(mats[frontal]) == {"steel_sheet"}
    # the frontal triangles really are the frontal wall's box: x in [wc, wc + t]
    v = np.asarray(b1.vertices)[np.asarray(b1.faces)[frontal]]
    assert v[..., 0].min() == pytest.approx(wc) and v[..., 0].max() == pytest.approx(wc + t)
    for wall in ("ego_left", "ego_right", "corner_left", "corner_right"):
        assert set(mats[names == wall]) == {lay["wall_material"]}
    assert set(mats[names == "road"]) == {"asphalt"}
    assert {f["material"] for f in rows(b1) if f["name"] == "frontal"} == {"steel_sheet"}
    assert {f["material"] for f in rows(b1) if f["name"] != "frontal"} == {lay["wall_material"]}


# --- layout overrides -----------------------------------------------------------------------


def test_override_offset_moves_frontal_face_away_from_road(tmp_path):
    base = load_scene(write(tmp_path, OVR_BASE, "base.toml"))
    moved = load_scene(write(tmp_path, OVR_BASE + "[layout.walls.frontal]\noffset = 1.0\n", "moved.toml"))
    assert [f["name"] for f in faces_on_line(base, (-1, 0), "x", 8.0)] == ["frontal"]
    assert faces_on_line(moved, (-1, 0), "x", 8.0) == []
    f = faces_on_line(moved, (-1, 0), "x", 9.0)  # 1 m further from the road (which is at x < 8)
    assert [x["name"] for x in f] == ["frontal"]
    assert f[0]["lo"] == pytest.approx(-18.0) and f[0]["hi"] == pytest.approx(18.0)
    # its back face moves too (thickness 0.5)
    assert [x["name"] for x in faces_on_line(moved, (1, 0), "x", 9.5)] == ["frontal"]
    # other walls stay
    assert [x["name"] for x in faces_on_line(moved, (1, 0), "x", 0.0)] == ["corner_right", "corner_left"]


def test_override_angle_rotates_frontal_reflector(tmp_path):
    scene = load_scene(write(tmp_path, OVR_BASE + "[layout.walls.frontal]\nangle_deg = 10\n"))
    frontal = [f for f in rows(scene) if f["name"] == "frontal"]
    # the road-facing face is the long one whose normal points mostly towards -x
    road = [f for f in frontal if f["n"][0] < -0.5]
    assert len(road) == 1
    f = road[0]
    a = math.radians(10.0)
    # normal (-1, 0) turned counter-clockwise by 10 degrees
    np.testing.assert_allclose(f["n"], [-math.cos(a), -math.sin(a)], atol=1e-9)
    d = (f["p1"] - f["p0"]) / f["length"]
    assert math.degrees(math.acos(abs(d[1]))) == pytest.approx(10.0, abs=1e-9)
    # rotated about the middle of the face, which stays at (8, 0); the length is unchanged
    np.testing.assert_allclose((f["p0"] + f["p1"]) / 2, [8.0, 0.0], atol=1e-9)
    assert f["length"] == pytest.approx(36.0)
    top = f["p0"] if f["p0"][1] > f["p1"][1] else f["p1"]
    np.testing.assert_allclose(top, [8.0 - 18.0 * math.sin(a), 18.0 * math.cos(a)], atol=1e-9)


def test_override_gap_splits_frontal_wall(tmp_path):
    scene = load_scene(write(tmp_path, OVR_BASE + "[layout.walls.frontal]\ngaps = [[20.0, 25.0]]\n"))
    # the frontal wall starts at y = -18: the gap is y in [-18 + 20, -18 + 25] = [2, 7]
    road = faces_on_line(scene, (-1, 0), "x", 8.0)
    assert [f["name"] for f in road] == ["frontal", "frontal"]
    assert road[0]["lo"] == pytest.approx(-18.0) and road[0]["hi"] == pytest.approx(2.0)
    assert road[1]["lo"] == pytest.approx(7.0) and road[1]["hi"] == pytest.approx(18.0)
    assert road[1]["lo"] - road[0]["hi"] == pytest.approx(5.0)
    # the opening's sides are reflectors facing into the gap, one wall thickness long
    end_lo = [f for f in faces_on_line(scene, (0, 1), "y", 2.0) if f["name"] == "frontal"]
    end_hi = [f for f in faces_on_line(scene, (0, -1), "y", 7.0) if f["name"] == "frontal"]
    assert len(end_lo) == 1 and len(end_hi) == 1
    assert end_lo[0]["lo"] == pytest.approx(8.0) and end_lo[0]["hi"] == pytest.approx(8.5)
    assert end_hi[0]["length"] == pytest.approx(0.5)
    # rays through the opening pass; rays beside it hit the frontal wall at x = 8
    tris = triangles(scene)
    d = ray_distances([[4.0, 4.5, 2.0], [4.0, 0.0, 2.0], [4.0, 10.0, 2.0]], [[1.0, 0.0, 0.0]] * 3, tris)
    assert np.all(np.isinf(d[0]))
    assert d[1].min() == pytest.approx(4.0) and d[2].min() == pytest.approx(4.0)


def test_sidewalk_width_zero_gives_no_curbs(tmp_path):
    with_walk = load_scene(write(tmp_path, OVR_BASE, "walk.toml"))
    assert len(with_walk.curbs) > 0
    # the ego-left curb is one sidewalk width (1.0) in front of the wall face at y = 3
    ys = sorted({round(float(c[0][1]), 9) for c in with_walk.curbs if abs(c[0][1] - c[1][1]) < 1e-9})
    assert 2.0 in ys and -2.0 in ys
    assert with_walk.curb_height == pytest.approx(0.15)
    text = OVR_BASE.replace("sidewalk_width = 1.0", "sidewalk_width = 0.0")
    assert text != OVR_BASE
    scene = load_scene(write(tmp_path, text, "nowalk.toml"))
    assert scene.curbs.shape == (0, 2, 2)
    assert not [o for o in scene.objects if o.kind == "sidewalk"]


# --- explicit walls and objects ---------------------------------------------------------------


def test_box_object_gives_four_reflectors(tmp_path):
    scene = load_scene(
        write(
            tmp_path,
            'name = "box"\n[[objects]]\nname = "crate"\nposition = [3.0, 4.0, 0.5]\n'
            "size = [4.0, 2.0, 1.5]\nyaw_deg = 30.0\n",
        )
    )
    fs = rows(scene)
    assert len(fs) == 4 and {f["name"] for f in fs} == {"crate"}
    assert sorted(f["length"] for f in fs) == pytest.approx([2.0, 2.0, 4.0, 4.0])
    a = math.radians(30.0)
    axis = np.array([math.cos(a), math.sin(a)])  # length direction
    side = np.array([-math.sin(a), math.cos(a)])  # width direction
    centre = np.array([3.0, 4.0])
    expected = {  # outward normal -> face centre
        (1,): (axis, centre + 2.0 * axis),
        (-1,): (-axis, centre - 2.0 * axis),
        (2,): (side, centre + 1.0 * side),
        (-2,): (-side, centre - 1.0 * side),
    }
    for normal, c in expected.values():
        match = [f for f in fs if np.allclose(f["n"], normal, atol=1e-9)]
        assert len(match) == 1
        np.testing.assert_allclose((match[0]["p0"] + match[0]["p1"]) / 2, c, atol=1e-9)
        want = 2.0 if abs(normal @ axis) > 0.5 else 4.0
        assert match[0]["length"] == pytest.approx(want)
    assert all(f["zmin"] == pytest.approx(0.5) and f["zmax"] == pytest.approx(2.0) for f in fs)


def test_touching_boxes_share_no_reflector(tmp_path):
    scene = load_scene(
        write(
            tmp_path,
            'name = "two"\n'
            '[[objects]]\nname = "a"\nposition = [0.0, 0.0, 0.0]\nsize = [2.0, 2.0, 2.0]\n'
            '[[objects]]\nname = "b"\nposition = [2.0, 0.0, 0.0]\nsize = [2.0, 2.0, 2.0]\n',
        )
    )
    # a spans x in [-1, 1], b spans x in [1, 3]: they touch on x = 1
    fs = rows(scene)
    on_contact = [f for f in fs if abs(f["p0"][0] - 1.0) < 1e-9 and abs(f["p1"][0] - 1.0) < 1e-9]
    assert on_contact == []
    assert len(fs) == 6
    assert sorted((f["name"], round(float(f["n"][0]), 6), round(float(f["n"][1]), 6)) for f in fs) == sorted(
        [("a", -1.0, 0.0), ("a", 0.0, 1.0), ("a", 0.0, -1.0), ("b", 1.0, 0.0), ("b", 0.0, 1.0), ("b", 0.0, -1.0)]
    )
    assert all(f["length"] == pytest.approx(2.0) for f in fs)


def test_explicit_wall_with_gap_and_touching_box(tmp_path):
    scene = load_scene(
        write(
            tmp_path,
            'name = "w"\n'
            '[[walls]]\nname = "w"\nstart = [0.0, 0.0]\nend = [10.0, 0.0]\nthickness = 0.4\nheight = 3.0\n'
            "gaps = [[7.0, 8.0]]\n"
            '[[objects]]\nname = "box"\nposition = [3.0, 1.2, 0.0]\nsize = [2.0, 2.0, 3.0]\n',
        )
    )
    # wall: y in [-0.2, 0.2], pieces x in [0, 7] and [8, 10]; box: x in [2, 4], y in [0.2, 2.2]
    north = faces_on_line(scene, (0, 1), "y", 0.2)
    assert spans(north) == [
        ("w", pytest.approx(0.0), pytest.approx(2.0)),
        ("w", pytest.approx(4.0), pytest.approx(7.0)),
        ("w", pytest.approx(8.0), pytest.approx(10.0)),
    ]
    south = faces_on_line(scene, (0, -1), "y", -0.2)
    assert spans(south) == [
        ("w", pytest.approx(0.0), pytest.approx(7.0)),
        ("w", pytest.approx(8.0), pytest.approx(10.0)),
    ]
    assert faces_on_line(scene, (0, -1), "y", 0.2) == []  # the box's face against the wall is hidden
    ends = [f for f in rows(scene) if f["name"] == "w" and abs(f["n"][1]) < 1e-9]
    got = sorted((float(f["p0"][0]), float(f["n"][0])) for f in ends)
    assert got == [
        (pytest.approx(0.0), -1.0),
        (pytest.approx(7.0), 1.0),
        (pytest.approx(8.0), -1.0),
        (pytest.approx(10.0), 1.0),
    ]
    assert all(f["length"] == pytest.approx(0.4) for f in ends)
    assert len([f for f in rows(scene) if f["name"] == "box"]) == 3


def test_explicit_wall_base_and_height(tmp_path):
    scene = load_scene(
        write(tmp_path, 'name = "w"\n[[walls]]\nname = "w"\nstart = [0.0, 0.0]\nend = [0.0, 5.0]\nbase = 1.0\nheight = 2.5\n')
    )
    fs = rows(scene)
    assert len(fs) == 4
    assert all(f["zmin"] == pytest.approx(1.0) and f["zmax"] == pytest.approx(3.5) for f in fs)
    # default thickness 0.3 centred on x = 0
    assert [f["name"] for f in faces_on_line(scene, (1, 0), "x", 0.15)] == ["w"]
    assert [f["name"] for f in faces_on_line(scene, (-1, 0), "x", -0.15)] == ["w"]


def test_mesh_object_relative_path_and_vertical_faces(tmp_path, monkeypatch):
    (tmp_path / "meshes").mkdir()
    trimesh.creation.box(extents=(2.0, 1.0, 3.0)).export(tmp_path / "meshes" / "crate.ply")
    path = write(
        tmp_path,
        'name = "m"\n[[objects]]\nname = "crate"\nshape = "mesh"\npath = "meshes/crate.ply"\n'
        'position = [10.0, 5.0, 3.0]\nyaw_deg = 90.0\nscale = 2.0\nmaterial = "metal"\n',
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # the mesh path is relative to the scene file, not the cwd
    scene = load_scene(path)
    # scaled extents (4, 2, 6), turned 90 degrees: x in [9, 11], y in [3, 7], z in [0, 6]
    fs = rows(scene)
    assert len(fs) == 4 and {f["name"] for f in fs} == {"crate"}
    assert {f["material"] for f in fs} == {"metal"}
    got = sorted((round(float(f["n"][0]), 6), round(float(f["n"][1]), 6), round(f["length"], 6)) for f in fs)
    assert got == sorted([(1.0, 0.0, 4.0), (-1.0, 0.0, 4.0), (0.0, 1.0, 2.0), (0.0, -1.0, 2.0)])
    assert [f["name"] for f in faces_on_line(scene, (1, 0), "x", 11.0)] == ["crate"]
    assert [f["name"] for f in faces_on_line(scene, (-1, 0), "x", 9.0)] == ["crate"]
    assert [f["name"] for f in faces_on_line(scene, (0, 1), "y", 7.0)] == ["crate"]
    assert [f["name"] for f in faces_on_line(scene, (0, -1), "y", 3.0)] == ["crate"]
    assert all(f["zmin"] == pytest.approx(0.0) and f["zmax"] == pytest.approx(6.0) for f in fs)
    oid = [o.name for o in scene.objects].index("crate")
    assert (scene.face_object == oid).sum() == 12


# --- the peer fixture -----------------------------------------------------------------------


def test_peer_fixture_has_18_reflectors(peer):
    # The PLY boxes (3 m tall):
    #   ego_left  x [-20, 10],  y [2.75, 3.05]     ego_right x [-20, 10], y [-3.05, -2.75]
    #   cross_wl  x [9.7, 10],  y [3.05, 20]       cross_wr  x [9.7, 10], y [-20, -3.05]
    #   frontal   x [15.5, 15.8], y [-20, 20]
    meshes = PEER.parent / "meshes"
    expect_bounds = {
        "ego_left": [[-20, 2.75, 0], [10, 3.05, 3]],
        "ego_right": [[-20, -3.05, 0], [10, -2.75, 3]],
        "cross_wl": [[9.7, 3.05, 0], [10, 20, 3]],
        "cross_wr": [[9.7, -20, 0], [10, -3.05, 3]],
        "frontal": [[15.5, -20, 0], [15.8, 20, 3]],
    }
    for name, bounds in expect_bounds.items():
        m = trimesh.load(meshes / f"{name}.ply", process=False)
        np.testing.assert_allclose(m.bounds, bounds, atol=1e-6)
    # cross_wl sits on top of ego_left's far end: ego_left's face y = 3.05 loses x in [9.7, 10] and
    # cross_wl's face y = 3.05 (all of it) is hidden. Mirrored on the right. So:
    #   ego_left: y=2.75 (-y), x=-20 (-x), y=3.05 for x in [-20, 9.7] (+y), x=10 for y in [2.75, 3.05]
    #   cross_wl: x=9.7 (-x), x=10 (+x), y=20 (+y)
    #   frontal: all four faces
    # 4 + 4 + 3 + 3 + 4 = 18
    fs = rows(peer)
    assert len(fs) == 18
    counts = {}
    for f in fs:
        counts[f["name"]] = counts.get(f["name"], 0) + 1
    assert counts == {"ego_left": 4, "ego_right": 4, "cross_wl": 3, "cross_wr": 3, "frontal": 4}

    top = faces_on_line(peer, (0, 1), "y", 3.05)
    assert spans(top) == [("ego_left", pytest.approx(-20.0, abs=1e-5), pytest.approx(9.7, abs=1e-5))]
    assert not [f for f in top if f["hi"] > 9.7 + 1e-4]  # x in [9.7, 10] hidden by cross_wl
    assert not [f for f in fs if f["name"] == "cross_wl" and np.allclose(f["n"], (0, -1))]
    bottom = faces_on_line(peer, (0, -1), "y", -3.05)
    assert spans(bottom) == [("ego_right", pytest.approx(-20.0, abs=1e-5), pytest.approx(9.7, abs=1e-5))]
    assert not [f for f in fs if f["name"] == "cross_wr" and np.allclose(f["n"], (0, 1))]
    # the end face x = 10 of ego_left stays (cross_wl only starts at y = 3.05)
    e = [f for f in faces_on_line(peer, (1, 0), "x", 10.0) if f["name"] == "ego_left"]
    assert len(e) == 1 and e[0]["lo"] == pytest.approx(2.75, abs=1e-5) and e[0]["hi"] == pytest.approx(3.05, abs=1e-5)
    # and cross_wl's x = 10 face spans y in [3.05, 20]
    c = [f for f in faces_on_line(peer, (1, 0), "x", 10.0) if f["name"] == "cross_wl"]
    assert len(c) == 1 and c[0]["lo"] == pytest.approx(3.05, abs=1e-5) and c[0]["hi"] == pytest.approx(20.0, abs=1e-5)
    assert {f["name"] for f in faces_on_line(peer, (-1, 0), "x", 15.5)} == {"frontal"}


# --- validation through load_scene ------------------------------------------------------------

VALID = 'name = "v"\n[layout]\nfar_side = "wall"\nroad_width = 5.5\n'


def load_error(tmp_path: Path, text: str) -> tuple[str, str]:
    path = write(tmp_path, text, "bad_scene.toml")
    with pytest.raises(ConfigError) as info:
        load_scene(path)
    return str(info.value), str(path)


def test_valid_base_loads(tmp_path):
    assert load_scene(write(tmp_path, VALID)).name == "v"


def test_unknown_top_level_key(tmp_path):
    msg, path = load_error(tmp_path, 'colour = "red"\n' + VALID)
    assert path in msg and "'colour'" in msg
    for allowed in ("layout", "walls", "objects", "materials", "name"):
        assert allowed in msg


def test_unknown_key_in_layout(tmp_path):
    msg, path = load_error(tmp_path, VALID + "roadwidth = 6.0\n")
    assert path in msg and "'layout.roadwidth'" in msg and "road_width" in msg


def test_unknown_wall_name_lists_allowed_walls(tmp_path):
    msg, path = load_error(tmp_path, VALID + "[layout.walls.far_left]\noffset = 1.0\n")
    assert path in msg and "'layout.walls.far_left'" in msg
    for wall in ("ego_left", "ego_right", "corner_left", "corner_right", "frontal"):
        assert wall in msg
    # far_left is a B2 wall: accepted there
    assert load_scene(write(tmp_path, VALID.replace('"wall"', '"open"') + "[layout.walls.far_left]\noffset = 1.0\n", "ok.toml"))


def test_wrong_type(tmp_path):
    msg, path = load_error(tmp_path, VALID.replace("road_width = 5.5", 'road_width = "wide"'))
    assert path in msg and "'layout.road_width'" in msg and "number" in msg


def test_out_of_range_value(tmp_path):
    msg, path = load_error(tmp_path, VALID.replace("road_width = 5.5", "road_width = 1.0"))
    assert path in msg and "'layout.road_width'" in msg and "[2.0, 30.0]" in msg
    msg, path = load_error(tmp_path, VALID + "[layout.walls.frontal]\noffset = 30.0\n")
    assert path in msg and "'layout.walls.frontal.offset'" in msg and "[-2.0, 20.0]" in msg


def test_negative_gap_distance_rejected(tmp_path):
    # WallOverride.gaps declares min = 0.0: distances along the wall cannot be negative
    msg, path = load_error(tmp_path, VALID + "[layout.walls.frontal]\ngaps = [[-3.0, 2.0]]\n")
    assert path in msg and "'layout.walls.frontal.gaps[0][0]'" in msg and ">= 0.0" in msg


def test_unknown_material_lists_known(tmp_path):
    msg, path = load_error(tmp_path, VALID + '[layout.walls.frontal]\nmaterial = "marble"\n')
    assert path in msg and "'layout.walls.frontal.material'" in msg and "'marble'" in msg
    for known in ("asphalt", "brick", "concrete", "glass", "metal", "wood"):
        assert known in msg
    # a material declared in the file is known
    ok = write(tmp_path, VALID + '[layout.walls.frontal]\nmaterial = "marble"\n[materials.marble]\nreflection = 0.4\n', "ok.toml")
    scene = load_scene(ok)
    assert "marble" in scene.materials
    assert {f["material"] for f in rows(scene) if f["name"] == "frontal"} == {"marble"}
    i = scene.materials.index("marble")
    assert scene.material_params[i][0] == pytest.approx(0.4)


def test_mesh_file_not_found(tmp_path):
    msg, path = load_error(
        tmp_path, VALID + '[[objects]]\nname = "m"\nshape = "mesh"\npath = "meshes/nope.ply"\n'
    )
    assert path in msg and "'objects[0].path'" in msg and "nope.ply" in msg and "not found" in msg


def test_bad_toml_syntax(tmp_path):
    msg, path = load_error(tmp_path, VALID + "[layout.walls\n")
    assert path in msg and "TOML" in msg


def test_far_side_bad_choice(tmp_path):
    msg, path = load_error(tmp_path, VALID.replace('"wall"', '"sideways"'))
    assert path in msg and "'layout.far_side'" in msg and "'wall'" in msg and "'open'" in msg


def test_wall_start_equals_end(tmp_path):
    msg, path = load_error(tmp_path, VALID + '[[walls]]\nname = "w"\nstart = [1.0, 2.0]\nend = [1.0, 2.0]\n')
    assert path in msg and "'walls[0].end'" in msg


def test_gap_from_not_before_to(tmp_path):
    msg, path = load_error(
        tmp_path, VALID + '[[walls]]\nname = "w"\nstart = [0.0, 0.0]\nend = [5.0, 0.0]\ngaps = [[3.0, 1.0]]\n'
    )
    assert path in msg and "'walls[0].gaps[0]'" in msg and "from < to" in msg
    msg, path = load_error(tmp_path, VALID + "[layout.walls.frontal]\ngaps = [[4.0, 4.0]]\n")
    assert path in msg and "'layout.walls.frontal.gaps[0]'" in msg and "from < to" in msg


def test_missing_file(tmp_path):
    path = tmp_path / "absent.toml"
    with pytest.raises(ConfigError) as info:
        load_scene(path)
    assert str(path) in str(info.value) and "not found" in str(info.value)


@pytest.mark.parametrize(("extra", "field", "why"), [
    ('[[walls]]\nname = "far"\nstart = [-1e300, 0.0]\nend = [1e300, 0.0]\n', "walls[0].start[0]", "expected a value >= -10000"),
    ('[[walls]]\nname = "w"\nstart = [0.0, 20.0]\nend = [4.0, 20.0]\ngaps = [[3.0, 5.0]]\n', "walls[0].gaps[0]",
     "expected a gap within the wall's 4.000 m"),
    ('[[walls]]\nname = "w"\nstart = [0.0, 20.0]\nend = [4.0, 20.0]\ngaps = [[0.0, 2.5], [2.0, 4.0]]\n', "walls[0].gaps",
     "the gaps leave nothing of the 4.000 m wall"),
    ('[[objects]]\nname = "huge"\nsize = [1e6, 1.0, 1.0]\n', "objects[0].size[0]", "expected a value <= 1000"),
    ('[[objects]]\nname = "far"\nposition = [0.0, 2e4, 0.0]\n', "objects[0].position[1]", "expected a value <= 10000"),
])
def test_geometry_out_of_what_the_simulator_represents_is_one_error(tmp_path, extra, field, why):
    msg, path = load_error(tmp_path, VALID + extra)
    assert path in msg and f"'{field}'" in msg and why in msg


def test_a_layout_gap_past_its_wall_or_over_all_of_it_is_one_error(tmp_path):
    msg, path = load_error(tmp_path, OVR_BASE + "[layout.walls.frontal]\ngaps = [[30.0, 40.0]]\n")
    assert path in msg and "'layout.walls.frontal.gaps'" in msg and "expected gaps within the wall's 36.000 m" in msg
    msg, _ = load_error(tmp_path, OVR_BASE + "[layout.walls.frontal]\ngaps = [[0.0, 36.0]]\n")
    assert "the gaps leave nothing of the 36.000 m wall" in msg
