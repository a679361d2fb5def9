"""Dataset generation: sample scenarios, simulate radar, camera and lidar, write scenario files.

Scenario ``i`` of seed ``s`` draws every random number from generators seeded by ``(s, i, ...)``,
so its file is the same whatever else is generated and however many worker processes share
the work. A re-run resumes: scenarios whose file is complete and made with the same seed and
configuration are kept.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from . import __version__
from .actors import body_mesh, odometry
from .camera import Appearance, Camera, CameraConfig, Lighting
from .dataset import DatasetError, read_scenario, write_manifest, write_scenario
from .lidar import Lidar, LidarConfig
from .radar import KIND_NOISE
from .labels import LABEL_NAMES, SEMANTIC_CLASSES
from .raytrace import Kind
from .scenario import PlannedScenario, SamplerConfig, ScenarioSpec, sample_scenario
from .scene import SceneSpec, layout_name
from .schema import Schema, from_dict, load_toml, spec, to_dict
from .simulator import SimulationConfig, Simulator

__all__ = ["GenerationConfig", "load_generation_config", "config_hash", "simulate_scenario", "generate", "Summary"]

#: Depth is stored as millimetres in uint16 (0: no hit); farther hits saturate.
DEPTH_SCALE = 1000.0


@dataclass(frozen=True)
class GenerationConfig(Schema):
    """Everything that decides the content of a dataset besides the scenes and the seed.

    ``lidar_every``: store a lidar scan every that many frames (0: no lidar).
    """

    simulation: SimulationConfig = spec(factory=SimulationConfig)
    sampler: SamplerConfig = spec(factory=SamplerConfig)
    camera: CameraConfig = spec(factory=CameraConfig)
    lidar: LidarConfig = spec(factory=LidarConfig)
    camera_enabled: bool = True
    lidar_every: int = spec(0, min=0, max=100000)


def load_generation_config(path: str | Path | None) -> GenerationConfig:
    """Defaults, or a TOML file with any of the sections ``[simulation]``, ``[sampler]``, ..."""
    if path is None:
        return GenerationConfig()
    return from_dict(GenerationConfig, load_toml(path), source=str(path))


def config_hash(config: GenerationConfig, scenes: dict[str, SceneSpec]) -> str:
    """Hash of the configuration and the scenes: files made with another are regenerated."""
    blob = json.dumps({"config": to_dict(config), "scenes": {k: to_dict(v) for k, v in sorted(scenes.items())}}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def simulate_scenario(
    plan: PlannedScenario, scenes: dict[str, SceneSpec], config: GenerationConfig, seed: int
) -> tuple[dict, dict[str, np.ndarray]]:
    """Sample and simulate one scenario; returns the file's ``(meta, arrays)``."""
    scenario = sample_scenario(scenes, plan.ego, config.sampler, np.random.default_rng([seed, plan.index, 0]), plan.layout)
    sim = Simulator(scenario, config.simulation, seed=seed * 100_003 + plan.index)
    times = sim.frame_times()
    odo = odometry(sim.ego, times, config.simulation.odometry, np.random.default_rng([seed, plan.index, 2]))
    look_rng = np.random.default_rng([seed, plan.index, 3])
    lighting = Lighting.sample(look_rng)
    appearance = Appearance.sample(len(scenario.pedestrians), look_rng)
    camera = Camera(sim.scene, config.camera) if config.camera_enabled else None
    lidar = Lidar(sim.scene, config.lidar) if config.lidar_every else None

    frames, cams, scans = [], [], []
    for k, t in enumerate(times):
        frame = sim.frame(t, np.random.default_rng([seed, plan.index, 1, k]))
        frames.append(frame)
        mesh = body_mesh(list(frame.bodies)) if (camera or lidar) else None
        if camera is not None:
            cams.append(camera.render(frame.ego_pose, mesh, lighting, appearance))
        if lidar is not None and k % config.lidar_every == 0:
            scans.append((k, lidar.scan(frame.ego_pose, mesh, np.random.default_rng([seed, plan.index, 4, k]))))

    det = [f.detections for f in frames]
    counts = np.array([len(d) for d in det])

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(d, name) for d in det])

    n_ped = len(scenario.pedestrians)
    refl = sim.scene.reflectors
    arrays: dict[str, np.ndarray] = {
        "time": times,
        "ego_pose": np.array([f.ego_pose for f in frames]).reshape(-1, 3),
        "odometry": odo,
        "radar_pose": np.array([f.radar_pose for f in frames]).reshape(-1, 4),
        "radar_velocity": np.array([f.radar_velocity for f in frames]).reshape(-1, 3),
        "radar_offsets": np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        "radar_points": cat("points"),
        "radar_label": cat("label"),
        "radar_order": cat("order"),
        "radar_kind": cat("kind"),
        "radar_chain_object": cat("chain_object"),
        "radar_chain_reflector": cat("chain_reflector"),
        "radar_chain_point": cat("chain_point"),
        "radar_scatterer": cat("scatterer_position"),
        "radar_instance": cat("instance"),
        "radar_n_merged": cat("n_merged"),
        "ped_position": np.array([f.pedestrians.position for f in frames], dtype=np.float32).reshape(-1, n_ped, 2),
        "ped_velocity": np.array([f.pedestrians.velocity for f in frames], dtype=np.float32).reshape(-1, n_ped, 2),
        "ped_heading": np.array([f.pedestrians.heading for f in frames], dtype=np.float32).reshape(-1, n_ped),
        "ped_nlos": np.array([f.pedestrians.nlos for f in frames], dtype=bool).reshape(-1, n_ped),
        "reflectors": refl.segments,
        "reflector_normal": refl.normal,
        "reflector_object": refl.object_id.astype(np.int32),
    }
    if camera is not None:
        arrays["camera_rgb"] = np.stack([c.rgb for c in cams])
        arrays["camera_semantic"] = np.stack([c.semantic for c in cams])
        arrays["camera_depth"] = np.stack(
            [np.clip(np.rint(c.depth * DEPTH_SCALE), 0, np.iinfo(np.uint16).max).astype(np.uint16) for c in cams]
        )
        arrays["camera_intrinsics"] = cams[0].intrinsics
        arrays["camera_extrinsics"] = np.stack([c.extrinsics for c in cams])
    if lidar is not None:
        arrays["lidar_frame"] = np.array([k for k, _ in scans], dtype=np.int64)
        arrays["lidar_offsets"] = np.concatenate([[0], np.cumsum([len(s) for _, s in scans])]).astype(np.int64)
        arrays["lidar_points"] = np.concatenate([s.points for _, s in scans])
        arrays["lidar_semantic"] = np.concatenate([s.semantic for _, s in scans])
        arrays["lidar_extrinsics"] = np.stack([s.extrinsics for _, s in scans])

    radar = config.simulation.radar
    meta = {
        "index": plan.index,
        "split": plan.split,
        "ego": plan.ego,
        "layout": layout_name(scenario.scene),
        "seed": seed,
        "config_hash": config_hash(config, scenes),
        "project_version": __version__,
        "frames": len(times),
        "points": int(counts.sum()),
        "frame_rate_hz": radar.frame_rate_hz,
        "radar": {"max_range": radar.max_range, "fov_deg": radar.fov_deg, "range_resolution": radar.range_resolution,
                  "doppler_resolution": radar.doppler_resolution, "max_doppler": radar.max_doppler,
                  "mount": list(scenario.ego.radar_mount)},
        "radar_points_columns": ["x", "y", "doppler", "rcs_dbsm", "snr_db"],
        "labels": list(LABEL_NAMES),
        "kinds": {**{k.name.lower(): int(k) for k in Kind}, "noise": KIND_NOISE},
        "objects": [{"name": o.name, "kind": o.kind} for o in sim.scene.objects]
        + [{"name": f"pedestrian_{i}", "kind": "pedestrian"} for i in range(n_ped)],
        "pedestrian_kinds": list(scenario.kinds),
        "camera": ({"model": config.camera.model, "width": config.camera.width, "height": config.camera.height,
                    "hfov_deg": config.camera.hfov_deg, "mount": list(config.camera.mount),
                    "depth_scale": DEPTH_SCALE, "semantic_classes": list(SEMANTIC_CLASSES)}
                   if camera is not None else None),
        "lidar": to_dict(config.lidar) if lidar is not None else None,
        "scenario": to_dict(scenario),
    }
    return meta, arrays


def _scenario_name(index: int) -> str:
    return f"scenario_{index:05d}.npz"


def _entry(meta: dict, name: str) -> dict:
    return {k: meta[k] for k in ("index", "split", "ego", "layout", "frames", "points")} | {"file": name}


def _is_complete(path: Path, seed: int, digest: str) -> dict | None:
    """The meta of an existing, readable file made with this seed and configuration, else None."""
    if not path.exists():
        return None
    try:
        with read_scenario(path) as f:
            meta = f.meta
    except DatasetError:
        return None
    return meta if meta.get("seed") == seed and meta.get("config_hash") == digest else None


@dataclass(frozen=True)
class _Job:
    plan: PlannedScenario
    scenes: dict[str, SceneSpec]
    config: GenerationConfig
    seed: int
    out: Path


def _run_job(job: _Job) -> dict:
    meta, arrays = simulate_scenario(job.plan, job.scenes, job.config, job.seed)
    name = _scenario_name(job.plan.index)
    write_scenario(job.out / name, meta, arrays)
    return _entry(meta, name)


@dataclass(frozen=True)
class Summary:
    """What a generation run did (timings are not part of any file)."""

    scenarios: int
    generated: int
    skipped: int
    frames: int
    points: int
    generated_frames: int
    seconds: float

    @property
    def frames_per_s(self) -> float:
        """Frames generated (not skipped) per second of wall time."""
        return self.generated_frames / self.seconds if self.seconds > 0 else float("nan")


def generate(
    out: str | Path,
    scenes: dict[str, SceneSpec],
    plan: list[PlannedScenario],
    config: GenerationConfig,
    seed: int,
    workers: int = 1,
    progress: Callable | None = None,
    header: dict | None = None,
) -> Summary:
    """Generate (or complete) a dataset directory.

    Args:
        scenes: layouts by name (``"B1"``, ``"B2"``). plan: which scenarios to make.
        progress: wraps the iterator of finished scenarios (e.g. ``tqdm``), given ``total=``.
        header: extra manifest fields (no timings or worker counts, to keep it reproducible).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    digest = config_hash(config, scenes)
    t0 = time.perf_counter()
    entries, todo, done = [], [], []
    for p in plan:
        meta = _is_complete(out / _scenario_name(p.index), seed, digest)
        if meta is not None:
            entries.append(_entry(meta, _scenario_name(p.index)))
        else:
            todo.append(_Job(p, scenes, config, seed, out))
    skipped = len(entries)
    wrap = progress or (lambda it, total: it)
    if workers > 1 and len(todo) > 1:
        with multiprocessing.get_context("fork").Pool(min(workers, len(todo))) as pool:
            for entry in wrap(pool.imap_unordered(_run_job, todo), total=len(todo)):
                done.append(entry)
    else:
        for entry in wrap(map(_run_job, todo), total=len(todo)):
            done.append(entry)
    entries += done
    write_manifest(
        out,
        {"seed": seed, "config_hash": digest, "project_version": __version__, "config": to_dict(config),
         "scenes": {k: to_dict(v) for k, v in sorted(scenes.items())}, **(header or {})},
        entries,
    )
    return Summary(
        scenarios=len(plan),
        generated=len(todo),
        skipped=skipped,
        frames=sum(e["frames"] for e in entries),
        points=sum(e["points"] for e in entries),
        generated_frames=sum(e["frames"] for e in done),
        seconds=time.perf_counter() - t0,
    )
