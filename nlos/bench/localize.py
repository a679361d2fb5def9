"""Every localizer on every held-out frame: the physics-guided tracer on the model's outputs, its
fixed-geometry variant (true walls) and the geometric baselines (Scheiner et al., Park et al.)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator

import numpy as np
import torch

from sim.geometry import to_local
from sim.poses import pose_velocity, sensor_poses
from sim.progress import Progress
from sim.labels import N_CLASSES, Label, is_pedestrian
from sim.scenario import EGO_KINDS

from ..data import FrameDataset, camera_rays
from ..datasets import Recording
from ..localizers import CameraView, FixedGeometry, FrameInputs, Park, Proposed, Scheiner, can_run, locate
from ..metrics import EarlyDetection, LocalizationScore, confusion, ratio_interval, reflector_errors, supported
from ..tracer import SOURCE_MIRRORED, Estimates
from ..train import TrainConfig
from .config import BenchConfig

__all__ = ["METHODS", "LAYOUTS", "FigureFrame", "Localization", "LocalizedFrame", "localized_frames", "localize", "scored_nlos_frames"]

#: Localizers scored on every held-out frame.
METHODS = ("proposed", "fixed_geometry", "scheiner", "park")
#: Layouts of the reflector table (paper Table 3).
LAYOUTS = ("B1", "B2")


@dataclass
class FigureFrame:
    """What a Fig. 4-style picture needs of one localized frame (radar frame, m)."""

    seq: int
    k: int
    xy: np.ndarray
    pred: np.ndarray
    surface: np.ndarray
    estimates: Estimates
    truth: np.ndarray
    nlos: np.ndarray


@dataclass
class _Reflectors:
    """RPE (m) and RAE (deg) of the tracer's chosen reflectors, with each one's scenario."""

    rpe: list = field(default_factory=list)
    rae: list = field(default_factory=list)
    scenario: list = field(default_factory=list)

    def result(self) -> dict:
        keys = {k: i for i, k in enumerate(dict.fromkeys(self.scenario))}
        ids = np.array([keys[k] for k in self.scenario], dtype=np.int64)
        count = np.bincount(ids, minlength=len(keys))

        def mean(v):
            return float(np.mean(v)) if v else float("nan")

        return {"rpe_m": mean(self.rpe), "rae_deg": mean(self.rae), "reflectors": len(self.rpe), "scenarios": len(keys),
                "ci95": {"rpe_m": ratio_interval(np.bincount(ids, self.rpe, minlength=len(keys)), count),
                         "rae_deg": ratio_interval(np.bincount(ids, self.rae, minlength=len(keys)), count)}}


@dataclass
class Localization:
    """Scores per method and ego condition (:meth:`LocalizationScore.result`), reflector errors
    per ego condition and layout, early detection, mean runtimes (ms), figure frames, and the
    model's point confusion matrix of each sequence (``(ego, (C, C))`` by name)."""

    scores: dict
    reflectors: dict
    early: dict
    runtime_ms: dict
    frames: list[FigureFrame]
    confusions: dict


def _observed(instance: np.ndarray, label: np.ndarray, n: int, min_points: int) -> np.ndarray:
    """(n,) whether the radar returned at least ``min_points`` pedestrian points (any bounce) from
    each pedestrian: the pedestrian-frames a localization scores."""
    return supported(instance, is_pedestrian(label), n, min_points)


def scored_nlos_frames(sequences: list[Recording], min_points: int) -> int:
    """The NLOS pedestrian-frames :func:`localize` scores in ``sequences``: hidden pedestrians
    (``ped_nlos``) the radar returned at least ``min_points`` pedestrian points from (any bounce)."""
    total = 0
    for seq in sequences:
        n = seq.ped_position.shape[1]
        for k in range(seq.n_frames):
            sl = seq.frame(k)
            total += int((_observed(seq.radar_instance[sl], seq.labels[sl], n, min_points) & seq.ped_nlos[k]).sum())
    return total


def _walls_in_radar(seq: Recording, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reflector segments (r, 4) and normals (r, 2) in the radar frame of ``pose`` ``[x, y, z, yaw]``."""
    walls = to_local(seq.reflectors.reshape(-1, 2), pose[:2], pose[3]).reshape(-1, 4)
    return walls, to_local(seq.reflector_normal, np.zeros(2), pose[3])


@dataclass
class LocalizedFrame:
    """One held-out frame localized by the proposed method, with its ground truth.

    ``inputs``: what every localizer reads of the frame (:class:`nlos.localizers.FrameInputs`,
    radar frame, the model's classes and surface map filled in); ``estimates``: the method's;
    ``truth``: (P, 2) pedestrians in the radar frame of the true pose (m); ``nlos``, ``observed``
    (the radar returned ``min_points`` from it), ``direct`` (as many 1st-bounce points): (P,);
    ``learn_s``, ``trace_s``: the two stages' times (s).
    """

    seq: int
    k: int
    inputs: FrameInputs
    estimates: Estimates
    truth: np.ndarray
    nlos: np.ndarray
    observed: np.ndarray
    direct: np.ndarray
    learn_s: float
    trace_s: float


def localized_frames(model: torch.nn.Module, cfg: TrainConfig, sequences: list[Recording], bench: BenchConfig,
                     progress: Progress) -> Iterator[LocalizedFrame]:
    """The model and the physics-guided tracer on every frame of ``sequences``, in sequence and
    time order (simulated: true poses and walls known)."""
    dataset = FrameDataset(sequences, cfg.data, use_camera=cfg.uses_camera)
    model.eval()
    method = Proposed(cfg.data.bev, bench.tracer)
    odometry: dict[int, np.ndarray | None] = {}
    rays: dict[int, np.ndarray | None] = {}
    for i in progress(range(len(dataset)), total=len(dataset), desc="localization"):
        si, k = dataset.index[i]
        seq = sequences[si]
        if si not in odometry:
            odometry[si] = sensor_poses(seq.odometry, seq.radar_mount) if seq.odometry is not None else None
            rays[si] = camera_rays(seq.camera_config(), seq.cam_to_radar, 4) if seq.images is not None else None
        sl = seq.frame(k)
        pose = seq.radar_pose[k]
        walls, normals = _walls_in_radar(seq, pose)
        camera = None if rays[si] is None else CameraView(seq.semantic[k], rays[si], seq.cam_to_radar[:3, 3], -seq.radar_mount.z)
        # the radar's velocity as the odometry reads it (the tracer's standing-radar rule, the baselines)
        frame = FrameInputs(seq.points[sl, :2].astype(np.float64), seq.points[sl, 2].astype(np.float64),
                            pose_velocity(odometry[si], k, seq.time) if odometry[si] is not None else None,
                            walls=walls, normals=normals, camera=camera)
        done = locate(model, dataset[i], frame, method)
        truth = to_local(seq.ped_position[k].astype(np.float64), pose[:2], pose[3])
        inst = seq.radar_instance[sl]
        lab = seq.labels[sl]
        # a pedestrian counts where the radar returned at least min_points from it this frame
        observed = _observed(inst, lab, len(truth), bench.min_points)
        # directly observed: as many 1st-bounce points as any localizer needs for a cluster (a
        # single limb return past a wall end is not yet an observation a LOS detector could use)
        direct = supported(inst, lab == Label.FIRST, len(truth), bench.min_points)
        yield LocalizedFrame(si, k, done.frame, done.estimates, truth, seq.ped_nlos[k], observed, direct, done.learn_s,
                             done.trace_s)


def localize(model: torch.nn.Module, cfg: TrainConfig, sequences: list[Recording], bench: BenchConfig,
             progress: Progress, cluster: str = "pedestrian") -> Localization:
    """Run every localizer on every frame of ``sequences`` (simulated: true poses and walls known).

    ``cluster``: what the bootstrap intervals of the scores resample, ``"pedestrian"`` or
    ``"scenario"`` (every pedestrian of a sequence together).
    """
    scores = {m: {e: LocalizationScore(bench.gate) for e in EGO_KINDS} for m in METHODS}
    reflect = {e: {lay: _Reflectors() for lay in LAYOUTS} for e in EGO_KINDS}
    early = EarlyDetection()
    learn_s, trace_s = [], []
    kept: list[FigureFrame] = []
    fallback: list[FigureFrame] = []
    confusions = {s.name: (s.ego, np.zeros((N_CLASSES, N_CLASSES), dtype=np.int64)) for s in sequences}
    others = {"fixed_geometry": FixedGeometry(bench.tracer), "scheiner": Scheiner(bench.scheiner), "park": Park(bench.park)}
    for lf in localized_frames(model, cfg, sequences, bench, progress):
        si, k, frame, est, truth, nlos = lf.seq, lf.k, lf.inputs, lf.estimates, lf.truth, lf.nlos
        seq = sequences[si]
        learn_s.append(lf.learn_s)
        trace_s.append(lf.trace_s)
        results = {"proposed": est, **{name: loc(frame) for name, loc in others.items() if can_run(loc, frame)}}
        observed, direct = lf.observed, lf.direct
        confusions[seq.name][1][...] += confusion(frame.classes, seq.labels[seq.frame(k)], N_CLASSES)
        ids = [(seq.name, p) if cluster == "pedestrian" else seq.name for p in range(len(truth))]
        located = set()
        for name, e in results.items():
            matched = scores[name][seq.ego].add(e.position, truth, nlos, observed, ids=ids, group=seq.name)
            if name == "proposed":
                located = set(matched)
        for p in range(len(truth)):
            early.add((seq.name, p), float(seq.time[k]), bool(observed[p]), bool(nlos[p]), bool(direct[p]), p in located)
        mir = est.source == SOURCE_MIRRORED
        rpe, rae = reflector_errors(est.reflector_point[mir], est.reflector_normal[mir], est.cluster[mir], frame.walls)
        if seq.layout in LAYOUTS:
            r = reflect[seq.ego][seq.layout]
            ok = np.isfinite(rpe) & np.isfinite(rae)
            r.rpe.extend(rpe[ok].tolist())
            r.rae.extend(rae[ok].tolist())
            r.scenario.extend([seq.name] * int(ok.sum()))
        # figure candidates: hidden pedestrians found through a mirror first, else any estimate
        interesting = np.any(mir) and np.any(nlos & observed)
        spare = len(est) and sum(sequences[f.seq].ego == seq.ego for f in fallback) < bench.figure_frames
        if interesting or spare:
            (kept if interesting else fallback).append(FigureFrame(si, k, frame.xy, frame.classes, frame.surface, est, truth, nlos))
    return Localization(
        scores={m: {e: s.result() for e, s in per.items()} for m, per in scores.items()},
        reflectors={e: {lay: r.result() for lay, r in d.items()} for e, d in reflect.items()},
        early=early.result(),
        runtime_ms={"learning": 1e3 * float(np.mean(learn_s)), "tracing": 1e3 * float(np.mean(trace_s))},
        frames=kept + fallback,
        confusions=confusions,
    )
