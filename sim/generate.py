"""Dataset generation: sample scenarios, simulate radar, camera and lidar, write scenario files.

Scenario ``i`` of seed ``s`` draws every random number from generators seeded by ``(s, i, ...)``,
so its file is the same whatever else is generated and however many worker processes (or Ray
tasks, on one machine or a cluster; :mod:`sim.executors`) share the work. A dataset directory is
owned by its manifest (seed, configuration hash, plan; :mod:`sim.ownership`): a re-run resumes, a
longer plan grows the dataset, anything else is refused unless forced.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from . import __version__
from .actors import body_mesh, odometry
from .camera import Appearance, Camera, CameraConfig, Lighting
from .dataset import DatasetError, read_manifest, write_scenario
from .executors import ClusterError, RayCluster, check_ray, run_jobs
from .lidar import Lidar, LidarConfig
from .detection import KIND_NOISE
from .labels import LABEL_NAMES, SEMANTIC_CLASSES
from .paths import Kind
from .conflict import DEFAULT_SPEED_KMH, ConflictConfig
from .conflict_sampler import sample_conflict
from .families import FamilySpec, sample_member, scene_hash
from . import ownership
from .ownership import GenerationInterrupted
from .plan import PlannedScenario
from .progress import Progress, silent
from .sampler import SamplerConfig, sample_scenario
from .scenario import ScenarioError, ScenarioSpec
from .scene import SceneSpec
from .radar import RadarConfig
from .schema import ConfigError, Schema, load_over, spec, to_dict
from .simulator import SimulationConfig, Simulator
from .window import nlos_observed, observation_times, window_check

__all__ = ["GenerationConfig", "load_generation_config", "with_radar", "with_conflict", "estimate_bytes", "config_hash", "sample_planned", "simulate_scenario", "generate",
           "check_dataset", "GenerationInterrupted", "Summary", "RayCluster", "ClusterError"]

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
    return load_over(GenerationConfig, GenerationConfig(), path)


def config_hash(config: GenerationConfig, scenes: dict[str, SceneSpec | FamilySpec]) -> str:
    """Hash of the configuration and the scenes: files made with another are regenerated."""
    blob = json.dumps({"config": to_dict(config), "scenes": {k: to_dict(v) for k, v in sorted(scenes.items())}}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def with_radar(config, radar: RadarConfig | None):
    """A configuration with a ``simulation`` table (generation, environment) with the simulated
    radar replaced (None: as it is)."""
    if radar is None:
        return config
    return dataclasses.replace(config, simulation=dataclasses.replace(config.simulation, radar=radar))


def with_conflict(generation: GenerationConfig, kind: str | None, speed_kmh: float | None) -> GenerationConfig:
    """The generation configuration drawing ``kind`` conflict scenarios at ``speed_kmh`` (None:
    the configuration's own, else the kind's default: 15 km/h for cpta, 30 for the others)."""
    if kind is None and speed_kmh is None:
        return generation
    base = generation.sampler.conflict
    if base is None and kind is None:
        raise ConfigError("--ego-speed sets a conflict kind's speed: give --conflict KIND (or a [sampler.conflict] table)")
    if base is None and speed_kmh is None:
        speed_kmh = DEFAULT_SPEED_KMH.get(kind)
    changes = {k: v for k, v in (("kind", kind), ("ego_speed_kmh", speed_kmh)) if v is not None}
    conflict = dataclasses.replace(base, **changes) if base is not None else ConflictConfig(**changes)
    return dataclasses.replace(generation, sampler=dataclasses.replace(generation.sampler, conflict=conflict))


#: How many members of its families a scenario draws, one after the other, before giving up (a
#: conflict kind rules out whole members at once: no through road, no room for its parked cars).
MEMBER_TRIES = 5
CONFLICT_MEMBER_TRIES = 20


def sample_planned(plan: PlannedScenario, scenes: dict[str, SceneSpec | FamilySpec], config: GenerationConfig,
                   seed: int) -> tuple[ScenarioSpec, dict]:
    """The scenario of one plan entry and what its scene is: ``{"source"`` (the key of
    ``scenes`` it came from), ``"name"``, ``"family"``, ``"parameters"``, ``"hash"}``.

    A family stands for one of its members, drawn for this scenario; when no valid scenario
    fits the member (a parked car blocking the only exit, say), another member is drawn.
    """
    rng = np.random.default_rng([seed, plan.index, 0])
    error = None
    conflict = config.sampler.conflict
    reasons: dict[str, int] = {}
    unfit = 0

    def rejected(why: str) -> None:
        key = why.split(" at t = ")[0]
        reasons[key] = reasons.get(key, 0) + 1

    tries = (CONFLICT_MEMBER_TRIES if conflict is not None else MEMBER_TRIES) if any(isinstance(s, FamilySpec) for s in scenes.values()) else 1
    for attempt in range(tries):
        member_rng = np.random.default_rng([seed, plan.index, 5, attempt])
        drawn = {name: sample_member(s, member_rng) if isinstance(s, FamilySpec) else (s, None) for name, s in scenes.items()}
        members = {k: v[0] for k, v in drawn.items()}
        try:
            if conflict is None:
                scenario = sample_scenario(members, plan.ego, config.sampler, rng, plan.layout, rejected=rejected)
            else:
                # a static plan entry stands the ego (0 km/h); a dynamic one drives at the set speed
                speed = 0.0 if plan.ego == "static" else conflict.ego_speed_kmh
                pool = {plan.layout: members[plan.layout]} if plan.layout is not None else members
                check = window_check(config.simulation, seed, plan.index) if conflict.nlos_lead_s is not None else None
                scenario = sample_conflict(pool, speed, config.sampler, rng, rejected=rejected, window=check)
        except ScenarioError as exc:
            error, unfit = exc, unfit + ("every scene was ruled out" in str(exc))
            continue
        source = next(k for k, (spec_, _) in drawn.items() if spec_.name == scenario.scene.name)
        family = scenes[source].family if isinstance(scenes[source], FamilySpec) else \
            ("testbed" if scenario.scene.layout is not None else "scene")
        return scenario, {"source": source, "name": scenario.scene.name, "family": family,
                          "parameters": drawn[source][1] or {}, "hash": scene_hash(scenario.scene),
                          "rejected": dict(sorted(reasons.items()))}
    if tries == 1:
        raise error
    kind = f" ({unfit} could not hold a {conflict.kind} scenario at all)" if conflict is not None else ""
    raise ScenarioError(f"none of {tries} scene draws held a valid scenario{kind}; the last draw: {error}")


@dataclass(frozen=True)
class _Recording:
    """A simulated scenario before it is written: its frames, camera images and lidar scans
    (``(frame index, scan)`` pairs)."""

    simulator: Simulator
    times: np.ndarray
    odometry: np.ndarray
    frames: list
    images: list
    scans: list


def _record(scenario: ScenarioSpec, config: GenerationConfig, seed: int, index: int) -> _Recording:
    """Run the simulator, the camera and the lidar over the scenario's frames."""
    sim = Simulator(scenario, config.simulation, seed=seed * 100_003 + index)
    times = sim.frame_times()
    odo = odometry(sim.ego, times, config.simulation.odometry, np.random.default_rng([seed, index, 2]))
    look_rng = np.random.default_rng([seed, index, 3])
    lighting = Lighting.sample(look_rng)
    appearance = Appearance.sample(len(scenario.pedestrians), look_rng)
    camera = Camera(sim.scene, config.camera) if config.camera_enabled else None
    lidar = Lidar(sim.scene, config.lidar) if config.lidar_every else None
    frames, images, scans = [], [], []
    for k, t in enumerate(times):
        frame = sim.frame(t, np.random.default_rng([seed, index, 1, k]))
        frames.append(frame)
        mesh = body_mesh(list(frame.bodies)) if (camera or lidar) else None
        if camera is not None:
            images.append(camera.render(frame.ego_pose, mesh, lighting, appearance))
        if lidar is not None and k % config.lidar_every == 0:
            scans.append((k, lidar.scan(frame.ego_pose, mesh, np.random.default_rng([seed, index, 4, k]))))
    return _Recording(sim, times, odo, frames, images, scans)


def _radar_arrays(rec: _Recording) -> dict[str, np.ndarray]:
    """The ego, radar, pedestrian and reflector arrays of the file format (``sim.dataset``)."""
    frames, times = rec.frames, rec.times
    det = [f.detections for f in frames]

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(d, name) for d in det])

    def per_pedestrian(name: str, dtype, *tail: int) -> np.ndarray:
        return np.array([getattr(f.pedestrians, name) for f in frames], dtype=dtype).reshape(-1, n_ped, *tail)

    scenario = rec.simulator.scenario
    n_ped = len(scenario.pedestrians)
    refl = rec.simulator.scene.reflectors
    offsets = np.concatenate([[0], np.cumsum([len(d) for d in det])]).astype(np.int64)
    instance, order = cat("instance"), cat("order")
    los = per_pedestrian("los", bool)
    observed = nlos_observed(offsets, instance, order, n_ped)
    t_first, t_emerge = observation_times(times, los, observed)
    t_conflict = np.full(n_ped, np.nan)
    if scenario.conflict is not None:
        t_conflict[scenario.conflict.pedestrian] = scenario.conflict.time
    return {
        "time": times,
        "ego_pose": np.array([f.ego_pose for f in frames]).reshape(-1, 3),
        "odometry": rec.odometry,
        "radar_pose": np.array([f.radar_pose for f in frames]).reshape(-1, 4),
        "radar_velocity": np.array([f.radar_velocity for f in frames]).reshape(-1, 3),
        "radar_offsets": offsets,
        "radar_points": cat("points"),
        "radar_label": cat("label"),
        "radar_order": order,
        "radar_kind": cat("kind"),
        "radar_chain_object": cat("chain_object"),
        "radar_chain_reflector": cat("chain_reflector"),
        "radar_chain_point": cat("chain_point"),
        "radar_scatterer": cat("scatterer_position"),
        "radar_instance": instance,
        "radar_n_merged": cat("n_merged"),
        "ped_position": per_pedestrian("position", np.float32, 2),
        "ped_velocity": per_pedestrian("velocity", np.float32, 2),
        "ped_heading": per_pedestrian("heading", np.float32),
        "ped_nlos": per_pedestrian("nlos", bool),
        "ped_los": los,
        "ped_nlos_observed": observed,
        "ped_t_first_nlos": t_first,
        "ped_t_emerge": t_emerge,
        "ped_t_conflict": t_conflict,
        "reflectors": refl.segments,
        "reflector_normal": refl.normal,
        "reflector_object": refl.object_id.astype(np.int32),
    }


def _camera_arrays(images: list) -> dict[str, np.ndarray]:
    if not images:
        return {}
    depth = [np.clip(np.rint(c.depth * DEPTH_SCALE), 0, np.iinfo(np.uint16).max).astype(np.uint16) for c in images]
    return {
        "camera_rgb": np.stack([c.rgb for c in images]),
        "camera_semantic": np.stack([c.semantic for c in images]),
        "camera_depth": np.stack(depth),
        "camera_intrinsics": images[0].intrinsics,
        "camera_extrinsics": np.stack([c.extrinsics for c in images]),
    }


def _lidar_arrays(scans: list) -> dict[str, np.ndarray]:
    if not scans:
        return {}
    return {
        "lidar_frame": np.array([k for k, _ in scans], dtype=np.int64),
        "lidar_offsets": np.concatenate([[0], np.cumsum([len(s) for _, s in scans])]).astype(np.int64),
        "lidar_points": np.concatenate([s.points for _, s in scans]),
        "lidar_semantic": np.concatenate([s.semantic for _, s in scans]),
        "lidar_extrinsics": np.stack([s.extrinsics for _, s in scans]),
    }


def _meta(rec: _Recording, plan: PlannedScenario, scene_info: dict, rejected: dict, config: GenerationConfig,
          digest: str, seed: int) -> dict:
    """The file's meta: what the scenario is and what made it."""
    sim, scenario = rec.simulator, rec.simulator.scenario
    radar = config.simulation.radar
    n_ped = len(scenario.pedestrians)
    camera = config.camera
    return {
        "index": plan.index,
        "split": plan.split,
        "ego": plan.ego,
        "layout": scene_info["source"],
        "family": scene_info["family"],
        "scene": scene_info,
        "sampling": {"rejected": rejected},
        "seed": seed,
        "config_hash": digest,
        "project_version": __version__,
        "frames": len(rec.times),
        "points": int(sum(len(f.detections) for f in rec.frames)),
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
        "camera": ({"model": camera.model, "width": camera.width, "height": camera.height,
                    "hfov_deg": camera.hfov_deg, "mount": list(camera.mount),
                    "depth_scale": DEPTH_SCALE, "semantic_classes": list(SEMANTIC_CLASSES)}
                   if rec.images else None),
        "lidar": to_dict(config.lidar) if rec.scans else None,
        "scenario": to_dict(scenario),
    }


def simulate_scenario(
    plan: PlannedScenario, scenes: dict[str, SceneSpec | FamilySpec], config: GenerationConfig, seed: int
) -> tuple[dict, dict[str, np.ndarray]]:
    """Sample and simulate one scenario; returns the file's ``(meta, arrays)``."""
    scenario, scene_info = sample_planned(plan, scenes, config, seed)
    rejected = scene_info.pop("rejected")
    rec = _record(scenario, config, seed, plan.index)
    arrays = _radar_arrays(rec) | _camera_arrays(rec.images) | _lidar_arrays(rec.scans)
    return _meta(rec, plan, scene_info, rejected, config, config_hash(config, scenes), seed), arrays


def check_dataset(out: str | Path, scenes: dict[str, SceneSpec | FamilySpec], plan: Sequence[PlannedScenario], config: GenerationConfig,
                  seed: int) -> None:
    """Raise :class:`DatasetError` unless ``out`` is a complete dataset of exactly this plan, seed,
    configuration and scenes (nothing is written)."""
    out = Path(out)
    manifest = read_manifest(out)
    identity = ownership.identity(seed, config_hash(config, scenes), plan)
    differs = [f"{k} {manifest.get(k)!r} (needed: {v!r})" for k, v in identity.items() if manifest.get(k) != v]
    if len(manifest["scenarios"]) != len(plan):
        differs.append(f"{len(manifest['scenarios'])} scenarios (needed: {len(plan)})")
    if differs:
        raise DatasetError(f"{out}: not the dataset this run needs: it has " + ", ".join(differs))


@dataclass(frozen=True)
class _Job:
    """Simulate one plan entry and write its file into ``out`` (absolute); its manifest entry."""

    plan: PlannedScenario
    scenes: dict[str, SceneSpec | FamilySpec]
    config: GenerationConfig
    seed: int
    out: Path

    def __call__(self) -> dict:
        meta, arrays = simulate_scenario(self.plan, self.scenes, self.config, self.seed)
        name = ownership.scenario_name(self.plan.index)
        write_scenario(self.out / name, meta, arrays)
        return ownership.entry(meta, name)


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

    def describe(self) -> str:
        """One line: what was generated, kept and how fast."""
        return (f"{self.scenarios} scenarios ({self.generated} generated, {self.skipped} already complete), {self.frames} "
                f"frames, {self.points} points ({self.points / max(self.frames, 1):.0f} per frame), {self.seconds:.1f} s, "
                f"{self.frames_per_s:.1f} frames/s")


#: Stored bytes per camera pixel and frame (RGB, semantic and 16-bit depth, compressed about 4.6x)
#: and per radar point (every per-point array), with a typical point count per frame, fitted to
#: the quick benchmark's files (85 KB per 320x160 frame).
_BYTES_PER_PIXEL = 1.3
_BYTES_PER_POINT = 60
_POINTS_PER_FRAME = 300


def estimate_bytes(config: GenerationConfig, scenarios: int) -> int:
    """Roughly how many bytes ``scenarios`` scenario files of this configuration take (scenes
    with many more radar points or conflict scenarios shorter than the duration differ)."""
    frames = scenarios * math.floor(config.sampler.duration * config.simulation.radar.frame_rate_hz + 1e-9)
    per_frame = _POINTS_PER_FRAME * _BYTES_PER_POINT
    if config.camera_enabled:
        per_frame += config.camera.width * config.camera.height * _BYTES_PER_PIXEL
    if config.lidar_every:
        lidar = config.lidar
        rays = lidar.channels * (lidar.azimuth_max_deg - lidar.azimuth_min_deg) / lidar.azimuth_step_deg
        per_frame += rays * 13 / config.lidar_every  # xyz float32 and a semantic byte, a scan every lidar_every frames
    return int(frames * per_frame)


def _open_directory(out: Path, identity: dict, plan: Sequence[PlannedScenario], force: bool) -> None:
    """Make the locked ``out`` ready for a generation of ``identity``: refused when another
    dataset owns it (cleared first with ``force``), stale temporary files removed."""
    problem = ownership.claim(out, identity, plan)
    if problem and not force:
        raise DatasetError(f"{out}: refusing to write into it: {problem}; use --force to replace its dataset files, "
                           "or write to another --out")
    if problem:
        ownership.clear(out)
    ownership.remove_temporary(out)


def generate(
    out: str | Path,
    scenes: dict[str, SceneSpec | FamilySpec],
    plan: Sequence[PlannedScenario],
    config: GenerationConfig,
    seed: int,
    workers: int = 1,
    progress: Progress = silent,
    header: dict | None = None,
    force: bool = False,
    ray: RayCluster | None = None,
) -> Summary:
    """Generate (or complete, or grow) a dataset directory that this plan owns.

    A directory belongs to its manifest: one holding another seed, configuration, plan or
    unknown files is refused (:class:`DatasetError`) unless ``force``, which first removes its
    dataset files (others are left alone). A plan longer than the directory's adds scenarios;
    complete files of the same plan entries are kept. A lock file keeps other generations out. A
    plan whose files would not fit the free space (:func:`estimate_bytes`) is refused before
    anything is written, unless ``force``. Ctrl-C stops the workers, leaves only complete files and raises :class:`GenerationInterrupted`.
    The files are the same whatever runs the scenarios: this process, worker processes or Ray.

    Args:
        scenes: layouts by name (``"B1"``, ``"B2"``). plan: which scenarios to make.
        workers: worker processes; with ``ray``, the CPUs of a local instance started for the run.
        progress: wraps the iterator over the plan's scenarios (:class:`sim.progress.Progress`, e.g. ``tqdm``).
        header: extra manifest fields (no timings or worker counts, to keep it reproducible).
        ray: run the scenarios as Ray tasks (:class:`RayCluster`); :class:`ClusterError` when Ray
            is not installed or cannot be reached.
    """
    if ray is not None:  # what can fail in seconds fails before the directory is touched
        check_ray(ray)
    out = Path(out)
    ownership.make_directory(out, lambda present: estimate_bytes(config, max(0, len(plan) - present)), force)
    digest = config_hash(config, scenes)
    identity = ownership.identity(seed, digest, plan)
    t0 = time.perf_counter()
    with ownership.dataset_lock(out):
        _open_directory(out, identity, plan, force)
        manifest = ownership.Manifest(out, {**identity, "total": len(plan), "project_version": __version__,
                                            "config": to_dict(config),
                                            "scenes": {k: to_dict(v) for k, v in sorted(scenes.items())}, **(header or {})})
        done = []

        def todo() -> Iterator[_Job]:
            for p in plan:
                name = ownership.scenario_name(p.index)
                meta = ownership.is_complete(out / name, seed, digest, p)
                if meta is not None:
                    manifest.entries[p.index] = ownership.entry(meta, name)
                else:
                    # absolute: a Ray worker's working directory need not be this one
                    yield _Job(p, scenes, config, seed, out.absolute())

        try:
            # Ray started (or reached) before the manifest claims a new directory
            with run_jobs(max(1, min(workers, len(plan))), ray) as run:  # no idle workers for a small plan
                manifest.write(complete=False)
                for entry in progress(run(todo()), total=len(plan), desc="generate"):
                    done.append(entry)
                    manifest.add(entry)
        except KeyboardInterrupt:
            manifest.write(complete=False)
            raise GenerationInterrupted(out, len(manifest.entries), len(plan)) from None
        manifest.write(complete=True)
    entries = manifest.entries.values()
    return Summary(scenarios=len(plan), generated=len(done), skipped=len(entries) - len(done),
                   frames=sum(e["frames"] for e in entries), points=sum(e["points"] for e in entries),
                   generated_frames=sum(e["frames"] for e in done), seconds=time.perf_counter() - t0)
