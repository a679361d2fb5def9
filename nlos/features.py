"""The per-point input features: what :mod:`nlos.data` puts in a batch and every point
classifier (the fusion model and the learned baselines) reads, in this column order.

x, y (m, the current radar frame), doppler (m/s, approaching positive), rcs (dBsm), age (s, 0 for
the current frame's points).
"""

from __future__ import annotations

__all__ = ["POINT_FEATURES"]

POINT_FEATURES = ("x", "y", "doppler", "rcs", "age")
