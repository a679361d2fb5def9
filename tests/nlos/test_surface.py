"""The pseudo ground-truth surface map, against hand geometry and Eq. 13 point by point."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nlos.bev import BevConfig
from nlos.surface import local_tangents, splat_surface


def test_tangents_follow_a_line_of_points_and_isolated_points_face_the_radar():
    xy = np.column_stack([np.linspace(2, 6, 21), 3.0 + 0.5 * np.linspace(2, 6, 21)])
    tangent = local_tangents(xy, radius=0.8)
    direction = np.array([1.0, 0.5]) / math.hypot(1.0, 0.5)
    np.testing.assert_allclose(np.abs(tangent @ direction), 1.0, atol=1e-9)
    lone = local_tangents(np.array([[5.0, 0.0]]), radius=0.8)
    np.testing.assert_allclose(np.abs(lone[0]), [0.0, 1.0], atol=1e-12)


def _eq13(cell, xy, tangent, sp, sq):
    """Eq. 13 at one cell, by brute force over the points."""
    best = 0.0
    for p, t in zip(xy, tangent):
        d = np.asarray(cell) - p
        par, perp = d @ t, d @ np.array([-t[1], t[0]])
        best = max(best, math.exp(-0.5 * (par**2 / sp**2 + perp**2 / sq**2)))
    return best


def test_pseudo_ground_truth_is_elongated_along_a_straight_wall_not_across():
    bev = BevConfig(resolution=0.1)
    # surface points along a wall at x = 8 m (a line along y)
    y = np.linspace(-3, 3, 25)
    xy = np.column_stack([np.full_like(y, 8.0), y])
    tangent = local_tangents(xy, radius=0.8)
    m = splat_surface(xy, tangent, bev, sigma_parallel=0.6, sigma_perp=0.15)
    xs, ys = bev.centres()
    row = np.argmin(np.abs(xs - 8.0))
    col = np.argmin(np.abs(ys - 0.0))
    # along the wall the map stays high; across it it falls off like the narrow Gaussian
    assert m[row, np.abs(ys) < 3.0].min() > 0.9
    width_along = np.sum(m[row] > 0.5) * bev.resolution
    width_across = np.sum(m[:, col] > 0.5) * bev.resolution
    assert width_along > 6.0 and width_across < 0.5
    # cell values agree with Eq. 13 evaluated point by point
    for i, j in [(row, col), (row + 2, col), (row - 3, col + 4), (row, np.argmin(np.abs(ys - 3.5)))]:
        assert m[i, j] == pytest.approx(_eq13((xs[i], ys[j]), xy, tangent, 0.6, 0.15), abs=1e-5)
