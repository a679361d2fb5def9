"""The ego's speed along its route: a cruise speed, braking for the turns (a lateral acceleration
limit) and yielding to pedestrians in its path.

``speed_limit`` is the highest speed (m/s) the route allows at each arc length: the cruise speed,
the turn speed on arcs, and the braking and acceleration envelopes around them. ``drive``
integrates the ego along the route under that limit and brakes to stop short of any pedestrian
whose body comes within the car's corridor ahead; it returns speed knots for
:class:`sim.actors.EgoSpec`. Everything is seeded by the inputs alone (no randomness).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .route import Route, SpeedProfile

__all__ = ["turn_speed", "speed_limit", "drive", "obstacle_times", "reach_time"]


def turn_speed(curvature: float, limit: float, lateral_accel: float) -> float:
    """The speed (m/s) a turn of ``curvature`` (1/m) allows: ``sqrt(a_lat / |k|)``, at most ``limit``."""
    return limit if abs(curvature) < 1e-12 else min(limit, math.sqrt(lateral_accel / abs(curvature)))


def speed_limit(route: Route, s: np.ndarray, cruise: float, turn_limit: float, lateral_accel: float, brake: float,
                accel: float) -> np.ndarray:
    """Highest speed (m/s) at arc lengths ``s`` (m): ``cruise`` on lines, the turn speed on arcs,
    reached by braking at ``brake`` before each arc and left by accelerating at ``accel`` after it,
    and braking to a stop at the route's end (a route cut short by a wall ends there)."""
    s = np.asarray(s, dtype=np.float64)
    v = np.minimum(float(cruise), np.sqrt(2 * brake * np.maximum(route.total_length - s, 0.0)))
    for start, length, k in zip(route.start_s, route.length, route.turn):
        if k == 0:
            continue
        vt = min(cruise, turn_speed(k, turn_limit, lateral_accel))
        end = start + length
        before = np.sqrt(vt**2 + 2 * brake * np.maximum(start - s, 0.0))
        after = np.sqrt(vt**2 + 2 * accel * np.maximum(s - end, 0.0))
        v = np.minimum(v, np.where(s < start, before, np.where(s > end, after, vt)))
    return v


def obstacle_times(duration: float, dt: float = 0.1, horizon: float = 2.0) -> np.ndarray:
    """The times (s) at which :func:`drive` reads the obstacles' positions."""
    return np.arange(0.0, duration + horizon + dt, dt)


def drive(route: Route, limit: Callable[[np.ndarray], np.ndarray], duration: float, v0: float, accel: float, brake: float,
          obstacles: np.ndarray, front: float, half_width: float, dt: float = 0.1,
          horizon: float = 2.0) -> tuple[tuple[float, float], ...]:
    """Speed knots ``(t, v)`` of an ego driving ``route`` from rest position 0 at speed ``v0``.

    Each step it aims at ``limit(s)``, and at the speed that stops it ``front`` metres (its nose
    ahead of the reference point) plus a margin short of the first obstacle on the route ahead,
    now or ``horizon`` seconds from now (``obstacles``: (n, T, 2) positions at
    :func:`obstacle_times`; ``half_width`` the lateral reach of car and pedestrian together); it
    changes speed at most ``accel`` up and ``brake`` down per second (a harder stop is taken when
    one is needed to avoid a collision).
    """
    times = np.arange(0.0, duration + dt / 2, dt)
    obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, len(obstacle_times(duration, dt, horizon)), 2)
    s_grid = np.linspace(0.0, route.total_length, max(2, int(route.total_length / 0.1) + 1))
    v_grid = limit(s_grid)
    s, v = 0.0, float(v0)
    speeds = np.empty(len(times))
    step_s = 0.25
    look = np.arange(0.0, 30.0, step_s)
    # the route ahead, sampled once: each step looks at a window of it
    path_s = np.arange(0.0, route.total_length + front + look[-1] + step_s, step_s)
    path, _, _ = route.evaluate(path_s)
    steps = [0, int(round(horizon / 2 / dt)), int(round(horizon / dt))]
    for i in range(len(times)):
        target = float(np.interp(s, s_grid, v_grid))
        if len(obstacles):
            first = int((s + front) / step_s)
            pts = path[first:first + len(look)]
            obs = obstacles[:, [i + k for k in steps]].reshape(-1, 2)
            d = np.linalg.norm(pts[:, None, :] - obs[None, :, :], axis=2).min(axis=1)
            inside = (d < half_width) & (path_s[first:first + len(look)] < route.total_length)
            if inside.any():
                gap = float(look[np.argmax(inside)]) - 1.0  # stop a metre short
                target = min(target, math.sqrt(2 * brake * max(gap, 0.0)))
        speeds[i] = v
        if v > target:
            need = (v - target) / dt
            v = max(target, v - max(brake, min(need, 3 * brake)) * dt)
        else:
            v = min(target, v + accel * dt)
        s += v * dt
    # knots at the steps where the speed changes its slope (the profile is piecewise linear)
    keep = np.ones(len(times), dtype=bool)
    if len(times) > 2:
        slope = np.diff(speeds)
        keep[1:-1] = np.abs(slope[1:] - slope[:-1]) > 1e-9
    return tuple((float(t), float(max(u, 0.0))) for t, u in zip(times[keep], speeds[keep]))


def reach_time(knots: tuple[tuple[float, float], ...], distance: float, horizon: float) -> float:
    """When (s) a body moving with these speed knots has covered ``distance`` (m); ``horizon``
    if it never does within it."""
    k = np.asarray(knots, dtype=np.float64)
    t = np.linspace(0.0, horizon, max(2, int(horizon * 100) + 1))
    travelled = SpeedProfile(k[:, 0], k[:, 1]).distance(t)
    if travelled[-1] < distance:
        return horizon
    return float(np.interp(distance, travelled, t))
