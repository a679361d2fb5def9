"""Beam tracing (visibility-pruned reflector sequences) and the tracer on box-cluttered scenes.

Oracles: hand-worked shadows, 2D visibility of points along each reflector, and the independent
plain-Python image-source implementation (``image_source.py``) on scenes with boxes.
"""

from __future__ import annotations

import dataclasses
import os
import sys

import numpy as np
import pytest
from sim.beams import Targets, beam_members
from sim.geometry import cross2, crosses_any
from sim.raytrace import Tracer
from sim.paths import Kind, Scatterers
from sim.scene import ObjectSpec, SceneSpec, WallSpec
from sim.meshing import build_scene

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from image_source import image_source_paths  # noqa: E402

H = 0.6  # height of the radar and the targets


def _box(name, x, y, length, width, height=2.5, yaw=0.0):
    return ObjectSpec(name=name, position=(x, y, 0.0), size=(length, width, height), yaw_deg=yaw, material="metal")


def _cluttered_b1(b1, rng, n):
    """B1 with ``n`` boxes in the crossing road, its branches and the ego road's left lane; every
    fifth one too low (0.4 m) to reflect or block at the radar's height."""
    regions = np.array([[0.8, 4.7, 3.5, 22.0], [0.8, 4.7, -22.0, -3.5], [-24.0, -2.0, 0.4, 2.2]])
    boxes, centres = [], np.zeros((0, 2))
    while len(boxes) < n:
        x0, x1, y0, y1 = regions[rng.integers(len(regions))]
        c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        if len(centres) and np.min(np.linalg.norm(centres - c, axis=1)) < 1.6:
            continue
        centres = np.vstack([centres, c])
        height = 0.4 if len(boxes) % 5 == 4 else 2.5
        boxes.append(_box(f"box{len(boxes)}", *c, rng.uniform(0.3, 1.1), rng.uniform(0.3, 1.1), height, rng.uniform(-30, 30)))
    return build_scene(dataclasses.replace(b1.spec, name="B1 boxes", objects=tuple(boxes)))


def _oracle_inputs(scene):
    """Reflectors that exist at height H, as the oracle's one-sided segments (also its occluders)."""
    r = scene.reflectors
    at_h = (r.zmin <= H) & (r.zmax >= H)
    return np.nonzero(at_h)[0], r.segments[at_h], r.normal[at_h]


def _free_points(rng, n, boxes, scene, margin=0.05):
    """Uniform points in boxes [x0, x1, y0, y1], outside every solid's footprint."""
    s = scene.solids
    # each solid's edges come in a run, counter-clockwise: inside is left of all of them
    first = np.flatnonzero(np.r_[True, np.any(s.a[1:] != s.b[:-1], axis=1)])
    out = []
    while len(out) < n:
        b = boxes[rng.integers(len(boxes))]
        p = np.array([rng.uniform(b[0], b[1]), rng.uniform(b[2], b[3])])
        if not np.logical_and.reduceat(cross2(s.b - s.a, p - s.a) > -margin, first).any():
            out.append(p)
    return np.array(out)


def _same_paths(got, ids, segs, normals, origin, target, max_reflections):
    """The tracer's paths to one target equal the oracle's: same reflector sequences, lengths."""
    expected = image_source_paths(segs, normals, origin, target, max_reflections)
    ref = {tuple(int(ids[i]) for i in p["reflectors"]): p["length"] for p in expected}
    mine = {tuple(int(v) for v in refl[:k]): length for k, refl, length in zip(got.n_reflections, got.reflector, got.length)}
    assert set(mine) == set(ref), (origin, target, set(mine) ^ set(ref))
    for key, length in ref.items():
        assert abs(mine[key] - length) < 1e-3
    return len(ref)


def test_a_solid_hides_part_of_a_wall_by_hand():
    # radar at the origin; a long wall whose face y = 5 looks at it; a 2 x 1 m box in between
    wall = WallSpec(name="w", start=(-10.0, 5.15), end=(10.0, 5.15), thickness=0.3, height=3.0)
    box = _box("b", 0.0, 2.5, 2.0, 1.0)
    tracer = Tracer(build_scene(SceneSpec(name="hand", walls=(wall,), objects=(box,), ground_margin=1.0)))
    r = tracer.reflectors
    face = next(i for i in range(len(r)) if np.allclose(r.normal[i], [0, -1]) and abs(r.p0[i, 1] - 5.0) < 1e-9)
    front = next(i for i in range(len(r)) if np.allclose(r.normal[i], [0, -1]) and abs(r.p0[i, 1] - 2.0) < 1e-9)
    (order1,) = tracer.beams(np.array([0.0, 0.0, H]), 1, (H, H))
    assert sorted(set(order1.reflector[:, 0].tolist())) == sorted([face, front])  # nothing else faces it
    # the box's near corners (+-1, 2) cast the shadow x in [-2.5, 2.5] on y = 5
    on_face = order1.reflector[:, 0] == face
    x = np.sort(r.p0[face, 0] + np.stack([order1.lo[on_face], order1.hi[on_face]], axis=1) * tracer.mirrors.tx[face], axis=1)
    np.testing.assert_allclose(x[np.argsort(x[:, 0])], [[-10.0, -2.5], [2.5, 10.0]], atol=1e-5)
    # the box's own front face is seen whole
    on_front = np.flatnonzero(order1.reflector[:, 0] == front)
    assert len(on_front) == 1
    np.testing.assert_allclose([order1.lo[on_front[0]], order1.hi[on_front[0]]], [0.0, 2.0], atol=1e-5)


def test_first_order_windows_are_the_visible_parts_of_every_reflector(b1):
    scene = _cluttered_b1(b1, np.random.default_rng(5), 14)
    tracer = Tracer(scene)
    s, r = scene.solids, scene.reflectors
    tall = (s.zmin <= 0.0) & (s.zmax >= 2.0)
    origin = np.array([-6.0, -1.0, H])
    (order1,) = tracer.beams(origin, 1, (0.02, 1.9))
    checked = 0
    for i in range(len(r)):
        if r.p0[i] @ r.normal[i] >= origin[:2] @ r.normal[i]:
            continue  # faces away
        s_along = np.linspace(0.0, r.length[i], 60)[1:-1]
        pts = r.p0[i] + s_along[:, None] * (r.p1[i] - r.p0[i]) / r.length[i]
        # a point is seen when the sight line crosses no tall solid edge before it
        seen = ~crosses_any(np.broadcast_to(origin[:2], pts.shape), pts, s.a[tall], s.b[tall], margin=1e-6)
        mine = order1.reflector[:, 0] == i
        inside = np.any((s_along[:, None] >= order1.lo[mine]) & (s_along[:, None] <= order1.hi[mine]), axis=1)
        # near a shadow's edge the answer depends on the tolerances
        edge = np.min(np.abs(s_along[:, None] - np.concatenate([order1.lo[mine], order1.hi[mine]])), axis=1, initial=np.inf) < 1e-2
        assert np.all(inside[~edge] == seen[~edge]), i
        checked += int(seen.sum())
    assert checked > 200


def test_members_in_chunks_equal_a_brute_force_test(b1):
    tracer = Tracer(_cluttered_b1(b1, np.random.default_rng(6), 10))
    beams = tracer.beams(np.array([-5.0, 1.0, H]), 2, (H, H))[1]
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-25, 6, 3000), rng.uniform(-25, 25, 3000)
    whole = set(zip(*(a.tolist() for a in beam_members(tracer.mirrors, beams, Targets(x, y)))))
    chunked = set(zip(*(a.tolist() for a in beam_members(tracer.mirrors, beams, Targets(x, y, per_cell=3), chunk=500))))
    assert whole == chunked and len(whole) > 1000
    # brute force: inside the cone from the image through the window, in front of the reflector
    m, last = tracer.mirrors, beams.reflector[:, -1]
    img = beams.image[:, -1]
    w0 = m.p0[last] + beams.lo[:, None] * m.tangent[last]
    w1 = m.p0[last] + beams.hi[:, None] * m.tangent[last]
    p = np.stack([x, y], axis=1)[:, None]  # targets x beams
    sign = np.sign(cross2(w0 - img, w1 - img))
    c0 = cross2(w0 - img, p - img) * sign / np.linalg.norm(w0 - img, axis=1)
    c1 = cross2(p - img, w1 - img) * sign / np.linalg.norm(w1 - img, axis=1)
    front = p[..., 0] * m.nx[last] + p[..., 1] * m.ny[last] - m.offset[last]
    inside = {(int(t), int(b)) for t, b in zip(*np.nonzero((c0 > 1e-4) & (c1 > 1e-4) & (front > 1e-4)))}
    outside = {(int(t), int(b)) for t, b in zip(*np.nonzero((c0 < -1e-4) | (c1 < -1e-4) | (front < -1e-4)))}
    assert inside <= whole and not (outside & whole)


def test_tracer_matches_oracle_on_box_cluttered_b1(b1):
    rng = np.random.default_rng(11)
    scene = _cluttered_b1(b1, rng, 12)
    tracer = Tracer(scene)
    ids, segs, normals = _oracle_inputs(scene)
    lay = b1.spec.layout
    roads = [[-25.0, -0.5, -lay.road_width / 2 + 0.2, lay.road_width / 2 - 0.2], [0.2, 5.3, -20.0, 20.0]]
    total = 0
    for radar in _free_points(rng, 3, [[-20.0, -2.0, -2.0, 2.0]], scene):
        targets = _free_points(rng, 10, roads, scene)
        got = tracer.specular_paths(np.array([*radar, H]), np.column_stack([targets, np.full(len(targets), H)]), 2)
        for i, target in enumerate(targets):
            total += _same_paths(got.take(got.target == i), ids, segs, normals, radar, target, 2)
    assert total > 100


def test_radar_loops_match_oracle_up_to_order_4():
    # a street: two facades, a van parked at an angle and a kerb stone too low to matter
    walls = (WallSpec(name="south", start=(-12.0, -3.15), end=(12.0, -3.15)), WallSpec(name="north", start=(-12.0, 3.15), end=(12.0, 3.15)))
    objects = (_box("van", 3.0, 1.5, 2.0, 1.0, yaw=20.0), _box("low", 5.0, -2.0, 1.0, 1.0, 0.3))
    scene = build_scene(SceneSpec(name="street", walls=walls, objects=objects, ground_margin=1.0))
    tracer = Tracer(scene)
    ids, segs, normals = _oracle_inputs(scene)
    ints = ("kind", "object_id", "instance", "part")
    shape = {"position": (0, 3), "velocity": (0, 3), "normal": (0, 2)}
    empty = Scatterers(**{f: np.zeros(shape.get(f, 0), dtype=int if f in ints else float) for f in Scatterers.__dataclass_fields__})
    total = 0
    for radar in ([-6.0, 0.5], [6.0, -1.0]):
        ret = tracer.returns(np.array([*radar, H]), np.zeros(3), empty, max_order=4, max_length=40.0)
        loops = ret.take(ret.kind == Kind.LOOP)
        expected = [p for p in image_source_paths(segs, normals, radar, radar, 4) if p["reflectors"] and p["length"] <= 40.0]
        ref = {tuple(int(ids[i]) for i in p["reflectors"]): p["length"] for p in expected}
        mine = {tuple(int(v) for v in c[c >= 0]): length for c, length in zip(loops.chain_reflector, loops.length)}
        assert set(mine) == set(ref), (radar, set(mine) ^ set(ref))
        for key, length in ref.items():
            assert abs(mine[key] - length) < 1e-3
        total += len(ref)
    assert total > 20


def test_beams_grow_with_what_is_seen_not_with_n_to_the_k(b1):
    scene = _cluttered_b1(b1, np.random.default_rng(3), 40)
    tracer = Tracer(scene)
    levels = tracer.beams(np.array([-8.0, -1.0, H]), 4, (H, H), max_length=35.84)
    n = len(scene.reflectors)
    assert n > 150
    # each order keeps a few times the previous one's beams, far below the n^k facing sequences
    assert [len(b) for b in levels][-1] < 5 * n


def test_the_path_search_in_blocks_finds_the_same_paths(b1, monkeypatch):
    """A scene of thousands of walls is searched a block of beams at a time: the blocks change
    nothing but the memory."""
    import sim.beams
    from sim.raytrace import Tracer

    origin, targets = np.array([-8.0, -1.0, 0.6]), np.array([[3.0, 8.0, 0.6], [5.0, -6.0, 0.6], [12.0, 1.0, 0.6]])
    whole = Tracer(b1).specular_paths(origin, targets, 3)
    monkeypatch.setattr(sim.beams, "PAIR_BUDGET", 7 * len(b1.reflectors))  # 7 beams per block
    blocked = Tracer(b1).specular_paths(origin, targets, 3)
    assert len(whole) > 10
    for name in ("target", "n_reflections", "reflector", "length", "points"):
        np.testing.assert_array_equal(getattr(blocked, name), getattr(whole, name))


def test_a_scene_too_large_for_the_path_search_is_one_error(b1, monkeypatch):
    import sim.raytrace
    from sim.schema import ConfigError

    monkeypatch.setattr(sim.raytrace, "MAX_REFLECTORS", len(b1.reflectors) - 1)
    with pytest.raises(ConfigError, match=f"the scene has {len(b1.reflectors)} reflector faces, more than"):
        sim.raytrace.Tracer(b1)
