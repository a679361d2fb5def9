"""Multi-target tracking over the localizer's per-frame estimates, and time to collision.

The tracer (:mod:`nlos.tracer`) gives, per radar frame, pedestrian estimates in that frame's radar
frame: direct (1st-bounce clusters) and mirrored (3rd-bounce clusters reflected across a wall).
:class:`Tracker` moves them into a fixed frame with the ego's *odometry* radar pose (as the data
pipeline compensates ego motion; never the true pose) and runs one constant-velocity Kalman filter
per pedestrian: state ``[x, y, vx, vy]`` (m, m/s, odometry world frame), process noise from a
white-noise acceleration of spectral density ``q`` (m^2/s^3), measurement noise by source (mirrored
estimates carry the reflector's error too). Estimates are assigned to tracks by the Hungarian
method on the squared Mahalanobis distance, inside a chi-square gate. A track is born tentative
from an estimate no track took, confirmed after M hits in its first N frames (else dropped), and
dies after K consecutive misses or once it leaves the field of view.

:func:`time_to_collision` predicts tracks at constant velocity against the ego's planned
:class:`sim.route.Trajectory` (route and speed profile, same world frame) and returns the first
time the ego's rectangle and a pedestrian disc overlap; :func:`warning` thresholds it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from sim.geometry import to_local, to_world
from sim.route import Trajectory
from sim.schema import FieldError, Schema, spec

from .metrics import gated_assignment
from .tracer import SOURCE_MIRRORED

__all__ = ["TrackerConfig", "TrackFrame", "Tracker", "constant_velocity", "mahalanobis", "kalman_update", "Footprint",
           "time_to_collision", "warning", "NO_UPDATE"]

#: ``source`` of a track that no estimate updated in a frame (it coasted on its prediction).
NO_UPDATE = 0


@dataclass(frozen=True)
class TrackerConfig(Schema):
    """Filter, gate and track management; defaults for a 10 Hz radar and walking pedestrians.

    ``acceleration_psd``: spectral density ``q`` of the white-noise acceleration (m^2/s^3; 0.5 lets
    a walker change speed by about 0.7 m/s within a second). ``sigma_direct`` / ``sigma_mirrored``:
    standard deviation (m, per axis) of a direct / mirrored estimate (about the localizer's LOS and
    NLOS errors). ``initial_speed_sd``: prior standard deviation (m/s) of a new track's velocity
    (mean zero). ``gate_probability``: the chi-square gate (2 degrees of freedom) holds a true
    estimate with this probability. ``confirm_hits`` of the first ``confirm_window`` frames (M of
    N, birth frame included) confirm a track; ``max_misses`` (K) consecutive misses end a
    confirmed one. Field of view (radar frame of the current odometry pose): a track farther than
    ``max_range`` (m) or more than ``half_fov_deg`` off boresight ends. By default no azimuth
    ends a track: mirrored estimates place hidden pedestrians outside the radar's own +/-60 deg
    sector, and a driving ego keeps seeing the pedestrians it passes (through walls and at the
    sector's edge) after they leave it; a 90 deg limit lost 8 % of the LOS pedestrian-frames of
    the ego-dynamic held-out scenarios (benchmarks/tracking.py).
    """

    acceleration_psd: float = spec(0.5, gt=0.0, max=100.0)
    sigma_direct: float = spec(0.35, gt=0.0, max=10.0)
    sigma_mirrored: float = spec(0.6, gt=0.0, max=10.0)
    initial_speed_sd: float = spec(1.5, gt=0.0, max=50.0)
    gate_probability: float = spec(0.99, gt=0.0, lt=1.0)
    confirm_hits: int = spec(2, min=1, max=100)
    confirm_window: int = spec(3, min=1, max=100)
    max_misses: int = spec(5, min=1, max=1000)
    max_range: float = spec(20.0, gt=0.0, max=1000.0)
    half_fov_deg: float = spec(180.0, gt=0.0, max=180.0)

    def _check(self) -> None:
        if self.confirm_hits > self.confirm_window:
            raise FieldError("confirm_hits", f"M = {self.confirm_hits} hits cannot fit in N = {self.confirm_window} frames")

    @property
    def gate(self) -> float:
        """Squared Mahalanobis distance of the gate."""
        return float(chi2.ppf(self.gate_probability, 2))

    def measurement_variance(self, source: np.ndarray) -> np.ndarray:
        """Per-axis variance (e,) m^2 of estimates with tracer ``source`` codes (e,)."""
        return np.where(np.asarray(source) == SOURCE_MIRRORED, self.sigma_mirrored**2, self.sigma_direct**2)


def constant_velocity(dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Transition ``F`` (4, 4) and process noise ``Q`` (4, 4) over ``dt`` (s) for ``[x, y, vx, vy]``
    driven by white acceleration noise of spectral density ``q`` (m^2/s^3)."""
    eye = np.eye(2)
    f = np.block([[eye, dt * eye], [np.zeros((2, 2)), eye]])
    qm = q * np.block([[dt**3 / 3 * eye, dt**2 / 2 * eye], [dt**2 / 2 * eye, dt * eye]])
    return f, qm


def mahalanobis(position: np.ndarray, cov: np.ndarray, z: np.ndarray, r_var: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distances (n, e) of estimates ``z`` (e, 2) with isotropic variances
    ``r_var`` (e,) from predicted positions (n, 2) with covariances ``cov`` (n, 2, 2)."""
    y = z[None, :, :] - position[:, None, :]  # n x e x 2
    a = cov[:, None, 0, 0] + r_var[None, :]
    b = np.broadcast_to(cov[:, None, 0, 1], a.shape)
    c = cov[:, None, 1, 1] + r_var[None, :]
    # the inverse of the 2 x 2 innovation covariance [[a, b], [b, c]] in closed form
    return (c * y[..., 0] ** 2 - 2 * b * y[..., 0] * y[..., 1] + a * y[..., 1] ** 2) / (a * c - b * b)


def kalman_update(x: np.ndarray, p: np.ndarray, z: np.ndarray, r_var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position updates of states (m, 4) and covariances (m, 4, 4) with estimates (m, 2) of
    isotropic variance (m,); Joseph form, so the covariances stay symmetric positive definite."""
    r = r_var[:, None, None] * np.eye(2)
    s = p[:, :2, :2] + r
    k = p[:, :, :2] @ np.linalg.inv(s)  # m x 4 x 2
    x = x + np.einsum("mij,mj->mi", k, z - x[:, :2])
    i_kh = np.eye(4) - np.concatenate([k, np.zeros_like(k)], axis=2)  # I - K H with H = [I 0]
    p = i_kh @ p @ i_kh.transpose(0, 2, 1) + k @ r @ k.transpose(0, 2, 1)
    return x, p


@dataclass(frozen=True)
class TrackFrame:
    """The live tracks after one frame (n rows), odometry world frame.

    ``state``: (n, 4) ``[x, y, vx, vy]`` (m, m/s); ``covariance``: (n, 4, 4); ``ids``: (n,);
    ``confirmed``: (n,); ``source``: (n,) the source of each track's last update (tracer codes);
    ``updated``: (n,) whether an estimate updated it in this frame; ``misses``: (n,) consecutive
    frames without one. What the tracker reports (:attr:`reported`): the confirmed tracks, coasting
    or not, and the tentative ones an estimate updated in this frame.
    """

    time: float
    state: np.ndarray
    covariance: np.ndarray
    ids: np.ndarray
    confirmed: np.ndarray
    source: np.ndarray
    updated: np.ndarray
    misses: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def reported(self) -> np.ndarray:
        """(n,) the tracks the tracker reports in this frame. A tentative track updated now stands on
        this frame's estimate, as the raw estimates would; confirmation decides whether a track
        may coast through frames without one (false alarms do not), so tracking can fill the
        gaps of the per-frame estimates without hiding the first frames of a pedestrian."""
        return self.confirmed | self.updated

    @property
    def position(self) -> np.ndarray:
        return self.state[:, :2]

    @property
    def velocity(self) -> np.ndarray:
        return self.state[:, 2:]


class Tracker:
    """Tracks of one recording, fed frame by frame in time order (:meth:`step`).

    ``history(track_id)`` keeps every track's filtered states, dead tracks included.
    """

    #: The per-track arrays, one row per live track.
    _PER_TRACK = ("x", "p", "ids", "age", "hits", "misses", "confirmed", "source")

    def __init__(self, config: TrackerConfig = TrackerConfig()):
        self.config = config
        self._gate = config.gate
        self.time: float | None = None
        self.x = np.zeros((0, 4))
        self.p = np.zeros((0, 4, 4))
        self.ids = np.zeros(0, dtype=np.int64)
        self.age = np.zeros(0, dtype=np.int64)  # frames since birth, the birth frame being 1
        self.hits = np.zeros(0, dtype=np.int64)
        self.misses = np.zeros(0, dtype=np.int64)
        self.confirmed = np.zeros(0, dtype=bool)
        self.source = np.zeros(0, dtype=np.int64)
        self._next_id = 0
        self._history: dict[int, list[tuple]] = {}

    def step(self, time: float, radar_pose: np.ndarray, position: np.ndarray, source: np.ndarray) -> TrackFrame:
        """Predict to ``time`` (s), assign and update, manage births and deaths.

        Args:
            radar_pose: ``[x, y, yaw]`` (3,) the odometry radar pose (m, rad); not finite: the
                frame cannot be placed and the tracks only coast (the frame does not count for
                birth or death).
            position: (e, 2) estimates in this frame's radar frame (m). source: (e,) tracer codes.
        """
        cfg = self.config
        dt = 0.0 if self.time is None else float(time) - self.time
        if dt < 0:
            raise ValueError(f"frames must come in time order: {time} s after {self.time} s")
        self.time = float(time)
        f, q = constant_velocity(dt, cfg.acceleration_psd)
        self.x = self.x @ f.T
        self.p = f @ self.p @ f.T + q
        pose = np.asarray(radar_pose, dtype=np.float64)
        updated = np.zeros(len(self.ids), dtype=bool)
        if np.isfinite(pose).all():
            z = to_world(np.asarray(position, dtype=np.float64).reshape(-1, 2), pose[:2], pose[2])
            source = np.asarray(source, dtype=np.int64).reshape(-1)
            r_var = cfg.measurement_variance(source)
            d2 = mahalanobis(self.x[:, :2], self.p[:, :2, :2], z, r_var)
            ti, zi = gated_assignment(d2, self._gate)
            self.x[ti], self.p[ti] = kalman_update(self.x[ti], self.p[ti], z[zi], r_var[zi])
            self.source[ti] = source[zi]
            updated[ti] = True
            self.hits += updated
            self.misses = np.where(updated, 0, self.misses + 1)
            # an estimate of the other source inside the gate of a track updated now is a second
            # view of that pedestrian (a direct and a mirrored estimate the tracer did not merge)
            # far more often than a new one: no birth. One of the same source is another pedestrian
            # beside it (the tracer merges one source's estimates of one pedestrian): born.
            other_view = (d2 <= self._gate) & updated[:, None] & (self.source[:, None] != source[None, :])
            free = ~np.isin(np.arange(len(z)), zi) & ~np.any(other_view, axis=0)
            self._birth(z[free], source[free], r_var[free])
            updated = np.concatenate([updated, np.ones(int(free.sum()), dtype=bool)])
            self.age += 1
            outside = self._outside(pose)
        else:
            outside = np.zeros(len(self.ids), dtype=bool)
        self.confirmed |= self.hits >= cfg.confirm_hits
        hopeless = ~self.confirmed & (self.hits + cfg.confirm_window - self.age < cfg.confirm_hits)
        keep = ~(hopeless | (self.misses >= cfg.max_misses) | outside)
        for tid, st, src, up in zip(self.ids[keep], self.x[keep], self.source[keep], updated[keep]):
            self._history[int(tid)].append((self.time, *st, int(src) if up else NO_UPDATE))
        for name in self._PER_TRACK:
            setattr(self, name, getattr(self, name)[keep])
        return TrackFrame(self.time, self.x.copy(), self.p.copy(), self.ids.copy(), self.confirmed.copy(),
                          self.source.copy(), updated[keep], self.misses.copy())

    def _birth(self, z: np.ndarray, source: np.ndarray, r_var: np.ndarray) -> None:
        """Tentative tracks at estimates (b, 2), at rest with the prior speed uncertainty."""
        b = len(z)
        p0 = np.zeros((b, 4, 4))
        p0[:, 0, 0] = p0[:, 1, 1] = r_var
        p0[:, 2, 2] = p0[:, 3, 3] = self.config.initial_speed_sd**2
        new_ids = np.arange(self._next_id, self._next_id + b)
        self._next_id += b
        self._history.update({int(t): [] for t in new_ids})
        born = {"x": np.column_stack([z, np.zeros((b, 2))]), "p": p0, "ids": new_ids, "age": np.zeros(b, dtype=np.int64),
                "hits": np.ones(b, dtype=np.int64), "misses": np.zeros(b, dtype=np.int64), "confirmed": np.zeros(b, dtype=bool),
                "source": source}
        for name in self._PER_TRACK:
            setattr(self, name, np.concatenate([getattr(self, name), born[name]]))

    def _outside(self, pose: np.ndarray) -> np.ndarray:
        """(n,) whether each track lies outside the field of view of radar pose ``pose``."""
        local = to_local(self.x[:, :2], pose[:2], pose[2])
        rng = np.hypot(local[:, 0], local[:, 1])
        azimuth = np.arctan2(local[:, 1], local[:, 0])
        return (rng > self.config.max_range) | (np.abs(azimuth) > math.radians(self.config.half_fov_deg))

    def history(self, track_id: int) -> np.ndarray:
        """(m, 6) ``[time, x, y, vx, vy, source]`` of a track's frames (source 0: coasted)."""
        return np.array(self._history[int(track_id)], dtype=np.float64).reshape(-1, 6)

    @property
    def track_ids(self) -> list[int]:
        """Every track ever started, in order of birth."""
        return list(self._history)


# --- time to collision ------------------------------------------------------------------------


@dataclass(frozen=True)
class Footprint(Schema):
    """The ego's rectangle (m): ``length`` x ``width``, heading along the route; the route's point
    (the rear-axle centre, as in :class:`sim.actors.EgoSpec`) lies ``rear_overhang`` ahead of the
    rear edge, on the centre line."""

    length: float = spec(4.5, gt=0.0, max=50.0)
    width: float = spec(1.8, gt=0.0, max=10.0)
    rear_overhang: float = spec(1.0, min=0.0, max=50.0)

    def _check(self) -> None:
        if self.rear_overhang > self.length:
            raise FieldError("rear_overhang", f"{self.rear_overhang} m exceeds the length {self.length} m")


def _overlap(ego: Trajectory, footprint: Footprint, t: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """Whether discs of ``radius`` (m) at ``centre`` (..., 2) touch the ego's rectangle at times
    ``t`` (...) s (world frame)."""
    pos, heading, _, _ = ego.state(t)
    u = np.stack([np.cos(heading), np.sin(heading)], -1)
    box = pos + (footprint.length / 2 - footprint.rear_overhang) * u  # rectangle centre
    d = centre - box
    along = d[..., 0] * u[..., 0] + d[..., 1] * u[..., 1]
    across = -d[..., 0] * u[..., 1] + d[..., 1] * u[..., 0]
    gx = np.maximum(np.abs(along) - footprint.length / 2, 0.0)
    gy = np.maximum(np.abs(across) - footprint.width / 2, 0.0)
    return gx**2 + gy**2 <= radius**2


def time_to_collision(ego: Trajectory, now: float, position: np.ndarray, velocity: np.ndarray,
                      footprint: Footprint = Footprint(), radius: float = 0.3, horizon: float = 5.0,
                      step: float = 0.05, tolerance: float = 1e-4) -> np.ndarray:
    """Time (s) until each pedestrian, moving at constant velocity, first touches the ego.

    Args:
        ego: the ego's planned route and speed profile, world frame; ``now`` (s) is the current
            time on its clock.
        position, velocity: (n, 2) pedestrians at ``now`` (tracks: m, m/s, same world frame).
        radius: the pedestrian disc (m). horizon: how far ahead to look (s).
        step: sampling interval (s) of the search; the first overlapping sample is refined by
            bisection to ``tolerance`` (s). A contact shorter than ``step`` can fall between samples.
    Returns:
        (n,) s; 0 when already touching, ``inf`` when no contact within ``horizon``.
    """
    position = np.asarray(position, dtype=np.float64).reshape(-1, 2)
    velocity = np.asarray(velocity, dtype=np.float64).reshape(-1, 2)
    n = len(position)
    tau = np.append(np.arange(0.0, horizon, step), horizon)  # T
    ped = position[:, None, :] + velocity[:, None, :] * tau[None, :, None]  # n x T x 2
    hit = _overlap(ego, footprint, now + np.broadcast_to(tau, (n, len(tau))), ped, radius)
    ttc = np.full(n, np.inf)
    first = np.argmax(hit, axis=1)
    found = hit[np.arange(n), first]
    ttc[found & (first == 0)] = 0.0
    refine = np.flatnonzero(found & (first > 0))
    lo, hi = tau[first[refine] - 1], tau[first[refine]]
    # bisection: lo stays apart, hi touching
    for _ in range(max(1, math.ceil(math.log2(step / tolerance)))):
        mid = (lo + hi) / 2
        touch = _overlap(ego, footprint, now + mid, position[refine] + velocity[refine] * mid[:, None], radius)
        hi, lo = np.where(touch, mid, hi), np.where(touch, lo, mid)
    ttc[refine] = hi
    return ttc


def warning(ttc: np.ndarray, threshold: float) -> np.ndarray:
    """Whether each time to collision (s) falls under ``threshold`` (s)."""
    return np.asarray(ttc) < threshold
