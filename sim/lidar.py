"""Spinning lidar emulation with Embree: one ray per (channel, azimuth), ranges with noise.

Feeds the paper's LiDAR-based labelling path (DBSCAN + RANSAC wall extraction, supp. 1.3), so the
rule used on real data can be scored against the exact simulated labels. Lidar frame: x forward,
y left, z up (metres), mounted at ``[x, y, z, yaw_deg]`` in the ego frame. Ring ``i`` has
elevation ``linspace(min_deg, max_deg, channels)[i]`` (ring 0 lowest); azimuth is positive to the
left. Each return is labelled with :data:`sim.labels.SEMANTIC_CLASSES` ids, the scene object id
(pedestrian ``i``: ``len(scene.objects) + i``) and the pedestrian instance id.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import nearest_hit, triangle_semantics
from .labels import Semantic
from .occluder import Occluder
from .poses import Mount, pose_matrix
from .scene import Scene
from .schema import FieldError, Schema, spec

__all__ = ["LidarConfig", "LidarScan", "Lidar", "ring_elevations", "azimuths", "beam_directions", "lidar_to_world"]


@dataclass(frozen=True)
class LidarConfig(Schema):
    """A spinning lidar; a 2D (single-plane) lidar is ``channels = 1`` with ``min_deg = max_deg``.

    ``azimuth_min_deg``/``azimuth_max_deg``: the horizontal span (a full 360 deg turn by default);
    ``dropout``: probability that a return is lost; ``range_noise_sd``: Gaussian range noise (m).
    """

    channels: int = spec(32, min=1, max=1024)
    min_deg: float = spec(-15.0, min=-90.0, max=90.0)
    max_deg: float = spec(15.0, min=-90.0, max=90.0)
    azimuth_step_deg: float = spec(0.4, gt=0.0, max=90.0)
    azimuth_min_deg: float = spec(-180.0, min=-180.0, max=180.0)
    azimuth_max_deg: float = spec(180.0, min=-180.0, max=180.0)
    max_range: float = spec(100.0, gt=0.0, max=2000.0)
    range_noise_sd: float = spec(0.02, min=0.0, max=10.0)
    dropout: float = spec(0.0, min=0.0, max=1.0)
    mount: tuple[float, float, float, float] = (1.0, 0.0, 1.9, 0.0)

    def _check(self) -> None:
        if self.min_deg > self.max_deg or (self.channels > 1 and self.min_deg == self.max_deg):
            raise FieldError("max_deg", f"expected max_deg > min_deg, got {self.min_deg} .. {self.max_deg}")
        if self.azimuth_max_deg <= self.azimuth_min_deg:
            raise FieldError("azimuth_max_deg", "expected azimuth_max_deg > azimuth_min_deg")


def ring_elevations(config: LidarConfig) -> np.ndarray:
    """(channels,) elevation of each ring (rad), evenly spaced from ``min_deg`` to ``max_deg``."""
    return np.radians(np.linspace(config.min_deg, config.max_deg, config.channels))


def azimuths(config: LidarConfig) -> np.ndarray:
    """(n,) azimuths (rad) from ``azimuth_min_deg`` in steps; a full turn does not repeat its start."""
    span = config.azimuth_max_deg - config.azimuth_min_deg
    n = int(math.floor(span / config.azimuth_step_deg + 1e-9)) + (0 if span >= 360.0 - 1e-9 else 1)
    return np.radians(config.azimuth_min_deg + config.azimuth_step_deg * np.arange(n))


def beam_directions(config: LidarConfig) -> np.ndarray:
    """(channels, n_azimuth, 3) unit beam directions in the lidar frame."""
    el, az = np.meshgrid(ring_elevations(config), azimuths(config), indexing="ij")
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1)


def lidar_to_world(config: LidarConfig, ego_pose: np.ndarray) -> np.ndarray:
    """(4, 4) lidar-to-world transform at ``ego_pose`` ``[x, y, yaw]`` (m, rad)."""
    m = Mount.from_config(config.mount)
    return pose_matrix(ego_pose) @ pose_matrix(m.planar, m.z)


@dataclass(frozen=True)
class LidarScan:
    """One sweep's returns (N of them), ring-major in beam order.

    Attributes:
        points: (N, 3) float32, lidar frame (x forward, y left, z up), metres, with range noise.
        world: (N, 3) float32, the same points in the world frame.
        ring: (N,) int16 channel index. semantic: (N,) uint8 :class:`sim.camera.Semantic` ids.
        object_id: (N,) int32 scene object id; pedestrian ``i`` is ``len(scene.objects) + i``.
        instance: (N,) int16 pedestrian instance id, -1 for static surfaces.
        extrinsics: (4, 4) float32 lidar-to-world transform of the sweep.
    """

    points: np.ndarray
    world: np.ndarray
    ring: np.ndarray
    semantic: np.ndarray
    object_id: np.ndarray
    instance: np.ndarray
    extrinsics: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


class Lidar:
    """Scans one scene (static Embree scene and beam directions built once)."""

    def __init__(self, scene: Scene, config: LidarConfig):
        self.scene = scene
        self.config = config
        beams = beam_directions(config)
        self._dirs = beams.reshape(-1, 3)  # channels n_az x 3, lidar frame
        self._ring = np.repeat(np.arange(config.channels, dtype=np.int16), beams.shape[1])
        self._static = Occluder(scene.vertices, scene.faces)
        self._semantic = triangle_semantics(scene)

    def scan(
        self,
        ego_pose: np.ndarray,
        bodies: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
        rng: np.random.Generator,
    ) -> LidarScan:
        """One sweep at ``ego_pose`` ``[x, y, yaw]`` (world, m, rad), taken instantaneously.

        Args:
            bodies: ``(vertices, faces, part_index)`` from :func:`sim.actors.body_mesh` (world), or None.
            rng: draws the range noise and the dropouts (one normal and one uniform per beam).
        """
        cfg = self.config
        pose = lidar_to_world(cfg, ego_pose)
        d = self._dirs @ pose[:3, :3].T  # beams x 3, world
        dynamic = None
        if bodies is not None and len(bodies[1]):
            part = np.asarray(bodies[2])
            dynamic = Occluder(bodies[0], bodies[1])
        dist, prim, is_dyn = nearest_hit(self._static, dynamic, np.broadcast_to(pose[:3, 3], d.shape), d)
        measured = dist + cfg.range_noise_sd * rng.standard_normal(len(d))
        lost = rng.random(len(d)) < cfg.dropout
        keep = np.nonzero((dist <= cfg.max_range) & (measured > 0) & (measured <= cfg.max_range) & ~lost)[0]
        prim, is_dyn = prim[keep], is_dyn[keep]
        points = self._dirs[keep] * measured[keep, None]
        sp = np.where(is_dyn, 0, prim)  # static triangle (0: a placeholder for bodies)
        instance = np.full(len(keep), -1, dtype=np.int64)
        if dynamic is not None:
            instance[is_dyn] = part[prim[is_dyn]] // 10
        return LidarScan(
            points=points.astype(np.float32),
            world=(points @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32),
            ring=self._ring[keep],
            semantic=np.where(is_dyn, np.uint8(Semantic.PEDESTRIAN), self._semantic[sp]).astype(np.uint8),
            object_id=np.where(is_dyn, len(self.scene.objects) + instance, self.scene.face_object[sp]).astype(np.int32),
            instance=instance.astype(np.int16),
            extrinsics=pose.astype(np.float32),
        )
