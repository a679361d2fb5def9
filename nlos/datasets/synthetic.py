"""Reader of the simulator's dataset format (``docs/dataset.md``) into :class:`Recording` s."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.dataset import DatasetError, read_manifest, read_scenario
from sim.poses import Mount

from .base import Recording

__all__ = ["read_synthetic"]


def _pose_matrix(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:3, 3] = [x, y, z]
    return m


def _lidar_in_radar_frame(f, n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Lidar scans moved into the radar frame of their radar frame; frames without a scan are empty."""
    frames, offsets, points = f["lidar_frame"], f["lidar_offsets"], f["lidar_points"].astype(np.float64)
    extrinsics, radar_pose = f["lidar_extrinsics"].astype(np.float64), f["radar_pose"]
    counts = np.zeros(n_frames, dtype=np.int64)
    counts[frames] = np.diff(offsets)
    moved = np.empty_like(points)
    for j, k in enumerate(frames):
        rp = radar_pose[k]
        lidar_to_radar = np.linalg.inv(_pose_matrix(rp[0], rp[1], rp[2], rp[3])) @ extrinsics[j]
        rows = slice(offsets[j], offsets[j + 1])
        moved[rows] = points[rows] @ lidar_to_radar[:3, :3].T + lidar_to_radar[:3, 3]
    # scans are stored in frame order, so the moved rows are already in the ragged layout
    return np.concatenate([[0], np.cumsum(counts)]), moved


def _window(meta: dict, f) -> dict:
    """What ``nlos stats`` reports of the NLOS window: each pedestrian's role, window times and
    NLOS-observed hidden frames, the ego's set (or highest) speed and when the run ends (s)."""
    scenario = meta["scenario"]
    conflict = scenario.get("conflict")
    speed = conflict["ego_speed_kmh"] if conflict else max(v for _, v in scenario["ego"]["speed_knots"]) * 3.6
    hidden_seen = f["ped_nlos_observed"] & ~f["ped_los"]
    return {"kinds": list(meta["pedestrian_kinds"]), "t_first_nlos": f["ped_t_first_nlos"], "t_emerge": f["ped_t_emerge"],
            "t_end": float(f["time"][-1] + 1.0 / meta["frame_rate_hz"]) if len(f["time"]) else 0.0,
            "nlos_frames": hidden_seen.sum(axis=0), "speed_kmh": float(round(speed, 1)), "conflict": conflict}


#: The meta fields the reader uses, with their types (``radar.mount``: four numbers).
_META = (("ego", str), ("split", str), ("layout", str), ("frame_rate_hz", (int, float)), ("radar", dict),
         ("pedestrian_kinds", list), ("scenario", dict))
_RADAR_META = (("max_range", (int, float)), ("fov_deg", (int, float)), ("mount", list))


def _check_meta(file: Path, meta: dict) -> None:
    """Refuse a scenario file whose meta lacks a field the reader needs, or holds one of another type."""
    for table, fields, prefix in ((meta, _META, ""), (meta.get("radar"), _RADAR_META, "radar.")):
        for key, kind in fields:
            value = table.get(key) if isinstance(table, dict) else None
            if not isinstance(value, kind) or isinstance(value, bool):
                raise DatasetError(f"{file}: field 'meta.{prefix}{key}': expected {_kind_name(kind)}, got {value!r}")
    mount = meta["radar"]["mount"]
    if len(mount) != 4 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in mount):
        raise DatasetError(f"{file}: field 'meta.radar.mount': expected [x, y, z, yaw_deg], got {mount!r}")


def _kind_name(kind) -> str:
    names = {str: "a string", dict: "an object", list: "a list", (int, float): "a number"}
    return names[kind]


def _same_dataset(file: Path, meta: dict, manifest: dict, entry: dict) -> None:
    """Refuse a scenario file that is not the one its manifest lists: another seed or
    configuration (a file of another dataset swapped in), another index, split or size."""
    expected = {**{k: manifest[k] for k in ("seed", "config_hash") if k in manifest},
                **{k: entry[k] for k in ("index", "split", "frames", "points")}}
    for key, value in expected.items():
        if meta.get(key) != value:
            raise DatasetError(f"{file}: field '{key}' is {meta.get(key)!r} in the file and {value!r} in the manifest: "
                               "not the scenario this dataset lists (a file of another dataset?)")


def read_synthetic(path: str | Path, splits: tuple[str, ...] | None = None,
                   files: set[str] | None = None) -> list[Recording]:
    """Every scenario of a dataset directory (in manifest order), optionally only some splits or
    only the scenario files named in ``files`` (none named: none read; a name the manifest lacks:
    :class:`~sim.dataset.DatasetError`)."""
    path = Path(path)
    manifest = read_manifest(path)
    missing = sorted(set(files or ()) - {e["file"] for e in manifest["scenarios"]})
    if missing:
        raise DatasetError(f"{path}: no scenario {missing[0]!r} in the manifest")
    out = []
    for entry in manifest["scenarios"]:
        if (splits is not None and entry["split"] not in splits) or (files is not None and entry["file"] not in files):
            continue
        with read_scenario(path / entry["file"]) as f:
            meta = f.meta
            _check_meta(path / entry["file"], meta)
            _same_dataset(path / entry["file"], meta, manifest, entry)
            mount = meta["radar"]["mount"]
            pts = f["radar_points"]
            camera = meta.get("camera")
            seq = Recording(
                name=entry["file"],
                ego=meta["ego"],
                split=meta["split"],
                layout=meta["layout"],
                family=meta.get("family"),
                time=f["time"],
                offsets=f["radar_offsets"],
                points=np.ascontiguousarray(pts[:, :4]),
                labels=f["radar_label"].astype(np.int64),
                odometry=f["odometry"],
                pose=f["ego_pose"],
                radar_mount=Mount.from_config(mount),
                ped_position=f["ped_position"],
                ped_nlos=f["ped_nlos"],
                reflectors=f["reflectors"],
                reflector_normal=f["reflector_normal"],
                radar_pose=f["radar_pose"],
                radar_instance=f["radar_instance"],
                extra={"radar": meta["radar"], "radar_scatterer": f["radar_scatterer"], "ped_velocity": f["ped_velocity"]},
            )
            if "ped_t_emerge" in f:  # version 2: the NLOS window's truth
                seq.extra["window"] = _window(meta, f)
            if camera:
                seq.images = f["camera_rgb"]
                seq.semantic = f["camera_semantic"]
                seq.camera = camera
                # the camera is rigidly mounted: any frame's extrinsics relative to the radar do
                rp = f["radar_pose"][0]
                world_radar = _pose_matrix(rp[0], rp[1], rp[2], rp[3])
                seq.cam_to_radar = np.linalg.inv(world_radar) @ f["camera_extrinsics"][0].astype(np.float64)
            if "lidar_frame" in f:
                seq.lidar_offsets, seq.lidar_points = _lidar_in_radar_frame(f, len(seq.time))
        out.append(seq)
    if not out and files is None:
        raise DatasetError(f"{path}: no scenarios{' in splits ' + ', '.join(splits) if splits else ''}")
    return out
