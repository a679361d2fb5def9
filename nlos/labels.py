"""Ego-motion compensation and the pseudo ground-truth surface map (paper Eq. 12-13).

All functions are pure numpy. Poses are ``[x, y, yaw]`` in the world (m, rad); radar points are
in the radar frame of their own frame (x forward, y left, m).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from sim.geometry import to_local, to_world

from .bev import BevConfig

__all__ = ["radar_poses", "radar_velocity", "compensate", "local_tangents", "splat_surface"]


def radar_poses(ego_poses: np.ndarray, mount: np.ndarray) -> np.ndarray:
    """Radar poses (F, 3) from ego poses (F, 3) and the radar mount ``[x, y, yaw]`` (ego frame)."""
    return np.column_stack([to_world(np.asarray(mount[:2], dtype=np.float64), ego_poses[:, :2], ego_poses[:, 2]),
                            ego_poses[:, 2] + mount[2]])


def radar_velocity(poses: np.ndarray, k: int, time: np.ndarray) -> np.ndarray:
    """Radar velocity (2,) in its own frame at frame ``k`` from radar poses (F, 3) and frame times
    (F,) s, m/s (backward difference; forward at the first frame, zero for a single frame)."""
    j = max(k - 1, 0)
    if j == k:
        j, k = k, min(k + 1, len(poses) - 1)
    if j == k or not time[k] > time[j]:
        return np.zeros(2)
    return to_local((poses[k, :2] - poses[j, :2]) / (time[k] - time[j]), np.zeros(2), poses[k, 2])


def compensate(xy: np.ndarray, source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Points (n, 2) seen from radar pose ``source`` re-expressed in the frame of pose ``target``;
    poses ``[x, y, yaw]`` (3,) for all points or (n, 3) one per point."""
    world = to_world(xy, source[..., :2], source[..., 2])
    return to_local(world, target[..., :2], target[..., 2])


def local_tangents(xy: np.ndarray, radius: float) -> np.ndarray:
    """Unit tangent (n, 2) at each point: the principal direction of its neighbours within ``radius``.

    Neighbours are weighted by a Gaussian of their distance; an isolated point gets the direction
    perpendicular to its line of sight (a surface facing the radar).
    """
    n = len(xy)
    if n == 0:
        return np.zeros((0, 2))
    pairs = cKDTree(xy).query_pairs(radius, output_type="ndarray")
    d = xy[pairs[:, 1]] - xy[pairs[:, 0]]
    w = np.exp(-np.sum(d**2, axis=1) / (2 * (radius / 2) ** 2))
    # weighted scatter matrix [[a, b], [b, c]] per point; a pair counts for both of its points
    terms = w[:, None] * np.column_stack([d[:, 0] ** 2, d[:, 0] * d[:, 1], d[:, 1] ** 2])
    cov = np.zeros((n, 3))
    np.add.at(cov, pairs[:, 0], terms)
    np.add.at(cov, pairs[:, 1], terms)
    a, b, c = cov.T
    # principal eigenvector of the symmetric 2 x 2 matrix in closed form
    angle = 0.5 * np.arctan2(2 * b, a - c)
    tangent = np.column_stack([np.cos(angle), np.sin(angle)])
    lonely = (a + c) < 1e-9
    los = xy[lonely] / np.maximum(np.linalg.norm(xy[lonely], axis=1, keepdims=True), 1e-9)
    tangent[lonely] = np.column_stack([-los[:, 1], los[:, 0]])
    return tangent


def splat_surface(xy: np.ndarray, tangent: np.ndarray, bev: BevConfig, sigma_parallel: float, sigma_perp: float) -> np.ndarray:
    """Eq. 13: ``S(u, v) = max_j exp(-(d_par^2 / sigma_par^2 + d_perp^2 / sigma_perp^2) / 2)``.

    Args:
        xy: (n, 2) surface points (radar frame). tangent: (n, 2) unit tangents.
    Returns:
        (H, W) float32 map in [0, 1].
    """
    h, w = bev.shape
    out = np.zeros((h, w), dtype=np.float32)
    if len(xy) == 0:
        return out
    reach = 3.0 * max(sigma_parallel, sigma_perp)
    k = int(np.ceil(reach / bev.resolution))
    offsets = np.arange(-k, k + 1)
    i0, j0, _ = bev.cell(xy)
    # points x window rows x window columns
    shape = (len(xy), len(offsets), len(offsets))
    ii = np.broadcast_to(i0[:, None, None] + offsets[None, :, None], shape)
    jj = np.broadcast_to(j0[:, None, None] + offsets[None, None, :], shape)
    cx = bev.x_min + (ii + 0.5) * bev.resolution
    cy = bev.y_min + (jj + 0.5) * bev.resolution
    dx, dy = cx - xy[:, 0, None, None], cy - xy[:, 1, None, None]
    par = dx * tangent[:, 0, None, None] + dy * tangent[:, 1, None, None]
    perp = -dx * tangent[:, 1, None, None] + dy * tangent[:, 0, None, None]
    value = np.exp(-0.5 * (par**2 / sigma_parallel**2 + perp**2 / sigma_perp**2))
    inside = (ii >= 0) & (ii < h) & (jj >= 0) & (jj < w) & (value > 1e-3)
    np.maximum.at(out, (ii[inside], jj[inside]), value[inside].astype(np.float32))
    return out
