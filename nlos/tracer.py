"""Physics-guided ray tracing (paper Sec. 4.5): from point classes and a surface map to pedestrians.

(i) Path-wise clustering (Eq. 15): DBSCAN (:mod:`nlos.clustering`) on the 1st- and 3rd-bounce
points. (ii) Ray-guided reflector search (Eq. 16): candidates along the ray from the radar to each
3rd-bounce cluster centre are scored on the surface map; each candidate's reflector line follows the map's local
ridge (structure tensor), and the candidate whose line collects the most surface evidence is the
reflector ``(c, n)``. (iii) Geometric mirroring (Eq. 17) and the final set (Eq. 18) with adjacent
candidates merged. With known walls instead of a map (:func:`trace_with_walls`, supp. Table 7) the
reflector is the first wall the ray crosses. Before clustering, given the points' Doppler and the
radar's speed, wall classes that a standing radar sees move become the pedestrian classes of the
same order (:func:`standing_relabel`). Radar frame throughout (x forward, y left, m); no learned
parts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter, map_coordinates

from sim.geometry import first_crossing
from sim.labels import Label
from sim.schema import Schema, spec

from .bev import BevConfig
from .clustering import dbscan

__all__ = ["TracerConfig", "Estimates", "cluster_centres", "mirror", "merge", "standing_relabel", "trace", "trace_with_walls",
           "SOURCE_DIRECT", "SOURCE_MIRRORED"]

SOURCE_DIRECT = 1
SOURCE_MIRRORED = 3
FIRST, THIRD = int(Label.FIRST), int(Label.THIRD)


@dataclass(frozen=True)
class TracerConfig(Schema):
    """DBSCAN radii (m) and minimum cluster sizes; reflector search step, evidence window and
    threshold; merge radius (m) of the final set. ``eps_third`` 0.6 m (not wider) keeps two
    hidden pedestrians walking a metre apart in two clusters, and ``surface_threshold`` 0.2 lets a
    faint stretch of the map still serve as a reflector: both chosen on a dataset of their own (30
    scenarios drawn with seed 1, none of them trained or scored on; README, "Tests and benchmarks").

    ``still_doppler``: a point classed as a wall return (1st- or 3rd-bounce surface) whose
    |Doppler| exceeds this (m/s) while the radar stands (speed at most ``still_speed``, m/s) is
    taken for the pedestrian return of the same order, since every path over static walls reads
    zero Doppler at a standing radar; 0 turns the rule off. A driving radar gets no such rule: a
    static multi-bounce path's Doppler depends on its departure direction, which is not measured.
    """

    eps_first: float = spec(0.6, gt=0.0)
    min_first: int = spec(3, min=1)
    eps_third: float = spec(0.6, gt=0.0)
    min_third: int = spec(3, min=1)
    ray_step: float = spec(0.1, gt=0.0)
    min_range: float = spec(1.0, min=0.0)
    line_half_length: float = spec(1.0, gt=0.0)
    structure_sigma: float = spec(0.5, gt=0.0)
    surface_threshold: float = spec(0.2, min=0.0, max=1.0)
    merge_radius: float = spec(0.8, min=0.0)
    still_doppler: float = spec(0.2, min=0.0, max=100.0)
    still_speed: float = spec(0.05, min=0.0, max=100.0)


@dataclass(frozen=True)
class Estimates:
    """Pedestrian estimates of one frame (E rows, radar frame).

    ``source``: 1 (a 1st-bounce cluster) or 3 (a mirrored 3rd-bounce cluster); ``cluster``: the
    cluster centre it came from; ``reflector_point``/``reflector_normal``: the reflector used
    (NaN for direct ones); ``support``: points behind the estimate.
    """

    position: np.ndarray
    source: np.ndarray
    cluster: np.ndarray
    reflector_point: np.ndarray
    reflector_normal: np.ndarray
    support: np.ndarray

    def __len__(self) -> int:
        return len(self.position)

    @staticmethod
    def empty() -> "Estimates":
        z2 = np.zeros((0, 2))
        return Estimates(z2, np.zeros(0, dtype=np.int64), z2, z2, z2, np.zeros(0, dtype=np.int64))

    @staticmethod
    def concat(items: list["Estimates"]) -> "Estimates":
        if not items:
            return Estimates.empty()
        return Estimates(*(np.concatenate([getattr(e, f) for e in items]) for f in Estimates.__dataclass_fields__))


def cluster_centres(xy: np.ndarray, eps: float, min_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """DBSCAN cluster centres (k, 2) and sizes (k,) of points (n, 2); noise points are dropped."""
    if len(xy) < min_samples:
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    lab = dbscan(xy, eps, min_samples)
    keep = lab >= 0
    if not keep.any():
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    lab = lab[keep]
    k = lab.max() + 1
    sizes = np.bincount(lab, minlength=k)
    centres = np.column_stack([np.bincount(lab, weights=xy[keep, 0], minlength=k), np.bincount(lab, weights=xy[keep, 1], minlength=k)])
    return centres / sizes[:, None], sizes


def mirror(points: np.ndarray, c: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Eq. 17: ``x = r - 2 ((r - c) . n) n`` for points (k, 2), reflector points and unit normals (k, 2)."""
    return points - 2 * np.sum((points - c) * n, axis=1, keepdims=True) * n


def merge(est: Estimates, radius: float) -> Estimates:
    """Merge estimates closer than ``radius``: direct observations win over mirrored ones."""
    if len(est) <= 1 or radius <= 0:
        return est
    group = dbscan(est.position, radius, 1)
    rows = []
    for g in range(group.max() + 1):
        members = np.nonzero(group == g)[0]
        direct = members[est.source[members] == SOURCE_DIRECT]
        use = direct if len(direct) else members
        w = est.support[use].astype(float)
        best = use[np.argmax(w)]
        pos = (est.position[use] * w[:, None]).sum(0) / w.sum()
        rows.append((pos, est.source[best], est.cluster[best], est.reflector_point[best], est.reflector_normal[best], est.support[members].sum()))
    return Estimates(*(np.array([r[i] for r in rows]) for i in range(6)))


def standing_relabel(labels: np.ndarray, doppler: np.ndarray | None, radar_speed: float | None,
                     cfg: TracerConfig = TracerConfig()) -> np.ndarray:
    """Point classes (n,) with the wall returns that move at a standing radar (|Doppler| above
    ``cfg.still_doppler`` m/s, radar speed at most ``cfg.still_speed`` m/s) made pedestrian returns
    of the same order; unchanged without Doppler (n,) or radar speed (m/s) or with the rule off."""
    if doppler is None or radar_speed is None or cfg.still_doppler <= 0 or radar_speed > cfg.still_speed:
        return labels
    moving = np.abs(np.asarray(doppler)) > cfg.still_doppler
    out = np.array(labels, copy=True)
    out[moving & (out == Label.FIRST_SURFACE)] = FIRST
    out[moving & (out == Label.THIRD_SURFACE)] = THIRD
    return out


def _direct(xy: np.ndarray, labels: np.ndarray, cfg: TracerConfig) -> Estimates:
    centres, sizes = cluster_centres(xy[labels == FIRST], cfg.eps_first, cfg.min_first)
    nan = np.full_like(centres, np.nan)
    return Estimates(centres, np.full(len(centres), SOURCE_DIRECT), centres, nan, nan, sizes)


def _sample(field: np.ndarray, xy: np.ndarray, bev: BevConfig) -> np.ndarray:
    """Bilinear samples (...,) of a BEV field (H, W) at points (..., 2); zero outside."""
    rows = (xy[..., 0] - bev.x_min) / bev.resolution - 0.5
    cols = (xy[..., 1] - bev.y_min) / bev.resolution - 0.5
    return map_coordinates(field, [rows.ravel(), cols.ravel()], order=1, mode="constant", cval=0.0).reshape(xy.shape[:-1])


def trace(xy: np.ndarray, labels: np.ndarray, surface: np.ndarray, bev: BevConfig, cfg: TracerConfig = TracerConfig(),
          doppler: np.ndarray | None = None, radar_speed: float | None = None) -> Estimates:
    """Localize pedestrians from predicted classes and a predicted surface map.

    Args:
        xy: (n, 2) the frame's radar points. labels: (n,) their (predicted) classes.
        surface: (H, W) reflective-surface probability on ``bev``.
        doppler: (n,) the points' Doppler (m/s) and radar_speed: the radar's speed (m/s, from
            odometry), for :func:`standing_relabel`; None: classes used as they are.
    """
    labels = standing_relabel(labels, doppler, radar_speed, cfg)
    direct = _direct(xy, labels, cfg)
    centres, sizes = cluster_centres(xy[labels == THIRD], cfg.eps_third, cfg.min_third)
    if len(centres) == 0:
        return merge(direct, cfg.merge_radius)
    # structure tensor of the map: its principal direction is the normal across the ridge
    sigma = cfg.structure_sigma / bev.resolution
    gx, gy = np.gradient(surface.astype(np.float64), bev.resolution)  # d/dx (rows), d/dy (columns)
    jxx, jxy, jyy = gaussian_filter(np.stack([gx * gx, gx * gy, gy * gy]), (0, sigma, sigma))  # 3 x H x W, one call
    # candidates along each ray (Eq. 16), up to the cluster centre: clusters x steps x 2
    dist = np.linalg.norm(centres, axis=1)
    direction = centres / dist[:, None]
    steps = np.arange(cfg.min_range, dist.max(), cfg.ray_step)
    cand = direction[:, None, :] * steps[None, :, None]
    valid = steps[None, :] < dist[:, None]
    a, b, c = (_sample(f, cand, bev) for f in (jxx, jxy, jyy))
    angle = 0.5 * np.arctan2(2 * b, a - c)
    normal = np.stack([np.cos(angle), np.sin(angle)], -1)
    tangent = np.stack([-normal[..., 1], normal[..., 0]], -1)
    # accumulated reflection consistency: the map along the candidate's reflector line
    offsets = np.linspace(-cfg.line_half_length, cfg.line_half_length, 9)
    line = cand[..., None, :] + offsets[:, None] * tangent[..., None, :]
    evidence = _sample(surface, line, bev).mean(-1) * _sample(surface, cand, bev)
    evidence = np.where(valid, evidence, -1.0)
    best = np.argmax(evidence, axis=1)
    rows = np.arange(len(centres))
    ok = evidence[rows, best] >= cfg.surface_threshold**2
    c_pt = cand[rows, best][ok]
    n = normal[rows, best][ok]
    # sub-cell refinement: move the reflector line onto the ridge (a parabola through the log of
    # three samples across it, exact for a Gaussian profile), then take its crossing with the ray
    h = bev.resolution / 2
    logs = [np.log(np.maximum(_sample(surface, c_pt + k * h * n, bev), 1e-6)) for k in (-1.0, 0.0, 1.0)]
    curv = logs[0] - 2 * logs[1] + logs[2]
    shift = np.where(curv < -1e-9, 0.5 * h * (logs[0] - logs[2]) / np.where(curv < -1e-9, curv, -1.0), 0.0)
    ridge = c_pt + np.clip(shift, -2 * h, 2 * h)[:, None] * n
    dn = np.sum(direction[ok] * n, axis=1)
    slant = np.abs(dn) > 1e-3
    along = np.sum(ridge * n, axis=1) / np.where(slant, dn, 1.0)
    c_pt = np.where(slant[:, None], direction[ok] * along[:, None], ridge)
    # the normal faces the radar, so the mirror image lands on the radar's side of the wall
    n = np.where(np.sum(n * -c_pt, axis=1, keepdims=True) < 0, -n, n)
    mirrored = Estimates(mirror(centres[ok], c_pt, n), np.full(ok.sum(), SOURCE_MIRRORED), centres[ok], c_pt, n, sizes[ok])
    return merge(Estimates.concat([direct, mirrored]), cfg.merge_radius)


def trace_with_walls(xy: np.ndarray, labels: np.ndarray, walls: np.ndarray, normals: np.ndarray, cfg: TracerConfig = TracerConfig(),
                     doppler: np.ndarray | None = None, radar_speed: float | None = None) -> Estimates:
    """The fixed-geometry variant: the reflector of each 3rd-bounce cluster is the first known wall
    (segments (r, 4) and unit normals (r, 2), radar frame) that the ray to the cluster crosses;
    ``doppler``, ``radar_speed`` as for :func:`trace`."""
    labels = standing_relabel(labels, doppler, radar_speed, cfg)
    direct = _direct(xy, labels, cfg)
    centres, sizes = cluster_centres(xy[labels == THIRD], cfg.eps_third, cfg.min_third)
    if len(centres) == 0 or len(walls) == 0:
        return merge(direct, cfg.merge_radius)
    first, crossing = first_crossing(centres, walls[:, :2], walls[:, 2:])
    ok = first >= 0
    c_pt = crossing[ok]
    n = normals[first[ok]]
    n = np.where(np.sum(n * -c_pt, axis=1, keepdims=True) < 0, -n, n)
    mirrored = Estimates(mirror(centres[ok], c_pt, n), np.full(ok.sum(), SOURCE_MIRRORED), centres[ok], c_pt, n, sizes[ok])
    return merge(Estimates.concat([direct, mirrored]), cfg.merge_radius)
