"""The radar point classes: which ids are pedestrian returns."""

from __future__ import annotations

import numpy as np

from sim.labels import LABEL_NAMES, N_CLASSES, PEDESTRIAN_LABELS, Label, is_pedestrian


def test_pedestrian_returns_are_the_bounce_classes_of_a_body():
    ids = np.arange(N_CLASSES)
    assert is_pedestrian(ids).tolist() == ["bounce" in n and "surface" not in n for n in LABEL_NAMES]
    assert set(ids[is_pedestrian(ids)]) == set(PEDESTRIAN_LABELS)
    grid = np.array([[Label.NONE, Label.THIRD], [Label.FIRST_SURFACE, Label.SECOND]])
    assert is_pedestrian(grid).tolist() == [[False, True], [False, True]]
