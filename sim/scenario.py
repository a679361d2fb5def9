"""Scenarios: who moves where in a scene and for how long, and whether that is physically possible.

A :class:`ScenarioSpec` is the complete, explicit description of one run (the jittered scene,
the ego route and speed profile, the pedestrians' routes and speeds, the duration, the conflict
of a conflict scenario); the simulator needs nothing else besides a seed. :func:`check_scenario`
says why one is impossible. The samplers that draw them are :mod:`sim.sampler` (the paper's
configurations) and :mod:`sim.conflict_sampler` (conflict scenarios); :mod:`sim.plan` lays out
which scenario of a dataset is which. World frame, metres, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .actors import Ego, EgoSpec, Pedestrian, PedestrianSpec
from .conflict import Conflict
from .poses import sensor_poses
from .scene import SceneSpec
from .schema import FieldError, Schema, spec

if TYPE_CHECKING:
    from .freespace import FreeSpace

__all__ = ["ScenarioSpec", "EGO_KINDS", "ScenarioError", "check_scenario", "radar_xy"]


@dataclass(frozen=True)
class ScenarioSpec(Schema):
    """The scene, the ego vehicle, the pedestrians and the duration (s) of one scenario.

    ``kinds`` names each pedestrian's role (``los_approach``, ``los_leave``, ``nlos_left``,
    ``nlos_right``, a conflict kind of :mod:`sim.conflict`, ``background``, or ``custom``);
    ``conflict`` describes the would-be impact of a conflict scenario.
    """

    scene: SceneSpec
    ego: EgoSpec
    pedestrians: tuple[PedestrianSpec, ...] = ()
    kinds: tuple[str, ...] = ()
    duration: float = spec(10.0, gt=0.0, max=3600.0)
    conflict: Conflict | None = None

    def _check(self) -> None:
        if self.conflict is not None and self.conflict.pedestrian >= len(self.pedestrians):
            raise FieldError("conflict.pedestrian", f"expected an index below {len(self.pedestrians)} (the pedestrians), "
                             f"got {self.conflict.pedestrian}")


#: Ego conditions: standing (``static``) or driving (``dynamic``).
EGO_KINDS = ("static", "dynamic")


class ScenarioError(ValueError):
    """No valid scenario could be placed: the message names the scene and the failed constraint."""


def check_scenario(scenario: ScenarioSpec, fs: FreeSpace, pedestrian_radius: float, step: float = 0.1) -> str | None:
    """Why the scenario is physically impossible at some time of its duration, or None: the radar
    inside a solid, the ego off the road or into a solid, a pedestrian inside a solid, overlapping
    the ego car's footprint or another pedestrian. Pedestrians are discs of ``pedestrian_radius``."""
    from .freespace import ego_footprint, touches

    times = np.arange(0.0, scenario.duration + step / 2, step)
    times = times[times <= scenario.duration]
    ego = scenario.ego
    pose = Ego(ego).pose(times)
    radar = radar_xy(ego, times)
    inside = fs.in_solid(radar)
    if inside.any():
        return f"the radar is inside a solid at t = {times[np.argmax(inside)]:.2f} s"
    foot = ego_footprint(pose, ego.length, ego.width, ego.radar_mount[0])
    off = ~fs.on_road(foot)
    if off.any():
        return f"the ego car leaves the road or touches a solid at t = {times[np.argmax(off)]:.2f} s"
    if not scenario.pedestrians:
        return None
    pos = np.stack([Pedestrian(p).trajectory.state(times)[0] for p in scenario.pedestrians])  # P x T x 2
    for i, track in enumerate(pos):
        bad = fs.in_solid(track, pedestrian_radius)
        if bad.any():
            return f"pedestrian {i} ({scenario.kinds[i] if i < len(scenario.kinds) else 'custom'}) is inside a solid at t = {times[np.argmax(bad)]:.2f} s"
        near = touches(foot, track, pedestrian_radius)
        if near.any():
            return f"pedestrian {i} overlaps the ego car at t = {times[np.argmax(near)]:.2f} s"
    if len(pos) > 1:
        gap = np.linalg.norm(pos[:, None] - pos[None], axis=-1)  # P x P x T
        gap[np.arange(len(pos)), np.arange(len(pos))] = np.inf
        clash = gap < 2 * pedestrian_radius
        if clash.any():
            i, j, t = np.argwhere(clash)[0]
            return f"pedestrians {i} and {j} overlap at t = {times[t]:.2f} s"
    return None


def radar_xy(ego: EgoSpec, t: np.ndarray) -> np.ndarray:
    """Radar positions (..., 2) of the ego at times ``t``."""
    return sensor_poses(Ego(ego).pose(t), ego.mount)[..., :2]
