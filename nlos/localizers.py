"""One interface for every pedestrian localizer: what it reads of a radar frame, what it returns.

A localizer maps one frame's :class:`FrameInputs` to :class:`~nlos.tracer.Estimates`, both in
the radar frame of that frame (m, m/s). The four the project scores:

* :class:`Proposed`: the physics-guided tracer (paper Sec. 4.5) on the model's point classes and
  reflector map;
* :class:`FixedGeometry`: the same tracer with the known walls instead of the map;
* :class:`Scheiner`: moving points mirrored across the known walls (Scheiner et al.);
* :class:`Park`: moving points mirrored across walls from the camera's road layout (Park et al.).

Each names the inputs it needs (``needs``); :func:`can_run` says whether a frame has them. The
learned stage comes first: :func:`predict` runs a point classifier on one sample, and
:func:`locate` runs it and then a localizer on its classes (the method: what the bench, the
sweeps, the closed loop and the README example call).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np
import torch

from .baselines.park import ParkConfig, park
from .baselines.scheiner import ScheinerConfig, scheiner
from .bev import BevConfig
from .data import Sample, collate
from .tracer import Estimates, TracerConfig, trace, trace_with_walls

__all__ = ["CameraView", "FrameInputs", "Localizer", "Proposed", "FixedGeometry", "Scheiner", "Park", "can_run",
           "predict", "Located", "locate"]


@dataclass
class CameraView:
    """The front camera as a layout-reading localizer sees it: per-cell ``semantic`` classes
    (h, w), their viewing ``rays`` (h, w, 3) and the camera ``origin`` (3,) in the radar frame,
    and the ground's height ``ground_z`` there (m)."""

    semantic: np.ndarray
    rays: np.ndarray
    origin: np.ndarray
    ground_z: float


@dataclass
class FrameInputs:
    """Everything a localizer may read of one radar frame (its radar frame, m and m/s).

    ``xy`` (n, 2) and ``doppler`` (n,, approaching positive): the frame's points;
    ``radar_velocity`` (2,): the radar's own velocity from odometry (None without odometry);
    ``classes`` (n,) and ``surface`` (H, W): a point classifier's classes and reflector
    probability map (None until :func:`predict` ran); ``walls`` (r, 4) and ``normals`` (r, 2):
    known reflector segments (None where unknown); ``camera``: None without a camera."""

    xy: np.ndarray
    doppler: np.ndarray
    radar_velocity: np.ndarray | None = None
    classes: np.ndarray | None = None
    surface: np.ndarray | None = None
    walls: np.ndarray | None = None
    normals: np.ndarray | None = None
    camera: CameraView | None = None

    @property
    def radar_speed(self) -> float | None:
        """The radar's speed (m/s; None without odometry)."""
        return None if self.radar_velocity is None else float(np.hypot(*self.radar_velocity))


class Localizer(Protocol):
    """Pedestrian estimates of one frame; ``needs``: the :class:`FrameInputs` fields it reads
    that may be None."""

    needs: ClassVar[tuple[str, ...]]

    def __call__(self, frame: FrameInputs) -> Estimates: ...


def can_run(localizer: Localizer, frame: FrameInputs) -> bool:
    """Whether ``frame`` holds every input ``localizer`` needs."""
    return all(getattr(frame, name) is not None for name in localizer.needs)


def _require(localizer: Localizer, frame: FrameInputs) -> None:
    missing = [name for name in localizer.needs if getattr(frame, name) is None]
    if missing:
        raise ValueError(f"{type(localizer).__name__} needs the frame's {', '.join(missing)}")


@dataclass(frozen=True)
class Proposed:
    """The physics-guided tracer on the predicted classes and surface map (grid ``bev``)."""

    bev: BevConfig
    cfg: TracerConfig = TracerConfig()
    needs: ClassVar[tuple[str, ...]] = ("classes", "surface")

    def __call__(self, frame: FrameInputs) -> Estimates:
        _require(self, frame)
        return trace(frame.xy, frame.classes, frame.surface, self.bev, self.cfg, frame.doppler, frame.radar_speed)


@dataclass(frozen=True)
class FixedGeometry:
    """The tracer on the predicted classes with the known walls as reflectors."""

    cfg: TracerConfig = TracerConfig()
    needs: ClassVar[tuple[str, ...]] = ("classes", "walls", "normals")

    def __call__(self, frame: FrameInputs) -> Estimates:
        _require(self, frame)
        return trace_with_walls(frame.xy, frame.classes, frame.walls, frame.normals, self.cfg, frame.doppler, frame.radar_speed)


@dataclass(frozen=True)
class Scheiner:
    """Scheiner et al.: moving points (odometry-compensated Doppler) mirrored across known walls."""

    cfg: ScheinerConfig = ScheinerConfig()
    needs: ClassVar[tuple[str, ...]] = ("walls", "normals")

    def __call__(self, frame: FrameInputs) -> Estimates:
        _require(self, frame)
        return scheiner(frame.xy, frame.doppler, frame.radar_velocity, frame.walls, frame.normals, self.cfg)


@dataclass(frozen=True)
class Park:
    """Park et al.: moving points mirrored across the walls the camera's road layout shows."""

    cfg: ParkConfig = ParkConfig()
    needs: ClassVar[tuple[str, ...]] = ("camera",)

    def __call__(self, frame: FrameInputs) -> Estimates:
        _require(self, frame)
        cam = frame.camera
        return park(frame.xy, frame.doppler, frame.radar_velocity, cam.semantic, cam.rays, cam.origin, cam.ground_z, self.cfg)


def predict(model: torch.nn.Module, sample: Sample) -> tuple[np.ndarray, np.ndarray | None]:
    """A point classifier on one sample (:class:`nlos.data.FrameDataset`'s): the classes (n,) of
    the sample's query points (its newest frame's) and the reflector probability map (H, W;
    None for a model without a surface head)."""
    with torch.no_grad():
        out = model(collate([sample]))
    surface = None if out.surface_logits is None else torch.sigmoid(out.surface_logits[0]).numpy()
    return out.point_logits.argmax(1).numpy(), surface


@dataclass
class Located:
    """:func:`locate`'s result: the frame with the model's ``classes`` and ``surface`` filled
    in, the localizer's estimates, and the two stages' wall times (s)."""

    frame: FrameInputs
    estimates: Estimates
    learn_s: float
    trace_s: float


def locate(model: torch.nn.Module, sample: Sample, frame: FrameInputs, localizer: Localizer) -> Located:
    """The method on one frame: :func:`predict` on ``sample`` (whose query points are
    ``frame``'s points, in order), then ``localizer`` (:class:`Proposed` for the paper's method)
    on the predicted classes and map."""
    t0 = time.perf_counter()
    classes, surface = predict(model, sample)
    learn_s = time.perf_counter() - t0
    frame = dataclasses.replace(frame, classes=classes, surface=surface)
    t0 = time.perf_counter()
    estimates = localizer(frame)
    return Located(frame, estimates, learn_s, time.perf_counter() - t0)
