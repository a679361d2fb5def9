"""Embree visibility queries: an :class:`Occluder` of triangles answers whether segments are
blocked and where rays first hit. World frame, metres; float32 inside Embree."""

from __future__ import annotations

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

__all__ = ["Occluder", "segment_rays", "EPS"]

#: Metres kept clear of a leg's end points in visibility queries.
EPS = 1e-4


def segment_rays(start: np.ndarray, end: np.ndarray, clear_end: np.ndarray | float = 0.0):
    """Embree rays (float32) testing segments ``start -> end`` (k, 3) for obstruction.

    The first and last ``EPS`` metres, plus ``clear_end`` (k,) metres at the end, are not tested,
    so legs that start or end on a surface do not hit it. Returns origins (k, 3), unit directions
    (k, 3), distances (k,) and (k,) bool: whether anything is left to test.
    """
    d = end - start
    length = np.linalg.norm(d, axis=1)
    unit = d / np.maximum(length, 1e-12)[:, None]
    tfar = length - 2 * EPS - clear_end
    origin = np.empty(d.shape, dtype=np.float32)
    np.add(start, EPS * unit, out=origin, casting="same_kind")
    return origin, unit.astype(np.float32), np.maximum(tfar, 0.0).astype(np.float32), tfar > 0


class Occluder:
    """An Embree scene of triangles answering visibility queries (float32 inside)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self._scene = rtcore_scene.EmbreeScene()
        self.n_triangles = len(faces)
        if len(faces):
            TriangleMesh(
                scene=self._scene,
                vertices=np.ascontiguousarray(vertices, dtype=np.float32),
                indices=np.ascontiguousarray(faces, dtype=np.int32),
            )

    def occluded(self, origin: np.ndarray, unit: np.ndarray, tfar: np.ndarray) -> np.ndarray:
        """Whether each float32 ray of :func:`segment_rays` hits a triangle within ``tfar``."""
        if self.n_triangles == 0 or len(origin) == 0:
            return np.zeros(len(origin), dtype=bool)
        return self._scene.run(origin, unit, dists=tfar, query="OCCLUDED") != -1

    def blocked(self, start: np.ndarray, end: np.ndarray, clear_end: np.ndarray | float = 0.0) -> np.ndarray:
        """Whether each segment ``start -> end`` (k, 3) hits a triangle (see :func:`segment_rays`)."""
        if self.n_triangles == 0 or len(start) == 0:
            return np.zeros(len(start), dtype=bool)
        origin, unit, tfar, test = segment_rays(start, end, clear_end)
        return self.occluded(origin, unit, tfar) & test

    def first_hit(self, origin: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (k,) to the first hit (inf for none) and the triangle index (k,) (-1 none)."""
        if self.n_triangles == 0 or len(origin) == 0:
            return np.full(len(origin), np.inf), np.full(len(origin), -1, dtype=np.int64)
        out = self._scene.run(
            np.ascontiguousarray(origin, dtype=np.float32),
            np.ascontiguousarray(direction, dtype=np.float32),
            output=True,
        )
        prim = out["primID"].astype(np.int64)
        dist = np.where(prim >= 0, out["tfar"].astype(np.float64), np.inf)
        return dist, prim
