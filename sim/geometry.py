"""Planar geometry on numpy arrays: rotations, mirroring, segment crossings, convex clipping.

Points are ``(..., 2)`` arrays in metres, in whatever frame the caller uses; every function is
pure and broadcasts over leading dimensions.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "WORLD_EXTENT",
    "rot2",
    "left_normal",
    "cross2",
    "rowdot",
    "mirror",
    "segment_crossing",
    "crosses_any",
    "first_crossing",
    "convex_clip",
    "to_local",
    "to_world",
]


#: How far from the origin (m) any coordinate of a scene, a pose or a query may lie: Embree works
#: in float32, which still resolves a millimetre at 10 km.
WORLD_EXTENT = 10_000.0


def rot2(yaw: float | np.ndarray) -> np.ndarray:
    """Rotation matrix (..., 2, 2) for counter-clockwise angle ``yaw`` in radians."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def left_normal(u: np.ndarray) -> np.ndarray:
    """``u`` (..., 2) turned 90 degrees counter-clockwise (the left of a heading)."""
    return np.stack([-u[..., 1], u[..., 0]], -1)


def cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z-component of the cross product of 2D vectors, broadcast."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def rowdot(a: np.ndarray, b) -> np.ndarray:
    """Row-wise dot products of (k, d) vectors ``a`` with ``b`` ((k, d), (d,) or a sequence of d
    columns or scalars), summed from zero left to right exactly as ``np.sum(a * b, axis=1)``
    (numpy reduces two- and three-wide rows many times slower)."""
    b = b.T if isinstance(b, np.ndarray) else b
    out = 0.0 + a[:, 0] * b[0]
    for k in range(1, a.shape[1]):
        out = out + a[:, k] * b[k]
    return out


def mirror(points: np.ndarray, line_point: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Reflect ``points`` (..., 2) across the lines through ``line_point`` with unit ``normal``."""
    d = np.sum((points - line_point) * normal, axis=-1, keepdims=True)
    return points - 2.0 * d * normal


def segment_crossing(
    a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Parameters where segments ``a0->a1`` and ``b0->b1`` meet, broadcast.

    Returns ``(s, u)`` with the meeting point ``a0 + s (a1 - a0) = b0 + u (b1 - b0)``;
    parallel pairs get ``nan``.
    """
    da = a1 - a0
    db = b1 - b0
    den = cross2(da, db)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = b0 - a0
        s = cross2(w, db) / den
        u = cross2(w, da) / den
    bad = np.abs(den) < 1e-15
    return np.where(bad, np.nan, s), np.where(bad, np.nan, u)


def crosses_any(
    starts: np.ndarray, ends: np.ndarray, seg0: np.ndarray, seg1: np.ndarray, margin: float = 1e-9
) -> np.ndarray:
    """For each segment ``starts[k] -> ends[k]``, whether it crosses any of ``seg0[m] -> seg1[m]``.

    A touch within ``margin`` of the query's own endpoints does not count, so a leg that starts or
    ends on a wall is not blocked by that wall.

    Args:
        starts, ends: (k, 2) query segments.
        seg0, seg1: (m, 2) blocking segments.
    Returns:
        (k,) bool.
    """
    if len(seg0) == 0 or len(starts) == 0:
        return np.zeros(len(starts), dtype=bool)
    s, u = segment_crossing(starts[:, None], ends[:, None], seg0[None], seg1[None])
    hit = (s > margin) & (s < 1 - margin) & (u >= -1e-12) & (u <= 1 + 1e-12)
    return np.any(hit, axis=1)


def first_crossing(targets: np.ndarray, seg0: np.ndarray, seg1: np.ndarray, origin: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The first segment each ray from ``origin`` (default (0, 0)) to ``targets`` (k, 2) crosses.

    Args:
        seg0, seg1: (r, 2) segment end points.
    Returns:
        index (k,) of the segment (-1: none before the target) and the crossing point (k, 2)
        (NaN: none).
    """
    k = len(targets)
    o = np.zeros(2) if origin is None else np.asarray(origin, dtype=np.float64)
    if k == 0 or len(seg0) == 0:
        return np.full(k, -1, dtype=np.int64), np.full((k, 2), np.nan)
    s, u = segment_crossing(np.broadcast_to(o, (k, 1, 2)), targets[:, None, :], seg0[None], seg1[None])  # k x r
    hit = (s > 1e-6) & (s < 1.0) & (u >= 0.0) & (u <= 1.0)
    s = np.where(hit, s, np.inf)
    first = np.argmin(s, axis=1)
    s_first = s[np.arange(k), first]
    ok = np.isfinite(s_first)
    point = np.where(ok[:, None], o + (targets - o) * np.where(ok, s_first, np.nan)[:, None], np.nan)
    return np.where(ok, first, -1), point


def convex_clip(a: np.ndarray, b: np.ndarray, polygon: np.ndarray, eps: float = 0.0) -> tuple[float, float] | None:
    """Parameter interval of segment ``a->b`` inside a convex polygon (Cyrus-Beck).

    Args:
        a, b: (2,) segment end points.
        polygon: (n, 2) vertices in counter-clockwise order.
        eps: the polygon is grown by this distance (metres) before clipping.
    Returns:
        ``(t0, t1)`` with ``0 <= t0 <= t1 <= 1``, or ``None`` when the segment misses it.
    """
    t0, t1 = 0.0, 1.0
    d = b - a
    n = len(polygon)
    for i in range(n):
        p, q = polygon[i], polygon[(i + 1) % n]
        edge = q - p
        outward = np.array([edge[1], -edge[0]]) / np.hypot(*edge)
        # inside means outward . (x - p) <= eps
        num = eps - outward @ (a - p)
        den = outward @ d
        if abs(den) < 1e-15:
            if num < 0:
                return None
            continue
        t = num / den
        if den > 0:
            t1 = min(t1, t)
        else:
            t0 = max(t0, t)
        if t0 > t1:
            return None
    return t0, t1


def to_local(points: np.ndarray, origin: np.ndarray, yaw: float | np.ndarray) -> np.ndarray:
    """World points (..., 2) into a frame at ``origin`` rotated by ``yaw`` (x forward, y left)."""
    c, s = np.cos(yaw), np.sin(yaw)
    d = points - origin
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def to_world(points: np.ndarray, origin: np.ndarray, yaw: float | np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_local`."""
    c, s = np.cos(yaw), np.sin(yaw)
    x, y = points[..., 0], points[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], -1) + origin
