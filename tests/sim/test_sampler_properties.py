"""Property tests of the scenario sampler on random family members and seeds, each constraint
checked by an independent computation (barycentric tests on the scene's own triangles, segment
crossings written out here), not by the sampler's shapely model."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from sim.actors import Ego, Pedestrian
from sim.conflict import CONFLICT_KINDS, ConflictConfig
from sim.families import BUILTIN_FAMILIES, builtin_family, sample_member
from sim.layout import Arm, Junction
from sim.conflict_sampler import sample_conflict
from sim.sampler import SamplerConfig, sample_scenario
from sim.scenario import ScenarioError
from sim.scene import SceneSpec
from sim.meshing import build_scene

STEP = 0.1
RADIUS = SamplerConfig().pedestrian_radius


def _solid_triangles(scene) -> np.ndarray:
    """(m, 3, 2) ground projections of the flat triangles of walls and objects below head height."""
    kinds = np.array([o.kind in ("wall", "object") for o in scene.objects])
    tri = scene.vertices[scene.faces]
    keep = kinds[scene.face_object] & (tri[..., 2].min(axis=1) < 2.0) & (np.ptp(tri[..., 2], axis=1) < 1e-9)
    return tri[keep][..., :2]


def _inside(points: np.ndarray, tri: np.ndarray, margin: float) -> np.ndarray:
    """(n,) whether points lie within ``margin`` of any triangle (barycentric, then edge distance)."""
    p = points[:, None, :]  # n x 1 x 2
    a, b, c = tri[None, :, 0], tri[None, :, 1], tri[None, :, 2]
    v0, v1, v2 = c - a, b - a, p - a
    d00, d01, d11 = (v0 * v0).sum(-1), (v0 * v1).sum(-1), (v1 * v1).sum(-1)
    d20, d21 = (v2 * v0).sum(-1), (v2 * v1).sum(-1)
    den = d00 * d11 - d01 * d01
    u = (d11 * d20 - d01 * d21) / den
    v = (d00 * d21 - d01 * d20) / den
    inside = (u >= 0) & (v >= 0) & (u + v <= 1)

    def seg_dist(q0, q1):
        d = q1 - q0
        t = np.clip(((p - q0) * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-12), 0, 1)
        return np.linalg.norm(p - (q0 + t[..., None] * d), axis=-1)

    near = np.minimum(np.minimum(seg_dist(a, b), seg_dist(b, c)), seg_dist(c, a)) < margin
    return (inside | near).any(axis=1)


def _crosses(p: np.ndarray, q: np.ndarray, segments: np.ndarray) -> bool:
    """Whether segment p -> q properly crosses any segment ``[x0, y0, x1, y1]``."""
    def orient(a, b, c):
        return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])

    a, b = segments[:, :2], segments[:, 2:]
    d1, d2 = orient(a, b, p), orient(a, b, q)
    d3, d4 = orient(p, q, a), orient(p, q, b)
    return bool(np.any((d1 * d2 < 0) & (d3 * d4 < 0)))


def _check(s, speed_kmh: float | None) -> None:
    scene = build_scene(s.scene)
    tri = _solid_triangles(scene)
    times = np.arange(0.0, s.duration + STEP / 2, STEP)
    times = times[times <= s.duration]
    pose = Ego(s.ego).pose(times)
    mx = s.ego.radar_mount[0]
    radar = pose[:, :2] + mx * np.column_stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])
    assert not _inside(radar, tri, 0.0).any(), "radar inside a solid"
    # the car's body: a grid of points over its footprint, none inside a solid
    xs, ys = np.meshgrid(np.linspace(mx - s.ego.length, mx, 10), np.linspace(-s.ego.width / 2, s.ego.width / 2, 5))
    body = np.stack([pose[:, None, 0] + np.cos(pose[:, None, 2]) * xs.ravel() - np.sin(pose[:, None, 2]) * ys.ravel(),
                     pose[:, None, 1] + np.sin(pose[:, None, 2]) * xs.ravel() + np.cos(pose[:, None, 2]) * ys.ravel()], -1)
    assert not _inside(body.reshape(-1, 2), tri, 0.0).any(), "ego body inside a solid"
    for i, (kind, p) in enumerate(zip(s.kinds, s.pedestrians)):
        track = Pedestrian(p).trajectory.state(times)[0]
        assert not _inside(track, tri, RADIUS - 0.02).any(), f"pedestrian {i} inside a solid"
        # away from the car: the pedestrian's centre at least its radius from the footprint rectangle
        local_x = (track[:, 0] - pose[:, 0]) * np.cos(pose[:, 2]) + (track[:, 1] - pose[:, 1]) * np.sin(pose[:, 2])
        local_y = -(track[:, 0] - pose[:, 0]) * np.sin(pose[:, 2]) + (track[:, 1] - pose[:, 1]) * np.cos(pose[:, 2])
        dx = np.maximum(0.0, np.maximum(local_x - mx, mx - s.ego.length - local_x))
        dy = np.maximum(0.0, np.abs(local_y) - s.ego.width / 2)
        assert not (np.hypot(dx, dy) < RADIUS - 0.02).any(), f"pedestrian {i} overlaps the ego"
        if kind.startswith("nlos") and p.start_time == 0.0:
            assert _crosses(radar[0], np.asarray(p.waypoints[0]), scene.reflectors.segments), "hidden pedestrian in sight"
    tracks = [Pedestrian(p).trajectory.state(times)[0] for p in s.pedestrians]
    for i in range(len(tracks)):
        for j in range(i + 1, len(tracks)):
            assert np.linalg.norm(tracks[i] - tracks[j], axis=1).min() >= 2 * RADIUS - 0.02, "pedestrians overlap"
    if speed_kmh is not None and speed_kmh > 0:
        assert np.array(s.ego.speed_knots)[:, 1].max() >= 0.95 * speed_kmh / 3.6


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(family=st.sampled_from(BUILTIN_FAMILIES), member=st.integers(0, 2**31 - 1), seed=st.integers(0, 2**31 - 1),
       ego=st.sampled_from(["static", "dynamic"]), speed=st.floats(0.0, 50.0))
def test_scenarios_on_random_members_are_physically_possible(family, member, seed, ego, speed):
    scene, _ = sample_member(builtin_family(family), np.random.default_rng(member))
    cfg = SamplerConfig(ego_speed_mean_kmh=speed, ego_speed_sd_kmh=0.0, ego_speed_min_kmh=speed, ego_speed_max_kmh=max(speed, 0.1))
    try:
        s = sample_scenario({family: scene}, ego, cfg, np.random.default_rng(seed))
    except ScenarioError as exc:
        # only a member that cannot host the ego at all may refuse: it says so
        assert family in str(exc) or scene.name in str(exc)
        return
    _check(s, speed if ego == "dynamic" else None)


def _parked_cars_apart(s) -> None:
    """No two parked cars of a junction overlap (their footprints, from the layout)."""
    from shapely.geometry import Polygon

    boxes = [Polygon(b) for _, b, _ in s.scene.junction.parked_boxes()] if s.scene.junction is not None else []
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            assert not boxes[i].intersects(boxes[j]), f"parked cars {i} and {j} overlap"


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(CONFLICT_KINDS), family=st.sampled_from(BUILTIN_FAMILIES), member=st.integers(0, 2**31 - 1),
       seed=st.integers(0, 2**31 - 1), speed=st.sampled_from([0.0, 10.0, 15.0, 20.0, 30.0, 45.0, 60.0]))
# the jitter's wider roads shortened a wall between two arms of this Y-junction to 10 m, and its
# driveway at 22.8-26.3 m no longer fitted on it
@example(kind="cpnco", family="y_junction", member=2071248, seed=1, speed=0.0)
def test_conflict_scenarios_on_random_members_are_physically_possible(kind, family, member, seed, speed):
    if kind == "cpta":
        speed = min(speed, 20.0)
    scene, _ = sample_member(builtin_family(family), np.random.default_rng(member))
    cfg = SamplerConfig(conflict=ConflictConfig(kind=kind, ego_speed_kmh=speed))
    try:
        s = sample_conflict({family: scene}, speed, cfg, np.random.default_rng(seed))
    except ScenarioError as exc:
        assert family in str(exc) and kind in str(exc)
        return
    _check(s, speed)
    _parked_cars_apart(s)
    c = s.conflict
    assert c.kind == kind and c.time >= 4.0 - 1e-9 and s.kinds[c.pedestrian] == kind
    # the ego holds its set speed, and the run ends before the bodies would touch
    assert np.allclose(np.array(s.ego.speed_knots)[:, 1], speed / 3.6)
    assert (c.contact_time is None) == (speed == 0) and (speed == 0 or s.duration < c.contact_time <= c.time + 1e-9)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), ego=st.sampled_from(["static", "dynamic"]))
def test_scenarios_on_the_testbeds_are_physically_possible(b1, b2, seed, ego):
    _check(sample_scenario({"B1": b1.spec, "B2": b2.spec}, ego, SamplerConfig(), np.random.default_rng(seed)), None)


def test_an_impossible_constraint_names_the_scene_and_the_constraint():
    from sim.jitter import JitterConfig

    # a 2.9 m approach road leaves no room for a pedestrian beside the car
    narrow = SceneSpec(name="lane", junction=Junction(arms=(Arm(180, 2.9, 30), Arm(90, 6, 25), Arm(270, 6, 25)), sidewalk_width=0.4))
    still = SamplerConfig(jitter=JitterConfig(wall_offset=0.0, wall_angle_deg=0.0, road_width=0.0, reflection=0.0, backscatter_db=0.0))
    with pytest.raises(ScenarioError, match="scene 'lane': no valid ego-static scenario in 50 tries; the last one failed: "
                                            "the ego road is too narrow"):
        sample_scenario({"lane": narrow}, "static", still, np.random.default_rng(0))
