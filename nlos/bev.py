"""The bird's-eye-view grid shared by the data pipeline, the pseudo ground truth and the model.

Radar frame (x forward, y left, metres). A BEV tensor is ``[C, H, W]`` with row ``i`` at
``x = x_min + (i + 0.5) * resolution`` and column ``j`` at ``y = y_min + (j + 0.5) * resolution``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.schema import FieldError, Schema, spec

__all__ = ["BevConfig", "MAX_CELLS"]

#: The largest grid side (cells): beyond it one BEV map alone outgrows the memory of a training batch.
MAX_CELLS = 4096


@dataclass(frozen=True)
class BevConfig(Schema):
    """Extent (m) and resolution (m per cell); the default covers the radar's 17.92 m, +/-60 deg."""

    x_min: float = spec(-1.0, min=-1000.0, max=1000.0)
    x_max: float = spec(19.0, min=-1000.0, max=1000.0)
    y_min: float = spec(-16.0, min=-1000.0, max=1000.0)
    y_max: float = spec(16.0, min=-1000.0, max=1000.0)
    resolution: float = spec(0.25, gt=0.0, max=10.0)

    def _check(self) -> None:
        if not self.x_min < 0.0 < self.x_max:
            raise FieldError("x_max", f"expected x_min < 0 < x_max (the radar inside the grid), got [{self.x_min}, {self.x_max}]")
        if not self.y_min < 0.0 < self.y_max:
            raise FieldError("y_max", f"expected y_min < 0 < y_max (the radar inside the grid), got [{self.y_min}, {self.y_max}]")
        if max(self.shape) > MAX_CELLS:
            raise FieldError("resolution", f"{self.resolution} m gives a {self.shape[0]} x {self.shape[1]} grid; "
                             f"at most {MAX_CELLS} cells a side")

    def covers(self, max_range: float, half_fov_deg: float) -> bool:
        """Whether the grid holds the sector of radius ``max_range`` (m), +/-``half_fov_deg`` about +x."""
        half = math.radians(half_fov_deg)
        angles = np.concatenate([[-half, half], np.arange(-np.pi / 2, np.pi / 2 + 0.1, np.pi / 2)])
        angles = angles[np.abs(angles) <= half]
        x, y = max_range * np.cos(angles), max_range * np.sin(angles)
        eps = 1e-9
        return bool(self.x_min <= min(0.0, x.min()) + eps and x.max() <= self.x_max + eps
                    and self.y_min <= y.min() + eps and y.max() <= self.y_max + eps)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W): cells along x, along y."""
        return (
            int(math.ceil((self.x_max - self.x_min) / self.resolution - 1e-9)),
            int(math.ceil((self.y_max - self.y_min) / self.resolution - 1e-9)),
        )

    def cell(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Row, column (n,) of points (n, 2) and whether each lies inside the grid."""
        h, w = self.shape
        i = np.floor((xy[:, 0] - self.x_min) / self.resolution).astype(np.int64)
        j = np.floor((xy[:, 1] - self.y_min) / self.resolution).astype(np.int64)
        inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
        return i, j, inside

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates: x (H,), y (W,)."""
        h, w = self.shape
        return self.x_min + (np.arange(h) + 0.5) * self.resolution, self.y_min + (np.arange(w) + 0.5) * self.resolution

    def normalised(self, xy):
        """Points (..., 2) as ``grid_sample`` coordinates ``(u, v)`` in [-1, 1] (``align_corners=False``):
        two arrays (...), numpy or torch alike."""
        h, w = self.shape
        u = (xy[..., 1] - self.y_min) / (w * self.resolution) * 2 - 1
        v = (xy[..., 0] - self.x_min) / (h * self.resolution) * 2 - 1
        return u, v
