"""Park et al. [24]: a rule-based NLOS localizer on a road layout derived from the camera.

The layout: where the semantic mask turns from ground (road, sidewalk) to wall going up the image
is a wall's foot; those image rays meet the ground plane on the foot line, and the foot points,
clustered in BEV (DBSCAN), give one or more wall lines per cluster (sequential RANSAC). The walls
of a junction continue beyond what the camera sees, so each wall is extended past its ends by a
set length, except where the camera sees through that extension (a ground cell or another wall's
foot behind it): there the wall has visibly ended. Localization is then Scheiner et al.'s rule
(:mod:`nlos.baselines.scheiner`) with these walls. Radar frame throughout (x forward, y left,
z up, m; the radar at the origin); no learned parts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.labels import Semantic
from sim.geometry import segment_crossing
from sim.schema import Schema, spec

from ..tracer import Estimates
from ..walls import WallFit, facing_normals, fit_walls
from .scheiner import ScheinerConfig, localize_moving, moving_mask

__all__ = ["ParkConfig", "camera_layout", "layout_and_free_space", "extend_walls", "park", "GROUND_CLASSES"]

#: Semantic ids that count as ground when looking for a wall's foot.
GROUND_CLASSES = (int(Semantic.ROAD), int(Semantic.SIDEWALK))


@dataclass(frozen=True)
class ParkConfig(Schema):
    """The moving-point rule (``rule``) and the camera layout.

    ``walls``: the clustering and line fitting of the BEV foot points. ``max_range`` (m): farther foot points are dropped (the foot's
    ground distance grows quadratically with range per pixel). ``refine``: place each foot at
    the mask's ground/wall boundary pixel in the full-resolution mask (rays interpolated between
    the two cells), else midway between the cells. ``cell_stride``: mask pixels per ray cell
    (0: ``H // h``, ``W // w``). ``extend`` (m): walls continue this far past each end unless
    seen through, and stop ``extend_margin`` (m) short of the first such sight line.
    ``foot_height`` (m): the feet are taken this far above the ground plane (walls standing on a
    sidewalk behind a curb; 0: on the ground).
    """

    rule: ScheinerConfig = ScheinerConfig()
    walls: WallFit = spec(factory=WallFit)
    max_range: float = spec(30.0, gt=0.0)
    refine: bool = True
    cell_stride: int = spec(0, min=0)
    extend: float = spec(10.0, min=0.0)
    extend_margin: float = spec(0.3, min=0.0)
    foot_height: float = spec(0.0, min=0.0)


def _cells(n_cells: int, n_pixels: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Continuous pixel coordinate (n,) of each cell centre and the mask index (n,) there."""
    s = stride or (n_pixels // n_cells if n_pixels >= n_cells else n_pixels / n_cells)
    centre = (np.arange(n_cells) + 0.5) * s - 0.5
    return centre, np.clip(np.floor(centre + 0.5), 0, n_pixels - 1).astype(np.int64)


def _on_ground(rays: np.ndarray, origin: np.ndarray, ground_z: float) -> tuple[np.ndarray, np.ndarray]:
    """Where rays (k, 3) from ``origin`` (3,) meet the plane z = ground_z: BEV points (k, 2), and
    which rays (k,) do (pointing down)."""
    dz = rays[:, 2]
    down = dz < -1e-9
    t = np.where(down, (ground_z - origin[2]) / np.where(down, dz, -1.0), np.nan)
    ok = down & (t > 0)
    return origin[:2] + t[:, None] * rays[:, :2], ok


def _foot_rays(semantic: np.ndarray, rays: np.ndarray, cfg: ParkConfig) -> tuple[np.ndarray, np.ndarray]:
    """Rays (k, 3) through the wall feet, and the ground cells' rays (m, 3).

    A foot: a ground cell whose upper neighbour (the row above, same column) is a wall cell.
    """
    H, W = semantic.shape
    h, w = rays.shape[:2]
    v, rows = _cells(h, H, cfg.cell_stride)
    _, cols = _cells(w, W, cfg.cell_stride)
    cls = semantic[np.ix_(rows, cols)]  # h x w, the class at each cell's centre pixel
    ground = np.isin(cls, GROUND_CLASSES)
    wall = cls == Semantic.WALL
    gi, gj = np.nonzero(ground[1:] & wall[:-1])
    gi = gi + 1  # the ground cell; the wall cell is gi - 1
    if cfg.refine and len(gi):
        lo, hi = rows[gi - 1], rows[gi]  # mask rows of the wall and the ground cell centres
        offs = np.arange(int((hi - lo).max()) + 1)
        scan = np.maximum(hi[:, None] - offs[None, :], lo[:, None])  # k x o, going up the image
        vals = semantic[scan, cols[gj][:, None]]
        first = np.argmax(~np.isin(vals, GROUND_CLASSES), axis=1)  # first non-ground pixel up
        keep = vals[np.arange(len(gi)), first] == Semantic.WALL  # not a pedestrian at the foot
        edge = (hi - first) + 0.5  # the boundary between it and the ground pixel below
        t = np.clip((edge - v[gi - 1]) / (v[gi] - v[gi - 1]), 0.0, 1.0)
        gi, gj, t = gi[keep], gj[keep], t[keep]
    else:
        t = np.full(len(gi), 0.5)
    foot = (1 - t)[:, None] * rays[gi - 1, gj] + t[:, None] * rays[gi, gj]
    foot /= np.maximum(np.linalg.norm(foot, axis=1, keepdims=True), 1e-12)
    return foot, rays[ground]


def layout_and_free_space(semantic, rays, origin, ground_z: float, cfg: ParkConfig = ParkConfig()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`camera_layout`'s walls (k, 4) and normals (k, 2), and the ground points (m, 2, BEV)
    that the camera sees unobstructed (ground cells and wall feet): the ends of its free sight
    lines, for :func:`extend_walls`."""
    semantic = np.asarray(semantic)
    rays = np.asarray(rays, dtype=np.float64)
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    foot, ground_rays = _foot_rays(semantic, rays, cfg)
    feet, ok = _on_ground(foot, origin, ground_z + cfg.foot_height)
    feet = feet[ok & (np.linalg.norm(feet, axis=1) <= cfg.max_range)]
    seen, ok = _on_ground(ground_rays.reshape(-1, 3), origin, ground_z)
    free = np.concatenate([seen[ok], feet])
    walls = fit_walls(feet, cfg.walls)
    return walls, facing_normals(walls), free


def camera_layout(semantic, rays, origin, ground_z: float, cfg: ParkConfig = ParkConfig()) -> tuple[np.ndarray, np.ndarray]:
    """The walls the camera sees, from the semantic mask's ground-to-wall boundaries.

    Args:
        semantic: (H, W) :class:`~sim.camera.Semantic` ids (any resolution; a ray cell reads the
            pixel at its centre). rays: (h, w, 3) unit camera rays in the radar frame, one per
            cell, row 0 at the top of the image. origin: (3,) the camera in the radar frame (m).
        ground_z: the ground plane's height in the radar frame (m, -0.6 for a radar 0.6 m up).
    Returns:
        walls (k, 4) ``[x0, y0, x1, y1]`` spanning each wall's observed feet, and unit normals
        (k, 2) facing the radar.
    """
    walls, normals, _ = layout_and_free_space(semantic, rays, origin, ground_z, cfg)
    return walls, normals


def extend_walls(walls: np.ndarray, normals: np.ndarray, camera_xy: np.ndarray, free: np.ndarray, length: float, margin: float = 0.3) -> np.ndarray:
    """Walls (k, 4) continued by ``length`` (m) past both ends, each extension stopped ``margin``
    short of the first free sight line across it, and where it meets another wall.

    A free sight line runs from the camera (``camera_xy`` (2,), BEV) to ground it sees
    (``free`` (m, 2)); one that ends more than ``margin`` behind a wall's line and crosses the
    extension shows that the wall does not continue there.
    """
    walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
    if len(walls) == 0 or length <= 0:
        return walls.copy()
    a, b = walls[:, :2], walls[:, 2:]
    d = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    ends = np.concatenate([a, b])  # 2k x 2: the start ends, then the far ends
    out = np.concatenate([-d, d])
    n = np.concatenate([normals, normals])
    reach = np.full(len(ends), float(length))
    free = np.asarray(free, dtype=np.float64).reshape(-1, 2)
    if len(free):
        cam = np.asarray(camera_xy, dtype=np.float64).reshape(1, 1, 2)
        s, u = segment_crossing(ends[:, None], (ends + length * out)[:, None], cam, free[None])  # 2k x m
        behind = -np.sum((free[None] - ends[:, None]) * n[:, None], axis=-1) > margin
        hit = (s > 0) & (s <= 1) & (u >= 0) & (u <= 1) & behind
        first = np.min(np.where(hit, s, 1.0), axis=1) * length
        reach = np.where(hit.any(axis=1), np.maximum(first - margin, 0.0), reach)
    # a wall continues up to the next wall it meets (a corner), not through it
    k = len(walls)
    s, u = segment_crossing(ends[:, None], (ends + length * out)[:, None], walls[None, :, :2], walls[None, :, 2:])  # 2k x k
    own = np.concatenate([np.arange(k), np.arange(k)])
    meet = (s > 0) & (s <= 1) & (u >= 0) & (u <= 1) & (np.arange(k)[None, :] != own[:, None])
    reach = np.minimum(reach, np.min(np.where(meet, s, 1.0), axis=1) * length)
    return np.column_stack([a - reach[:k, None] * d, b + reach[k:, None] * d])


def park(
    xy: np.ndarray,
    doppler: np.ndarray,
    radar_velocity: np.ndarray,
    semantic,
    rays,
    origin,
    ground_z: float,
    cfg: ParkConfig = ParkConfig(),
) -> Estimates:
    """Localize pedestrians in one frame: moving radar points, mirrored across the camera's walls.

    Args:
        xy, doppler, radar_velocity: as :func:`nlos.baselines.scheiner.scheiner`.
        semantic, rays, origin, ground_z: as :func:`camera_layout`.
    """
    walls, normals, free = layout_and_free_space(semantic, rays, origin, ground_z, cfg)
    walls = extend_walls(walls, normals, np.asarray(origin, dtype=np.float64)[:2], free, cfg.extend, cfg.extend_margin)
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    moving = moving_mask(xy, doppler, radar_velocity, cfg.rule.moving_threshold, cfg.rule.min_range)
    return localize_moving(xy, moving, walls, normals, cfg.rule)
