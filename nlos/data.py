"""Training and evaluation samples: accumulated radar points, camera, labels, pseudo-GT surface.

For frame ``t`` a sample holds the radar points of frames ``t-K+1 .. t`` ego-motion compensated
into the radar frame at ``t`` with odometry (never the true pose), each with its age; the frame's
own points come first and are the ones classified. The pseudo ground-truth surface map aggregates
the 1st-bounce-surface points of frames ``t-K_h .. t+K_f`` the same way (Eq. 12) and splats them
anisotropically along their local tangent (Eq. 13).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Dataset

from sim.camera import CameraConfig, unproject
from sim.dataset import DatasetError
from sim.labels import Label
from sim.poses import compensate, sensor_poses
from sim.schema import FieldError, Schema, spec

from .bev import BevConfig
from .datasets import Recording
from .features import POINT_FEATURES
from .surface import local_tangents, splat_surface
from .models import CAMERA_STRIDE

__all__ = ["DataConfig", "Sample", "Batch", "FrameDataset", "collate", "camera_rays", "accumulate", "make_sample"]


@dataclass(frozen=True)
class DataConfig(Schema):
    """How samples are built.

    ``history``: K, frames accumulated (the current one included); ``surface_past`` and
    ``surface_future``: K_h and K_f of the pseudo ground truth; ``sigma_parallel`` >
    ``sigma_perp`` (m) its Gaussian along / across the surface; ``tangent_radius`` (m) the
    neighbourhood of the tangent estimate; ``image_scale``: the camera image is resized by this
    factor. The lift rays are cast through the camera encoder's cells
    (:data:`nlos.models.CAMERA_STRIDE` pixels), and a point's age is the time since its frame's
    timestamp (s).
    """

    bev: BevConfig = BevConfig()
    history: int = spec(4, min=1, max=64)
    surface_past: int = spec(5, min=0, max=100)
    surface_future: int = spec(5, min=0, max=100)
    sigma_parallel: float = spec(0.6, gt=0.0, max=10.0)
    sigma_perp: float = spec(0.15, gt=0.0, max=10.0)
    tangent_radius: float = spec(0.8, gt=0.0, max=10.0)
    image_scale: float = spec(1.0, gt=0.0, max=4.0)

    def _check(self) -> None:
        if self.sigma_parallel < self.sigma_perp:
            raise FieldError("sigma_parallel", f"expected at least sigma_perp ({self.sigma_perp}): the splat is long "
                             f"along the surface, got {self.sigma_parallel}")


@dataclass
class Sample:
    """One frame as a point classifier reads it (:meth:`FrameDataset.__getitem__`).

    ``points`` (N, 5) float32 ``[x, y, doppler, rcs, age]`` (:data:`nlos.features.POINT_FEATURES`)
    in the newest frame's radar frame, that frame's ``n_query`` points first (the ones classified);
    ``labels`` (n_query,) int64 their classes (-1: unknown); ``surface`` (H, W) float32 the
    pseudo ground-truth reflector map; ``sequence``, ``frame``: where it comes from; ``ego``: the
    ego condition. With a camera: ``image`` (3, H_img, W_img) float32 in [0, 1], ``semantic``
    (H_img, W_img) int64 (None where unlabelled), ``rays`` (h, w, 3) float32 unit lift rays and
    ``camera_origin`` (3,) float32, both in the radar frame (m)."""

    points: torch.Tensor
    n_query: int
    labels: torch.Tensor
    surface: torch.Tensor
    sequence: int
    frame: int
    ego: str
    image: torch.Tensor | None = None
    semantic: torch.Tensor | None = None
    rays: torch.Tensor | None = None
    camera_origin: torch.Tensor | None = None


@dataclass
class Batch:
    """Samples stacked by :func:`collate` (B of them).

    ``points`` (N, 5) every sample's points concatenated, ``batch`` (N,) long the sample of each
    row; ``query`` (M,) long the rows to classify (each sample's newest frame) and ``labels``
    (M,) their classes; ``surface`` (B, H, W); ``size``: B; ``ego`` and ``frame`` (sequence,
    frame index) per sample. Camera tensors where every sample has them (else None): ``image``
    (B, 3, H_img, W_img), ``semantic`` (B, H_img, W_img), ``rays`` (B, h, w, 3),
    ``camera_origin`` (B, 3)."""

    points: torch.Tensor
    batch: torch.Tensor
    query: torch.Tensor
    labels: torch.Tensor
    surface: torch.Tensor
    size: int
    ego: list[str]
    frame: list[tuple[int, int]]
    image: torch.Tensor | None = None
    semantic: torch.Tensor | None = None
    rays: torch.Tensor | None = None
    camera_origin: torch.Tensor | None = None


def _resize_nearest(img: np.ndarray, scale: float) -> np.ndarray:
    if scale == 1.0:
        return img
    h, w = img.shape[:2]
    rows = np.minimum((np.arange(int(round(h * scale))) + 0.5) / scale, h - 1).astype(np.int64)
    cols = np.minimum((np.arange(int(round(w * scale))) + 0.5) / scale, w - 1).astype(np.int64)
    return img[rows][:, cols]


def camera_rays(camera: CameraConfig, cam_to_radar: np.ndarray, stride: int, scale: float = 1.0) -> np.ndarray:
    """Unit rays (h, w, 3) in the radar frame through the centres of ``stride``-pixel cells of the
    image of ``camera`` resized by ``scale``; ``cam_to_radar`` (4, 4) the camera's pose in the
    radar frame."""
    pixels = stride / scale  # original pixels per cell
    h = int(round(camera.height * scale)) // stride
    w = int(round(camera.width * scale)) // stride
    v, u = np.meshgrid((np.arange(h) + 0.5) * pixels - 0.5, (np.arange(w) + 0.5) * pixels - 0.5, indexing="ij")
    rays = unproject(camera, np.column_stack([u.ravel(), v.ravel()]))  # optical frame
    return (rays @ cam_to_radar[:3, :3].T).reshape(h, w, 3).astype(np.float32)


def accumulate(frames: list[np.ndarray], poses: np.ndarray, target: int) -> tuple[np.ndarray, np.ndarray]:
    """Points of several frames moved into the radar frame of frame ``target`` of them.

    ``frames``: each (n_i, C) float64, x and y first, in its own radar frame; ``poses``
    (len(frames), 3) the radar pose ``[x, y, yaw]`` of each (odometry). A frame whose pose, or
    the target's, is not finite cannot be moved and is left out (the target's own points never
    are). Returns the points (n, C) in ``frames`` order and (len(frames),) which frames were kept."""
    known = bool(np.isfinite(poses[target]).all())
    kept = np.array([j == target or (known and bool(np.isfinite(p).all())) for j, p in enumerate(poses)], dtype=bool)
    out = []
    for j, (pts, pose) in enumerate(zip(frames, poses)):
        if kept[j]:
            pts = pts.copy()
            if j != target:
                pts[:, :2] = compensate(pts[:, :2], pose, poses[target])
            out.append(pts)
    return (np.concatenate(out) if out else np.zeros((0, frames[0].shape[1] if frames else 4))), kept


def make_sample(points: np.ndarray, age: np.ndarray, n_query: int, config: DataConfig, labels: np.ndarray | None = None,
                surface: np.ndarray | None = None, image: np.ndarray | None = None, semantic: np.ndarray | None = None,
                rays: np.ndarray | None = None, camera_origin: np.ndarray | None = None, sequence: int = -1, frame: int = 0,
                ego: str = "dynamic") -> Sample:
    """The :class:`Sample` of accumulated ``points`` (n, 4) ``[x, y, doppler, rcs]`` with their
    ``age`` (n,) s, the newest frame's ``n_query`` first; ``labels`` (n_query,) (None: unknown),
    ``surface`` (H, W) pseudo ground truth (None: none, zeros); camera ``image`` (H, W, 3) uint8
    and ``semantic`` (H, W) at full resolution (resized by ``config.image_scale``), ``rays`` (h, w, 3)
    and ``camera_origin`` (3,) in the radar frame. What a recording's frame and a live one share."""
    pts = np.array(points, dtype=np.float64)
    # a source without Doppler or strength (a TI cloud without velocity) has NaN there: no evidence
    pts[:, 2:4] = np.nan_to_num(pts[:, 2:4], nan=0.0)
    sample = Sample(
        points=torch.from_numpy(np.column_stack([pts, age]).astype(np.float32)),
        n_query=int(n_query),
        labels=torch.from_numpy(np.full(n_query, -1, dtype=np.int64) if labels is None else labels),
        surface=torch.from_numpy(np.zeros(config.bev.shape, dtype=np.float32) if surface is None else surface),
        sequence=sequence,
        frame=frame,
        ego=ego,
    )
    if image is not None:
        img = _resize_nearest(image, config.image_scale)
        sample.image = torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1))).float() / 255.0
        if semantic is not None:
            sample.semantic = torch.from_numpy(_resize_nearest(semantic, config.image_scale).astype(np.int64))
        sample.rays = torch.from_numpy(rays)
        sample.camera_origin = torch.from_numpy(np.asarray(camera_origin, dtype=np.float32))
    return sample


class FrameDataset(Dataset):
    """Every frame (or every ``frame_stride``-th) of some sequences as a sample (see :func:`collate`).

    Surface maps are computed on first use and cached (float16).
    """

    def __init__(self, sequences: list[Recording], config: DataConfig, use_camera: bool = True, frame_stride: int = 1):
        self.sequences = sequences
        self.config = config
        if use_camera:
            blind = [s.name for s in sequences if s.images is None or s.camera is None or s.cam_to_radar is None]
            if blind:
                raise DatasetError(f"{', '.join(blind[:3])}{' ...' if len(blind) > 3 else ''}: no calibrated camera images "
                                 "for a camera model; use the radar-only variant "
                                 "([model] use_camera = false, query = key = value = \"radar\")")
        self.use_camera = use_camera
        self.index = [(si, k) for si, s in enumerate(sequences) for k in range(0, s.n_frames, frame_stride)]
        # without odometry the ego is taken as standing still: past frames are accumulated as they are
        self._poses = [sensor_poses(s.odometry, s.radar_mount) if s.odometry is not None else np.zeros((s.n_frames, 3))
                       for s in sequences]
        self._surface: dict[tuple[int, int], np.ndarray] = {}
        self._rays: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.index)

    def _accumulate(self, si: int, k: int, frames: range, keep=None) -> tuple[np.ndarray, np.ndarray]:
        """Points of ``frames`` (those in the sequence) in frame ``k``'s radar frame, only those
        whose labels pass ``keep``: features (n, 4) and age (n,) s."""
        seq, poses = self.sequences[si], self._poses[si]
        frames = [f for f in frames if 0 <= f < seq.n_frames]
        rows = [np.arange(seq.frame(f).start, seq.frame(f).stop) for f in frames]
        if keep is not None:
            rows = [r[keep(seq.labels[r])] for r in rows]
        pts, kept = accumulate([seq.points[r].astype(np.float64) for r in rows], poses[frames], frames.index(k))
        ages = [np.full(len(r), seq.time[k] - seq.time[f]) for f, r, ok in zip(frames, rows, kept) if ok]
        return pts, (np.concatenate(ages) if ages else np.zeros(0))

    def surface(self, si: int, k: int) -> np.ndarray:
        """The pseudo ground-truth surface map (H, W) of frame ``k`` of sequence ``si``."""
        key = (si, k)
        if key not in self._surface:
            cfg = self.config
            frames = range(k - cfg.surface_past, k + cfg.surface_future + 1)
            pts, _ = self._accumulate(si, k, frames, keep=lambda lab: lab == Label.FIRST_SURFACE)
            xy = pts[:, :2]
            tangent = local_tangents(xy, cfg.tangent_radius)
            self._surface[key] = splat_surface(xy, tangent, cfg.bev, cfg.sigma_parallel, cfg.sigma_perp).astype(np.float16)
        return self._surface[key].astype(np.float32)

    def _camera_rays(self, si: int) -> np.ndarray:
        if si not in self._rays:
            seq = self.sequences[si]
            self._rays[si] = camera_rays(seq.camera_config(), seq.cam_to_radar, CAMERA_STRIDE, self.config.image_scale)
        return self._rays[si]

    def __getitem__(self, i: int) -> Sample:
        si, k = self.index[i]
        seq = self.sequences[si]
        pts, age = self._accumulate(si, k, range(k, k - self.config.history, -1))
        camera = {}
        if self.use_camera:
            camera = dict(image=seq.images[k], semantic=None if seq.semantic is None else seq.semantic[k],
                          rays=self._camera_rays(si), camera_origin=seq.cam_to_radar[:3, 3])
        return make_sample(pts, age, seq.frame(k).stop - seq.frame(k).start, self.config, seq.labels[seq.frame(k)],
                           self.surface(si, k), sequence=si, frame=k, ego=seq.ego, **camera)


def collate(samples: list[Sample]) -> Batch:
    """Stack samples into a :class:`Batch`: their points concatenated, the camera tensors (where
    every sample has them) stacked."""
    points, batch, query = [], [], []
    start = 0
    for b, s in enumerate(samples):
        n = len(s.points)
        points.append(s.points)
        batch.append(torch.full((n,), b, dtype=torch.long))
        query.append(torch.arange(start, start + s.n_query))
        start += n

    def stacked(name: str) -> torch.Tensor | None:
        return torch.stack([getattr(s, name) for s in samples]) if all(getattr(s, name) is not None for s in samples) else None

    return Batch(
        points=torch.cat(points) if points else torch.zeros(0, len(POINT_FEATURES)),
        batch=torch.cat(batch),
        query=torch.cat(query),
        labels=torch.cat([s.labels for s in samples]),
        surface=torch.stack([s.surface for s in samples]),
        size=len(samples),
        ego=[s.ego for s in samples],
        frame=[(s.sequence, s.frame) for s in samples],
        image=stacked("image"),
        semantic=stacked("semantic"),
        rays=stacked("rays"),
        camera_origin=stacked("camera_origin"),
    )
