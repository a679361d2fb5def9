"""The paper's LiDAR-based labelling of radar points (supp. 1.3), for real recordings.

1. Walls from lidar: the points at about the radar's height are clustered (DBSCAN) and a line is
   fitted to each cluster (RANSAC, repeated for corners) into reflector segments.
2. Pedestrian classes by virtual ray tracing between the radar, the annotated pedestrian positions
   and the reflectors: every outbound / return specular path pair through a pedestrian gives an
   apparent position (half the path length along the arrival direction); radar points near one
   get its order (1, 2 or 3).
3. Static points (Doppler explained by the ego motion): within 0.50 m of the nearest reflector
   that is also the first one the ray from the radar crosses -> 1st-bounce surface; otherwise, if
   the ray crosses a reflector, the point mirrored across the first one within 0.50 m of another
   reflector -> 3rd-bounce surface. Everything else is none.

The LOS/NLOS rule: a pedestrian is NLOS when the ray from the radar to it crosses a reflector.
Radar frame throughout (x forward, y left, m); the radar is the origin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.geometry import crosses_any, first_crossing, mirror, to_local
from sim.poses import Mount, pose_velocity, sensor_poses
from sim.raytrace import Tracer
from sim.scene import SceneSpec, WallSpec
from sim.meshing import build_scene
from sim.schema import Schema, spec

from .datasets.base import Recording
from .walls import WallFit, facing_normals, fit_walls

__all__ = ["AutolabelConfig", "extract_walls", "segment_distance", "label_frame", "label_sequence", "is_nlos"]


@dataclass(frozen=True)
class AutolabelConfig(Schema):
    """Thresholds of the rules (m, m/s) and of the wall extraction."""

    surface_distance: float = spec(0.5, gt=0.0)
    lidar_height: tuple[float, float] = (-0.3, 1.5)
    voxel: float = spec(0.05, gt=0.0)
    # 5 cm cells of a lidar wall: a tight line, gaps of a cell spacing or two at range
    walls: WallFit = spec(factory=lambda: WallFit(eps=0.5, ransac_threshold=0.1, ransac_trials=100, min_points=8,
                                                  split_gap=0.5))
    ghost_gate: float = spec(0.7, gt=0.0)
    static_doppler: float = spec(0.4, gt=0.0)
    max_reflections: int = spec(2, min=0, max=2)


def extract_walls(lidar: np.ndarray, cfg: AutolabelConfig = AutolabelConfig()) -> np.ndarray:
    """Reflector segments (r, 4) from lidar points (m, 3, radar frame): DBSCAN clusters, RANSAC lines.

    Points between ``lidar_height`` (m above the radar: walls, not the ground) are thinned to one
    per ``voxel`` cell of the ground plane, since a wall's channels stack on the same line and
    would only slow the clustering; ``walls.min_points`` counts cells. Each cluster gives up to
    ``walls.max_lines`` lines (a corner gives two); a line's segment spans the extent of its inliers.
    """
    z = lidar[:, 2]
    xy = lidar[(z >= cfg.lidar_height[0]) & (z <= cfg.lidar_height[1]), :2]
    cells = np.unique(np.floor(xy / cfg.voxel).astype(np.int64), axis=0)
    return fit_walls((cells + 0.5) * cfg.voxel, cfg.walls)


def segment_distance(points: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Distances (n, r) from points (n, 2) to segments (r, 4)."""
    a, b = walls[None, :, :2], walls[None, :, 2:]
    d = b - a
    t = np.clip(np.sum((points[:, None] - a) * d, -1) / np.maximum(np.sum(d * d, -1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(points[:, None] - (a + t[..., None] * d), axis=-1)


def is_nlos(pedestrians: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """The paper's rule for pedestrians (p, 2): NLOS when the ray from the radar crosses a wall."""
    return crosses_any(np.zeros_like(pedestrians), pedestrians, walls[:, :2], walls[:, 2:])


def _ghost_positions(pedestrians: np.ndarray, walls: np.ndarray, max_reflections: int) -> tuple[np.ndarray, np.ndarray]:
    """Apparent positions (g, 2) and orders (g,) of every return through each pedestrian.

    The walls become thin two-sided boxes and the simulator's image-source tracer finds the
    one-way specular paths radar -> pedestrian; each ordered pair of paths is one return.
    """
    if len(pedestrians) == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    specs = tuple(WallSpec(name=f"w{i}", start=(w[0], w[1]), end=(w[2], w[3]), thickness=0.02, height=5.0, base=-2.0)
                  for i, w in enumerate(walls) if np.hypot(w[2] - w[0], w[3] - w[1]) > 1e-3)
    if not specs:
        return pedestrians.copy(), np.ones(len(pedestrians), dtype=np.int64)
    tracer = Tracer(build_scene(SceneSpec(name="lidar_walls", walls=specs, ground_margin=0.0)))
    targets = np.column_stack([pedestrians, np.zeros(len(pedestrians))])
    paths = tracer.specular_paths(np.zeros(3), targets, max_reflections)
    # every ordered pair (outbound a, return b) of paths through the same pedestrian is one return
    a, b = np.nonzero((paths.target[:, None] == paths.target[None, :]))
    order = paths.n_reflections[a] + paths.n_reflections[b] + 1
    keep = order <= 3
    a, b, order = a[keep], b[keep], order[keep]
    arrival = paths.depart[b, :2] / np.linalg.norm(paths.depart[b, :2], axis=1, keepdims=True)
    return arrival * ((paths.length[a] + paths.length[b]) / 2)[:, None], order.astype(np.int64)


def label_frame(
    xy: np.ndarray,
    doppler: np.ndarray,
    radar_velocity: np.ndarray,
    walls: np.ndarray,
    pedestrians: np.ndarray,
    cfg: AutolabelConfig = AutolabelConfig(),
) -> np.ndarray:
    """Class ids (n,) of one frame's radar points by the paper's rules.

    Args:
        xy: (n, 2) points. doppler: (n,) m/s (approaching positive). radar_velocity: (2,) m/s in the
            radar frame. walls: (r, 4) reflector segments. pedestrians: (p, 2) annotated positions.
    """
    n = len(xy)
    labels = np.zeros(n, dtype=np.int64)
    if n == 0:
        return labels
    # pedestrian classes: the nearest apparent position of a return within the gate
    ghost, order = _ghost_positions(np.asarray(pedestrians, dtype=np.float64).reshape(-1, 2), walls, cfg.max_reflections)
    if len(ghost):
        d = np.linalg.norm(xy[:, None] - ghost[None], axis=2)
        nearest = np.argmin(d, axis=1)
        hit = d[np.arange(n), nearest] <= cfg.ghost_gate
        labels[hit] = order[nearest[hit]]
    if len(walls) == 0:
        return labels
    # static points: Doppler explained by the ego motion alone
    u = xy / np.maximum(np.linalg.norm(xy, axis=1, keepdims=True), 1e-9)
    static = (labels == 0) & (np.abs(doppler - u @ radar_velocity) <= cfg.static_doppler)
    dist = segment_distance(xy, walls)
    nearest_wall = np.argmin(dist, axis=1)
    first, _ = first_crossing(xy, walls[:, :2], walls[:, 2:])
    # a point on a wall may just miss crossing it: its nearest wall is then the first one
    near = dist[np.arange(n), nearest_wall] <= cfg.surface_distance
    first_seen = (first == nearest_wall) | (first < 0)
    surface = static & near & first_seen
    labels[surface] = 4
    behind = static & ~surface & (first >= 0)
    idx = np.nonzero(behind)[0]
    if len(idx):
        normals = facing_normals(walls)
        wall = first[idx]
        mirrored = mirror(xy[idx], walls[wall, :2], normals[wall])
        dm = segment_distance(mirrored, walls)
        dm[np.arange(len(idx)), wall] = np.inf  # the mirror's own wall does not count
        labels[idx[dm.min(axis=1) <= cfg.surface_distance]] = 5
    return labels


def label_sequence(seq: Recording, cfg: AutolabelConfig = AutolabelConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Labels (N,) of every radar point of a sequence and a mask (N,) of the labelled ones.

    Frames with a lidar scan get walls from that scan and are labelled; the others keep -1. The
    radar's velocity comes from the ego poses (``seq.pose`` where known, else the odometry);
    pedestrian annotations (world) move into the radar frame with the same poses. Points of
    several radars in one car frame (``extra["sensor"]``, ``extra["sensor_mounts"]``) are labelled
    from their own radar's position and boresight, since every rule casts rays from the radar.
    """
    if seq.lidar_offsets is None or seq.lidar_points is None:
        raise ValueError(f"{seq.name}: the sequence has no lidar scans to label from")
    labels = np.full(len(seq.points), -1, dtype=np.int64)
    ego = seq.pose if seq.pose is not None else seq.odometry
    if ego is None:
        ego = np.zeros((seq.n_frames, 3))
    if "sensor" in seq.extra:
        sensor, mounts = np.asarray(seq.extra["sensor"]), np.asarray(seq.extra["sensor_mounts"], dtype=np.float64)
    else:
        sensor, mounts = np.zeros(len(seq.points), dtype=np.int64), np.zeros((1, 3))
    # each radar's own trajectory, so its velocity includes the lever arm of the car's yaw rate
    radar = sensor_poses(ego, seq.radar_mount)
    tracks = [sensor_poses(radar, Mount(m[0], m[1], yaw=m[2])) for m in mounts]
    for k in np.nonzero(np.diff(seq.lidar_offsets) > 0)[0]:
        sl = seq.frame(k)
        walls = extract_walls(seq.lidar_points[seq.lidar_offsets[k]:seq.lidar_offsets[k + 1]], cfg)
        world = np.zeros((0, 2)) if seq.ped_position is None else seq.ped_position[k].astype(np.float64)
        world = world[np.isfinite(world).all(axis=1)]
        pts = seq.points[sl].astype(np.float64)
        for s in np.unique(sensor[sl]):
            mine = sensor[sl] == s
            at, yaw, track = mounts[s, :2], mounts[s, 2], tracks[s]
            labels[sl.start + np.nonzero(mine)[0]] = label_frame(
                to_local(pts[mine, :2], at, yaw), pts[mine, 2], pose_velocity(track, int(k), seq.time),
                to_local(walls.reshape(-1, 2), at, yaw).reshape(-1, 4), to_local(world, track[k, :2], track[k, 2]), cfg)
    return labels, labels >= 0
