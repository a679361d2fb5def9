"""Sensor mounts and poses in the plane: where a sensor sits on the ego, where that puts it in
the world, and how points and motion move between poses.

Ego frame: origin at the rear-axle centre on the ground, x forward, y left, z up (m). A pose is
``[x, y, yaw]`` (m, rad) of a frame in its parent (the world, or the ego for a mount). Angles are
radians everywhere inside the code; degrees appear only in configuration and scene files, which
:meth:`Mount.from_config` reads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .geometry import to_local, to_world

__all__ = ["Mount", "pose_matrix", "sensor_poses", "compensate", "pose_velocity"]


@dataclass(frozen=True)
class Mount:
    """Where a sensor sits on the ego: ``x`` forward, ``y`` left, ``z`` up (m, ego frame), its
    boresight ``yaw`` from the ego's heading (rad, counter-clockwise) and its ``pitch`` down (rad)."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0
    pitch: float = 0.0

    @classmethod
    def from_config(cls, values: Sequence[float]) -> Mount:
        """A configuration's ``[x, y, z, yaw_deg]`` or ``[x, y, z, yaw_deg, pitch_deg]`` (m, deg)."""
        x, y, z, yaw, *pitch = (float(v) for v in values)
        return cls(x, y, z, math.radians(yaw), math.radians(pitch[0]) if pitch else 0.0)

    @property
    def planar(self) -> np.ndarray:
        """The mount as a pose ``[x, y, yaw]`` (m, rad) in the ego frame."""
        return np.array([self.x, self.y, self.yaw])


def pose_matrix(pose: np.ndarray, z: float = 0.0) -> np.ndarray:
    """(4, 4) transform of a frame at ``[x, y, yaw]`` (m, rad) and height ``z`` into its parent."""
    x, y, yaw = (float(v) for v in np.asarray(pose, dtype=np.float64).reshape(3))
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]])


def sensor_poses(ego_poses: np.ndarray, mount: Mount) -> np.ndarray:
    """World poses ``[x, y, yaw]`` (..., 3) of a sensor at ``mount`` on an ego at ``ego_poses``
    (..., 3) in the world."""
    ego_poses = np.asarray(ego_poses, dtype=np.float64)
    xy = to_world(np.array([mount.x, mount.y]), ego_poses[..., :2], ego_poses[..., 2])
    return np.concatenate([xy, (ego_poses[..., 2] + mount.yaw)[..., None]], -1)


def compensate(xy: np.ndarray, source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Points (n, 2) seen from pose ``source`` re-expressed in the frame of pose ``target``;
    poses ``[x, y, yaw]`` (3,) for all points or (n, 3) one per point."""
    world = to_world(xy, source[..., :2], source[..., 2])
    return to_local(world, target[..., :2], target[..., 2])


def pose_velocity(poses: np.ndarray, k: int, time: np.ndarray) -> np.ndarray:
    """Velocity (2,) m/s of a frame in its own axes at frame ``k`` from its poses (F, 3) and the
    frame times (F,) s (backward difference; forward at the first frame, zero for a single frame)."""
    j = max(k - 1, 0)
    if j == k:
        j, k = k, min(k + 1, len(poses) - 1)
    if j == k or not time[k] > time[j]:
        return np.zeros(2)
    return to_local((poses[k, :2] - poses[j, :2]) / (time[k] - time[j]), np.zeros(2), poses[k, 2])
