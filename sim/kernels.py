"""Compiled kernels (numba) of the radar frame's bookkeeping: the loops that numpy can only write
as many small whole-array passes (pairing paths into returns, merging returns into resolution
cells).

Each kernel does the same floating-point operations in the same order as the numpy code it
replaces (sums accumulate in index order, as ``np.bincount``), so frames stay byte-identical.
Kernels compile on their first call and are cached on disk (``cache=True``); this module is
imported by the radar-return path only, so one-way path queries (``nlos paths``) do not load
numba. The first-call compile time is in ``benchmarks/results/sim_speed.json``.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["pair_paths", "chain_rows", "merge_cells"]

_jit = numba.njit(cache=True, nogil=True)


@_jit
def _pairs(target, n_reflections, length, starts, counts, max_order, max_length):
    n_pairs = 0
    for i in range(len(target)):
        n_pairs += counts[target[i]]
    out_i = np.empty(n_pairs, dtype=np.int64)
    back_i = np.empty(n_pairs, dtype=np.int64)
    order = np.empty(n_pairs, dtype=np.int64)
    total = np.empty(n_pairs)
    k = 0
    for i in range(len(target)):
        t = target[i]
        for b in range(starts[t], starts[t] + counts[t]):
            o = n_reflections[i] + n_reflections[b] + 1
            d = length[i] + length[b]
            if o <= max_order and d <= max_length:
                out_i[k], back_i[k], order[k], total[k] = i, b, o, d
                k += 1
    return out_i[:k], back_i[:k], order[:k], total[:k]


def pair_paths(target: np.ndarray, n_reflections: np.ndarray, length: np.ndarray, n_targets: int,
               max_order: int, max_length: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every ordered pair (out, back) of one-way paths to the same target, out-major, whose
    interactions (reflections of both plus the target's own) are at most ``max_order`` and whose
    total length is at most ``max_length`` (m).

    Args:
        target: (p,) target of each path, sorted. n_reflections, length: (p,) of each path.
    Returns:
        out, back: (k,) path indices; order: (k,) interactions; length: (k,) metres.
    """
    counts = np.bincount(target, minlength=n_targets)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return _pairs(target.astype(np.int64), n_reflections.astype(np.int64), length.astype(np.float64), starts,
                  counts, int(max_order), float(max_length))


@_jit
def chain_rows(out_i, back_i, target, n_reflections, width, columns, n_paths, n_targets):
    """Rows (k, columns) into the table [every path's reflection points (p x width rows), every
    target, padding] of each pair's interactions from TX to RX: the out path's reflections, the
    target, the back path's reflections in reverse, then padding."""
    rows = np.empty((len(out_i), columns), dtype=np.int64)
    pad = n_paths * width + n_targets
    for k in range(len(out_i)):
        nr_out, nr_back = n_reflections[out_i[k]], n_reflections[back_i[k]]
        for c in range(columns):
            if c < nr_out:
                rows[k, c] = out_i[k] * width + c
            elif c == nr_out:
                rows[k, c] = n_paths * width + target[k]
            elif c <= nr_out + nr_back:
                rows[k, c] = back_i[k] * width + nr_out + nr_back - c
            else:
                rows[k, c] = pad
    return rows


@_jit
def merge_cells(key, power, values, order):
    """Merge contributions into cells: ``order`` sorts them by key (the strongest first within a
    key). Returns each cell's key, summed power, power-weighted mean of each row of ``values``
    (v, n), contribution count and strongest contribution (an index)."""
    n = len(key)
    inverse = np.empty(n, dtype=np.int64)
    first = np.empty(n, dtype=np.int64)
    cells = -1
    for s in range(n):
        i = order[s]
        if s == 0 or key[i] != key[order[s - 1]]:
            cells += 1
            first[cells] = i
        inverse[i] = cells
    cells += 1
    total = np.zeros(cells)
    merged = np.zeros(cells, dtype=np.int64)
    for i in range(n):
        total[inverse[i]] += power[i]
        merged[inverse[i]] += 1
    means = np.zeros((values.shape[0], cells))
    for v in range(values.shape[0]):
        for i in range(n):
            means[v, inverse[i]] += power[i] * values[v, i]
        for c in range(cells):
            means[v, c] = means[v, c] / total[c]
    strongest = first[:cells].copy()
    cell_key = np.empty(cells, dtype=key.dtype)
    for c in range(cells):
        cell_key[c] = key[strongest[c]]
    return cell_key, total, means, merged, strongest
