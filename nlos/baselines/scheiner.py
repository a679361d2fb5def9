"""Scheiner et al. [27], "Seeing around street corners": a rule-based localizer with known walls.

No learned point classes: a radar point is *moving* when its Doppler departs from what a static
point at its bearing would show for the radar's own motion; moving points are clustered (DBSCAN),
and a cluster whose ray from the radar crosses a known relay wall is taken for a reflection and
mirrored across the first wall it crosses; any other cluster is a direct observation. Estimates
closer than a merge radius are merged (direct ones win). Radar frame throughout (x forward,
y left, m; the radar at the origin).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.geometry import first_crossing
from sim.schema import Schema, spec

from ..tracer import SOURCE_DIRECT, SOURCE_MIRRORED, Estimates, cluster_centres, merge, mirror

__all__ = ["ScheinerConfig", "scheiner", "moving_mask", "first_wall", "localize_moving"]


@dataclass(frozen=True)
class ScheinerConfig(Schema):
    """``moving_threshold``: |Doppler - static Doppler| (m/s) above which a point moves; ``eps``
    (m) and ``min_samples``: DBSCAN of the moving points; ``merge_radius`` (m) of the final set;
    ``min_range`` (m): points nearer the radar than this have no usable bearing and are dropped."""

    moving_threshold: float = spec(0.4, min=0.0)
    eps: float = spec(0.8, gt=0.0)
    min_samples: int = spec(3, min=1)
    merge_radius: float = spec(0.8, min=0.0)
    min_range: float = spec(0.1, min=0.0)


def moving_mask(xy: np.ndarray, doppler: np.ndarray, radar_velocity: np.ndarray, threshold: float, min_range: float = 0.1) -> np.ndarray:
    """Which points (n,) move: ``|doppler - u . v| > threshold``.

    Args:
        xy: (n, 2) points, radar frame (m). doppler: (n,) m/s, approaching positive
            (``-1/2 d(path)/dt``), so a static point at unit bearing ``u`` reads ``u . v``.
        radar_velocity: (2,) the radar's velocity ``v`` in its own frame (m/s).
        min_range: points nearer than this (m) are never moving (no bearing).
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    doppler = np.asarray(doppler, dtype=np.float64).reshape(-1)
    v = np.asarray(radar_velocity, dtype=np.float64).reshape(2)
    r = np.linalg.norm(xy, axis=1)
    far = r > max(min_range, 1e-9)
    u = xy / np.where(far, r, 1.0)[:, None]
    return far & (np.abs(doppler - u @ v) > threshold)


def first_wall(targets: np.ndarray, walls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first wall (r, 4) each ray from the radar to ``targets`` (k, 2) crosses: index (-1:
    none) and crossing point (NaN: none)."""
    walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
    return first_crossing(np.asarray(targets, dtype=np.float64).reshape(-1, 2), walls[:, :2], walls[:, 2:])


def localize_moving(xy: np.ndarray, moving: np.ndarray, walls: np.ndarray, normals: np.ndarray, cfg: ScheinerConfig) -> Estimates:
    """Cluster the moving points and mirror the clusters behind walls (shared with Park et al.)."""
    centres, sizes = cluster_centres(xy[moving], cfg.eps, cfg.min_samples)
    if len(centres) == 0:
        return Estimates.empty()
    walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
    normals = np.asarray(normals, dtype=np.float64).reshape(-1, 2)
    idx, c_pt = first_wall(centres, walls)
    behind = idx >= 0
    nan = np.full((int((~behind).sum()), 2), np.nan)
    direct = Estimates(centres[~behind], np.full(len(nan), SOURCE_DIRECT), centres[~behind], nan, nan, sizes[~behind])
    c_pt = c_pt[behind]
    n = normals[idx[behind]]
    n = np.where(np.sum(n * -c_pt, axis=1, keepdims=True) < 0, -n, n)  # facing the radar
    mirrored = Estimates(mirror(centres[behind], c_pt, n), np.full(len(c_pt), SOURCE_MIRRORED), centres[behind], c_pt, n, sizes[behind])
    return merge(Estimates.concat([direct, mirrored]), cfg.merge_radius)


def scheiner(
    xy: np.ndarray,
    doppler: np.ndarray,
    radar_velocity: np.ndarray,
    walls: np.ndarray,
    normals: np.ndarray,
    cfg: ScheinerConfig = ScheinerConfig(),
) -> Estimates:
    """Localize pedestrians in one frame from moving radar points and known relay walls.

    Args:
        xy: (n, 2) the frame's radar points (radar frame, m). doppler: (n,) m/s, approaching
            positive. radar_velocity: (2,) the radar's velocity in its own frame (odometry, m/s).
        walls: (r, 4) known relay wall segments ``[x0, y0, x1, y1]``; normals: (r, 2) their unit
            normals (either side; they are turned to face the radar).
    Returns:
        :class:`~nlos.tracer.Estimates`: direct (source 1) and mirrored (source 3) clusters.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    moving = moving_mask(xy, doppler, radar_velocity, cfg.moving_threshold, cfg.min_range)
    return localize_moving(xy, moving, walls, normals, cfg)
