"""Visibility beams: the reflector sequences that can carry a specular path from an origin.

Horizontal plane, world frame, metres. Unfolded, a specular path from the origin ``o`` through
reflectors ``r1 .. rk`` to a target ``x`` is the straight line from the k-th image ``I_k`` (``o``
mirrored across ``r1``, then ``r2``, ...) to ``x``. A **beam** of order k is such a sequence with a
**window**: an interval of ``rk`` through which ``I_k`` can be seen. Its region is the cone from
``I_k`` through the window, in front of ``rk``; a target reached through the sequence lies in it.

The beams of order k + 1 are the parts of reflectors inside a beam of order k that no solid hides
from its window (beam tracing), so their number grows with what can be seen rather than as
``n^k``. A solid only hides what it covers at every height of the query. Windows are grown and
shadows shrunk by small tolerances, so the pruning only ever keeps too much: every path that the
tracer's exact back-trace and Embree test accept lies inside a beam of its sequence (held against
an independent image-source implementation by the tests).

Hot loops work on coordinate columns (x and y as separate 1-D arrays): numpy gathers and
reduces two-wide rows many times slower.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import mirror
from .scene import Reflectors, Solids

__all__ = ["Mirrors", "Blockers", "Beams", "Targets", "trace_beams", "beam_members"]

GROW = 1e-6  # m: windows grow, shadows shrink, cone tests pass within this distance
MARGIN = 1e-3  # m: a solid only hides what lies this far beyond a leg's start and before its end
_MERGE = 1e-9  # m: shadows closer than this along a reflector hide it without a gap between them


@dataclass(frozen=True)
class Mirrors:
    """The scene's reflectors as oriented lines (what beam tracing and back-tracing need).

    Attributes:
        p0, normal, tangent: (n, 2) start point, unit normal of the reflecting side, unit direction.
        offset: (n,) ``p0 . normal``; ``length``: (n,) metres.
        ahead: (n, n) bool, ``ahead[i, j]``: reflector i lies at least partly in front of j.
        px, py, nx, ny, tx, ty: (n,) the columns of ``p0``, ``normal`` and ``tangent``.
    """

    p0: np.ndarray
    normal: np.ndarray
    tangent: np.ndarray
    offset: np.ndarray
    length: np.ndarray
    ahead: np.ndarray
    px: np.ndarray
    py: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    tx: np.ndarray
    ty: np.ndarray

    @classmethod
    def of(cls, r: Reflectors) -> "Mirrors":
        offset = np.sum(r.p0 * r.normal, axis=1)
        n = len(offset)
        ahead = np.empty((n, n), dtype=bool)
        step = max(1, PAIR_BUDGET // max(n, 1))
        for k in range(0, n, step):  # a block of rows at a time: no (n, n) float temporaries
            rows = slice(k, min(k + step, n))
            ahead[rows] = (r.p0[rows] @ r.normal.T - offset[None] > 1e-9) | (r.p1[rows] @ r.normal.T - offset[None] > 1e-9)
        tangent = (r.p1 - r.p0) / np.maximum(r.length, 1e-12)[:, None]
        columns = [np.ascontiguousarray(a[:, k]) for a in (r.p0, r.normal, tangent) for k in (0, 1)]
        return cls(r.p0, r.normal, tangent, offset, r.length, ahead, *columns)

    def __len__(self) -> int:
        return len(self.p0)

    def side(self, j: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Signed distance (m) of points ``(x, y)`` in front of reflectors ``j`` (broadcast)."""
        return x * self.nx[j] + y * self.ny[j] - self.offset[j]

    def at(self, j: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points ``s`` metres along reflectors ``j`` from their start."""
        return self.px[j] + s * self.tx[j], self.py[j] + s * self.ty[j]


def _ragged(count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For counts (k,): the owner (sum,) of each expanded item and its rank within its owner."""
    owner = np.repeat(np.arange(len(count)), count)
    return owner, np.arange(len(owner)) - np.repeat(np.cumsum(count) - count, count)


class _Grid:
    """Uniform grid over a box (about ``cells`` square cells), items (boxes) listed per cell."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, cells: int, item_lo: np.ndarray, item_hi: np.ndarray):
        self.origin = lo
        span = np.maximum(hi - lo, 1e-6)
        self.size = max(float(np.sqrt(span[0] * span[1] / max(cells, 1))), 1e-3)
        self.shape = np.maximum(np.ceil(span / self.size).astype(np.int64), 1)
        item, cell = self.overlaps(item_lo[:, 0], item_lo[:, 1], item_hi[:, 0], item_hi[:, 1])
        order = np.argsort(cell, kind="stable")
        self.items = item[order]
        self.start = np.searchsorted(cell[order], np.arange(self.shape[0] * self.shape[1] + 1))

    def index(self, v: np.ndarray, axis: int) -> np.ndarray:
        return np.clip(np.floor((v - self.origin[axis]) / self.size).astype(np.int64), 0, self.shape[axis] - 1)

    def overlaps(self, x0, y0, x1, y1) -> tuple[np.ndarray, np.ndarray]:
        """Every (box, cell) pair of boxes ``[x0, x1] x [y0, y1]`` (k,) and the cells they touch."""
        i0, j0 = self.index(x0, 0), self.index(y0, 1)
        wide = self.index(x1, 0) - i0 + 1
        box, local = _ragged(wide * (self.index(y1, 1) - j0 + 1))
        return box, (i0[box] + local % wide[box]) * self.shape[1] + j0[box] + local // wide[box]

    def items_in(self, cell: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(k,) cells -> every (position in ``cell``, item listed there) pair."""
        where, local = _ragged(self.start[cell + 1] - self.start[cell])
        return where, self.items[self.start[cell][where] + local]


class Blockers:
    """The scene's solid footprint edges, with a grid to find those near a region (built once)."""

    def __init__(self, solids: Solids):
        self.ax, self.ay = np.ascontiguousarray(solids.a[:, 0]), np.ascontiguousarray(solids.a[:, 1])
        self.bx, self.by = np.ascontiguousarray(solids.b[:, 0]), np.ascontiguousarray(solids.b[:, 1])
        self.zmin, self.zmax = solids.zmin, solids.zmax
        self.lo, self.hi = np.minimum(solids.a, solids.b), np.maximum(solids.a, solids.b)
        if len(solids):
            self.grid = _Grid(self.lo.min(axis=0), self.hi.max(axis=0), len(solids), self.lo, self.hi)

    def __len__(self) -> int:
        return len(self.ax)

    def covering(self, zlo: float, zhi: float) -> np.ndarray:
        """(e,) bool: the edges whose solids span every height from ``zlo`` to ``zhi`` (m)."""
        return (self.zmin <= zlo - MARGIN) & (self.zmax >= zhi + MARGIN)

    def near(self, x0, y0, x1, y1, use: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(box, edge) pairs of used edges whose bounding boxes may meet boxes ``[x0, x1] x [y0, y1]``.

        Each pair comes once: from the cell holding the lower corner of the two boxes' overlap.
        """
        if len(self) == 0 or not use.any():
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        g = self.grid
        box, cell = g.overlaps(x0, y0, x1, y1)
        where, edge = g.items_in(cell)
        box, cell = box[where], cell[where]
        ref = g.index(np.maximum(x0[box], self.lo[edge, 0]), 0) * g.shape[1] + g.index(np.maximum(y0[box], self.lo[edge, 1]), 1)
        keep = np.flatnonzero(use[edge] & (ref == cell))
        return box[keep], edge[keep]


@dataclass(frozen=True)
class Beams:
    """The beams of one order k (B of them), sorted by reflector sequence.

    Attributes:
        reflector: (B, k) int64 reflector ids from the origin on.
        image: (B, k, 2) the origin's image after each reflection, metres.
        lo, hi: (B,) the window on the last reflector, metres along its tangent from ``p0``.
        sequence: (B,) int64 rank of the beam's sequence among this order's distinct sequences
            (lexicographic); beams that share a sequence have disjoint windows.
    """

    reflector: np.ndarray
    image: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    sequence: np.ndarray

    def __len__(self) -> int:
        return len(self.lo)

    @property
    def n_sequences(self) -> int:
        return int(self.sequence[-1]) + 1 if len(self.sequence) else 0


def _keep_side(alpha: np.ndarray, beta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Narrow ``[lo, hi]`` to the s where ``alpha + beta s >= 0``; empty intervals get lo > hi."""
    with np.errstate(divide="ignore", invalid="ignore"):
        root = -alpha / beta
    lo = np.where(beta > 0, np.maximum(lo, root), lo)
    hi = np.where(beta < 0, np.minimum(hi, root), hi)
    return lo, np.where((beta == 0) & (alpha < 0), -np.inf, hi)


def _clip(f_a: np.ndarray, f_b: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Narrow the parameter range ``[t0, t1]`` of segments to where a linear ``f >= 0`` (``f_a``,
    ``f_b``: its values at the ends); segments wholly outside get t0 > t1."""
    with np.errstate(divide="ignore", invalid="ignore"):
        cut = f_a / (f_a - f_b)
    t0 = np.where((f_a < 0) & (f_b >= 0), np.maximum(t0, cut), t0)
    t1 = np.where((f_a >= 0) & (f_b < 0), np.minimum(t1, cut), t1)
    return t0, np.where((f_a < 0) & (f_b < 0), -np.inf, t1)


def _cone(ax, ay, x0, y0, x1, y1):
    """Inward unit normals ``(n0x, n0y, n1x, n1y)`` of the cones from apex ``(ax, ay)`` through
    ``(x0, y0)`` and ``(x1, y1)``: a point p is inside when ``n . (p - apex) >= 0`` for both."""
    u0x, u0y, u1x, u1y = x0 - ax, y0 - ay, x1 - ax, y1 - ay
    l0 = np.maximum(np.hypot(u0x, u0y), 1e-300)
    l1 = np.maximum(np.hypot(u1x, u1y), 1e-300)
    sign = np.sign(u0x * u1y - u0y * u1x)
    return -u0y * sign / l0, u0x * sign / l0, u1y * sign / l1, -u1x * sign / l1


def _shadows(m: Mirrors, blockers: Blockers, use, ax, ay, j, r, lo, hi):
    """Shadows ``(pair, s0, s1)`` that used blocker edges cast on reflectors ``j`` seen from
    apexes ``(ax, ay)`` through windows on reflectors ``r`` (-1: the apex is the origin itself).

    A shadow is the interval of ``j`` whose legs from the window cross an edge at least
    ``MARGIN`` beyond the window and before ``j``. Only edges near the region between the window
    and ``j``'s part ``lo .. hi`` are looked at.
    """
    qx0, qy0 = m.at(j, lo)
    qx1, qy1 = m.at(j, hi)
    # the legs start where the rays from the apex to j cross the window's line (or at the origin)
    window = r >= 0
    rr = np.maximum(r, 0)
    h_apex = m.side(rr, ax, ay)

    def start(qx, qy):
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.where(window, h_apex / (h_apex - m.side(rr, qx, qy)), 0.0)
        return ax + lam * (qx - ax), ay + lam * (qy - ay)

    sx0, sy0 = start(qx0, qy0)
    sx1, sy1 = start(qx1, qy1)
    pair, edge = blockers.near(
        np.minimum(np.minimum(qx0, qx1), np.minimum(sx0, sx1)),
        np.minimum(np.minimum(qy0, qy1), np.minimum(sy0, sy1)),
        np.maximum(np.maximum(qx0, qx1), np.maximum(sx0, sx1)),
        np.maximum(np.maximum(qy0, qy1), np.maximum(sy0, sy1)),
        use,
    )
    jp = j[pair]
    h_apex = m.side(jp, ax[pair], ay[pair])
    ex0, ey0, ex1, ey1 = blockers.ax[edge], blockers.ay[edge], blockers.bx[edge], blockers.by[edge]
    ha, hb = m.side(jp, ex0, ey0), m.side(jp, ex1, ey1)
    # in front of j by the margin, and nearer to j than the apex
    t0, t1 = _clip(ha - MARGIN, hb - MARGIN, np.zeros(len(pair)), np.ones(len(pair)))
    t0, t1 = _clip(h_apex - MARGIN - ha, h_apex - MARGIN - hb, t0, t1)
    rp = r[pair]
    on = rp >= 0
    if on.any():  # beyond the window's reflector by the margin
        rp = np.maximum(rp, 0)
        t0, t1 = _clip(np.where(on, m.side(rp, ex0, ey0) - MARGIN, 1.0), np.where(on, m.side(rp, ex1, ey1) - MARGIN, 1.0), t0, t1)
    ok = np.flatnonzero(t1 > t0)
    pair, jp, h_apex, t0, t1 = pair[ok], jp[ok], h_apex[ok], t0[ok], t1[ok]
    ex0, ey0, ex1, ey1 = ex0[ok], ey0[ok], ex1[ok], ey1[ok]
    apx, apy = ax[pair], ay[pair]
    base = (apx - m.px[jp]) * m.tx[jp] + (apy - m.py[jp]) * m.ty[jp]

    def along_j(t):  # where the ray from the apex through the edge point at t meets j's line
        # unclipped end points stay exact copies of the shared corner vertices
        x = np.where(t == 0, ex0, np.where(t == 1, ex1, ex0 + t * (ex1 - ex0)))
        y = np.where(t == 0, ey0, np.where(t == 1, ey1, ey0 + t * (ey1 - ey0)))
        mu = h_apex / (h_apex - m.side(jp, x, y))
        return base + mu * ((x - apx) * m.tx[jp] + (y - apy) * m.ty[jp])

    s0, s1 = along_j(t0), along_j(t1)
    return pair, np.minimum(s0, s1), np.maximum(s0, s1)


def _visible(lo, hi, pair, s0, s1):
    """The parts of intervals ``[lo, hi]`` (P,) left by shadows ``(pair, s0, s1)``: (owner, lo, hi).

    Overlapping or touching shadows merge before shrinking by ``GROW``, so a solid whose edges
    meet at a corner casts one shadow with no gap.
    """
    P = len(lo)
    keep = np.flatnonzero((s1 > lo[pair] - GROW) & (s0 < hi[pair] + GROW))
    order = keep[np.lexsort((s0[keep], pair[keep]))]
    pair, s0, s1 = pair[order], s0[order], s1[order]
    if len(pair):
        # running maximum of the shadow ends within each pair (pairs offset so they do not mix)
        base = s0.min()
        step = 2.0 * (s1.max() - base) + 1.0
        reach = np.maximum.accumulate(s1 - base + pair * step) - pair * step + base
    else:
        reach = s1
    new = np.ones(len(pair), dtype=bool)
    new[1:] = (pair[1:] != pair[:-1]) | (s0[1:] > reach[:-1] + _MERGE)
    last = np.ones(len(pair), dtype=bool)
    last[:-1] = new[1:]
    c_pair, c_lo, c_hi = pair[new], s0[new] + GROW, reach[last] - GROW
    n = np.bincount(c_pair, minlength=P)
    rank = _ragged(n)[1]
    # pieces [lo, c_lo_1], [c_hi_1, c_lo_2], ..., [c_hi_m, hi] of each pair, in order
    w = n.max(initial=0) + 2
    key_lo = np.concatenate([np.arange(P) * w, c_pair * w + rank + 1])
    key_hi = np.concatenate([c_pair * w + rank, np.arange(P) * w + n])
    p_lo = np.concatenate([lo, np.maximum(c_hi, lo[c_pair])])[np.argsort(key_lo, kind="stable")]
    p_hi = np.concatenate([np.minimum(c_lo, hi[c_pair]), hi])[np.argsort(key_hi, kind="stable")]
    ok = np.flatnonzero(p_hi > p_lo)
    return np.repeat(np.arange(P), n + 1)[ok], p_lo[ok], p_hi[ok]


def _segment_distance(px, py, x0, y0, x1, y1):
    """Distance (m) from points to segments, broadcast."""
    dx, dy = x1 - x0, y1 - y0
    t = np.clip(((px - x0) * dx + (py - y0) * dy) / np.maximum(dx * dx + dy * dy, 1e-300), 0.0, 1.0)
    return np.hypot(x0 + t * dx - px, y0 + t * dy - py)


def _sorted(reflector, image, lo, hi) -> Beams:
    """Beams in lexicographic order of their sequences (windows of one sequence in order)."""
    order = np.lexsort(tuple(reflector[:, k] for k in range(reflector.shape[1] - 1, -1, -1)))
    reflector, image = np.take(reflector, order, axis=0), np.take(image, order, axis=0)
    new = np.ones(len(order), dtype=bool)
    new[1:] = np.any(reflector[1:] != reflector[:-1], axis=1)
    return Beams(reflector, image, lo[order], hi[order], np.cumsum(new) - 1)


#: The most (beams x reflectors) candidate tests built at once: a block of beams at a time keeps a
#: scene of thousands of walls within some tens of MB per step.
PAIR_BUDGET = 4_000_000


def _first_pairs(origin: np.ndarray, m: Mirrors):
    """(parent, reflector, window reflector, apex x, apex y, lo, hi) of the reflectors facing the
    origin: candidates for beams of order 1."""
    j = np.flatnonzero(origin @ m.normal.T - m.offset > 1e-9)
    k = len(j)
    return np.zeros(k, dtype=np.int64), j, np.full(k, -1), np.full(k, origin[0]), np.full(k, origin[1]), np.full(k, -GROW), m.length[j] + GROW


def _next_pairs(beams: Beams, m: Mirrors):
    """Candidates for beams of the next order: the parts of reflectors inside each beam's cone
    that face its image and lie partly in front of its reflector. Beams are taken a block at a
    time, so that the (beams x reflectors) tests stay within :data:`PAIR_BUDGET` elements."""
    step = max(1, PAIR_BUDGET // max(len(m), 1))
    blocks = [_block_pairs(beams, m, k, min(k + step, len(beams))) for k in range(0, len(beams), step)]
    if len(blocks) == 1:
        return blocks[0]
    return tuple(np.concatenate(parts) for parts in zip(*blocks))


def _block_pairs(beams: Beams, m: Mirrors, start: int, stop: int):
    """:func:`_next_pairs` of the beams ``start:stop`` (parents indexed into all beams)."""
    last, img = beams.reflector[start:stop, -1], beams.image[start:stop, -1]
    ok = (img @ m.normal.T - m.offset[None] > 1e-9) & m.ahead.T[last] & (np.arange(len(m))[None] != last[:, None])
    local, j = np.nonzero(ok)
    parent = local + start
    r = last[local]
    ax, ay = img[local, 0], img[local, 1]
    n0x, n0y, n1x, n1y = _cone(ax, ay, *m.at(r, beams.lo[parent]), *m.at(r, beams.hi[parent]))
    qx, qy, tx, ty = m.px[j] - ax, m.py[j] - ay, m.tx[j], m.ty[j]
    lo, hi = np.full(len(j), -GROW), m.length[j] + GROW
    lo, hi = _keep_side(n0x * qx + n0y * qy + GROW, n0x * tx + n0y * ty, lo, hi)
    lo, hi = _keep_side(n1x * qx + n1y * qy + GROW, n1x * tx + n1y * ty, lo, hi)
    lo, hi = _keep_side(m.side(r, m.px[j], m.py[j]) + GROW, tx * m.nx[r] + ty * m.ny[r], lo, hi)
    inside = np.flatnonzero(hi > lo)
    return tuple(v[inside] for v in (parent, j, r, ax, ay, lo, hi))


def _beams(m, blockers, use, pairs, prev: Beams | None, max_length, goal, last) -> Beams:
    """The beams that the candidate pairs leave once solids have cast their shadows."""
    parent, j, r, ax, ay, lo, hi = pairs
    ix, iy = mirror(np.column_stack([ax, ay]), np.take(m.p0, j, axis=0), np.take(m.normal, j, axis=0)).T
    if goal is not None and last:
        # the goal seen from the new image must cross j inside the window
        with np.errstate(divide="ignore", invalid="ignore"):
            h_g, h_i = m.side(j, *goal), m.side(j, ix, iy)
            lam = h_i / (h_i - h_g)
        s = (ix + lam * (goal[0] - ix) - m.px[j]) * m.tx[j] + (iy + lam * (goal[1] - iy) - m.py[j]) * m.ty[j]
        sees = np.flatnonzero((h_g > 0) & (s >= lo) & (s <= hi))
        parent, j, r, ax, ay, lo, hi, ix, iy = (v[sees] for v in (parent, j, r, ax, ay, lo, hi, ix, iy))
    owner, lo, hi = _visible(lo, hi, *_shadows(m, blockers, use, ax, ay, j, r, lo, hi))
    parent, j, ix, iy = parent[owner], j[owner], ix[owner], iy[owner]
    # unfolded distance from the new image to its window: every later leg only adds to it
    w = (*m.at(j, lo), *m.at(j, hi))
    least = _segment_distance(ix, iy, *w)
    if goal is not None:
        least = least + _segment_distance(goal[0], goal[1], *w)
    near = np.flatnonzero(least <= max_length)
    parent, j = parent[near], j[near]
    image = np.column_stack([ix[near], iy[near]])[:, None]
    if prev is not None:
        reflector = np.concatenate([np.take(prev.reflector, parent, axis=0), j[:, None]], axis=1)
        image = np.concatenate([np.take(prev.image, parent, axis=0), image], axis=1)
    else:
        reflector = j[:, None]
    return _sorted(reflector, image, lo[near], hi[near])


def trace_beams(
    origin: np.ndarray,
    m: Mirrors,
    blockers: Blockers,
    use: np.ndarray,
    max_order: int,
    max_length: float = np.inf,
    goal: np.ndarray | None = None,
    start: Beams | None = None,
) -> list[Beams]:
    """The beams of orders 1 .. ``max_order`` seen from ``origin`` (2,).

    Args:
        blockers, use: solid edges and which of them hide (:meth:`Blockers.covering`).
        max_length: beams that only paths longer than this (m) could pass are dropped.
        goal: (2,) the one target every path ends at, if there is one (the radar's own loops):
            beams of ``max_order`` must contain it, and the way on from a window to it counts.
        start: beams of some order k already traced from ``origin``: only orders k + 1 ..
            ``max_order`` are traced, on from them.
    Returns:
        One :class:`Beams` per order traced (fewer when an order has none).
    """
    origin = np.asarray(origin, dtype=np.float64)
    out: list[Beams] = []
    first = 1 if start is None else start.reflector.shape[1] + 1
    if len(m) == 0 or (start is not None and len(start) == 0):
        return out
    prev = start
    for order in range(first, max_order + 1):
        pairs = _first_pairs(origin, m) if prev is None else _next_pairs(prev, m)
        prev = _beams(m, blockers, use, pairs, prev, max_length, goal, order == max_order)
        if len(prev) == 0:
            break
        out.append(prev)
    return out


class Targets:
    """Target points binned on a grid, for testing many of them against beams at once.

    Args:
        x, y: (k,) target coordinates, metres; about ``per_cell`` targets share a cell.
    """

    def __init__(self, x: np.ndarray, y: np.ndarray, per_cell: int = 8):
        self.x, self.y = x, y
        x0, y0 = (x.min(), y.min()) if len(x) else (0.0, 0.0)
        span = max(float(x.max() - x0) * float(y.max() - y0), 1e-6) if len(x) else 1.0
        self.size = max(float(np.sqrt(span * per_cell / max(len(x), 1))), 1e-3)
        rows = int(np.ceil((y.max() - y0) / self.size)) + 1 if len(x) else 1
        cell = np.floor((x - x0) / self.size).astype(np.int64) * rows + np.floor((y - y0) / self.size).astype(np.int64)
        self.order = np.argsort(cell, kind="stable")
        cell = cell[self.order]
        first = np.flatnonzero(np.diff(cell, prepend=-1))
        self.start, self.count = first, np.diff(first, append=len(cell))
        ix, iy = np.divmod(cell[first], rows)
        self.cx, self.cy = x0 + (ix + 0.5) * self.size, y0 + (iy + 0.5) * self.size

    def __len__(self) -> int:
        return len(self.x)


def beam_members(m: Mirrors, beams: Beams, targets: Targets, chunk: int = 1 << 20) -> tuple[np.ndarray, np.ndarray]:
    """Every (target, beam) pair with the target inside the beam's region (within ``GROW``).

    Whole cells of targets are tested against a beam first, so the work grows with the pairs
    found, in chunks of about ``chunk`` pairs.
    """
    if len(beams) == 0 or len(targets) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    r = beams.reflector[:, -1]
    ax, ay = beams.image[:, -1, 0], beams.image[:, -1, 1]
    n0x, n0y, n1x, n1y = _cone(ax, ay, *m.at(r, beams.lo), *m.at(r, beams.hi))
    # three half-planes per beam, n . p + c >= 0: the cone's two sides and the front of r
    planes = [(n0x, n0y, GROW - n0x * ax - n0y * ay), (n1x, n1y, GROW - n1x * ax - n1y * ay), (m.nx[r], m.ny[r], GROW - m.offset[r])]
    half = targets.size / 2  # to the farthest point of a cell from its centre
    out_t, out_b = [], []
    step = max(1, chunk // len(targets))
    for b0 in range(0, len(beams), step):
        sl = slice(b0, b0 + step)
        touch = True
        for nx, ny, c in planes:  # cells x beams
            touch = touch & (targets.cx[:, None] * nx[None, sl] + targets.cy[:, None] * ny[None, sl] + (c + half * (np.abs(nx) + np.abs(ny)))[None, sl] >= 0)
        ci, bi = np.nonzero(touch)
        owner, local = _ragged(targets.count[ci])
        target = targets.order[targets.start[ci][owner] + local]
        beam = bi[owner] + b0
        x, y = targets.x[target], targets.y[target]
        inside = True
        for nx, ny, c in planes:
            inside = inside & (x * nx[beam] + y * ny[beam] + c[beam] >= 0)
        keep = np.flatnonzero(inside)
        out_t.append(target[keep])
        out_b.append(beam[keep])
    return np.concatenate(out_t), np.concatenate(out_b)
