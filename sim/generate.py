"""Dataset generation: sample scenarios, simulate radar, camera and lidar, write scenario files.

Scenario ``i`` of seed ``s`` draws every random number from generators seeded by ``(s, i, ...)``,
so its file is the same whatever else is generated and however many worker processes (or Ray
tasks, on one machine or a cluster) share the work. A dataset directory is owned by its manifest
(seed, configuration hash, plan): a re-run resumes, a longer plan grows the dataset, anything else
is refused unless forced.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import multiprocessing
import os
import queue
import re
import signal
import socket
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

from . import __version__
from .actors import body_mesh, odometry
from .camera import Appearance, Camera, CameraConfig, Lighting
from .dataset import MANIFEST, DatasetError, read_manifest, read_scenario, write_manifest, write_scenario
from .lidar import Lidar, LidarConfig
from .radar import KIND_NOISE
from .labels import LABEL_NAMES, SEMANTIC_CLASSES
from .raytrace import Kind
from .conflict_sampler import sample_conflict
from .families import FamilySpec, sample_member, scene_hash
from .plan import GrowingPlan, PlannedScenario
from .sampler import SamplerConfig, sample_scenario
from .scenario import ScenarioError, ScenarioSpec
from .scene import SceneSpec
from .schema import Schema, load_over, spec, to_dict
from .simulator import SimulationConfig, Simulator
from .window import nlos_observed, observation_times, window_check

__all__ = ["GenerationConfig", "load_generation_config", "config_hash", "simulate_scenario", "generate", "check_dataset",
           "dataset_lock", "GenerationInterrupted", "Summary", "LOCK", "RayCluster", "ClusterError"]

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


def simulate_scenario(
    plan: PlannedScenario, scenes: dict[str, SceneSpec | FamilySpec], config: GenerationConfig, seed: int
) -> tuple[dict, dict[str, np.ndarray]]:
    """Sample and simulate one scenario; returns the file's ``(meta, arrays)``."""
    scenario, scene_info = sample_planned(plan, scenes, config, seed)
    rejected = scene_info.pop("rejected")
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
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    instance, order = cat("instance"), cat("order")
    los = np.array([f.pedestrians.los for f in frames], dtype=bool).reshape(-1, n_ped)
    observed = nlos_observed(offsets, instance, order, n_ped)
    t_first, t_emerge = observation_times(times, los, observed)
    t_conflict = np.full(n_ped, np.nan)
    if scenario.conflict is not None:
        t_conflict[scenario.conflict.pedestrian] = scenario.conflict.time
    arrays: dict[str, np.ndarray] = {
        "time": times,
        "ego_pose": np.array([f.ego_pose for f in frames]).reshape(-1, 3),
        "odometry": odo,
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
        "ped_position": np.array([f.pedestrians.position for f in frames], dtype=np.float32).reshape(-1, n_ped, 2),
        "ped_velocity": np.array([f.pedestrians.velocity for f in frames], dtype=np.float32).reshape(-1, n_ped, 2),
        "ped_heading": np.array([f.pedestrians.heading for f in frames], dtype=np.float32).reshape(-1, n_ped),
        "ped_nlos": np.array([f.pedestrians.nlos for f in frames], dtype=bool).reshape(-1, n_ped),
        "ped_los": los,
        "ped_nlos_observed": observed,
        "ped_t_first_nlos": t_first,
        "ped_t_emerge": t_emerge,
        "ped_t_conflict": t_conflict,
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
        "layout": scene_info["source"],
        "family": scene_info["family"],
        "scene": scene_info,
        "sampling": {"rejected": rejected},
        "seed": seed,
        "config_hash": config_hash(config, scenes),
        "project_version": __version__,
        "frames": len(times),
        "points": int(counts.sum()),
        "frame_rate_hz": radar.frame_rate_hz,
        "radar": {"max_range": radar.max_range, "fov_deg": radar.fov_deg, "range_resolution": radar.range_resolution,
                  "doppler_resolution": radar.doppler_resolution, "max_doppler": radar.max_doppler,
                  "mount": list(sim.scenario.ego.radar_mount)},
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
        "scenario": to_dict(sim.scenario),
    }
    return meta, arrays


def _scenario_name(index: int) -> str:
    return f"scenario_{index:05d}.npz"


_SCENARIO_FILE = re.compile(r"scenario_(\d{5,})\.npz")
# temporary files of atomic writes (sim.dataset) whose writer died before renaming them
_TEMPORARY_FILE = re.compile(r"\.(scenario_\d{5,}\.npz|manifest\.json)\.tmp-\d+")
#: The lock file a generation holds in its dataset directory.
LOCK = ".nlos-generate.lock"


def _entry(meta: dict, name: str) -> dict:
    return {k: meta[k] for k in ("index", "split", "ego", "layout", "family", "frames", "points")} | {"file": name}


def _plan_identity(plan: Sequence[PlannedScenario]) -> dict:
    """A :class:`GrowingPlan`'s identity, or an explicit list of entries as itself."""
    if isinstance(plan, GrowingPlan):
        return plan.identity()
    return {"kind": "explicit", "scenarios": [dataclasses.asdict(p) for p in plan]}


def _identity(seed: int, digest: str, plan: Sequence[PlannedScenario]) -> dict:
    """What a dataset directory is: every file in it was made with this seed, configuration and plan."""
    return {"seed": seed, "config_hash": digest, "plan": _plan_identity(plan)}


def _planned(plan: Sequence[PlannedScenario]) -> Callable[[int], bool]:
    """Whether a scenario index belongs to the plan (a :class:`GrowingPlan` holds ``0 .. len - 1``)."""
    if isinstance(plan, GrowingPlan):
        return lambda i: i < len(plan)
    indices = {p.index for p in plan}
    return indices.__contains__


def _is_complete(path: Path, seed: int, digest: str, planned: PlannedScenario) -> dict | None:
    """The meta of an existing, readable file made with this seed and configuration for this plan
    entry (same index, ego condition, split and planned layout), else None."""
    if not path.exists():
        return None
    try:
        with read_scenario(path) as f:
            meta = f.meta
    except DatasetError:
        return None
    same = (meta.get("seed") == seed and meta.get("config_hash") == digest and meta.get("index") == planned.index
            and meta.get("ego") == planned.ego and meta.get("split") == planned.split
            and planned.layout in (None, meta.get("layout")))
    return meta if same else None


class GenerationInterrupted(Exception):
    """Ctrl-C stopped a generation: ``done`` of ``total`` scenarios are complete in ``out`` (only
    complete files are left; running the same generation again resumes)."""

    def __init__(self, out: Path, done: int, total: int):
        super().__init__(f"{out}: interrupted with {done} of {total} scenarios complete; run the same command again to resume")
        self.out, self.done, self.total = out, done, total


def _lock_holder(path: Path) -> dict | None:
    try:
        holder = json.loads(path.read_text())
        return holder if isinstance(holder, dict) else None
    except (OSError, ValueError):
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def dataset_lock(out: Path) -> Iterator[None]:
    """Hold ``out/.nlos-generate.lock`` (exclusive creation) while writing into ``out``; a lock left
    by a process that is gone (same host, no such pid) is taken over."""
    path = out / LOCK
    me = {"pid": os.getpid(), "host": socket.gethostname()}
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            holder = _lock_holder(path)
            stale = holder is not None and holder.get("host") == me["host"] and not _alive(int(holder.get("pid", -1)))
            if stale:
                path.unlink(missing_ok=True)
                continue
            who = f"pid {holder.get('pid')} on {holder.get('host')}" if holder else "another process"
            raise DatasetError(f"{out}: another generation ({who}) is writing into it; wait for it to finish, or remove "
                               f"{path} if no such process runs") from None
        except OSError as exc:
            raise DatasetError(f"{out}: cannot write into the directory: {exc.strerror}") from None
        with os.fdopen(fd, "w") as fh:
            json.dump(me, fh)
        break
    try:
        yield
    finally:
        path.unlink(missing_ok=True)


def _ours(name: str, planned: Callable[[int], bool]) -> bool:
    """Whether a file name is one a generation of these planned indices writes."""
    m = _SCENARIO_FILE.fullmatch(name)
    return name == MANIFEST or (m is not None and planned(int(m.group(1)))) or _TEMPORARY_FILE.fullmatch(name) is not None


def _claim(out: Path, identity: dict, plan: Sequence[PlannedScenario]) -> str | None:
    """Why ``out`` may not take a generation of ``identity`` and ``plan`` (None: it may)."""
    names = sorted(p.name for p in out.iterdir() if p.name != LOCK)
    if not names:
        return None
    if MANIFEST not in names:
        return f"it holds files ({', '.join(names[:3])}{', ...' if len(names) > 3 else ''}) but no {MANIFEST}, so no dataset owns them"
    try:
        manifest = read_manifest(out, require_complete=False)
    except DatasetError as exc:
        return f"its {MANIFEST} is not one nlos generate wrote ({exc})"
    differs = [f"{k} {manifest.get(k)!r} (this run: {v!r})" for k, v in identity.items() if manifest.get(k) != v]
    if differs:
        return "it was made with " + ", ".join(differs)
    planned = int(manifest.get("total", len(manifest["scenarios"])))
    if planned > len(plan):
        return f"it holds a plan of {planned} scenarios and this one has {len(plan)} (the rest would be orphaned); plan {planned} or more"
    unknown = [n for n in names if not _ours(n, _planned(plan))]
    if unknown:
        return f"it holds files its manifest does not know ({', '.join(unknown[:3])}{', ...' if len(unknown) > 3 else ''})"
    return None


def _clear(out: Path) -> None:
    """Remove what a generation writes (scenario files, the manifest, temporary files); other
    files are left alone."""
    for p in out.iterdir():
        if _SCENARIO_FILE.fullmatch(p.name) or p.name == MANIFEST or _TEMPORARY_FILE.fullmatch(p.name):
            p.unlink()


def check_dataset(out: str | Path, scenes: dict[str, SceneSpec | FamilySpec], plan: Sequence[PlannedScenario], config: GenerationConfig,
                  seed: int) -> None:
    """Raise :class:`DatasetError` unless ``out`` is a complete dataset of exactly this plan, seed,
    configuration and scenes (nothing is written)."""
    out = Path(out)
    manifest = read_manifest(out)
    identity = _identity(seed, config_hash(config, scenes), plan)
    differs = [f"{k} {manifest.get(k)!r} (needed: {v!r})" for k, v in identity.items() if manifest.get(k) != v]
    if len(manifest["scenarios"]) != len(plan):
        differs.append(f"{len(manifest['scenarios'])} scenarios (needed: {len(plan)})")
    if differs:
        raise DatasetError(f"{out}: not the dataset this run needs: it has " + ", ".join(differs))


@dataclass(frozen=True)
class _Job:
    plan: PlannedScenario
    scenes: dict[str, SceneSpec | FamilySpec]
    config: GenerationConfig
    seed: int
    out: Path


def _run_job(job: _Job) -> dict:
    meta, arrays = simulate_scenario(job.plan, job.scenes, job.config, job.seed)
    name = _scenario_name(job.plan.index)
    write_scenario(job.out / name, meta, arrays)
    return _entry(meta, name)


class ClusterError(RuntimeError):
    """Generation on Ray cannot run: Ray is not installed, the cluster cannot be reached, or a
    node cannot do the work (it does not see the output directory)."""


@dataclass(frozen=True)
class RayCluster:
    """Run the scenarios as Ray tasks (one CPU each; the optional extra ``nlos-radar[ray]``).

    ``address``: a running cluster's (``"HOST:6379"``, ``"auto"``, ``"ray://HOST:10001"``), or
    None for the Ray this process is connected to, else a local instance with ``workers`` CPUs
    started for the run. Each task writes its file into the output directory itself, so every
    node must see that directory at the same absolute path (shared storage) and run the same
    code as this process.
    """

    address: str | None = None


def _import_ray():
    try:
        import ray
    except ImportError as exc:
        raise ClusterError(f"generation on Ray needs the optional extra ({exc}): pip install 'nlos-radar[ray]'") from None
    return ray


def _probe(address: str) -> None:
    """Fail in seconds where ``HOST:PORT`` takes no connection (``ray.init`` retries for minutes)."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not (sep and port.isdigit()):
        return  # "auto" and the like: Ray finds the address itself
    try:
        socket.create_connection((host, int(port)), timeout=10).close()
    except OSError as exc:
        raise ClusterError(f"cannot reach the Ray cluster at {address}: {exc.strerror or exc}; is `ray start --head` "
                           "running there?") from None


def _run_job_on_node(job: _Job) -> dict:
    """:func:`_run_job` as a Ray task, on a node that must see the output directory."""
    if not job.out.is_dir():
        raise ClusterError(f"{job.out}: no such directory on {socket.gethostname()}: every Ray node must see the output "
                           "directory at the same path (shared storage)")
    return _run_job(job)


def _quiet_worker() -> None:
    # Ctrl-C reaches the whole process group: the parent alone handles it, and stops the workers
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class _Processes:
    """``workers`` processes on this machine, started by a fork server: a plain fork of a process
    that has already traced rays can leave a worker hanging in Embree's thread pool."""

    def __init__(self, workers: int):
        self.slots = workers
        self._pool = multiprocessing.get_context("forkserver").Pool(workers, initializer=_quiet_worker)
        # entries, or the exceptions of failed jobs, as the pool's result thread hands them over
        self._done: queue.SimpleQueue = queue.SimpleQueue()

    def submit(self, job: _Job) -> None:
        self._pool.apply_async(_run_job, (job,), callback=self._done.put, error_callback=self._done.put)

    def next_done(self) -> dict:
        result = self._done.get()
        if isinstance(result, BaseException):
            raise result
        return result

    def close(self, failed: bool) -> None:
        if failed:
            self._pool.terminate()
        else:
            self._pool.close()
        self._pool.join()


class _RayTasks:
    """Ray tasks on a cluster, on the Ray this process is connected to, or on a local instance."""

    def __init__(self, cluster: RayCluster, workers: int):
        self._ray = ray = _import_ray()
        self._owned = cluster.address is not None or not ray.is_initialized()
        if self._owned:
            try:
                if cluster.address is None:
                    # "local": a new instance even where `ray start` runs one on this machine
                    ray.init(address="local", num_cpus=workers, include_dashboard=False, logging_level=logging.WARNING)
                else:
                    ray.init(address=cluster.address, logging_level=logging.WARNING)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise ClusterError(f"cannot start or reach Ray at {cluster.address or 'a local instance'}: {exc}") from None
        self.slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._task = ray.remote(num_cpus=1)(_run_job_on_node)
        self._running: list = []

    def submit(self, job: _Job) -> None:
        self._running.append(self._task.remote(job))

    def next_done(self) -> dict:
        (ready,), self._running = self._ray.wait(self._running, num_returns=1)
        try:
            return self._ray.get(ready)
        except self._ray.exceptions.RayTaskError as exc:
            raise exc.cause from None  # the job's own error, as a local run raises it
        except self._ray.exceptions.RayError as exc:
            raise ClusterError(f"Ray: {exc}") from None

    def close(self, failed: bool) -> None:
        if failed and self._running:
            for ref in self._running:
                self._ray.cancel(ref, force=True)
            # no task writes into the directory once its lock is released
            self._ray.wait(self._running, num_returns=len(self._running), timeout=60)
        if self._owned:
            self._ray.shutdown()


def _windowed(jobs: Iterator[_Job], backend: _Processes | _RayTasks) -> Iterator[dict]:
    """Run jobs on a backend, at most two per slot in flight (a lazy plan of any size never
    queues up in memory); entries as the jobs finish."""
    running = 0
    for job in jobs:
        backend.submit(job)
        running += 1
        if running == 2 * backend.slots:
            running -= 1
            yield backend.next_done()
    for _ in range(running):
        yield backend.next_done()


@contextmanager
def _executor(workers: int, ray: RayCluster | None) -> Iterator[Callable[[Iterator[_Job]], Iterator[dict]]]:
    """What runs the jobs: this process (one worker), ``workers`` processes or Ray tasks; they are
    stopped at once when the generation fails or is interrupted."""
    if ray is None and workers == 1:
        yield lambda jobs: map(_run_job, jobs)
        return
    backend = _RayTasks(ray, workers) if ray is not None else _Processes(workers)
    try:
        yield lambda jobs: _windowed(jobs, backend)
    except BaseException:
        backend.close(failed=True)
        raise
    backend.close(failed=False)


class _Manifest:
    """The dataset's manifest, rewritten (atomically) as scenarios complete: at most every few
    seconds, and once more at the end with ``complete`` set."""

    def __init__(self, out: Path, header: dict, entries: dict[int, dict]):
        self.out, self.header, self.entries = out, header, entries
        self.written = -math.inf

    def add(self, entry: dict) -> None:
        self.entries[entry["index"]] = entry
        if time.monotonic() - self.written > 5.0:
            self.write(complete=False)

    def write(self, complete: bool) -> None:
        write_manifest(self.out, {**self.header, "complete": complete}, self.entries.values())
        self.written = time.monotonic()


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
    scenes: dict[str, SceneSpec | FamilySpec],
    plan: Sequence[PlannedScenario],
    config: GenerationConfig,
    seed: int,
    workers: int = 1,
    progress: Callable | None = None,
    header: dict | None = None,
    force: bool = False,
    ray: RayCluster | None = None,
) -> Summary:
    """Generate (or complete, or grow) a dataset directory that this plan owns.

    A directory belongs to its manifest: one holding another seed, configuration, plan or
    unknown files is refused (:class:`DatasetError`) unless ``force``, which first removes its
    dataset files (others are left alone). A plan longer than the directory's adds scenarios;
    complete files of the same plan entries are kept. A lock file keeps other generations out.
    Ctrl-C stops the workers, leaves only complete files and raises :class:`GenerationInterrupted`.
    The files are the same whatever runs the scenarios: this process, worker processes or Ray.

    Args:
        scenes: layouts by name (``"B1"``, ``"B2"``). plan: which scenarios to make.
        workers: worker processes; with ``ray``, the CPUs of a local instance started for the run.
        progress: wraps the iterator over the plan's scenarios (e.g. ``tqdm``), given ``total=``.
        header: extra manifest fields (no timings or worker counts, to keep it reproducible).
        ray: run the scenarios as Ray tasks (:class:`RayCluster`); :class:`ClusterError` when Ray
            is not installed or cannot be reached.
    """
    if ray is not None:  # what can fail in seconds fails before the directory is touched
        _import_ray()
        if ray.address is not None:
            _probe(ray.address)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"{out}: not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DatasetError(f"{out}: cannot create the directory: {exc.strerror}") from None
    digest = config_hash(config, scenes)
    identity = _identity(seed, digest, plan)
    t0 = time.perf_counter()
    with dataset_lock(out):
        problem = _claim(out, identity, plan)
        if problem and not force:
            raise DatasetError(f"{out}: refusing to write into it: {problem}; use --force to replace its dataset files, "
                               "or write to another --out")
        if problem:
            _clear(out)
        for p in out.iterdir():
            if _TEMPORARY_FILE.fullmatch(p.name):
                p.unlink()
        manifest = _Manifest(out, {**identity, "total": len(plan), "project_version": __version__, "config": to_dict(config),
                                   "scenes": {k: to_dict(v) for k, v in sorted(scenes.items())}, **(header or {})}, {})
        skipped, done = [0], []

        def todo() -> Iterator[_Job]:
            for p in plan:
                meta = _is_complete(out / _scenario_name(p.index), seed, digest, p)
                if meta is not None:
                    manifest.entries[p.index] = _entry(meta, _scenario_name(p.index))
                    skipped[0] += 1
                else:
                    # absolute: a Ray worker's working directory need not be this one
                    yield _Job(p, scenes, config, seed, out.absolute())

        wrap = progress or (lambda it, total: it)
        try:
            # Ray started (or reached) before the manifest claims a new directory
            with _executor(workers, ray) as run:
                manifest.write(complete=False)
                for entry in wrap(run(todo()), total=len(plan)):
                    done.append(entry)
                    manifest.add(entry)
        except KeyboardInterrupt:
            manifest.write(complete=False)
            raise GenerationInterrupted(out, len(manifest.entries), len(plan)) from None
        manifest.write(complete=True)
    entries = manifest.entries.values()
    return Summary(
        scenarios=len(plan),
        generated=len(done),
        skipped=skipped[0],
        frames=sum(e["frames"] for e in entries),
        points=sum(e["points"] for e in entries),
        generated_frames=sum(e["frames"] for e in done),
        seconds=time.perf_counter() - t0,
    )
