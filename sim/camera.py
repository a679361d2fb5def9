"""Front camera rendered with Embree primary rays: RGB, semantic mask, depth and instance ids.

Frames: world is the scene's own; ego: x forward, y left, z up, origin at the rear-axle centre on
the ground. The camera's **optical frame** is OpenCV's: x right, y down, z forward. Pixel
coordinates ``(u, v)`` are (column, row) with the centre of pixel ``[row i, column j]`` at
``(u, v) = (j, i)``; the image spans ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``. Square pixels,
``cx = (W - 1) / 2``, ``cy = (H - 1) / 2``; ``pinhole``: ``u = f x / z + cx``, ``v = f y / z + cy``,
``f = (W / 2) / tan(hfov / 2)``; ``fisheye`` (equidistant): a ray ``theta`` off the optical axis
lands at radius ``r = f theta`` from ``(cx, cy)`` towards its ``(x, y)``, ``f = (W / 2) / (hfov / 2)``,
so the left and right edges are at ``theta = hfov / 2`` (up to 100 deg).

Shading (linear RGB): ``albedo * (ambient + sun * max(0, n . l) * unshadowed) * exposure``, then
sRGB. ``albedo``: material colour times a deterministic procedural texture of the world hit point
(hashes of integer cells, no global random state), filtered by the pixel footprint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geometry import rowdot
from .labels import Semantic
from .occluder import Occluder, segment_rays
from .poses import Mount, pose_matrix
from .scene import TEXTURES, Scene
from .schema import FieldError, Schema, spec

__all__ = [
    "CameraConfig", "Lighting", "Appearance", "CameraFrame", "Camera",
    "intrinsics", "extrinsics", "pose_matrix", "unproject", "project", "pixel_rays",
    "triangle_semantics", "nearest_hit", "texture_albedo",
]


_KIND_SEMANTIC = {"road": Semantic.ROAD, "sidewalk": Semantic.SIDEWALK, "wall": Semantic.WALL, "object": Semantic.OBJECT}
# the optical frame's axes as columns in the camera body frame (x forward, y left, z up)
_OPTICAL_TO_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class CameraConfig(Schema):
    """A camera. ``mount``: ``[x, y, z, yaw_deg, pitch_deg]`` in the ego frame (m, deg), yaw
    positive to the left, pitch positive looking down. ``hfov_deg``: horizontal field of view."""

    model: str = spec("pinhole", choices=("pinhole", "fisheye"))
    width: int = spec(320, min=2, max=8192)
    height: int = spec(160, min=2, max=8192)
    hfov_deg: float = spec(100.0, gt=1.0, max=200.0)
    mount: tuple[float, float, float, float, float] = (1.8, 0.0, 1.4, 0.0, 5.0)

    def _check(self) -> None:
        if self.model == "pinhole" and self.hfov_deg > 170.0:
            raise FieldError("hfov_deg", f"a pinhole camera needs hfov_deg <= 170, got {self.hfov_deg}")
        corner = self.hfov_deg / 2 * math.hypot(self.width, self.height) / self.width
        if self.model == "fisheye" and corner >= 180.0:
            raise FieldError("hfov_deg", f"the image corners would look {corner:.1f} deg off axis (< 180 allowed)")


def _focal(config: CameraConfig) -> float:
    half = math.radians(config.hfov_deg) / 2
    return config.width / 2 / (math.tan(half) if config.model == "pinhole" else half)


def intrinsics(config: CameraConfig) -> np.ndarray:
    """(3, 3) ``[[f, 0, cx], [0, f, cy], [0, 0, 1]]``; for ``fisheye`` f is the equidistant r / theta."""
    f = _focal(config)
    return np.array([[f, 0.0, (config.width - 1) / 2], [0.0, f, (config.height - 1) / 2], [0.0, 0.0, 1.0]])


def extrinsics(config: CameraConfig, ego_pose: np.ndarray) -> np.ndarray:
    """(4, 4) camera(optical)-to-world transform at ``ego_pose`` ``[x, y, yaw]`` (m, rad)."""
    m = Mount.from_config(config.mount)
    c, s = math.cos(m.pitch), math.sin(m.pitch)
    pitch_down = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # +pitch turns x towards -z
    mount = pose_matrix(m.planar, m.z)
    mount[:3, :3] = mount[:3, :3] @ pitch_down @ _OPTICAL_TO_BODY
    return pose_matrix(ego_pose) @ mount


def unproject(config: CameraConfig, uv: np.ndarray) -> np.ndarray:
    """Unit ray directions (n, 3), optical frame, through pixel coordinates ``uv`` (n, 2)."""
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    k = intrinsics(config)
    dx, dy = (uv[:, 0] - k[0, 2]) / k[0, 0], (uv[:, 1] - k[1, 2]) / k[1, 1]
    if config.model == "pinhole":
        d = np.column_stack([dx, dy, np.ones_like(dx)])
        return d / np.linalg.norm(d, axis=1, keepdims=True)
    theta = np.hypot(dx, dy)
    s = np.sinc(theta / np.pi)  # sin(theta) / theta, 1 on the axis
    return np.column_stack([dx * s, dy * s, np.cos(theta)])


def project(config: CameraConfig, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (n, 2) of points (n, 3) in the optical frame, and a (n,) valid mask.

    Valid: projectable (pinhole: z > 0; fisheye: not on the backward axis) and inside the image
    ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``. Points that cannot be projected get NaN.
    """
    p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    k = intrinsics(config)
    rho, z = np.hypot(p[:, 0], p[:, 1]), p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        if config.model == "pinhole":
            ok, scale = z > 1e-12, 1.0 / z
        else:  # r / rho = f theta / rho, which tends to f / z on the axis
            ok = (rho > 1e-12) | (z > 1e-12)
            scale = np.where(rho > 1e-12, np.arctan2(rho, z) / rho, 1.0 / z)
        uv = np.where(ok[:, None], k[0, 0] * p[:, :2] * scale[:, None] + k[:2, 2], np.nan)
    inside = np.all((uv >= -0.5) & (uv <= [config.width - 0.5, config.height - 0.5]), axis=1)
    return uv, ok & inside


def pixel_rays(config: CameraConfig) -> np.ndarray:
    """(H, W, 3) unit ray directions through the pixel centres, optical frame."""
    v, u = np.mgrid[0 : config.height, 0 : config.width].astype(np.float64)
    return unproject(config, np.column_stack([u.ravel(), v.ravel()])).reshape(config.height, config.width, 3)


@dataclass(frozen=True)
class Lighting:
    """Sun and sky. ``sun_azimuth``/``sun_elevation``: world direction towards the sun (rad,
    counter-clockwise from +x / above the horizon); ``sun_intensity``, ``ambient``: irradiance
    scaling the albedo; ``exposure`` scales all before sRGB; ``sky_colour``: zenith, linear RGB."""

    sun_azimuth: float = spec(2.4, min=-7.0, max=7.0)
    sun_elevation: float = spec(0.7, min=0.0, max=math.pi / 2)
    sun_intensity: float = spec(1.0, min=0.0, max=10.0)
    ambient: float = spec(0.35, min=0.0, max=10.0)
    exposure: float = spec(1.0, gt=0.0, max=100.0)
    sky_colour: tuple[float, float, float] = spec((0.33, 0.52, 0.90), min=0.0, max=1.0)

    @property
    def sun_direction(self) -> np.ndarray:
        """(3,) unit vector towards the sun, world."""
        ce = math.cos(self.sun_elevation)
        return np.array([ce * math.cos(self.sun_azimuth), ce * math.sin(self.sun_azimuth), math.sin(self.sun_elevation)])

    @classmethod
    def sample(cls, rng: np.random.Generator) -> "Lighting":
        """Daytime: sun 10-70 deg high from any side, clear to overcast skies, exposure +/- 1/3 EV."""
        cloud = float(rng.uniform(0.0, 1.0))
        sky = (1 - cloud) * np.array([0.30, 0.50, 0.92]) + cloud * np.array([0.62, 0.65, 0.70])
        return cls(
            sun_azimuth=float(rng.uniform(-math.pi, math.pi)),
            sun_elevation=math.radians(float(rng.uniform(10.0, 70.0))),
            sun_intensity=float(rng.uniform(0.9, 1.3)) * (1.0 - 0.7 * cloud),
            ambient=float(rng.uniform(0.2, 0.35)) + 0.25 * cloud,
            exposure=float(2 ** rng.uniform(-1 / 3, 1 / 3)),
            sky_colour=tuple(float(c) for c in sky),
        )


@dataclass(frozen=True)
class Appearance:
    """Linear RGB albedo (P, 3) per pedestrian: shirt (torso, arms), trousers (legs), skin (head)."""

    shirt: np.ndarray
    trousers: np.ndarray
    skin: np.ndarray

    @classmethod
    def sample(cls, n_pedestrians: int, rng: np.random.Generator) -> "Appearance":
        """Any shirt colour; denim, black, grey, khaki or navy trousers; light to dark skin."""
        n = n_pedestrians
        palette = np.array([[0.05, 0.08, 0.20], [0.02, 0.02, 0.02], [0.15, 0.15, 0.15], [0.35, 0.28, 0.16], [0.02, 0.03, 0.09]])
        trousers = palette[rng.integers(0, len(palette), n)] * rng.uniform(0.8, 1.2, (n, 1))
        t = rng.uniform(0.0, 1.0, (n, 1))
        skin = (1 - t) * np.array([0.62, 0.44, 0.34]) + t * np.array([0.09, 0.05, 0.03])
        return cls(shirt=rng.uniform(0.02, 0.75, (n, 3)), trousers=trousers, skin=skin)

    @classmethod
    def neutral(cls, n_pedestrians: int) -> "Appearance":
        """Grey clothes and a mid skin tone for everyone."""
        return cls(*(np.tile(c, (n_pedestrians, 1)) for c in ([0.4] * 3, [0.15] * 3, [0.35, 0.24, 0.18])))

    def part_colours(self) -> np.ndarray:
        """(10 P, 3) albedo per flattened part index (``PART_NAMES`` order per pedestrian)."""
        parts = np.stack([self.shirt, self.skin] + [self.shirt] * 4 + [self.trousers] * 4, axis=1)  # P x 10 x 3
        return parts.reshape(-1, 3)


@dataclass(frozen=True)
class CameraFrame:
    """One rendered image.

    Attributes:
        rgb: (H, W, 3) uint8, sRGB after exposure. semantic: (H, W) uint8 :class:`Semantic` ids.
        depth: (H, W) float32, metres along each pixel's ray to the first hit (0: sky / no hit).
        instance: (H, W) int16 pedestrian instance id, -1 elsewhere.
        intrinsics: (3, 3) float32. extrinsics: (4, 4) float32 camera(optical)-to-world.
    """

    rgb: np.ndarray
    semantic: np.ndarray
    depth: np.ndarray
    instance: np.ndarray
    intrinsics: np.ndarray
    extrinsics: np.ndarray


def triangle_semantics(scene: Scene) -> np.ndarray:
    """(F,) uint8 :class:`Semantic` id of every scene triangle, from its object's kind."""
    return np.array([_KIND_SEMANTIC[o.kind] for o in scene.objects], dtype=np.uint8)[scene.face_object]


def nearest_hit(static: Occluder, dynamic: Occluder | None, origin: np.ndarray, direction: np.ndarray):
    """First hits of rays (k, 3) in two scenes: distance (k,) (inf: none), triangle (k,) of the
    nearer scene (-1: none) and (k,) bool, True where the dynamic scene's hit is nearer."""
    dist, prim = static.first_hit(origin, direction)
    if dynamic is None or dynamic.n_triangles == 0:
        return dist, prim, np.zeros(len(dist), dtype=bool)
    d_dist, d_prim = dynamic.first_hit(origin, direction)
    is_dyn = d_dist < dist
    return np.where(is_dyn, d_dist, dist), np.where(is_dyn, d_prim, prim), is_dyn


def _hash(i: np.ndarray, j: np.ndarray, salt: int) -> np.ndarray:
    """Deterministic uniform [0, 1) per integer cell ``(i, j)`` (murmur3's 64-bit finaliser)."""
    return _mix(*_keys(i, j, salt))


def _keys(i: np.ndarray, j: np.ndarray, salt: int) -> tuple[np.ndarray, np.ndarray]:
    """The two integer keys :func:`_hash` mixes; moving one cell along i or j adds a constant."""
    return (
        np.asarray(i, dtype=np.int64).view(np.uint64) * np.uint64(0x9E3779B97F4A7C15),
        np.asarray(j, dtype=np.int64).view(np.uint64) * np.uint64(0xD6E8FEB86659FD93) + np.uint64(salt),
    )


def _mix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Uniform [0, 1) from two keys."""
    h = a ^ b
    for m in (0xFF51AFD7ED558CCD, 0xC4CEB9FE1A85EC53):
        h ^= h >> np.uint64(33)
        h *= np.uint64(m)
    h ^= h >> np.uint64(33)
    return (h >> np.uint64(11)).astype(np.float64) * 2.0**-53


def _value_noise(s: np.ndarray, t: np.ndarray, cell: float, salt: int) -> np.ndarray:
    """Smooth noise in [0, 1) on a lattice of ``cell`` metres (smoothstep-bilinear)."""
    x, y = s / cell, t / cell
    i, j = np.floor(x), np.floor(y)
    fx, fy = x - i, y - j
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    ki, kj = _keys(i, j, salt)
    # cell (i + di, j + dj): the keys shift by di and dj times their multipliers (mod 2^64)
    a, b, c, d = (_mix(ki + np.uint64(di * 0x9E3779B97F4A7C15), kj + np.uint64(dj * 0xD6E8FEB86659FD93)) for dj in (0, 1) for di in (0, 1))
    return (a + (b - a) * fx) * (1 - fy) + (c + (d - c) * fx) * fy


def _joint(x: np.ndarray, period: float, width: float, fp: np.ndarray) -> np.ndarray:
    """Coverage (0-1) of joints ``[k period, k period + width)`` in a box of width ``fp`` around x
    (exact box filter of the periodic pulse, so thin mortar lines never alias)."""
    def cum(z):  # total joint length in [0, z]
        return np.floor(z / period) * width + np.minimum(np.mod(z, period), width)
    fp = np.maximum(fp, 1e-6)
    return (cum(x + fp / 2) - cum(x - fp / 2)) / fp


def _detail(fp: np.ndarray, feature: float) -> np.ndarray:
    """Weight (0-1) of a ``feature``-metre pattern seen with a ``fp``-metre pixel footprint."""
    return np.clip(1.5 - fp / feature, 0.0, 1.0)


def _grain(s: np.ndarray, t: np.ndarray, cell: float, salt: int, fp: np.ndarray, smooth: bool = False) -> np.ndarray:
    """Zero-mean noise on ``cell``-metre cells (smooth: value noise), faded by :func:`_detail`."""
    w = _detail(fp, cell)
    out = np.zeros(len(s))
    on = np.nonzero(w > 0)[0]
    s, t = s[on], t[on]
    out[on] = (_value_noise(s, t, cell, salt) if smooth else _hash(np.floor(s / cell), np.floor(t / cell), salt)) - 0.5
    return out * w


def texture_albedo(texture: np.ndarray, colour: np.ndarray, p: np.ndarray, n: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Albedo (k, 3) at hit points ``p`` (k, 3, world) on surfaces with geometric normals ``n``.

    ``texture``: (k,) index into ``TEXTURES``; ``colour``: (k, 3) base albedo; ``fp``: (k,) pixel
    footprint (m): patterns finer than a pixel fade to their mean. Surface coordinates are
    ``(x, y)`` on horizontal faces and (position along the face, z) on the others.
    """
    flat = np.abs(n[:, 2]) > 0.7
    tx, ty = -n[:, 1], n[:, 0]
    length = np.maximum(np.sqrt(tx * tx + ty * ty), 1e-12)
    s_all = np.where(flat, p[:, 0], rowdot(p[:, :2], (tx / length, ty / length)))
    t_all = np.where(flat, p[:, 1], p[:, 2])
    out = colour.copy()
    for i, name in enumerate(TEXTURES):
        m = np.flatnonzero(texture == i)
        if name == "plain" or len(m) == 0:
            continue
        s, t, f, c = s_all[m], t_all[m], fp[m], np.take(colour, m, axis=0)
        if name == "brick":  # running bond, 0.25 x 0.075 m courses, 12 mm darker mortar
            L, H = 0.25, 0.075
            row = np.floor(t / H)
            s = s + 0.5 * L * np.mod(row, 2)
            tint = 0.95 + (0.8 + 0.35 * _hash(np.floor(s / L), row, 11) - 0.95) * _detail(f, L)
            tint *= 1.0 + 0.12 * _grain(s, t, 0.03, 12, f, smooth=True)
            mortar = (1 - (1 - _joint(s, L, 0.012, f)) * (1 - _joint(t, H, 0.012, f)))[:, None]
            out[m] = c * tint[:, None] * (1 - mortar) + (0.24 * c + 0.065) * mortar
        elif name == "concrete":  # cloudy stains and fine grain
            g = 1 + 0.10 * (_value_noise(s, t, 0.7, 21) - 0.5) + 0.06 * _grain(s, t, 0.12, 22, f, True)
            out[m] = c * (g + 0.06 * _grain(s, t, 0.01, 23, f))[:, None]
        elif name == "asphalt":  # dark speckled aggregate on large patches; no lane markings
            g = 1 + 0.12 * (_value_noise(s, t, 2.5, 31) - 0.5) + 0.35 * _grain(s, t, 0.015, 32, f)
            out[m] = c * g[:, None]
        elif name == "paving":  # 0.4 m square tiles with 10 mm joints
            P = 0.4
            tint = 1 + 0.12 * (_hash(np.floor(s / P), np.floor(t / P), 41) - 0.5) * _detail(f, P)
            joint = 1 - (1 - _joint(s, P, 0.01, f)) * (1 - _joint(t, P, 0.01, f))
            out[m] = c * (tint * (1 - 0.55 * joint))[:, None]
        elif name == "corrugated":  # vertical ribs 0.2 m apart on 1 m wide panels with dark seams
            R, W = 0.2, 1.0
            ribs = 1 + 0.10 * np.cos(2 * np.pi * s / R) * _detail(f, R)
            panel = 1 + 0.06 * (_hash(np.floor(s / W), np.zeros_like(s), 51) - 0.5) * _detail(f, W)
            seam = _joint(s, W, 0.02, f)
            out[m] = c * (ribs * panel * (1 - 0.5 * seam) + 0.04 * _grain(s, t, 0.05, 52, f, True))[:, None]
    return out


def _srgb(linear: np.ndarray) -> np.ndarray:
    """Linear RGB (0-1, clipped) to 8-bit sRGB."""
    x = np.clip(linear, 0.0, 1.0)
    return np.round(255 * np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)).astype(np.uint8)


class Camera:
    """Renders :class:`CameraFrame` s of one scene (static Embree scene and rays built once)."""

    def __init__(self, scene: Scene, config: CameraConfig):
        self.scene = scene
        self.config = config
        self._rays = pixel_rays(config).reshape(-1, 3)  # H W x 3, optical frame
        self._pixel_angle = 1.0 / _focal(config)  # rad per pixel near the axis
        self._static = Occluder(scene.vertices, scene.faces)
        self._semantic = triangle_semantics(scene)
        tri = scene.vertices[scene.faces]  # F x 3 x 3
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        self._normal = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        mats = [scene.material_specs[m] for m in scene.face_material]
        self._texture = np.array([TEXTURES.index(m.texture) for m in mats], dtype=np.int64)
        self._colour = np.array([m.colour for m in mats], dtype=np.float64).reshape(-1, 3)

    def render(
        self,
        ego_pose: np.ndarray,
        bodies: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        lighting: Lighting = Lighting(),
        appearance: Appearance | None = None,
    ) -> CameraFrame:
        """Render at ``ego_pose`` ``[x, y, yaw]`` (world, m, rad).

        Args:
            bodies: ``(vertices, faces, part_index)`` of this frame's pedestrians (world), from
                :func:`sim.actors.body_mesh`, or None; ``part_index // 10`` is the instance id.
            appearance: clothing per pedestrian; None: :meth:`Appearance.neutral`.
        """
        cfg = self.config
        cam = extrinsics(cfg, ego_pose)
        origin = cam[:3, 3]
        d = self._rays @ cam[:3, :3].T  # H W x 3, world
        dynamic = None
        if bodies is not None and len(bodies[1]):
            verts, faces, part = (np.asarray(a) for a in bodies)
            dynamic = Occluder(verts, faces)
        dist, prim, is_dyn = nearest_hit(self._static, dynamic, np.broadcast_to(origin, d.shape), d)
        hit = np.isfinite(dist)
        t = np.where(hit, dist, 0.0)
        p = origin + d * t[:, None]
        sp = np.where(hit & ~is_dyn, prim, 0)  # static triangle per pixel (0: a placeholder)
        semantic = np.where(hit, self._semantic[sp], np.uint8(Semantic.SKY))
        instance = np.full(len(d), -1, dtype=np.int16)
        normal = np.take(self._normal, sp, axis=0)
        facing = rowdot(normal, d)
        fp = t * self._pixel_angle / np.maximum(np.abs(facing), 0.2)
        albedo = texture_albedo(self._texture[sp], np.take(self._colour, sp, axis=0), p, normal, fp)
        if np.any(is_dyn):
            on = np.flatnonzero(is_dyn)
            dp = prim[on]
            tri = verts[faces[dp]]  # k x 3 x 3
            nd = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            normal[on] = nd / np.maximum(np.linalg.norm(nd, axis=1, keepdims=True), 1e-12)
            facing[on] = rowdot(normal[on], d[on])
            semantic[on] = Semantic.PEDESTRIAN
            instance[on] = part[dp] // 10
            look = appearance or Appearance.neutral(int(part.max()) // 10 + 1)
            albedo[on] = look.part_colours()[part[dp]]
        # normals face the camera; shadow rays leave just above the surface towards the sun
        normal *= np.where(facing > 0, -1.0, 1.0)[:, None]
        sun = lighting.sun_direction
        cos_sun = np.where(hit, normal @ sun, 0.0)
        lit = np.flatnonzero(cos_sun > 0)
        p_lit = np.take(p, lit, axis=0)
        rays = segment_rays(p_lit + 1e-3 * np.take(normal, lit, axis=0), p_lit + 1e3 * sun)
        shadow = self._static.occluded(*rays[:3])
        if dynamic is not None:
            shadow |= dynamic.occluded(*rays[:3])
        direct = np.zeros(len(d))
        direct[lit] = cos_sun[lit] * ~(shadow & rays[3])
        linear = albedo * (lighting.ambient + lighting.sun_intensity * direct)[:, None]
        sky = np.asarray(lighting.sky_colour)
        horizon = 0.55 * sky + 0.45 * np.array([0.85, 0.87, 0.90])
        linear[~hit] = horizon + (sky - horizon) * np.sqrt(np.clip(d[~hit, 2:3], 0.0, 1.0))
        shape = (cfg.height, cfg.width)  # H x W rows of pixels
        return CameraFrame(
            rgb=_srgb(linear * lighting.exposure).reshape(*shape, 3),
            semantic=semantic.reshape(shape),
            depth=t.astype(np.float32).reshape(shape),
            instance=instance.reshape(shape),
            intrinsics=intrinsics(cfg).astype(np.float32),
            extrinsics=cam.astype(np.float32),
        )
