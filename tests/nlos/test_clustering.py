"""DBSCAN of nlos.clustering against scikit-learn's on random point sets: the same labels."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.cluster import DBSCAN

from nlos.clustering import dbscan


def _point_sets():
    rng = np.random.default_rng(7)
    for trial in range(60):
        n = int(rng.integers(1, 160))
        # blobs of a few points each plus uniform noise: cores, border points and noise all occur
        centres = rng.uniform(-10, 10, (int(rng.integers(1, 8)), 2))
        blob = centres[rng.integers(0, len(centres), n)] + rng.normal(0, rng.uniform(0.1, 1.0), (n, 2))
        noise = rng.uniform(-12, 12, (int(rng.integers(0, 30)), 2))
        yield trial, np.vstack([blob, noise]), float(rng.uniform(0.2, 1.5)), int(rng.integers(1, 7))


@pytest.mark.parametrize("trial, xy, eps, min_samples", list(_point_sets()))
def test_labels_equal_scikit_learns(trial, xy, eps, min_samples):
    assert np.array_equal(dbscan(xy, eps, min_samples), DBSCAN(eps=eps, min_samples=min_samples).fit_predict(xy))


def test_a_border_point_joins_the_first_cluster_that_reaches_it():
    # clusters with cores at x = 2.1 .. 2.4 (found first) and x = 0.9 .. 1.2 share the border
    # point at x = 1.65, which has only three points within eps
    x = [2.1, 2.2, 2.3, 2.4, 1.65, 0.9, 1.0, 1.1, 1.2, 5.0]
    xy = np.column_stack([x, np.zeros(len(x))])
    labels = dbscan(xy, 0.5, 4)
    assert np.array_equal(labels, DBSCAN(eps=0.5, min_samples=4).fit_predict(xy))
    assert labels.tolist() == [0, 0, 0, 0, 0, 1, 1, 1, 1, -1]


def test_empty_and_all_noise():
    assert dbscan(np.zeros((0, 2)), 1.0, 3).shape == (0,)
    assert dbscan(np.array([[0.0, 0.0], [5.0, 5.0]]), 1.0, 3).tolist() == [-1, -1]
