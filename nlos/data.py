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
from sim.schema import FieldError, Schema, spec

from .bev import BevConfig
from .datasets import Sequence
from .features import POINT_FEATURES
from .labels import compensate, local_tangents, radar_poses, splat_surface

__all__ = ["DataConfig", "FrameDataset", "collate", "camera_rays"]


@dataclass(frozen=True)
class DataConfig(Schema):
    """How samples are built.

    ``history``: K, frames accumulated (the current one included); ``surface_past`` and
    ``surface_future``: K_h and K_f of the pseudo ground truth; ``sigma_parallel`` >
    ``sigma_perp`` (m) its Gaussian along / across the surface; ``tangent_radius`` (m) the
    neighbourhood of the tangent estimate; ``image_scale``: the camera image is resized by this
    factor; ``camera_stride``: pixels per camera feature cell of the lift rays (a camera model
    checks it equals :data:`nlos.models.CAMERA_STRIDE`); ``frame_period`` (s): the age step
    between accumulated frames.
    """

    bev: BevConfig = BevConfig()
    history: int = spec(4, min=1, max=64)
    surface_past: int = spec(5, min=0, max=100)
    surface_future: int = spec(5, min=0, max=100)
    sigma_parallel: float = spec(0.6, gt=0.0, max=10.0)
    sigma_perp: float = spec(0.15, gt=0.0, max=10.0)
    tangent_radius: float = spec(0.8, gt=0.0, max=10.0)
    image_scale: float = spec(1.0, gt=0.0, max=4.0)
    camera_stride: int = spec(8, min=1, max=64)
    frame_period: float = spec(0.1, gt=0.0, max=10.0)

    def _check(self) -> None:
        if self.sigma_parallel < self.sigma_perp:
            raise FieldError("sigma_parallel", f"expected at least sigma_perp ({self.sigma_perp}): the splat is long "
                             f"along the surface, got {self.sigma_parallel}")


def _resize_nearest(img: np.ndarray, scale: float) -> np.ndarray:
    if scale == 1.0:
        return img
    h, w = img.shape[:2]
    rows = np.minimum((np.arange(int(round(h * scale))) + 0.5) / scale, h - 1).astype(np.int64)
    cols = np.minimum((np.arange(int(round(w * scale))) + 0.5) / scale, w - 1).astype(np.int64)
    return img[rows][:, cols]


def camera_rays(seq: Sequence, stride: int, scale: float = 1.0) -> np.ndarray:
    """Unit rays (h, w, 3) in the radar frame through the centres of ``stride``-pixel cells of the
    camera image resized by ``scale``."""
    cam = seq.camera
    cfg = CameraConfig(model=cam["model"], width=cam["width"], height=cam["height"], hfov_deg=cam["hfov_deg"], mount=tuple(cam["mount"]))
    pixels = stride / scale  # original pixels per cell
    h = int(round(cam["height"] * scale)) // stride
    w = int(round(cam["width"] * scale)) // stride
    v, u = np.meshgrid((np.arange(h) + 0.5) * pixels - 0.5, (np.arange(w) + 0.5) * pixels - 0.5, indexing="ij")
    rays = unproject(cfg, np.column_stack([u.ravel(), v.ravel()]))  # optical frame
    return (rays @ seq.cam_to_radar[:3, :3].T).reshape(h, w, 3).astype(np.float32)


class FrameDataset(Dataset):
    """Every frame (or every ``frame_stride``-th) of some sequences as a sample (see :func:`collate`).

    Surface maps are computed on first use and cached (float16).
    """

    def __init__(self, sequences: list[Sequence], config: DataConfig, use_camera: bool = True, frame_stride: int = 1):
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
        self._poses = [radar_poses(s.odometry, s.radar_mount) if s.odometry is not None else np.zeros((s.n_frames, 3))
                       for s in sequences]
        self._surface: dict[tuple[int, int], np.ndarray] = {}
        self._rays: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.index)

    def _accumulate(self, si: int, k: int, frames: range, keep=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points of ``frames`` in frame ``k``'s radar frame: features (n, 4), rows (n,), age (n,)."""
        seq, poses = self.sequences[si], self._poses[si]
        feats, rows, ages = [], [], []
        for f in frames:
            if not 0 <= f < seq.n_frames:
                continue
            # a past frame whose pose (or the current one's) is unknown cannot be moved: left out
            if f != k and not (np.isfinite(poses[f]).all() and np.isfinite(poses[k]).all()):
                continue
            sl = seq.frame(f)
            idx = np.arange(sl.start, sl.stop)
            if keep is not None:
                idx = idx[keep(seq.labels[idx])]
            pts = seq.points[idx].astype(np.float64)
            if f != k:
                pts[:, :2] = compensate(pts[:, :2], poses[f], poses[k])
            feats.append(pts)
            rows.append(idx)
            ages.append(np.full(len(idx), (k - f) * self.config.frame_period))
        if not feats:
            return np.zeros((0, 4)), np.zeros(0, dtype=np.int64), np.zeros(0)
        return np.concatenate(feats), np.concatenate(rows), np.concatenate(ages)

    def surface(self, si: int, k: int) -> np.ndarray:
        """The pseudo ground-truth surface map (H, W) of frame ``k`` of sequence ``si``."""
        key = (si, k)
        if key not in self._surface:
            cfg = self.config
            frames = range(k - cfg.surface_past, k + cfg.surface_future + 1)
            pts, _, _ = self._accumulate(si, k, frames, keep=lambda lab: lab == Label.FIRST_SURFACE)
            xy = pts[:, :2]
            tangent = local_tangents(xy, cfg.tangent_radius)
            self._surface[key] = splat_surface(xy, tangent, cfg.bev, cfg.sigma_parallel, cfg.sigma_perp).astype(np.float16)
        return self._surface[key].astype(np.float32)

    def _camera_rays(self, si: int) -> np.ndarray:
        if si not in self._rays:
            self._rays[si] = camera_rays(self.sequences[si], self.config.camera_stride, self.config.image_scale)
        return self._rays[si]

    def __getitem__(self, i: int) -> dict:
        si, k = self.index[i]
        seq = self.sequences[si]
        cfg = self.config
        pts, rows, age = self._accumulate(si, k, range(k, k - cfg.history, -1))
        # a source without Doppler or strength (a TI cloud without velocity) has NaN there: no evidence
        pts[:, 2:4] = np.nan_to_num(pts[:, 2:4], nan=0.0)
        n_query = seq.frame(k).stop - seq.frame(k).start
        sample = {
            "points": torch.from_numpy(np.column_stack([pts, age]).astype(np.float32)),
            "n_query": n_query,
            "labels": torch.from_numpy(seq.labels[seq.frame(k)]),
            "surface": torch.from_numpy(self.surface(si, k)),
            "sequence": si,
            "frame": k,
            "ego": seq.ego,
        }
        if self.use_camera:
            img = _resize_nearest(seq.images[k], cfg.image_scale)
            sample["image"] = torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1))).float() / 255.0
            if seq.semantic is not None:
                sample["semantic"] = torch.from_numpy(_resize_nearest(seq.semantic[k], cfg.image_scale).astype(np.int64))
            sample["rays"] = torch.from_numpy(self._camera_rays(si))
            sample["camera_origin"] = torch.from_numpy(seq.cam_to_radar[:3, 3].astype(np.float32))
        return sample


def collate(samples: list[dict]) -> dict:
    """Stack a list of samples into a batch.

    Points of all samples are concatenated: ``points`` (N, 5) with ``batch`` (N,) the sample
    index; ``query`` (M,) indexes the rows to classify (each sample's current frame) and
    ``labels`` (M,) their classes. Images (B, 3, H, W), ``semantic`` (B, H, W), ``rays``
    (B, h, w, 3), ``camera_origin`` (B, 3), ``surface`` (B, H_bev, W_bev).
    """
    points, batch, query = [], [], []
    start = 0
    for b, s in enumerate(samples):
        n = len(s["points"])
        points.append(s["points"])
        batch.append(torch.full((n,), b, dtype=torch.long))
        query.append(torch.arange(start, start + s["n_query"]))
        start += n
    out = {
        "points": torch.cat(points) if points else torch.zeros(0, len(POINT_FEATURES)),
        "batch": torch.cat(batch),
        "query": torch.cat(query),
        "labels": torch.cat([s["labels"] for s in samples]),
        "surface": torch.stack([s["surface"] for s in samples]),
        "size": len(samples),
        "ego": [s["ego"] for s in samples],
        "frame": [(s["sequence"], s["frame"]) for s in samples],
    }
    for key in ("image", "semantic", "rays", "camera_origin"):
        if all(key in s for s in samples):
            out[key] = torch.stack([s[key] for s in samples])
    return out
