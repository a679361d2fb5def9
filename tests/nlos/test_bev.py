"""The BEV grid: its rules at construction and the sector it covers, by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nlos.bev import BevConfig
from sim.schema import FieldError


def test_the_default_grid_covers_the_default_radar():
    # 17.92 m at +/-60 deg reaches x 17.92 m and |y| 17.92 sin 60 = 15.52 m: inside [-1, 19] x [-16, 16]
    assert BevConfig().covers(17.92, 60.0)


@pytest.mark.parametrize(("max_range", "half_fov", "inside"), [
    (19.0, 45.0, True),        # x reaches 19 exactly, |y| 13.4 m
    (19.5, 60.0, False),       # beyond x_max
    (18.4, 60.0, True),        # |y| = 15.93 m
    (18.6, 60.0, False),       # |y| = 16.11 m
    (15.0, 90.0, True),        # a half-plane: y reaches +/-15 at 90 deg, x stays >= 0
    (16.5, 90.0, False),
])
def test_covers_by_hand(max_range, half_fov, inside):
    assert BevConfig().covers(max_range, half_fov) is inside
    assert (max_range * math.sin(math.radians(min(half_fov, 90.0))) <= 16.0 and max_range <= 19.0) is inside


def test_the_radar_must_lie_inside_the_grid():
    with pytest.raises(FieldError, match="radar inside the grid"):
        BevConfig(x_min=1.0)
    with pytest.raises(FieldError, match="radar inside the grid"):
        BevConfig(y_min=0.5)


def test_a_grid_too_fine_for_memory_is_refused():
    with pytest.raises(FieldError, match="cells a side"):
        BevConfig(resolution=0.001)


def test_normalised_takes_numpy_and_torch_alike():
    import torch

    bev = BevConfig()
    xy = np.array([[-1.0, -16.0], [19.0, 16.0], [9.0, 0.0]])
    u, v = bev.normalised(xy)
    np.testing.assert_allclose(u, [-1.0, 1.0, 0.0])
    np.testing.assert_allclose(v, [-1.0, 1.0, 0.0])
    tu, tv = bev.normalised(torch.tensor(xy))
    np.testing.assert_allclose(tu.numpy(), u) and np.testing.assert_allclose(tv.numpy(), v)
