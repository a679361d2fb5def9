"""The frame interface every dataset reader fills in."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim.camera import CameraConfig
from sim.poses import Mount, sensor_poses


__all__ = ["Recording"]


@dataclass
class Recording:
    """One recording, all frames in memory.

    Radar points are ragged: frame k owns rows ``offsets[k]:offsets[k + 1]``. Frames: radar frame
    (x forward, y left, m) for points; world for poses. Optional parts are None where a source has
    none.

    Attributes:
        name: identifier (file name). ego: ``"static"``/``"dynamic"`` or None. split, layout: names.
        family: the junction family of a simulated scene (``testbed`` for B1/B2), or None.
        time: (F,) s. offsets: (F + 1,). points: (N, 4) ``[x, y, doppler, rcs]`` (m, m/s, dBsm).
        labels: (N,) class ids 0-5, -1 unknown.
        odometry: (F, 3) ego ``[x, y, yaw]`` from odometry; pose: (F, 3) true ego pose.
        radar_mount: the radar's :class:`sim.poses.Mount` on the ego (its ``z``: the height of
            the points' frame above the ground, m).
        images: (F, H, W, 3) uint8; semantic: (F, H, W) uint8; camera: ``dict(model, width, height,
            hfov_deg, mount)``; cam_to_radar: (4, 4) camera optical frame -> radar frame.
        ped_position: (F, P, 2) world; ped_nlos: (F, P); reflectors: (R, 4) world segments
            ``[x0, y0, x1, y1]`` and reflector_normal: (R, 2) their unit normals, where known.
        radar_pose: (F, 4) the true radar pose ``[x, y, z, yaw]`` in the world (m, rad), where the
            source knows it; radar_instance: (N,) the pedestrian each point came from (-1: none),
            where the source knows it (a simulation's provenance).
        lidar_offsets: (F + 1,) and lidar_points: (M, 3) lidar points of each frame in the radar
            frame (m), where the source has a lidar.
        extra: anything else a reader keeps (for example the provenance arrays, or
            ``extra["ignored"]``: counts of points a reader left out, by reason). Points of several
            radars in one car frame: ``extra["sensor"]`` (N,) the index of each point's radar into
            ``extra["sensor_mounts"]`` (S, 3) ``[x, y, yaw]`` in the points' frame (m, rad).
    """

    name: str
    ego: str | None
    split: str | None
    layout: str | None
    time: np.ndarray
    offsets: np.ndarray
    points: np.ndarray
    labels: np.ndarray
    odometry: np.ndarray | None
    pose: np.ndarray | None
    radar_mount: Mount
    family: str | None = None
    images: np.ndarray | None = None
    semantic: np.ndarray | None = None
    camera: dict | None = None
    cam_to_radar: np.ndarray | None = None
    ped_position: np.ndarray | None = None
    ped_nlos: np.ndarray | None = None
    reflectors: np.ndarray | None = None
    reflector_normal: np.ndarray | None = None
    radar_pose: np.ndarray | None = None
    radar_instance: np.ndarray | None = None
    lidar_offsets: np.ndarray | None = None
    lidar_points: np.ndarray | None = None
    extra: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return len(self.time)

    def frame(self, k: int) -> slice:
        """Rows of frame ``k`` in the per-point arrays."""
        return slice(int(self.offsets[k]), int(self.offsets[k + 1]))

    def radar_trajectory(self) -> np.ndarray:
        """Radar poses (F, 3) ``[x, y, yaw]`` in the world: exact where the source knows them,
        else from the ego pose or odometry and the mount, else the origin (no ego motion known)."""
        if self.radar_pose is not None:
            return np.asarray(self.radar_pose, dtype=np.float64)[:, [0, 1, 3]]
        ego = self.pose if self.pose is not None else self.odometry
        return sensor_poses(ego, self.radar_mount) if ego is not None else np.zeros((self.n_frames, 3))

    def camera_config(self) -> CameraConfig:
        """The camera as a :class:`sim.camera.CameraConfig` (its intrinsics; the pose is
        ``cam_to_radar``)."""
        if self.camera is None:
            raise ValueError(f"{self.name}: no camera")
        cam = self.camera
        return CameraConfig(model=cam["model"], width=cam["width"], height=cam["height"], hfov_deg=cam["hfov_deg"],
                            mount=tuple(cam["mount"]))

    @property
    def max_range(self) -> float:
        """The radar's range (m) where the source says, else unbounded."""
        return float(self.extra.get("radar", {}).get("max_range", np.inf))

    @property
    def fov_deg(self) -> float:
        """The radar's azimuth half-angle (deg) where the source says, else all around."""
        return float(self.extra.get("radar", {}).get("fov_deg", 180.0))
