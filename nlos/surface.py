"""The pseudo ground-truth surface map (paper Eq. 12-13): local tangents of the accumulated
first-bounce surface points and their anisotropic Gaussian splat on the BEV grid.

All functions are pure numpy; points are in the radar frame (x forward, y left, m). Moving points
between poses is :func:`sim.poses.compensate`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


from .bev import BevConfig

__all__ = ["local_tangents", "splat_surface"]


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
