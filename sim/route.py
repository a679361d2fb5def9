"""Planar routes (lines joined by circular fillets) and piecewise-linear speed profiles.

Both ego vehicle and pedestrians move along a :class:`Route` at the speed of a
:class:`SpeedProfile`; :class:`Trajectory` combines them into poses, velocities and yaw rates
that are exact (closed form) at any time, so Doppler and finite differences agree.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["Route", "SpeedProfile", "Trajectory"]


@dataclass(frozen=True)
class Route:
    """A curve of straight pieces and circular arcs, parametrised by arc length ``s`` (m).

    Arrays per piece: ``start_s``, ``length``, ``kind`` (0 line, 1 arc), ``p0`` (start point),
    ``heading0`` (start heading, rad), ``turn`` (signed curvature 1/m, 0 for lines).
    """

    start_s: np.ndarray
    length: np.ndarray
    p0: np.ndarray
    heading0: np.ndarray
    turn: np.ndarray

    @staticmethod
    def from_waypoints(points: np.ndarray, corner_radius: float = 0.0) -> "Route":
        """Polyline through ``points`` (n, 2) with corners rounded to ``corner_radius`` (m).

        The radius shrinks where the neighbouring pieces are too short to hold the fillet.
        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError(f"route needs at least two (x, y) waypoints, got shape {pts.shape}")
        seg = np.diff(pts, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        if np.any(seg_len < 1e-9):
            raise ValueError("route waypoints must be distinct consecutive points")
        dirs = seg / seg_len[:, None]
        headings = np.arctan2(dirs[:, 1], dirs[:, 0])
        # tangent length of each interior corner's fillet
        turn_angle = np.angle(np.exp(1j * (headings[1:] - headings[:-1])))
        tan_half = np.tan(np.abs(turn_angle) / 2)
        radius = np.full(len(turn_angle), float(corner_radius))
        tangent = radius * tan_half
        avail = np.minimum(seg_len[:-1], seg_len[1:]) / 2
        too_long = tangent > avail
        radius = np.where(too_long & (tan_half > 0), avail / np.maximum(tan_half, 1e-12), radius)
        tangent = radius * tan_half
        cut_start = np.concatenate([[0.0], tangent])
        cut_end = np.concatenate([tangent, [0.0]])

        # headings accumulated through the turns stay continuous across +/-pi
        cum_heading = headings[0] + np.concatenate([[0.0], np.cumsum(turn_angle)])
        start_s, length, p0, heading0, turn = [], [], [], [], []
        s = 0.0
        for i in range(len(seg)):
            line_len = seg_len[i] - cut_start[i] - cut_end[i]
            if line_len > 1e-12:
                start_s.append(s), length.append(line_len), p0.append(pts[i] + dirs[i] * cut_start[i])
                heading0.append(cum_heading[i]), turn.append(0.0)
                s += line_len
            if i < len(turn_angle) and radius[i] > 0 and abs(turn_angle[i]) > 1e-12:
                arc_len = radius[i] * abs(turn_angle[i])
                start_s.append(s), length.append(arc_len), p0.append(pts[i + 1] - dirs[i] * tangent[i])
                heading0.append(cum_heading[i]), turn.append(np.sign(turn_angle[i]) / radius[i])
                s += arc_len
        return Route(
            start_s=np.array(start_s),
            length=np.array(length),
            p0=np.array(p0).reshape(-1, 2),
            heading0=np.array(heading0),
            turn=np.array(turn),
        )

    @property
    def total_length(self) -> float:
        return float(self.start_s[-1] + self.length[-1])

    def tail(self, s: float) -> "Route":
        """The rest of the route from arc length ``s`` (m, clamped to the route), whose own arc
        length starts at 0 there: ``tail(s).evaluate(u)`` is ``evaluate(s + u)``."""
        s = float(np.clip(s, 0.0, self.total_length))
        i = int(np.clip(np.searchsorted(self.start_s, s, side="right") - 1, 0, len(self.start_s) - 1))
        pos, heading, _ = self.evaluate(np.array(s))
        return Route(
            start_s=np.concatenate([[0.0], self.start_s[i + 1:] - s]),
            length=np.concatenate([[self.start_s[i] + self.length[i] - s], self.length[i + 1:]]),
            p0=np.vstack([pos[None], self.p0[i + 1:]]),
            heading0=np.concatenate([[float(heading)], self.heading0[i + 1:]]),
            turn=self.turn[i:].copy(),
        )

    def evaluate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (..., 2), heading (...,) rad and signed curvature (...,) 1/m at arc length ``s``.

        ``s`` is clamped to the route, so points beyond its end stay at the end.
        """
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.total_length)
        i = np.clip(np.searchsorted(self.start_s, s, side="right") - 1, 0, len(self.start_s) - 1)
        ds = s - self.start_s[i]
        k = self.turn[i]
        h0 = self.heading0[i]
        heading = h0 + k * ds
        # exact for both: a line is the k -> 0 limit of the arc
        small = np.abs(k) < 1e-12
        safe_k = np.where(small, 1.0, k)
        dx = np.where(small, ds * np.cos(h0), (np.sin(heading) - np.sin(h0)) / safe_k)
        dy = np.where(small, ds * np.sin(h0), (np.cos(h0) - np.cos(heading)) / safe_k)
        pos = self.p0[i] + np.stack([dx, dy], -1)
        return pos, heading, k


@dataclass(frozen=True)
class SpeedProfile:
    """Speed (m/s) linear between knots ``(times[i], speeds[i])``, constant outside them.

    Time starts at 0: the first knot may not be earlier, and distances count from t = 0.
    """

    times: np.ndarray
    speeds: np.ndarray

    @staticmethod
    def constant(speed: float, start_time: float = 0.0) -> "SpeedProfile":
        """Standing until ``start_time`` (s), then moving at ``speed`` (m/s)."""
        if start_time <= 0:
            return SpeedProfile(np.array([0.0]), np.array([float(speed)]))
        eps = 1e-6
        return SpeedProfile(np.array([0.0, start_time, start_time + eps]), np.array([0.0, 0.0, float(speed)]))

    def __post_init__(self) -> None:
        t, v = np.asarray(self.times, float), np.asarray(self.speeds, float)
        if t.ndim != 1 or t.shape != v.shape or len(t) == 0:
            raise ValueError("speed profile needs matching 1-D times and speeds")
        if np.any(np.diff(t) <= 0):
            raise ValueError("speed profile times must increase strictly")
        if t[0] < 0:
            raise ValueError(f"speed profile times start at 0 s or later, got {t[0]}")
        if np.any(v < 0):
            raise ValueError("speed profile speeds must be >= 0")

    def speed(self, t: np.ndarray) -> np.ndarray:
        return np.interp(t, self.times, self.speeds)

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, float)
        if len(self.times) < 2:
            return np.zeros_like(t)
        slope = np.diff(self.speeds) / np.diff(self.times)
        i = np.searchsorted(self.times, t, side="right") - 1
        inside = (i >= 0) & (i < len(slope))
        return np.where(inside, slope[np.clip(i, 0, len(slope) - 1)], 0.0)

    @cached_property
    def _knots(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Times (s) from t = 0, speeds (m/s) and distances travelled (m) at the knots."""
        knots_t = np.concatenate([[0.0], self.times])
        knots_v = self.speed(knots_t)
        return knots_t, knots_v, np.concatenate([[0.0], np.cumsum(np.diff(knots_t) * (knots_v[1:] + knots_v[:-1]) / 2)])

    def distance(self, t: np.ndarray) -> np.ndarray:
        """Distance travelled since t = 0 (m), exact for the piecewise-linear speed."""
        t = np.asarray(t, dtype=np.float64)
        knots_t, knots_v, cum = self._knots
        i = np.clip(np.searchsorted(knots_t, t, side="right") - 1, 0, len(knots_t) - 1)
        dt = t - knots_t[i]
        v0 = knots_v[i]
        v1 = self.speed(t)
        return cum[i] + dt * (v0 + v1) / 2


@dataclass(frozen=True)
class Trajectory:
    """A body moving along ``route`` at ``speed``; it stops at the route's end."""

    route: Route
    speed: SpeedProfile

    def arc_length(self, t: np.ndarray) -> np.ndarray:
        return np.minimum(self.speed.distance(t), self.route.total_length)

    def state(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position (..., 2), heading (...,), velocity (..., 2) m/s and yaw rate (...,) rad/s."""
        t = np.asarray(t, dtype=np.float64)
        s = self.speed.distance(t)
        arrived = s >= self.route.total_length
        pos, heading, k = self.route.evaluate(s)
        v = np.where(arrived, 0.0, self.speed.speed(t))
        vel = v[..., None] * np.stack([np.cos(heading), np.sin(heading)], -1)
        return pos, heading, vel, v * k

    def moving_speed(self, t: np.ndarray) -> np.ndarray:
        """Speed (m/s), zero once the route's end is reached."""
        t = np.asarray(t, dtype=np.float64)
        return np.where(self.speed.distance(t) >= self.route.total_length, 0.0, self.speed.speed(t))
