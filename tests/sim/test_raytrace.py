"""The Embree image-source tracer against independent computations.

Oracles: the peer tools' paths (Sionna RT and pyroomacoustics) on an external-mesh T-junction, an
independent plain-Python 2D image-source implementation (``image_source.py``) on B1 and B2,
hand-worked mirror geometry and finite differences for Doppler.
"""

from __future__ import annotations

import json
import math
import os
import re
import sys

import numpy as np
import pytest

from sim.labels import Label
from sim.raytrace import Tracer, is_nlos
from sim.occluder import Occluder
from sim.paths import Kind, Scatterers, label_from_chain
from sim.scene import SceneSpec, WallSpec
from sim.meshing import build_scene, load_scene

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from image_source import image_source_paths  # noqa: E402

from conftest import FIXTURES  # noqa: E402

H = 0.6  # radar height used for planar queries


def _as_set(paths, scene_names=None):
    out = {}
    for k, length, refl, pts in zip(paths.n_reflections, paths.length, paths.reflector, paths.points):
        out[tuple(int(r) for r in refl[:k])] = (float(length), pts[:k, :2])
    return out


# --- peer tools ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def peer():
    scene = load_scene(FIXTURES / "tjunction_peer_paths" / "scene.toml")
    data = json.loads((FIXTURES / "tjunction_peer_paths" / "paths.json").read_text())
    return scene, Tracer(scene), data


def test_peer_named_receivers_every_path(peer):
    scene, tracer, data = peer
    radar = np.array(data["radar"])
    names = [o.name for o in scene.objects]
    for label, expected in data["receivers"].items():
        x, y = (float(v) for v in re.search(r"\(([^)]*)\)", label).group(1).split(","))
        got = tracer.specular_paths(radar, np.array([[x, y, radar[2]]]), 2)
        assert len(got) == len(expected), label
        mine = {
            tuple(names[scene.reflectors.object_id[r]] for r in refl[:k]): (length, pts[:k])
            for k, length, refl, pts in zip(got.n_reflections, got.length, got.reflector, got.points)
        }
        for path in expected:
            key = tuple(path["walls"])
            assert key in mine, (label, key)
            length, pts = mine[key]
            assert abs(length - path["length_m"]) < 1e-3
            if path["points"]:
                # the fixture rounds reflection points to 0.1 mm
                np.testing.assert_allclose(pts, np.array(path["points"]), atol=2e-4)


def test_peer_grid_counts_and_lengths(peer):
    _, tracer, data = peer
    grid = data["grid"]
    radar = np.array(data["radar"])
    got = tracer.specular_paths(radar, np.array(grid["receivers"]), 2)
    assert len(got) == grid["total_paths"] == 176
    for i, (count, lengths) in enumerate(zip(grid["path_counts"], grid["path_lengths_m"])):
        mine = np.sort(got.length[got.target == i])
        assert len(mine) == count, i
        np.testing.assert_allclose(mine, np.sort(lengths), atol=1e-3)


# --- independent image-source oracle on the built-in scenes ---------------------------------------


def _random_points(rng, n, boxes):
    """Uniform points in a random choice of axis-aligned boxes [x0, x1, y0, y1]."""
    boxes = np.asarray(boxes, dtype=float)
    pick = boxes[rng.integers(0, len(boxes), n)]
    return np.column_stack([rng.uniform(pick[:, 0], pick[:, 1]), rng.uniform(pick[:, 2], pick[:, 3])])


@pytest.mark.parametrize("name", ["b1", "b2"])
def test_tracer_matches_oracle_on_builtin_scenes(name, request):
    scene = request.getfixturevalue(name)
    tracer = request.getfixturevalue(f"tracer_{name}")
    lay = scene.spec.layout
    w, wc, he = lay.road_width, lay.cross_road_width, lay.half_extent
    rng = np.random.default_rng(7 if name == "b1" else 8)
    radars = _random_points(rng, 6, [[-20.0, -1.0, -w / 2 + 0.3, w / 2 - 0.3]])
    roads = [
        [-25.0, -0.5, -w / 2 + 0.2, w / 2 - 0.2],  # ego road
        [0.2, wc - 0.2, -he + 1.0, he - 1.0],  # crossing road and branches
    ]
    if lay.far_side == "open":
        roads.append([wc + 0.5, wc + lay.far_road_length - 0.5, -w / 2 + 0.2, w / 2 - 0.2])
    segs, normals = scene.reflectors.segments, scene.reflectors.normal
    total = 0
    for radar in radars:
        targets = _random_points(rng, 25, roads)
        got = tracer.specular_paths(np.array([*radar, H]), np.column_stack([targets, np.full(len(targets), H)]), 2)
        for i, target in enumerate(targets):
            expected = image_source_paths(segs, normals, radar, target, 2)
            mine = _as_set(got.take(np.nonzero(got.target == i)[0]))
            ref = {p["reflectors"]: (p["length"], p["points"]) for p in expected}
            assert set(mine) == set(ref), (radar, target, set(mine) ^ set(ref))
            for key, (length, pts) in ref.items():
                assert abs(mine[key][0] - length) < 1e-3
                np.testing.assert_allclose(mine[key][1], pts, atol=1e-3)
            total += len(ref)
    assert total > 300  # the sample covers many multipath configurations


def test_reciprocity_and_mirror_law(tracer_b1, b1):
    rng = np.random.default_rng(3)
    a = np.array([-6.0, -1.2, H])
    targets = np.column_stack([rng.uniform(0.5, 5.0, 20), rng.uniform(-15.0, 15.0, 20), np.full(20, H)])
    fwd = tracer_b1.specular_paths(a, targets, 2)
    assert len(fwd) > 20
    refl = b1.reflectors
    for i, t in enumerate(targets):
        back = tracer_b1.specular_paths(t, a[None], 2)
        f = _as_set(fwd.take(np.nonzero(fwd.target == i)[0]))
        b = {key[::-1]: v for key, v in _as_set(back).items()}
        assert set(f) == set(b)
        for key in f:
            assert abs(f[key][0] - b[key][0]) < 1e-6
    # angle of incidence equals angle of reflection at every reflection point
    for p in range(len(fwd)):
        k = fwd.n_reflections[p]
        nodes = np.vstack([a[:2], fwd.points[p, :k, :2], targets[fwd.target[p], :2]])
        for j in range(k):
            n = refl.normal[fwd.reflector[p, j]]
            into = nodes[j + 1] - nodes[j]
            out = nodes[j + 2] - nodes[j + 1]
            into, out = into / np.linalg.norm(into), out / np.linalg.norm(out)
            np.testing.assert_allclose(out, into - 2 * np.dot(into, n) * n, atol=1e-9)


def test_occluder_blocks_and_clearance():
    box = Occluder(
        np.array([[1, -1, -1], [1, 1, -1], [1, 1, 1], [1, -1, 1]], dtype=float), np.array([[0, 1, 2], [0, 2, 3]])
    )
    start = np.zeros((3, 3))
    end = np.array([[2.0, 0.0, 0.0], [0.5, 0.0, 0.0], [2.0, 3.0, 0.0]])
    assert box.blocked(start, end).tolist() == [True, False, False]
    # the last 1.5 m before the end are the target's own body: not an occluder
    assert box.blocked(start, end, np.array([1.5, 0.0, 0.0])).tolist() == [False, False, False]


# --- returns: geometry, labels, Doppler -----------------------------------------------------------


def _one_wall_scene(extra=()):
    """A long wall whose face y = 0 looks at +y, with optional extra walls."""
    walls = (WallSpec(name="w", start=(-30.0, -0.15), end=(30.0, -0.15), thickness=0.3, height=3.0),) + tuple(extra)
    return build_scene(SceneSpec(name="one_wall", walls=walls, ground_margin=1.0))


def _point_scatterer(pos, vel=(0.0, 0.0, 0.0), kind=Kind.PEDESTRIAN, normal=(0.0, 0.0), exponent=0.0, rcs=1.0, bistatic=0.0):
    return Scatterers(
        position=np.array([pos], dtype=float),
        velocity=np.array([vel], dtype=float),
        rcs=np.array([rcs]),
        normal=np.array([normal], dtype=float),
        exponent=np.array([exponent]),
        bistatic=np.array([bistatic]),
        kind=np.array([kind], dtype=np.int8),
        object_id=np.array([99]),
        instance=np.array([0 if kind == Kind.PEDESTRIAN else -1]),
        part=np.array([0]),
        clearance=np.array([0.0]),
    )


def _measured_xy(ret, radar):
    """Where the radar places a return: half the path length along its arrival direction."""
    u = ret.arrive[:, :2] / np.linalg.norm(ret.arrive[:, :2], axis=1, keepdims=True)
    horiz = np.sqrt(np.maximum((ret.length / 2) ** 2 - 0.0, 0.0))
    return radar[:2] + horiz[:, None] * u


def test_symmetric_third_bounce_appears_at_mirror_image():
    scene = _one_wall_scene()
    tracer = Tracer(scene)
    radar = np.array([0.0, 4.0, H])
    ped = np.array([6.0, 2.0, H])
    ret = tracer.returns(radar, np.zeros(3), _point_scatterer(ped), max_order=3)
    wall = next(i for i in range(len(scene.reflectors)) if np.allclose(scene.reflectors.normal[i], [0, 1]))
    sym = (ret.order == 3) & (ret.chain_reflector[:, 0] == wall) & (ret.chain_reflector[:, 2] == wall)
    assert sym.sum() == 1
    xy = _measured_xy(ret.take(np.nonzero(sym)[0]), radar)
    np.testing.assert_allclose(xy[0], [6.0, -2.0], atol=1e-9)  # ped mirrored across y = 0
    assert ret.label[sym][0] == Label.THIRD
    # the direct (1st-bounce) return sits on the pedestrian itself
    direct = ret.order == 1
    np.testing.assert_allclose(_measured_xy(ret.take(np.nonzero(direct)[0]), radar)[0], ped[:2], atol=1e-9)
    # order 2 in both directions, arriving from the pedestrian and from the wall
    assert (ret.order == 2).sum() == 2
    assert np.all(ret.label[ret.order == 2] == Label.SECOND)
    # order-3 lengths: radar -> wall -> ped -> wall -> radar equals twice the image distance
    image = np.array([6.0, -2.0])
    assert abs(ret.length[sym][0] - 2 * np.linalg.norm(image - radar[:2])) < 1e-9


def test_labels_follow_provenance_for_each_class():
    # label table itself
    order = np.array([1, 2, 3, 4, 1, 2, 3, 4, 1, 3, 2, 1])
    kind = np.array([Kind.PEDESTRIAN] * 4 + [Kind.SURFACE] * 4 + [Kind.GROUND] * 2 + [Kind.LOOP] * 2)
    assert label_from_chain(order, kind).tolist() == [1, 2, 3, 0, 4, 0, 5, 0, 0, 0, 0, 4]

    # hand-built scene: two parallel walls y = 0 (facing +y) and y = 6 (facing -y)
    scene = _one_wall_scene(extra=(WallSpec(name="v", start=(-30.0, 6.15), end=(30.0, 6.15), thickness=0.3),))
    tracer = Tracer(scene)
    radar = np.array([0.0, 3.0, H])
    patch = _point_scatterer((5.0, 6.0, H), kind=Kind.SURFACE, normal=(0.0, -1.0), exponent=2.0)
    ret = tracer.returns(radar, np.zeros(3), patch, max_order=3)
    via = ret.take(np.nonzero(ret.kind == Kind.SURFACE)[0])
    chains = {tuple(int(v) for v in r[r >= 0]): (o, lab) for r, o, lab in zip(via.chain_reflector, via.order, via.label)}
    r = scene.reflectors
    low = next(i for i in range(len(r)) if np.allclose(r.normal[i], [0, 1]) and abs(r.p0[i, 1]) < 1e-9)
    # patch seen directly: 1st-bounce surface; via the opposite wall one way: static order 2
    assert chains[()] == (1, Label.FIRST_SURFACE)
    assert chains[(low,)] == (2, Label.NONE)
    # radar -> low wall -> patch on the high wall -> low wall -> radar: 3rd-bounce surface
    assert chains[(low, low)] == (3, Label.THIRD_SURFACE)
    # ground clutter never gets a surface label
    ground = _point_scatterer((5.0, 2.0, 0.02), kind=Kind.GROUND)
    g = tracer.returns(radar, np.zeros(3), ground, max_order=3)
    g = g.take(np.nonzero(g.kind == Kind.GROUND)[0])
    assert len(g) > 0 and np.all(g.label == Label.NONE)
    # an order-4 ghost of a pedestrian is unlabelled
    ped = tracer.returns(radar, np.zeros(3), _point_scatterer((5.0, 2.0, H)), max_order=4)
    ped = ped.take(np.nonzero(ped.kind == Kind.PEDESTRIAN)[0])
    assert np.any(ped.order == 4) and np.all(ped.label[ped.order == 4] == Label.NONE)
    # the radar facing the wall at normal incidence sees it at the foot of the perpendicular
    loops = ret.take(np.nonzero(ret.kind == Kind.LOOP)[0])
    first = loops.take(np.nonzero(loops.order == 1)[0])
    assert sorted(np.round(first.length, 9).tolist()) == [6.0, 6.0]
    assert np.all(first.label == Label.FIRST_SURFACE)


def test_doppler_matches_finite_differences_of_path_length():
    scene = _one_wall_scene(extra=(WallSpec(name="v", start=(8.15, 2.0), end=(8.15, 20.0), thickness=0.3),))
    tracer = Tracer(scene)
    v_radar = np.array([3.0, 0.4, 0.0])
    v_ped = np.array([-0.7, 1.3, 0.2])
    r0, p0 = np.array([0.0, 3.0, H]), np.array([5.0, 5.0, 1.0])

    def at(t):
        return tracer.returns(r0 + t * v_radar, v_radar, _point_scatterer(p0 + t * v_ped, v_ped), max_order=3)

    h = 1e-4
    now, plus, minus = at(0.0), at(h), at(-h)

    def key(ret):
        return {tuple(c): i for i, c in enumerate(ret.chain_reflector.tolist())}

    kp, km = key(plus), key(minus)
    checked = 0
    for c, i in key(now).items():
        if c in kp and c in km:
            fd = (plus.length[kp[c]] - minus.length[km[c]]) / (2 * h)
            assert abs(now.range_rate[i] - fd / 2) < 1e-6, c
            checked += 1
    assert checked >= 6  # direct, wall bounces of orders 2-3, specular loops


def test_higher_orders_are_weaker_on_the_same_geometry():
    scene = _one_wall_scene()
    ret = Tracer(scene).returns(np.array([0.0, 4.0, H]), np.zeros(3), _point_scatterer((6.0, 2.0, H)), max_order=3)
    ped = ret.kind == Kind.PEDESTRIAN
    strength = ret.rcs * ret.gain / (ret.out_length**2 * ret.in_length**2)
    by_order = [strength[ped & (ret.order == k)].max() for k in (1, 2, 3)]
    assert by_order[0] > by_order[1] > by_order[2]


def test_bodies_shadow_what_is_behind_them(tracer_b1):
    radar = np.array([-8.0, 0.0, H])
    target = np.array([[-2.0, 0.0, H]])
    free = tracer_b1.specular_paths(radar, target, 0)
    assert len(free) == 1
    # a 0.5 m box halfway blocks the direct path
    c = np.array([-5.0, 0.0, H])
    corners = np.array([[sx, sy, sz] for sx in (-0.25, 0.25) for sy in (-0.25, 0.25) for sz in (-0.25, 0.25)]) + c
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    blocked = tracer_b1.specular_paths(radar, target, 0, dynamic=Occluder(corners, faces))
    assert len(blocked) == 0


def test_nlos_rule_by_hand(b1):
    radar = np.array([-5.0, -1.0])
    # in the ego road and in the junction: LOS; deep in the left branch behind the corner: NLOS
    pts = np.array([[-1.0, 0.5], [3.0, 1.0], [2.0, 10.0], [3.0, -12.0], [5.4, 0.0]])
    assert is_nlos(radar, pts, b1.reflectors).tolist() == [False, False, True, True, False]


def test_reflection_height_follows_the_unfolded_path():
    # a 0.5 m high wall with its face on y = 0; radar and target 4 m in front of it, 6 m apart
    low = WallSpec(name="low", start=(-10.0, -0.15), end=(10.0, -0.15), thickness=0.3, height=0.5)
    tracer = Tracer(build_scene(SceneSpec(name="low", walls=(low,), ground_margin=1.0)))
    radar = np.array([-3.0, 4.0, 0.6])
    # symmetric geometry: the reflection point is half-way along the unfolded path, at the mean height
    below = tracer.specular_paths(radar, np.array([[3.0, 4.0, 0.2]]), 1)
    hit = below.take(np.nonzero(below.n_reflections == 1)[0])
    assert len(hit) == 1
    np.testing.assert_allclose(hit.points[0, 0], [0.0, 0.0, 0.4], atol=1e-12)
    assert hit.length[0] == pytest.approx(math.sqrt(6.0**2 + 8.0**2 + 0.4**2))
    # with the target at the radar height the reflection would be at 0.6 m, above the wall
    above = tracer.specular_paths(radar, np.array([[3.0, 4.0, 0.6]]), 1)
    assert np.all(above.n_reflections == 0)


@pytest.mark.parametrize(("origin", "targets", "order", "message"), [
    ([0.0, 0.0, H], np.zeros((3, 2)), 2, r"targets: expected points of shape \(n, 3\)"),
    ([0.0, 0.0], np.zeros((1, 3)), 2, r"origin: expected a point of shape \(3,\)"),
    ([np.nan, 0.0, H], np.zeros((1, 3)), 2, "origin: expected finite coordinates within"),
    ([1e308 * 10, 0.0, H], np.zeros((1, 3)), 2, "origin: expected finite coordinates within"),
    ([0.0, 0.0, H], [[1.0, 2.0, np.inf]], 2, "targets: expected finite coordinates within"),
    ([0.0, 0.0, H], np.zeros((1, 3)), -1, "max_reflections: expected an integer >= 0"),
    ([0.0, 0.0, H], np.zeros((1, 3)), 1.5, "max_reflections: expected an integer >= 0"),
])
def test_bad_path_queries_are_refused_by_name(tracer_b1, origin, targets, order, message):
    from sim.schema import ArgumentError

    with pytest.raises(ArgumentError, match=message) as info:
        tracer_b1.specular_paths(np.array(origin), np.array(targets), order)
    assert message.startswith(info.value.argument)


def _returns_equal(a, b) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True) for f in a.__dataclass_fields__ if f != "rays")


def test_a_standing_radar_keeps_its_static_share_exactly(b1):
    from dataclasses import replace

    from sim.sampler import demo_scenario
    from sim.simulator import SimulationConfig, Simulator

    sim = Simulator(demo_scenario(b1.spec, np.random.default_rng(3), ego_speed_kmh=0.0), SimulationConfig(), seed=0)
    reach = 2 * sim.config.radar.max_range

    def both(t, tracer=sim.tracer, radar_shift=(0.0, 0.0, 0.0), rcs_scale=1.0):
        radar, _, v = sim.ego.radar_state(t)
        radar = radar + np.array(radar_shift)
        sc, occ = sim.scatterers(t, radar)
        fixed = int(np.count_nonzero(sc.kind != Kind.PEDESTRIAN))
        sc = replace(sc, rcs=np.where(np.arange(len(sc)) == 0, rcs_scale, 1.0) * sc.rcs)
        kept = tracer.returns(radar, v, sc, max_order=3, max_length=reach, dynamic=occ, fixed=fixed)
        fresh = Tracer(b1).returns(radar, v, sc, max_order=3, max_length=reach, dynamic=occ, fixed=fixed)
        return kept, fresh, fixed

    static_counts = set()
    for t in np.linspace(0.5, 6.0, 6):
        kept, fresh, fixed = both(t)
        assert _returns_equal(kept, fresh), t
        static_counts.add(int(np.count_nonzero((kept.scatterer >= 0) & (kept.scatterer < fixed))))
    assert sim.tracer._still is not None  # the later frames came from the kept share
    # the walking bodies hide different static paths from frame to frame
    assert len(static_counts) > 1
    # a count of static scatterers that the frame does not hold is refused by name
    radar, _, v = sim.ego.radar_state(6.0)
    sc, occ = sim.scatterers(6.0, radar)
    for bad in (-1, len(sc) + 1, 2.0):
        with pytest.raises(ValueError, match="fixed: expected a count of scatterers"):
            sim.tracer.returns(radar, v, sc, max_order=3, max_length=reach, dynamic=occ, fixed=bad)
    # a radar moved by a centimetre, or a static scatterer that changed, is traced afresh
    for change in ({"radar_shift": (0.01, 0.0, 0.0)}, {"rcs_scale": 2.0}):
        kept, fresh, _ = both(6.0, **change)
        assert _returns_equal(kept, fresh), change
