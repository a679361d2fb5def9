"""Wall segments from points on the ground plane: DBSCAN clusters, sequential RANSAC lines.

Serves the paper's LiDAR-based labeller (lidar returns, :mod:`nlos.autolabel`) and Park et al.'s
camera road layout (wall feet, :mod:`nlos.baselines.park`). Radar frame (x forward, y left, m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.cluster import DBSCAN
from sklearn.linear_model import LinearRegression, RANSACRegressor

from sim.schema import Schema, spec

__all__ = ["WallFit", "fit_walls", "facing_normals"]


@dataclass(frozen=True)
class WallFit(Schema):
    """``eps`` (m), ``min_samples``: DBSCAN of the points; ``ransac_threshold`` (m),
    ``ransac_trials``, ``seed``: each line fit; ``max_lines``: lines taken from one cluster (one
    per wall of a corner); a line's inliers split where consecutive ones are more than
    ``split_gap`` (m) apart, and a piece is a wall with at least ``min_points`` points and
    ``min_length`` (m)."""

    eps: float = spec(1.5, gt=0.0)
    min_samples: int = spec(3, min=1)
    ransac_threshold: float = spec(0.25, gt=0.0)
    ransac_trials: int = spec(200, min=1)
    seed: int = 0
    max_lines: int = spec(3, min=1)
    min_points: int = spec(4, min=2)
    min_length: float = spec(1.0, min=0.0)
    split_gap: float = spec(3.0, gt=0.0)


def _split_runs(s: np.ndarray, gap: float) -> list[np.ndarray]:
    """Indices of ``s`` grouped into runs of sorted values no more than ``gap`` apart."""
    order = np.argsort(s)
    cuts = np.nonzero(np.diff(s[order]) > gap)[0] + 1
    return np.split(order, cuts)


def _fit_lines(pts: np.ndarray, cfg: WallFit) -> list[np.ndarray]:
    """Wall segments ``[x0, y0, x1, y1]`` in one cluster of points (n, 2): sequential RANSAC."""
    segments = []
    rest = pts
    for _ in range(cfg.max_lines):
        if len(rest) < max(cfg.min_points, 2):
            break
        mean = rest.mean(axis=0)
        _, _, vt = np.linalg.svd(rest - mean, full_matrices=False)
        # regress the coordinate across the principal direction on the one along it, so a wall
        # along y (x = const) is fit as x(y): the conditioning of that regression is good
        steep = abs(vt[0, 1]) > abs(vt[0, 0])
        a_axis, b_axis = (1, 0) if steep else (0, 1)
        a = rest[:, a_axis] - mean[a_axis]
        b = rest[:, b_axis] - mean[b_axis]
        ransac = RANSACRegressor(LinearRegression(), min_samples=2, residual_threshold=cfg.ransac_threshold,
                                 max_trials=cfg.ransac_trials, random_state=cfg.seed)
        try:
            ransac.fit(a[:, None], b)
        except ValueError:  # no consensus set
            break
        inl = ransac.inlier_mask_
        if inl.sum() < cfg.min_points:
            break
        slope, icpt = float(ransac.estimator_.coef_[0]), float(ransac.estimator_.intercept_)
        p0, d = mean.copy(), np.zeros(2)
        p0[b_axis] += icpt
        d[a_axis], d[b_axis] = 1.0, slope
        d /= np.linalg.norm(d)
        s = (rest[inl] - p0) @ d
        for run in _split_runs(s, cfg.split_gap):
            lo, hi = s[run].min(), s[run].max()
            if len(run) >= cfg.min_points and hi - lo >= cfg.min_length:
                segments.append(np.concatenate([p0 + lo * d, p0 + hi * d]))
        rest = rest[~inl]
    return segments


def fit_walls(xy: np.ndarray, cfg: WallFit = WallFit()) -> np.ndarray:
    """Wall segments (k, 4) ``[x0, y0, x1, y1]`` through points (n, 2) on the ground plane."""
    segments: list[np.ndarray] = []
    if len(xy) >= cfg.min_samples:
        lab = DBSCAN(eps=cfg.eps, min_samples=cfg.min_samples).fit_predict(xy)
        for g in range(lab.max() + 1):
            segments += _fit_lines(xy[lab == g], cfg)
    return np.array(segments, dtype=np.float64).reshape(-1, 4)


def facing_normals(walls: np.ndarray) -> np.ndarray:
    """Unit normals (k, 2) of segments (k, 4) on the side facing the radar at the origin."""
    d = walls[:, 2:] - walls[:, :2]
    n = np.column_stack([-d[:, 1], d[:, 0]]) / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    # n . p is the same for every point p of the segment's line, so its start decides the side
    return np.where(np.sum(n * -walls[:, :2], axis=1, keepdims=True) < 0, -n, n)
