"""The realism report: point-cloud statistics of a dataset beside the paper's real-data figures.

Definitions (also in ``docs/dataset.md``):

* **points per frame**: detected radar points divided by frames.
* **class share**: fraction of all points with each label id.
* **clutter ratio**: fraction of the points of a condition (ego-static / ego-dynamic) labelled 0.
* **surface coverage**: reflectors are cut into 0.5 m bins; a bin is *observable* in a frame when
  its centre faces the radar, lies within the radar's range and field of view, and the ray from
  the radar to it crosses no other reflector. Each 1st-bounce-surface point (label 4) goes to the
  nearest observable bin within 0.5 m. Coverage is the fraction of observable bins that got at
  least one point, averaged over frames with observable bins.
* **surface concentration**: the Herfindahl index ``sum_b s_b^2`` of the shares ``s_b`` of
  assigned surface points per bin (1 when all fall into one bin, ``1 / n`` when they spread evenly
  over ``n`` bins), averaged over frames with assigned points.
"""

from __future__ import annotations

import math
from typing import Iterable, Protocol

import numpy as np

from .conflict import CONFLICT_KINDS
from .geometry import crosses_any, to_world
from .labels import Label

__all__ = ["PAPER", "BIN", "Recording", "surface_metrics", "realism_report", "HIDDEN_ROLES", "window_report"]

#: Pedestrian roles that start hidden and whose NLOS window the report measures: the paper
#: sampler's hidden roles and every conflict kind (background and line-of-sight roles are left out).
HIDDEN_ROLES = ("nlos_left", "nlos_right", *CONFLICT_KINDS)

#: The paper's real-data figures (supp. Tables 3 and 5; 2,853,228 points over 12,539 frames).
PAPER = {
    "points_per_frame": 2_853_228 / 12_539,
    "class_share": {"0": 0.2483, "1": 0.2049, "2": 0.0312, "3": 0.0413, "4": 0.3618, "5": 0.1125},
    "clutter_ratio": {"static": 0.138, "dynamic": 0.316},
    "surface_coverage": {"static": 0.478, "dynamic": 0.412},
    "surface_concentration": {"static": 0.135, "dynamic": 0.213},
}
BIN = 0.5  # m, reflector bin length and assignment distance


def _bins(reflectors: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bin centres (b, 2), their reflector (b,) and normal (b, 2)."""
    p0, p1 = reflectors[:, :2], reflectors[:, 2:]
    n = np.maximum(np.ceil(np.linalg.norm(p1 - p0, axis=1) / BIN).astype(np.int64), 1)
    seg = np.repeat(np.arange(len(reflectors)), n)
    within = np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n)
    frac = (within + 0.5) / n[seg]
    return p0[seg] + frac[:, None] * (p1[seg] - p0[seg]), seg, normals[seg]


def surface_metrics(
    reflectors: np.ndarray,
    normals: np.ndarray,
    radar_pose: np.ndarray,
    surface_xy: list[np.ndarray],
    max_range: float,
    fov_deg: float,
) -> tuple[list[float], list[float]]:
    """Per-frame surface coverage and concentration of one scenario.

    Args:
        reflectors: (r, 4) segments, normals (r, 2), world. radar_pose: (F, 3) ``[x, y, yaw]``.
        surface_xy: per frame, the world positions (k, 2) of the 1st-bounce-surface points.
    Returns:
        coverage per frame with observable bins; concentration per frame with assigned points.
    """
    centre, seg, normal = _bins(reflectors, normals)
    probe = centre + 0.01 * normal  # just in front of the face, so its own segment does not block
    coverage, concentration = [], []
    fov = math.radians(fov_deg)
    last_pose, observable = None, None
    for pose, pts in zip(radar_pose, surface_xy):
        if last_pose is None or not np.allclose(pose, last_pose):
            rel = centre - pose[:2]
            dist = np.linalg.norm(rel, axis=1)
            az = np.angle(np.exp(1j * (np.arctan2(rel[:, 1], rel[:, 0]) - pose[2])))
            facing = np.sum(normal * -rel, axis=1) > 0
            cand = np.nonzero(facing & (dist < max_range) & (np.abs(az) <= fov))[0]
            blocked = crosses_any(np.broadcast_to(pose[:2], (len(cand), 2)), probe[cand], reflectors[:, :2], reflectors[:, 2:])
            observable = cand[~blocked]
            last_pose = pose
        if len(observable) == 0:
            continue
        hits = np.zeros(len(observable))
        if len(pts):
            d = np.linalg.norm(pts[:, None] - centre[observable][None], axis=2)  # points x bins
            nearest = np.argmin(d, axis=1)
            close = d[np.arange(len(pts)), nearest] <= BIN
            hits = np.bincount(nearest[close], minlength=len(observable)).astype(float)
        coverage.append(float(np.mean(hits > 0)))
        if hits.sum() > 0:
            share = hits / hits.sum()
            concentration.append(float(np.sum(share**2)))
    return coverage, concentration


class Recording(Protocol):
    """What the report reads of one recording (:class:`nlos.datasets.Recording` is one).

    ``labels`` (N,) class ids, -1 unknown (counted apart, in no share); ``offsets`` (F + 1,);
    ``points`` (N, >= 2) in the radar frame, ``[x, y, ...]`` (m); :meth:`radar_trajectory` (F, 3)
    ``[x, y, yaw]`` world; ``reflectors`` (r, 4) and ``reflector_normal`` (r, 2) world, or None
    where the walls are unknown (no surface figures); ``ego`` ``"static"``/``"dynamic"`` or None
    (in the totals only); ``max_range`` (m) and ``fov_deg`` (the half-angle) of the radar.
    """

    ego: str | None
    labels: np.ndarray
    offsets: np.ndarray
    points: np.ndarray
    reflectors: np.ndarray | None
    reflector_normal: np.ndarray | None

    @property
    def max_range(self) -> float: ...

    @property
    def fov_deg(self) -> float: ...

    def radar_trajectory(self) -> np.ndarray: ...


def realism_report(recordings: Iterable[Recording]) -> dict:
    """The report over recordings; per-ego figures are NaN where a condition has no frames."""
    counts = {"static": np.zeros(6), "dynamic": np.zeros(6)}
    frames = {"static": 0, "dynamic": 0}
    every = {"static": 0, "dynamic": 0}  # points of any label, unknown ones too
    cov = {"static": [], "dynamic": []}
    conc = {"static": [], "dynamic": []}
    total, n_frames, n_scen, unknown = np.zeros(6), 0, 0, 0
    for r in recordings:
        n_scen += 1
        known = r.labels >= 0
        c = np.bincount(r.labels[known], minlength=6)[:6]
        unknown += int((~known).sum())
        total += c
        n = len(r.offsets) - 1
        n_frames += n
        if r.ego not in counts:
            continue
        counts[r.ego] += c
        every[r.ego] += len(r.labels)
        frames[r.ego] += n
        if r.reflectors is None or r.reflector_normal is None:
            continue
        surf = []
        pose = r.radar_trajectory()
        for k in range(n):
            sl = slice(r.offsets[k], r.offsets[k + 1])
            xy = r.points[sl, :2][r.labels[sl] == Label.FIRST_SURFACE].astype(float)
            surf.append(to_world(xy, pose[k, :2], pose[k, 2]))
        cv, cc = surface_metrics(r.reflectors, r.reflector_normal, pose, surf, r.max_range, r.fov_deg)
        cov[r.ego] += cv
        conc[r.ego] += cc

    def mean(v):
        return float(np.mean(v)) if len(v) else float("nan")

    def ratio(c):
        return float(c[0] / c.sum()) if c.sum() else float("nan")

    return {
        "scenarios": n_scen,
        "frames": n_frames,
        "points": int(total.sum()),
        "unlabelled_points": unknown,
        "points_per_frame": float((total.sum() + unknown) / n_frames) if n_frames else float("nan"),
        "points_per_frame_by_ego": {e: float(every[e] / frames[e]) if frames[e] else float("nan") for e in counts},
        "class_share": {str(i): float(total[i] / total.sum()) if total.sum() else float("nan") for i in range(6)},
        "clutter_ratio": {e: ratio(counts[e]) for e in counts},
        "surface_coverage": {e: mean(cov[e]) for e in cov},
        "surface_concentration": {e: mean(conc[e]) for e in conc},
    }


def window_report(windows: Iterable[dict]) -> dict:
    """The physical NLOS lead of the hidden pedestrians (:data:`HIDDEN_ROLES`) of scenarios, from
    the version-2 truth each scenario's ``window`` holds (its keys: ``kinds``, ``t_first_nlos``,
    ``t_emerge``, ``t_end``, ``nlos_frames``): :func:`sim.window.lead_summary` of their leads plus
    ``scenarios`` and ``nlos_pedestrian_frames`` (hidden frames with an NLOS observation)."""
    from .window import lead_summary, leads

    lead, frames, n = [], 0, 0
    for w in windows:
        n += 1
        keep = np.array([k in HIDDEN_ROLES for k in w["kinds"]], dtype=bool)
        if not keep.any():
            continue
        lead.append(leads(np.asarray(w["t_first_nlos"])[keep], np.asarray(w["t_emerge"])[keep], w["t_end"]))
        frames += int(np.asarray(w["nlos_frames"])[keep].sum())
    return {"scenarios": n, "nlos_pedestrian_frames": frames, **lead_summary(np.concatenate(lead) if lead else np.zeros(0))}
