"""DBSCAN for the small point sets of one radar frame, with scikit-learn's exact labels.

scikit-learn's :class:`sklearn.cluster.DBSCAN` spends about a millisecond of fixed cost on every
call (estimator validation, a neighbour tree), which dominates on the tracer's 10-300 points.
Here the neighbourhoods come from one dense distance matrix (O(n^2) memory: meant for up to a few
thousand points) and the clusters from label propagation over it; the labels are scikit-learn's
own, numbering included:

- a point is **core** when at least ``min_samples`` points (itself included) lie within ``eps``
  (Euclidean distance ``<= eps``);
- clusters are the connected components of the core points, numbered in the order of their
  lowest-index core point (the order of scikit-learn's depth-first search);
- a non-core point within ``eps`` of a core point is a **border** point of the lowest-numbered
  cluster among its core neighbours (the first search to reach it); any other point is noise, -1.
"""

from __future__ import annotations

import numpy as np

__all__ = ["dbscan"]


def dbscan(points: np.ndarray, eps: float, min_samples: int) -> np.ndarray:
    """Cluster labels (n,) int64 of points (n, d): 0, 1, ... per cluster, -1 for noise.

    Args:
        points: (n, d) coordinates (metres for the tracer). eps: neighbourhood radius, same unit.
        min_samples: neighbours (the point itself included) that make a point core.
    """
    x = np.asarray(points, dtype=np.float64)
    n = len(x)
    labels = np.full(n, -1, dtype=np.int64)
    if n == 0:
        return labels
    # squared distances summed coordinate by coordinate, as scikit-learn's trees compare them
    d2 = np.zeros((n, n))
    for k in range(x.shape[1]):
        diff = x[:, None, k] - x[None, :, k]
        d2 += diff * diff
    near = d2 <= eps * eps
    core = np.flatnonzero(near.sum(axis=1) >= min_samples)
    if len(core) == 0:
        return labels
    # connected components of the core points, each labelled by its lowest index: propagate the
    # smallest label over the links, jumping along labels, until nothing changes
    linked = near[np.ix_(core, core)]
    k = len(core)
    lowest = np.arange(k)
    while True:
        step = np.where(linked, lowest[None, :], k).min(axis=1)
        step = step[step]
        if np.array_equal(step, lowest):
            break
        lowest = step
    # clusters numbered in the order of their lowest-index core point
    roots, component = np.unique(lowest, return_inverse=True)
    n_clusters = len(roots)
    labels[core] = component
    # border points join the lowest-numbered cluster among their core neighbours
    is_core = np.zeros(n, dtype=bool)
    is_core[core] = True
    other = np.flatnonzero(~is_core)
    if len(other):
        reach = np.where(near[np.ix_(other, core)], labels[core][None, :], n_clusters)
        lowest = reach.min(axis=1)
        border = lowest < n_clusters
        labels[other[border]] = lowest[border]
    return labels
