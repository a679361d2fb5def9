"""Junction families: members within their ranges, seeded, distinct; random members traced exactly."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.families import BUILTIN_FAMILIES, builtin_family, load_family, sample_member, scene_hash
from sim.freespace import FreeSpace
from sim.raytrace import Tracer
from sim.meshing import build_scene
from sim.schema import ConfigError

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from image_source import image_source_paths  # noqa: E402

H = 0.6


@pytest.mark.parametrize("name", BUILTIN_FAMILIES)
def test_every_builtin_family_draws_members_within_its_ranges(name):
    f = builtin_family(name)
    assert f.family == name
    names = set()
    for i in range(15):
        scene, params = sample_member(f, np.random.default_rng([1, i]))
        j = scene.junction
        names.add(scene.name)
        assert params["family"] == name and scene.name.startswith(name + "-")
        widths = [a.width for a in j.arms]
        assert f.approach_width[0] <= widths[0] <= f.approach_width[1]
        assert all(f.branch_width[0] <= w <= f.branch_width[1] for w in widths[1:] if w != widths[0] or name != "cross")
        assert f.sidewalk_width[0] <= j.sidewalk_width <= f.sidewalk_width[1]
        assert f.wall_height[0] <= j.wall_height <= f.wall_height[1]
        assert f.parked_cars[0] <= len(j.parked) <= f.parked_cars[1]
        assert all(o.material in f.wall_materials for o in j.walls.values())
        assert len(j.arms) == {"t_junction": 3, "l_junction": 2, "cross": 4, "y_junction": 3}[name]
        if name == "t_junction":
            d = j.far_wall.distance - widths[1] / 2
            assert f.frontal_distance[0] - 1e-9 <= d <= f.frontal_distance[1] + 1e-9
            assert f.frontal_angle_deg[0] <= j.far_wall.angle_deg <= f.frontal_angle_deg[1]
        if name == "y_junction":
            left, right = params["branch_angles_deg"]
            assert f.branch_angle_deg[0] <= left <= f.branch_angle_deg[1] and f.branch_angle_deg[0] <= right <= f.branch_angle_deg[1]
        build_scene(scene)
    assert len(names) == 15  # every member is its own geometry


def test_members_are_seeded():
    f = builtin_family("cross")
    a, pa = sample_member(f, np.random.default_rng(5))
    b, pb = sample_member(f, np.random.default_rng(5))
    c, _ = sample_member(f, np.random.default_rng(6))
    assert a == b and pa == pb and a != c
    assert scene_hash(a) == scene_hash(b) != scene_hash(c)


def test_family_files_are_validated(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('family = "t_junction"\napproach_width = [8.0, 4.0]\n')
    with pytest.raises(ConfigError, match="bad.toml: field 'approach_width': expected \\[low, high\\]"):
        load_family(bad)
    bad.write_text('family = "roundabout"\n')
    with pytest.raises(ConfigError, match="field 'family'"):
        load_family(bad)
    bad.write_text('family = "cross"\nwall_materials = ["cheese"]\n')
    with pytest.raises(ConfigError, match="unknown material 'cheese'"):
        load_family(bad)
    with pytest.raises(ConfigError, match="unknown family 'roundabout'"):
        builtin_family("roundabout")


def _road_points(fs: FreeSpace, rng: np.random.Generator, n: int) -> np.ndarray:
    """Uniform points of the modelled roads, away from the solids."""
    x0, y0, x1, y1 = fs.scene.bounds
    pts = np.column_stack([rng.uniform(x0, x1, 20 * n), rng.uniform(y0, y1, 20 * n)])
    from shapely import contains_xy

    keep = contains_xy(fs.road, pts[:, 0], pts[:, 1]) & ~fs.in_solid(pts, 0.2)
    return pts[keep][:n]


@settings(max_examples=6, deadline=None)
@given(family=st.sampled_from(BUILTIN_FAMILIES), seed=st.integers(0, 2**31 - 1))
def test_one_way_paths_on_random_members_match_the_image_source_method(family, seed):
    rng = np.random.default_rng(seed)
    scene = build_scene(sample_member(builtin_family(family), rng)[0])
    tracer = Tracer(scene)
    fs = FreeSpace(scene)
    segs, normals = scene.reflectors.segments, scene.reflectors.normal
    # the image-source oracle treats every reflector as an occluder: fine while walls reach above H
    radar = _road_points(fs, rng, 1)[0]
    targets = _road_points(fs, rng, 8)
    got = tracer.specular_paths(np.array([*radar, H]), np.column_stack([targets, np.full(len(targets), H)]), 2)
    for i, target in enumerate(targets):
        expected = image_source_paths(segs, normals, radar, target, 2)
        sel = np.nonzero(got.target == i)[0]
        mine = {tuple(int(r) for r in got.reflector[j, :got.n_reflections[j]]): float(got.length[j]) for j in sel}
        ref = {p["reflectors"]: p["length"] for p in expected}
        assert set(mine) == set(ref), (family, seed, radar, target, set(mine) ^ set(ref))
        for key, length in ref.items():
            assert abs(mine[key] - length) < 1e-3
