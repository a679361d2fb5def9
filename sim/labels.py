"""Class ids shared by the simulator, the dataset format, the method and its reports.

Radar point classes (docs/dataset.md, "Class ids"; paper supp. 1.3) and camera/lidar semantic
classes. The integer ids are fixed: datasets store them.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

__all__ = ["Label", "LABEL_NAMES", "N_CLASSES", "PEDESTRIAN_LABELS", "is_pedestrian", "Semantic", "SEMANTIC_CLASSES",
           "N_SEMANTIC"]


class Label(IntEnum):
    """Radar point classes."""

    NONE = 0  # clutter, false alarms, order > 3, static order 2
    FIRST = 1  # radar -> pedestrian -> radar
    SECOND = 2  # radar -> wall -> pedestrian -> radar, or the reverse
    THIRD = 3  # radar -> wall -> pedestrian -> wall -> radar (any order-3 chain with one pedestrian)
    FIRST_SURFACE = 4  # radar -> wall -> radar (diffuse backscatter)
    THIRD_SURFACE = 5  # radar -> wall A -> wall B -> wall A -> radar


#: Point class names indexed by id.
LABEL_NAMES = ("none", "1st bounce", "2nd bounce", "3rd bounce", "1st bounce surface", "3rd bounce surface")
N_CLASSES = len(Label)
#: The classes of returns from a pedestrian, any bounce order.
PEDESTRIAN_LABELS = (Label.FIRST, Label.SECOND, Label.THIRD)


def is_pedestrian(labels: np.ndarray) -> np.ndarray:
    """Whether each radar point class of ``labels`` (any shape) is a pedestrian return."""
    labels = np.asarray(labels)
    return (labels >= Label.FIRST) & (labels <= Label.THIRD)


class Semantic(IntEnum):
    """Semantic class ids of camera pixels and lidar points."""

    SKY = 0  # sky / background: the ray hits nothing
    ROAD = 1  # scene objects of kind "road" (the ground plane)
    SIDEWALK = 2  # kind "sidewalk" (slabs and curbs)
    WALL = 3  # kind "wall"
    PEDESTRIAN = 4  # any pedestrian body part
    OBJECT = 5  # kind "object": extra static objects


#: Semantic class names indexed by id: ``SEMANTIC_CLASSES[Semantic.WALL] == "wall"``.
SEMANTIC_CLASSES = tuple(c.name.lower() for c in Semantic)
N_SEMANTIC = len(Semantic)
