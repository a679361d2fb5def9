"""The Embree camera (`sim.camera`) against hand-worked geometry.

Expectations come from the documented conventions, worked out by hand in each test: OpenCV
optical frame (x right, y down, z forward), pixel centres at integer (u, v), pinhole
``f = (W / 2) / tan(hfov / 2)``, equidistant fisheye ``f = (W / 2) / (hfov / 2)``, ego x forward,
y left, z up, pitch positive looking down. A test wall is a 0.3 m thick box around the line x = 10,
so its camera-facing face is the plane x = 9.85.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.actors import Pedestrian, PedestrianSpec, body_mesh
from sim.camera import (
    Appearance,
    Camera,
    CameraConfig,
    Lighting,
    extrinsics,
    intrinsics,
    pixel_rays,
    project,
    unproject,
)
from sim.labels import SEMANTIC_CLASSES, Semantic
from sim.scene import SceneSpec, WallSpec
from sim.meshing import build_scene
from sim.schema import ConfigError, from_dict

FACE_X = 9.85


def wall_scene(material: str = "concrete"):
    wall = WallSpec(name="w", start=(10.0, -30.0), end=(10.0, 30.0), thickness=0.3, height=12.0, material=material)
    return build_scene(SceneSpec(name="wall", walls=(wall,), ground_margin=20.0))


def srgb(x: np.ndarray) -> np.ndarray:
    """The sRGB transfer function (IEC 61966-2-1), 0-255."""
    x = np.clip(np.asarray(x, float), 0, 1)
    return 255 * np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def linear(code: np.ndarray) -> np.ndarray:
    c = np.asarray(code, float) / 255
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def standing(x: float, y: float) -> tuple:
    """A pedestrian standing at (x, y) facing +x (t = 0: gait amplitude zero)."""
    return Pedestrian(PedestrianSpec(waypoints=((x, y), (x + 1.0, y)))).state(0.0)


def test_semantic_table():
    assert SEMANTIC_CLASSES[:6] == ("sky", "road", "sidewalk", "wall", "pedestrian", "object")
    assert [int(Semantic[n.upper()]) for n in SEMANTIC_CLASSES] == list(range(len(SEMANTIC_CLASSES)))


def test_config_validation():
    assert from_dict(CameraConfig, {}, source="t") == CameraConfig()
    with pytest.raises(ConfigError, match="model"):
        from_dict(CameraConfig, {"model": "orthographic"}, source="t")
    with pytest.raises(ConfigError, match="hfov_deg"):
        from_dict(CameraConfig, {"model": "pinhole", "hfov_deg": 175.0}, source="t")
    with pytest.raises(ConfigError, match="hfov_deg"):
        from_dict(CameraConfig, {"model": "fisheye", "hfov_deg": 210.0}, source="t")
    from_dict(CameraConfig, {"model": "fisheye", "hfov_deg": 200.0, "width": 200, "height": 100}, source="t")


# --- depth against the analytic wall ----------------------------------------------------------


def test_pinhole_depth_to_wall():
    cfg = CameraConfig(width=161, height=81, hfov_deg=90.0, mount=(0.0, 0.0, 1.5, 0.0, 0.0))
    frame = Camera(wall_scene(), cfg).render(np.zeros(3))
    f = 80.5 / math.tan(math.radians(45))  # by hand: (W / 2) / tan(hfov / 2)
    assert frame.depth[40, 80] == pytest.approx(FACE_X, abs=1e-4)  # centre pixel (u, v) = (80, 40)
    assert frame.semantic[40, 80] == Semantic.WALL
    dx, dy = (130 - 80) / f, (20 - 40) / f  # pixel row 20, column 130: up and to the right
    assert frame.depth[20, 130] == pytest.approx(FACE_X * math.sqrt(1 + dx**2 + dy**2), rel=1e-5)
    # bottom-centre pixel looks down at the ground plane z = 0, 1.5 m below the camera
    dy = 40 / f
    assert frame.depth[80, 80] == pytest.approx(1.5 * math.sqrt(1 + dy**2) / dy, rel=1e-5)
    assert frame.semantic[80, 80] == Semantic.ROAD
    assert np.all(frame.instance == -1)
    assert frame.depth.dtype == np.float32 and frame.rgb.dtype == np.uint8 and frame.rgb.shape == (81, 161, 3)


def test_depth_with_ego_pose_and_mount():
    scene = wall_scene()
    # the ego yawed by 0.3 rad and the camera yawed back: it looks along world +x
    cfg = CameraConfig(width=161, height=81, hfov_deg=90.0, mount=(0.5, 0.0, 1.5, -math.degrees(0.3), 0.0))
    frame = Camera(scene, cfg).render(np.array([2.0, 1.0, 0.3]))
    assert frame.depth[40, 80] == pytest.approx(FACE_X - 2.0 - 0.5 * math.cos(0.3), abs=1e-4)
    # pitched 10 deg down, the optical axis meets the ground 1.5 / tan(10 deg) = 8.5 m ahead
    cfg = CameraConfig(width=161, height=81, hfov_deg=90.0, mount=(0.0, 0.0, 1.5, 0.0, 10.0))
    frame = Camera(scene, cfg).render(np.zeros(3))
    assert frame.depth[40, 80] == pytest.approx(1.5 / math.sin(math.radians(10)), rel=1e-5)
    assert frame.semantic[40, 80] == Semantic.ROAD


def test_fisheye_depth_beyond_pinhole_range():
    cfg = CameraConfig(model="fisheye", width=161, height=81, hfov_deg=190.0, mount=(0.0, 0.0, 1.5, 0.0, 0.0))
    frame = Camera(wall_scene(), cfg).render(np.zeros(3))
    f = 80.5 / math.radians(95)  # by hand: r = f theta reaches the edge at theta = hfov / 2
    assert frame.depth[40, 80] == pytest.approx(FACE_X, abs=1e-4)
    # on the centre row the ray stays horizontal, theta to the right: 24, 47 and 59 deg here
    for col in (100, 120, 130):
        theta = (col - 80) / f
        assert frame.depth[40, col] == pytest.approx(FACE_X / math.cos(theta), rel=1e-5)
    # past 90 deg off axis (theta = 94 deg) the camera sees behind its own plane: nothing there
    assert frame.semantic[40, 160] == Semantic.SKY and frame.depth[40, 160] == 0


# --- semantic classes in B1 -------------------------------------------------------------------

POSE_B1 = np.array([-9.0, -1.375, 0.0])  # ego in the right lane, 9 m before the junction
# default camera: mount (1.8, 0, 1.4), pitch 5 deg down, 320 x 160, hfov 100 deg
CAM_X, CAM_Y, CAM_Z, PITCH = -9.0 + 1.8, -1.375, 1.4, math.radians(5)
F, CX, CY = 160 / math.tan(math.radians(50)), 159.5, 79.5


def _b1_pixel(x: float, y: float, z: float) -> tuple[int, int]:
    """(row, column) of the pixel that sees world point (x, y, z) from POSE_B1 (ego yaw 0)."""
    fwd, left, up = x - CAM_X, y - CAM_Y, z - CAM_Z
    along = fwd * math.cos(PITCH) - up * math.sin(PITCH)  # optical z
    down = -(fwd * math.sin(PITCH) + up * math.cos(PITCH))  # optical y
    return round(CY + F * down / along), round(CX - F * left / along)


def _plane_depth(row: int, col: int, plane_x: float) -> float:
    """Distance along the ray of pixel (row, col) from the camera to the vertical plane x = plane_x."""
    dx, dy = (col - CX) / F, (row - CY) / F
    # optical (dx, dy, 1) is body (forward 1, left -dx, up -dy); pitching down mixes forward and up
    forward = (math.cos(PITCH) - dy * math.sin(PITCH)) / math.sqrt(1 + dx * dx + dy * dy)
    return (plane_x - CAM_X) / forward


def test_b1_semantics(b1):
    frame = Camera(b1, CameraConfig()).render(POSE_B1)
    # bottom rows look 35.6 deg down: the road 2 m ahead, far from the sidewalks at |y| >= 2 m
    assert np.all(frame.semantic[150:, 150:170] == Semantic.ROAD)
    # the frontal wall (face x = 5.5) straight ahead at camera height, and both sidewalk tops
    row, col = _b1_pixel(5.5, CAM_Y, CAM_Z)
    assert (row, col) == (68, 160)  # 5 deg above the optical axis
    assert np.all(frame.semantic[row - 3 : row + 4, 140:180] == Semantic.WALL)
    assert frame.depth[row, col] == pytest.approx(_plane_depth(row, col, 5.5), rel=1e-5)
    for y in (-2.4, 2.4):  # sidewalks span 2.0 <= |y| <= 2.75, 0.12 m high
        row, col = _b1_pixel(-4.0, y, 0.12)
        assert np.all(frame.semantic[row - 1 : row + 2, col - 1 : col + 2] == Semantic.SIDEWALK), y
    row, col = _b1_pixel(-2.0, 2.75, 2.0)  # the ego road's left wall
    assert np.all(frame.semantic[row - 1 : row + 2, col - 1 : col + 2] == Semantic.WALL)
    # top rows look 25.6 deg up: over the 3 m walls (4.7 m high at the end of the ego road)
    assert np.all(frame.semantic[:10, 140:180] == Semantic.SKY)
    assert np.all(frame.depth[:10, 140:180] == 0)
    assert np.all((frame.depth == 0) == (frame.semantic == Semantic.SKY))


def test_b1_pedestrians(b1):
    cam = Camera(b1, CameraConfig())
    states = [standing(-3.0, -1.375), standing(-3.0, 0.125)]
    frame = cam.render(POSE_B1, body_mesh(states), Lighting(), Appearance.sample(2, np.random.default_rng(0)))
    # torso centre 0.53 h + 0.144 h = 1.18 m up; its front face 0.065 m before x = -3
    front = -3.0 - 0.065
    row, col = _b1_pixel(front, CAM_Y, 0.674 * 1.75)
    assert frame.semantic[row, col] == Semantic.PEDESTRIAN
    assert frame.instance[row, col] == 0
    assert frame.depth[row, col] == pytest.approx(_plane_depth(row, col, front), abs=2e-3)
    # the second pedestrian stands 1.5 m to the left: all of its pixels lie left of the centre
    cols = np.nonzero(frame.instance == 1)[1]
    assert len(cols) > 50 and cols.max() < CX
    assert np.all((frame.instance >= 0) == (frame.semantic == Semantic.PEDESTRIAN))
    assert frame.instance.dtype == np.int16
    # without bodies the same pixel sees the frontal wall
    assert cam.render(POSE_B1).semantic[row, col] == Semantic.WALL


# --- projection -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "cfg",
    [
        CameraConfig(),
        CameraConfig(model="fisheye", hfov_deg=190.0),
        CameraConfig(model="fisheye", width=96, height=96, hfov_deg=200.0),
    ],
)
def test_projection_round_trip(cfg):
    rays = pixel_rays(cfg)
    assert rays.shape == (cfg.height, cfg.width, 3)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=1e-12)
    v, u = np.mgrid[0 : cfg.height, 0 : cfg.width]
    uv, valid = project(cfg, rays.reshape(-1, 3) * 7.3)
    assert valid.all()
    np.testing.assert_allclose(uv, np.column_stack([u.ravel(), v.ravel()]), atol=1e-7)
    # 3D points project and unproject onto their own rays, behind the image plane included
    rng = np.random.default_rng(1)
    max_theta = math.radians(min(cfg.hfov_deg / 2 + 20, 170) if cfg.model == "fisheye" else 60)
    theta, phi = rng.uniform(0, max_theta, 500), rng.uniform(-math.pi, math.pi, 500)
    unit = np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    pts = rng.uniform(0.5, 40, (500, 1)) * unit
    uv, valid = project(cfg, pts)
    assert valid.sum() > 100
    back = unproject(cfg, uv[valid])
    np.testing.assert_allclose(back, pts[valid] / np.linalg.norm(pts[valid], axis=1, keepdims=True), atol=1e-9)


def test_projection_by_hand():
    pin = CameraConfig(width=320, height=160, hfov_deg=100.0)
    f = 160 / math.tan(math.radians(50))
    np.testing.assert_allclose(intrinsics(pin), [[f, 0, 159.5], [0, f, 79.5], [0, 0, 1]])
    uv, valid = project(pin, np.array([[math.tan(math.radians(30)), 0.0, 1.0], [0.0, 0.0, -1.0]]))
    assert uv[0] == pytest.approx([159.5 + f * math.tan(math.radians(30)), 79.5])
    assert valid.tolist() == [True, False]  # behind a pinhole camera
    # the edge of the image (u = -0.5) is hfov / 2 off axis
    edge = unproject(pin, np.array([[-0.5, 79.5]]))[0]
    assert math.degrees(math.acos(edge[2])) == pytest.approx(50.0) and edge[0] < 0
    fish = CameraConfig(model="fisheye", width=320, height=160, hfov_deg=190.0)
    f = 160 / math.radians(95)
    theta = math.radians(94)  # behind the image plane, 4 deg short of the right edge
    uv, valid = project(fish, np.array([[math.sin(theta), 0.0, math.cos(theta)], [0.0, 0.0, -1.0]]))
    assert uv[0] == pytest.approx([159.5 + f * theta, 79.5]) and valid.tolist() == [True, False]
    edge = unproject(fish, np.array([[319.5, 79.5]]))[0]
    assert math.degrees(math.acos(edge[2])) == pytest.approx(95.0) and edge[0] > 0


def test_extrinsics_by_hand_and_against_depth():
    cfg = CameraConfig(width=161, height=81, hfov_deg=90.0, mount=(1.2, 0.3, 1.5, 10.0, 5.0))
    pose = np.array([1.0, 0.5, 0.2])
    ext = extrinsics(cfg, pose)
    yaw, pitch = 0.2 + math.radians(10), math.radians(5)
    c, s = math.cos(0.2), math.sin(0.2)
    origin = [1.0 + 1.2 * c - 0.3 * s, 0.5 + 1.2 * s + 0.3 * c, 1.5]
    np.testing.assert_allclose(ext[:3, 3], origin, atol=1e-12)
    np.testing.assert_allclose(ext[:3, 0], [math.sin(yaw), -math.cos(yaw), 0], atol=1e-12)  # right
    forward = [math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), -math.sin(pitch)]
    np.testing.assert_allclose(ext[:3, 2], forward, atol=1e-12)
    np.testing.assert_allclose(ext[3], [0, 0, 0, 1])
    frame = Camera(wall_scene(), cfg).render(pose)
    np.testing.assert_allclose(frame.extrinsics, ext, atol=1e-6)
    rays = pixel_rays(cfg)
    for target in ([FACE_X, 2.0, 2.0], [FACE_X, 6.0, 0.5], [FACE_X, 3.0, 4.0]):
        target = np.array(target)
        cam_pt = np.linalg.inv(ext) @ np.append(target, 1.0)
        uv, valid = project(cfg, cam_pt[None, :3])
        assert valid[0]
        col, row = np.round(uv[0]).astype(int)
        depth = float(frame.depth[row, col])
        assert depth == pytest.approx(np.linalg.norm(target - origin), abs=0.1)
        hit = ext[:3, 3] + depth * (ext[:3, :3] @ rays[row, col])
        assert hit[0] == pytest.approx(FACE_X, abs=1e-3)  # on the wall face
        assert np.linalg.norm(hit - target) < 0.1  # within a pixel of the projected point


# --- shading ----------------------------------------------------------------------------------


def test_shading_plain_wall_by_hand():
    scene = wall_scene(material="metal")  # plain texture, colour (0.70, 0.72, 0.75)
    cam = Camera(scene, CameraConfig(width=161, height=81, hfov_deg=90.0, mount=(0.0, 0.0, 1.5, 0.0, 0.0)))
    albedo = np.array([0.70, 0.72, 0.75])
    # sun behind the camera (towards -x), 30 deg high: the wall (normal -x) gets cos = 0.866
    lit = cam.render(np.zeros(3), lighting=Lighting(sun_azimuth=math.pi, sun_elevation=math.radians(30), ambient=0.3))
    expect = srgb(albedo * (0.3 + math.cos(math.radians(30))))
    assert np.abs(lit.rgb[40, 80].astype(float) - expect).max() <= 1.0
    # sun behind the wall: ambient only, exposure doubles it
    back = cam.render(np.zeros(3), lighting=Lighting(sun_azimuth=0.0, ambient=0.3, exposure=2.0))
    assert np.abs(back.rgb[40, 80].astype(float) - srgb(albedo * 0.6)).max() <= 1.0


def test_wall_casts_shadow_on_ground():
    low = WallSpec(name="w", start=(10.0, -30.0), end=(10.0, 30.0), height=2.0)
    cam = Camera(build_scene(SceneSpec(name="low", walls=(low,), ground_margin=20.0)),
                 CameraConfig(width=161, height=81, hfov_deg=90.0, mount=(0.0, 0.0, 1.5, 0.0, 0.0)))
    # the sun 45 deg high beyond the 2 m wall shades the ground from x = 9.85 - 2 = 7.85 to the
    # wall; the same sun from behind the camera shades nothing and lights the ground equally
    elevation = math.radians(45)
    behind = cam.render(np.zeros(3), lighting=Lighting(sun_azimuth=0.0, sun_elevation=elevation, ambient=0.3))
    front = cam.render(np.zeros(3), lighting=Lighting(sun_azimuth=math.pi, sun_elevation=elevation, ambient=0.3))
    # row v sees the ground at x = 1.5 f / (v - cy), f = 80.5, cy = 40: row 55 at 8.05 m, row 64 at 5.03 m
    ratio = linear(behind.rgb[55, 60:101]) / linear(front.rgb[55, 60:101])
    assert ratio.mean() == pytest.approx(0.3 / (0.3 + math.sin(elevation)), rel=0.05)
    ratio = linear(behind.rgb[64, 60:101]) / linear(front.rgb[64, 60:101])
    assert ratio.mean() == pytest.approx(1.0, rel=0.02)


def test_textures_vary_and_bricks_show_courses():
    # 2 m before a brick wall, 20 deg over 161 columns: 4.4 mm per pixel, 75 mm courses = 17 rows
    cfg = CameraConfig(width=161, height=321, hfov_deg=20.0, mount=(7.85, 0.0, 1.5, 0.0, 0.0))
    frame = Camera(wall_scene(material="brick"), cfg).render(np.zeros(3), lighting=Lighting(sun_azimuth=math.pi))
    f = 80.5 / math.tan(math.radians(10))
    column = linear(frame.rgb[:, 100, 0])  # 88 mm off centre: between the vertical joints
    spectrum = np.abs(np.fft.rfft(column - column.mean()))
    period = len(column) / (1 + np.argmax(spectrum[1:]))
    assert period == pytest.approx(0.075 / (2.0 / f), rel=0.06)
    assert frame.rgb[:, :, 0].std() > 5
    # concrete and asphalt are textured too; a plain material is flat
    plain = Camera(wall_scene(material="metal"), cfg).render(np.zeros(3), lighting=Lighting(sun_azimuth=math.pi))
    assert np.ptp(plain.rgb.reshape(-1, 3), axis=0).max() == 0
    concrete = Camera(wall_scene(material="concrete"), cfg).render(np.zeros(3), lighting=Lighting(sun_azimuth=math.pi))
    assert concrete.rgb.std() > 1


# --- determinism ------------------------------------------------------------------------------


def test_deterministic_and_lighting_only_changes_rgb(b1):
    cam = Camera(b1, CameraConfig(width=128, height=64))
    bodies = body_mesh([standing(-3.0, -1.375)])
    look = Appearance.sample(1, np.random.default_rng(5))
    a = cam.render(POSE_B1, bodies, Lighting(), look)
    b = Camera(b1, CameraConfig(width=128, height=64)).render(POSE_B1, bodies, Lighting(), look)
    for name in ("rgb", "semantic", "depth", "instance", "intrinsics", "extrinsics"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    c = cam.render(POSE_B1, bodies, Lighting.sample(np.random.default_rng(9)), look)
    assert np.any(a.rgb != c.rgb)
    for name in ("semantic", "depth", "instance"):
        np.testing.assert_array_equal(getattr(a, name), getattr(c, name))


def test_lighting_and_appearance_sampling():
    rng = np.random.default_rng(0)
    for _ in range(50):
        light = Lighting.sample(rng)
        assert math.radians(10) <= light.sun_elevation <= math.radians(70)
        assert 0 < light.sun_intensity <= 1.3 and light.ambient > 0
        assert np.linalg.norm(light.sun_direction) == pytest.approx(1.0)
    assert Lighting.sample(np.random.default_rng(3)) == Lighting.sample(np.random.default_rng(3))
    look = Appearance.sample(3, np.random.default_rng(0))
    colours = look.part_colours()
    assert colours.shape == (30, 3) and np.all((colours >= 0) & (colours <= 1))
    np.testing.assert_array_equal(colours[10 + 1], look.skin[1])  # head of pedestrian 1
    np.testing.assert_array_equal(colours[10 + 8], look.trousers[1])  # its left shin
    np.testing.assert_array_equal(colours[3], look.shirt[0])  # right upper arm of pedestrian 0
