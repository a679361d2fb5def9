"""Closed loop: collision warning and automatic emergency braking in the radar environment.

Every episode of :class:`sim.env.RadarEnv` is driven by a cruise driver (the scenario's speed on
the straights, the sampler's lateral-acceleration limit in the turns, :func:`sim.driver.speed_limit`)
and one AEB policy, told apart by what it perceives pedestrians by:

* ``no_aeb``: nothing (the driver alone: how often the scenarios end in a collision);
* ``los_only``: tracks of the method's direct estimates only (1st-bounce clusters: what a sensor
  that does not use the reflections sees);
* ``nlos_aware``: tracks of all the method's estimates, direct and mirrored (:class:`OnlineLocalizer`,
  :class:`nlos.tracking.Tracker`);
* ``oracle``: the ground-truth pedestrians;
* ``physical_limit``: the ground truth of each pedestrian from the first frame the radar detects
  it in (``min_points`` points, directly or through reflections) on: the ceiling of what any
  perception of these radar frames could give.

The ego's side is the same for all: the odometry readings of the observation, dead-reckoned from
the start pose (the data pipeline's odometry frame), give the distance along the known route and
the radar pose; the planned trajectory is the rest of the route at the current speed. The time to
collision (:func:`nlos.tracking.time_to_collision`) of every perceived pedestrian (a track: the
reported ones, at their filtered velocity) gives a *warning* when it falls under
``warning_ttc``; the AEB brakes at the environment's full deceleration from when it falls under
the time the car needs to stop plus ``brake_margin``, holds the brake to a standstill (the time to
collision at a falling speed grows, and releasing on it would drive back into the pedestrian), and
releases it once the time to collision of the way ahead at the speed the driver would take is back
above ``warning_ttc``; the driver drives otherwise. On a conflict scenario the driver holds the
scenario's set speed, as the protocol's ego does (no slowing for turns or the route's end), so
that the encounters happen at the nominal speed, and so on the conflict-free drives made of them.

:func:`run_closed_loop` runs every policy over the same seeded scenarios at each ego speed: the
sampler's own, or conflict scenarios (:mod:`sim.conflict`) of the configured kinds in turn, run on
past their open-loop end (``EnvConfig.conflict_run_on``) so that the ego can stop or hit, and
conflict-free drives (a conflict scenario with its conflict pedestrian taken out). The policies of
one scenario run together (:func:`run_paired`): they share the environment's steps and the
perception while their actions are the same, and go on in forks from the step they first differ,
each with exactly the episode it would have alone. It scores, per policy and speed, over the
conflict scenarios: the collision rate (with its Wilson interval, and the exact McNemar p-value
of the paired episodes against LOS-only); the mean impact speed of the collisions (the ego's
speed at contact, km/h: the pedestrian crosses, so it is the relative speed along the ego's
path) with its bootstrap interval; the Euro NCAP 2026 score of the impact speeds
(:mod:`nlos.ncap`); the minimum true time to collision (ground truth against the true ego,
capped at the horizon, 0 for a collision), averaged over episodes; the warning lead over
LOS-only (the time of its first true warning minus the policy's, over the scenarios where both
gave one; a true warning is one that is not false) with its bootstrap interval; over every
drive, false warnings per km (warning onsets with no pedestrian truly on a collision course, no
finite true time to collision within the horizon, from ``false_window`` seconds before to as
long after); over the conflict-free drives, the false brakings per km (braking events with no
pedestrian truly on a collision course; onsets within ``false_window`` of the last braking
continue an event, so the events are close to independent) with their exact Poisson interval; and, for ``nlos_aware``, frame-level and tracked NLOS recall and ID switches
against the ground truth.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from sim.camera import CameraConfig, extrinsics
from sim.driver import speed_limit
from sim.env import EnvConfig, RadarEnv
from sim.geometry import to_local
from sim.poses import Mount, pose_matrix, pose_velocity, sensor_poses
from sim.progress import Progress, silent
from sim.labels import is_pedestrian
from sim.provenance import git_commit, versions
from sim.route import Route, SpeedProfile, Trajectory
from sim.sampler import SamplerConfig
from sim.scenario import ScenarioSpec
from sim.conflict import CONFLICT_KINDS, ConflictConfig
from sim.schema import ConfigError, FieldError, Schema, spec, to_dict

from .tables import Interval, jsonable, write_table
from .data import Sample, accumulate, camera_rays, make_sample
from . import ncap
from .metrics import (LocalizationScore, TrackScore, mcnemar_exact, poisson_interval, ratio_interval, supported,
                      wilson_interval)
from .localizers import FrameInputs, Proposed, locate
from .models import CAMERA_STRIDE
from .tracer import SOURCE_DIRECT, Estimates, TracerConfig
from .tracking import Footprint, Tracker, TrackerConfig, time_to_collision
from .train import TrainConfig, load_fusion_run

__all__ = ["POLICIES", "ClosedLoopConfig", "Odometer", "OnlineLocalizer", "EpisodeResult", "TrackingScores", "run_episode",
           "run_paired", "run_closed_loop"]

#: The policies, in the order of the tables.
POLICIES = ("no_aeb", "los_only", "nlos_aware", "oracle", "physical_limit")
#: The policies that perceive through the method's estimates (a trained run).
TRACKED = ("los_only", "nlos_aware")
#: The metrics of every policy and speed.
METRICS = ("collision_rate", "impact_speed_kmh", "ncap_score", "min_ttc_s", "warning_lead_s", "false_warnings_per_km",
           "false_brakings_per_km")
#: The metrics given with an interval, and the summary key of it: Wilson for the collision rate,
#: percentile bootstrap for the means, exact Poisson for the false brakings.
INTERVALS = {"collision_rate": "collision_interval", "impact_speed_kmh": "impact_interval",
             "warning_lead_s": "warning_lead_interval", "false_brakings_per_km": "false_brakings_interval"}
#: The speed (m/s, odometry) under which the car counts as standing.
STOPPED = 0.05
#: The kind of a conflict-free drive.
FREE = "free"


@dataclass(frozen=True)
class ClosedLoopConfig(Schema):
    """The evaluation: ``scenarios`` seeded scenarios per ego speed (km/h), the same for every
    policy; the warning threshold and braking margin (s), the time-to-collision horizon (s),
    the window (s) around a warning in which no true collision course makes it false, the driver's speed-tracking gain (1/s); ``gate`` (m)
    and ``min_points`` of the tracking scores (as the benchmark's); the tracker, the tracer, and the
    environment (by default every hidden pedestrian crosses the junction: a conflict with the ego)."""

    speeds_kmh: tuple[float, ...] = spec((10.0, 20.0, 30.0, 40.0, 50.0), min=1.0, max=130.0, min_length=1, unit="km/h",
                                         doc="ego speeds")
    scenarios: int = spec(4, min=1, max=100_000, doc="scenarios per speed")
    seed: int = spec(0, min=0, doc="seed of the scenarios, the same for every policy")
    policies: tuple[str, ...] = spec(POLICIES, min_length=1, items=POLICIES, doc="the policies to run")
    warning_ttc: float = spec(3.0, gt=0.0, max=30.0)
    brake_margin: float = spec(0.6, min=0.0, max=10.0)
    horizon: float = spec(5.0, gt=0.0, max=30.0)
    false_window: float = spec(1.0, min=0.0, max=10.0)
    driver_gain: float = spec(2.0, gt=0.0, max=50.0)
    gate: float = spec(2.0, gt=0.0, max=50.0)
    min_points: int = spec(3, min=1, max=10_000)
    conflicts: tuple[str, ...] = spec((), items=CONFLICT_KINDS,
                                      doc="conflict kinds the scenarios of a speed take in turn (none: the sampler's own)")
    conflict_free: int = spec(0, min=0, max=100_000,
                              doc="drives per speed with the conflict pedestrian taken out (background pedestrians only)")
    tracker: TrackerConfig = spec(factory=TrackerConfig)
    tracer: TracerConfig = spec(factory=TracerConfig)
    env: EnvConfig = spec(factory=lambda: EnvConfig(sampler=SamplerConfig(crossing_share=1.0), conflict_run_on=3.0))

    def _check(self) -> None:
        if self.conflict_free and not self.conflicts:
            raise FieldError("conflict_free", "conflict-free drives take the conflict pedestrian out of conflict scenarios: "
                             "give conflicts too")
        for kind in self.conflicts:
            for v in self.speeds_kmh:
                try:
                    ConflictConfig(kind=kind, ego_speed_kmh=v)
                except FieldError as e:
                    raise FieldError("speeds_kmh", f"{kind}: {e}") from None


class Odometer:
    """Dead reckoning of wheel-speed and yaw-rate readings (trapezoidal, per frame) from a start
    pose ``[x, y, yaw]`` (world, m, rad): the ego pose, its radar's and the distance driven (m)."""

    def __init__(self, start: np.ndarray, reading: np.ndarray, radar_mount: Mount):
        self.pose = np.asarray(start, dtype=np.float64).copy()
        self.distance = 0.0
        self.last = np.asarray(reading, dtype=np.float64)
        self.mount = radar_mount

    def update(self, reading: np.ndarray, dt: float) -> None:
        reading = np.asarray(reading, dtype=np.float64)
        ds, dyaw = (self.last + reading) / 2 * dt
        ds = max(float(ds), 0.0)  # the car never reverses
        mid = self.pose[2] + dyaw / 2
        self.pose += [ds * math.cos(mid), ds * math.sin(mid), dyaw]
        self.distance += ds
        self.last = reading

    @property
    def speed(self) -> float:
        return max(float(self.last[0]), 0.0)

    @property
    def radar_pose(self) -> np.ndarray:
        return sensor_poses(self.pose[None], self.mount)[0]


class OnlineLocalizer:
    """The method on a live stream: the last K frames (radar points, odometry pose, camera image)
    become one sample exactly as :class:`nlos.data.FrameDataset` builds it from a recording, then
    :func:`nlos.localizers.locate` (the model, then the physics-guided tracer) localizes the
    pedestrians of the newest frame (its radar frame)."""

    def __init__(self, model: torch.nn.Module, cfg: TrainConfig, tracer: TracerConfig, camera: CameraConfig | None):
        self.model, self.cfg, self.camera = model.eval(), cfg, camera
        self.method = Proposed(cfg.data.bev, tracer)
        self.frames: deque = deque(maxlen=cfg.data.history)

    def fork(self) -> "OnlineLocalizer":
        """A copy with the same frames so far that goes on independently (the model shared)."""
        twin = copy.copy(self)
        twin.frames = deque(self.frames, maxlen=self.frames.maxlen)
        return twin

    def start(self, radar_mount: Mount) -> None:
        """A new stream, from a radar at ``radar_mount`` on the ego."""
        self.mount = radar_mount
        if self.camera is not None:
            # the camera's pose in the radar frame, from the rigid mounts of both
            self.cam_to_radar = np.linalg.inv(pose_matrix(radar_mount.planar, radar_mount.z)) @ extrinsics(self.camera, np.zeros(3))
            self.rays = camera_rays(self.camera, self.cam_to_radar, CAMERA_STRIDE, self.cfg.data.image_scale)
        self.frames.clear()

    def __call__(self, t: float, points: np.ndarray, ego_pose: np.ndarray, image: np.ndarray | None) -> Estimates:
        """Estimates of a new frame at ``t`` (s): its points (n, >= 4) ``[x, y, doppler, rcs,
        ...]`` (radar frame), the odometry ego pose (3,) and, for a camera model, the image (H, W, 3)."""
        sample = self.sample(t, points, ego_pose, image)
        newest = self.frames[-1][1].astype(np.float64)
        return locate(self.model, sample, FrameInputs(newest[:, :2], newest[:, 2], self.radar_velocity()), self.method).estimates

    def radar_velocity(self) -> np.ndarray | None:
        """The radar's velocity (2,) in its newest frame (m/s) over the last two frames' odometry
        poses; None on a stream's first frame."""
        if len(self.frames) < 2:
            return None
        (t0, _, p0, _), (t1, _, p1, _) = self.frames[-2], self.frames[-1]
        return pose_velocity(sensor_poses(np.stack([p0, p1]), self.mount), 1, np.array([t0, t1]))

    def sample(self, t: float, points: np.ndarray, ego_pose: np.ndarray, image: np.ndarray | None) -> Sample:
        """Add a new frame (as :meth:`__call__`) and return its sample: the last K frames moved
        into the newest radar frame by their odometry poses, as :class:`nlos.data.FrameDataset`
        builds one from a recording (:func:`nlos.data.accumulate`, :func:`nlos.data.make_sample`)."""
        self.frames.append((t, np.array(points[:, :4], dtype=np.float32), np.array(ego_pose, dtype=np.float64), image))
        newest_first = list(self.frames)[::-1]
        poses = sensor_poses(np.stack([f[2] for f in newest_first]), self.mount)
        pts, kept = accumulate([f[1].astype(np.float64) for f in newest_first], poses, 0)
        age = np.concatenate([np.full(len(f[1]), t - f[0]) for f, ok in zip(newest_first, kept) if ok])
        camera = {}
        if self.camera is not None:
            camera = dict(image=image, rays=self.rays, camera_origin=self.cam_to_radar[:3, 3])
        return make_sample(pts, age, len(points), self.cfg.data, **camera)


@dataclass
class EpisodeResult:
    """One episode: whether and how fast it collided (m/s), the distance driven (m), the steps, the
    first true warning (s; None: none), the warning onsets that were false, the smallest true time to
    collision (s, capped at the horizon) and the wall time of the steps (s); what explains a
    collision: the pedestrian hit (-1: none), when the AEB first braked (s; None: never) and the
    perceived and the true time to collision then (s); its braking events (onsets within
    ``false_window`` of the last braking continue it) and how many of them were false (no
    pedestrian on a collision course around the onset); and the scenario's conflict kind
    (``free``: a conflict-free drive, "" none)."""

    collided: bool
    impact_speed: float
    distance: float
    steps: int
    first_warning: float | None
    false_warnings: int
    min_ttc: float
    wall_s: float
    pedestrian: int = -1
    brake_onset: float | None = None
    brake_ttc: float | None = None
    brake_true_ttc: float | None = None
    brakings: int = 0
    false_brakings: int = 0
    kind: str = ""


@dataclass
class TrackingScores:
    """Frame-level and tracked localization scores and identity scores, accumulated over the
    episodes of a tracked policy (pedestrians keyed by episode seed and index)."""

    gate: float
    frame: LocalizationScore = field(init=False)
    tracked: LocalizationScore = field(init=False)
    identity: TrackScore = field(init=False)

    def __post_init__(self) -> None:
        self.frame, self.tracked, self.identity = LocalizationScore(self.gate), LocalizationScore(self.gate), TrackScore(self.gate)

    def result(self) -> dict:
        fr, tr = self.frame.result(), self.tracked.result()
        return {"nlos_recall_frame": fr["nlos_recall"], "nlos_recall_tracked": tr["nlos_recall"],
                "nlos_error_frame_m": fr["nlos_error_m"], "nlos_error_tracked_m": tr["nlos_error_m"],
                "los_recall_frame": fr["los_recall"], "los_recall_tracked": tr["los_recall"],
                "false_positives_per_frame_frame": fr["false_positives_per_frame"],
                "false_positives_per_frame_tracked": tr["false_positives_per_frame"],
                "nlos_pedestrian_frames": fr["nlos_pedestrian_frames"], "nlos_pedestrians": fr["nlos_pedestrians"],
                **self.identity.result()}


def _planned(route: Route, s: float, v: float) -> Trajectory:
    """The rest of the route from ``s`` (m) at constant speed ``v`` (m/s), time 0 now."""
    return Trajectory(route.tail(s), SpeedProfile.constant(max(v, 0.0)))


class _Drive:
    """One policy's side of an episode: its odometry, tracker, warnings and braking, from the
    episode's first observation on. :meth:`action` decides a step's acceleration (m/s^2) from the
    observation (and the localizer's estimates, for the tracked policies), :meth:`update` takes
    the environment's answer, :meth:`result` the episode's record."""

    def __init__(self, env: RadarEnv, policy: str, cfg: ClosedLoopConfig, obs: dict, info: dict,
                 scores: TrackingScores | None, hold_speed: bool):
        self.policy, self.cfg, self.scores = policy, cfg, scores
        scenario = env.scenario
        self.kind = scenario.conflict.kind if scenario.conflict is not None else ""
        ego = scenario.ego
        self.seed = env.episode_seed
        self.route = Route.from_waypoints(np.asarray(ego.waypoints), ego.corner_radius)
        sampler = env.config.sampler
        self.max_brake, self.yield_brake, self.accel_limit = env.config.max_brake, sampler.ego_yield_brake, sampler.ego_accel
        self.dt = env.dt
        cruise = float(ego.speed_knots[0][1])
        self.limit_grid = np.linspace(0.0, self.route.total_length, max(2, int(self.route.total_length / 0.25) + 1))
        if hold_speed:
            self.limit = np.full(len(self.limit_grid), cruise)
        else:
            self.limit = speed_limit(self.route, self.limit_grid, cruise=cruise, turn_limit=sampler.ego_turn_speed_kmh / 3.6,
                                     lateral_accel=sampler.ego_lateral_accel, brake=sampler.ego_brake, accel=sampler.ego_accel)
        self.footprint = Footprint(ego.length, ego.width, ego.length - ego.radar_mount[0])
        self.radius = sampler.pedestrian_radius
        # the odometry frame starts at the true start pose, as the recordings' odometry does
        self.odo = Odometer(info["ego_pose"], obs["odometry"], ego.mount)
        self.tracker = Tracker(cfg.tracker) if policy in TRACKED else None
        self.warnings: list[bool] = []
        self.true_ttc: list[float] = []
        self.collided, self.impact, self.steps, self.wall, self.braking = False, 0.0, 0, 0.0, False
        self.braked: list[bool] = []
        self.hit, self.onset = -1, None  # onset: (time, perceived and true time to collision) of the first braking
        self.detected = np.zeros(len(info["pedestrians"]["present"]), dtype=bool)  # by pedestrian, for physical_limit

    def action(self, obs: dict, info: dict, est: Estimates | None) -> float:
        """The acceleration (m/s^2) of this step."""
        cfg = self.cfg
        now = info["time"]
        present = info["pedestrians"]["present"]
        truth = info["pedestrians"]["position"][present]
        truth_v = info["pedestrians"]["velocity"][present]
        true_plan = _planned(self.route, info["route_s"], info["ego_speed"])
        self.true_ttc.append(float(np.min(time_to_collision(true_plan, 0.0, truth, truth_v, self.footprint, self.radius,
                                                            cfg.horizon), initial=math.inf)))
        # what the policy perceives, world (odometry) frame
        if self.policy == "oracle":
            seen, seen_v = truth, truth_v
        elif self.policy == "physical_limit":
            self.detected |= supported(info["radar_instance"], is_pedestrian(info["radar_label"]), len(self.detected),
                                       cfg.min_points)
            known = self.detected[present]
            seen, seen_v = truth[known], truth_v[known]
        elif self.tracker is not None:
            keep = est.source == SOURCE_DIRECT if self.policy == "los_only" else np.ones(len(est), dtype=bool)
            pose = self.odo.radar_pose
            tracks = self.tracker.step(now, pose, est.position[keep], est.source[keep])
            shown = tracks.reported
            seen, seen_v = tracks.position[shown], tracks.velocity[shown]
            if self.scores is not None:
                _score_step(self.scores, info, self.seed, est.position[keep], to_local(seen, pose[:2], pose[2]),
                            tracks.ids[shown], cfg.min_points)
        else:
            seen, seen_v = np.zeros((0, 2)), np.zeros((0, 2))
        ttc = float(np.min(time_to_collision(_planned(self.route, self.odo.distance, self.odo.speed), 0.0, seen, seen_v,
                                             self.footprint, self.radius, cfg.horizon), initial=math.inf))
        self.warnings.append(ttc < cfg.warning_ttc)
        target = float(np.interp(self.odo.distance, self.limit_grid, self.limit))
        accel = float(np.clip(cfg.driver_gain * (target - self.odo.speed), -self.yield_brake, self.accel_limit))
        if not self.braking:
            # braking starts when stopping takes all the time left
            self.braking = ttc < self.odo.speed / self.max_brake + cfg.brake_margin
        elif self.odo.speed <= STOPPED:
            # standing: the brake holds while the way ahead, at the speed the driver would take, is
            # not clear for the warning time
            go = _planned(self.route, self.odo.distance, max(target, STOPPED))
            self.braking = float(np.min(time_to_collision(go, 0.0, seen, seen_v, self.footprint, self.radius, cfg.horizon),
                                        initial=math.inf)) < cfg.warning_ttc
        self.braked.append(self.braking)
        if self.braking:
            accel = -self.max_brake
            self.onset = self.onset or (now, ttc, self.true_ttc[-1])
        return accel

    def update(self, obs: dict, info: dict, wall_s: float) -> None:
        """The environment's answer to this step's action, which took ``wall_s`` seconds."""
        self.odo.update(obs["odometry"], self.dt)
        self.steps += 1
        self.wall += wall_s
        if info["collision"]:
            self.collided, self.impact, self.hit = True, info["impact_speed"], int(info["collided_with"])

    def result(self, info: dict) -> EpisodeResult:
        """The episode's record, from its last step's ``info``."""
        cfg = self.cfg
        true_ttc = np.array(self.true_ttc)
        window = max(1, int(round(cfg.false_window / self.dt)))
        first, _, false = _onsets(self.warnings, true_ttc, window, self.dt)
        _, brakings, false_brakings = _onsets(self.braked, true_ttc, window, self.dt, gap=window)
        onset = tuple(float(v) for v in self.onset) if self.onset else (None, None, None)
        return EpisodeResult(self.collided, float(self.impact), float(info["route_s"]), self.steps, first, false,
                             0.0 if self.collided else float(min(true_ttc.min(initial=math.inf), cfg.horizon)), self.wall,
                             self.hit, *onset, brakings, false_brakings, self.kind)


def run_paired(env: RadarEnv, seed: int, policies: tuple[str, ...], cfg: ClosedLoopConfig,
               localizer: OnlineLocalizer | None = None, scores: TrackingScores | None = None,
               scenario: ScenarioSpec | None = None, hold_speed: bool | None = None) -> dict[str, EpisodeResult]:
    """Drive one episode (``env.reset(seed=seed)``, of ``scenario`` if given) with every policy
    of ``policies`` at once: they share the environment's steps, and the tracked policies the
    ``localizer``'s estimates, while their actions are the same, and go on in forks of the
    environment (and the localizer) from the step their actions first differ. Each result is
    what :func:`run_episode` gives for that policy alone, wall times aside (a shared step counts
    in full for each policy that took it). ``scores`` scores ``nlos_aware``'s estimates and tracks.
    ``hold_speed``: the driver holds the scenario's set speed instead of slowing for turns and the
    route's end (None: on conflict scenarios, as the protocol's ego does)."""
    tracked = [p for p in policies if p in TRACKED]
    if tracked and localizer is None:
        raise ConfigError(f"the {' and '.join(tracked)} policies need a localizer (a trained run)")
    obs, info = env.reset(seed=seed, options={"scenario": scenario} if scenario is not None else None)
    if localizer is not None:
        localizer.start(env.scenario.ego.mount)
    hold = env.scenario.conflict is not None if hold_speed is None else hold_speed
    drives = [_Drive(env, p, cfg, obs, info, scores if p == "nlos_aware" else None, hold) for p in policies]
    # a branch: an environment, its localizer (None: no tracked policy in it), the drives on it and
    # the last observation and info
    branches = [(env, localizer if tracked else None, drives, obs, info)]
    results: dict[str, EpisodeResult] = {}
    while branches:
        following = []
        for env_b, loc, mine, obs, info in branches:
            t0 = time.perf_counter()
            est = None
            if loc is not None:
                pose = next(d for d in mine if d.tracker is not None).odo.pose
                est = loc(info["time"], obs["radar"][obs["radar_mask"] == 1], pose, obs.get("camera"))
            accels = [np.float32(d.action(obs, info, est)) for d in mine]
            shared = time.perf_counter() - t0
            groups: dict = {}
            for d, a in zip(mine, accels):
                groups.setdefault(a.tobytes(), (a, []))[1].append(d)
            # every group but the first goes on in a fork made before any step, and so does the first
            # where it no longer needs the camera
            forks = []
            for n, (_, group) in enumerate(groups.values()):
                sees = any(d.tracker is not None for d in group)
                keep = n == 0 and (sees or not env_b.renders_camera)
                forks.append((env_b if keep else env_b.fork(camera=sees),
                              None if not sees or loc is None else loc if n == 0 else loc.fork()))
            for (a, group), (env_g, loc_g) in zip(groups.values(), forks):
                t0 = time.perf_counter()
                obs_g, _, terminated, truncated, info_g = env_g.step(np.array([a], dtype=np.float32))
                step_s = shared + time.perf_counter() - t0
                for d in group:
                    d.update(obs_g, info_g, step_s)
                if terminated or truncated:
                    results.update({d.policy: d.result(info_g) for d in group})
                else:
                    following.append((env_g, loc_g, group, obs_g, info_g))
        branches = following
    return {p: results[p] for p in policies}


def run_episode(env: RadarEnv, seed: int, policy: str, cfg: ClosedLoopConfig, localizer: OnlineLocalizer | None = None,
                scores: TrackingScores | None = None, scenario: ScenarioSpec | None = None) -> EpisodeResult:
    """Drive one episode (``env.reset(seed=seed)``, of ``scenario`` if given) with ``policy``;
    ``localizer`` for the tracked policies, whose estimates and tracks ``scores`` (if given)
    scores against the truth."""
    return run_paired(env, seed, (policy,), cfg, localizer, scores if policy == "nlos_aware" else None, scenario)[policy]


def _score_step(scores: TrackingScores, info: dict, seed: int, estimates: np.ndarray, tracks: np.ndarray,
                track_ids: np.ndarray, min_points: int) -> None:
    """Score one step's estimates and shown tracks (radar frame, m) against the truth in ``info``;
    pedestrian ``p`` of episode ``seed`` is identity ``(seed, p)``."""
    present = info["pedestrians"]["present"]
    truth = info["pedestrians"]["position"][present]
    rp = info["radar_pose"]
    local_truth = to_local(truth, rp[:2], rp[3])
    observed = supported(info["radar_instance"], is_pedestrian(info["radar_label"]), len(truth), min_points)
    nlos = info["pedestrians"]["nlos"][present]
    ids = [(seed, p) for p in range(len(truth))]
    scores.frame.add(estimates, local_truth, nlos, observed, ids=ids, group=seed)
    scores.tracked.add(tracks, local_truth, nlos, observed, ids=ids, group=seed)
    scores.identity.add([(seed, int(k)) for k in track_ids], tracks, local_truth, observed, ids)


def _onsets(active: list[bool], true_ttc: np.ndarray, window: int, dt: float, gap: int = 0) -> tuple[float | None, int, int]:
    """The events of a per-step flag (warning, braking): the time of the first real onset (s;
    None: none), how many onsets there were and how many were false. An onset is false when no
    pedestrian was on a collision course within ``window`` steps of it; one that comes within
    ``gap`` steps of the flag's last step continues that event (a car that stops short of what it
    brakes for and creeps on brakes again and again for the same thing)."""
    on = np.flatnonzero(np.asarray(active, dtype=bool))
    onsets = [int(k) for i, k in enumerate(on) if i == 0 or k - on[i - 1] > gap + 1]
    false = [bool(np.all(np.isinf(true_ttc[max(0, k - window):k + window + 1]))) for k in onsets]
    real = [k for k, f in zip(onsets, false) if not f]
    return (real[0] * dt if real else None), len(onsets), sum(false)


def _env_config(base: EnvConfig, speed_kmh: float, camera: bool, kind: str | None = None) -> EnvConfig:
    """The environment of one speed: the sampler's ego cruises at exactly ``speed_kmh``; with a
    conflict ``kind``, the sampler draws that kind's scenarios at that speed."""
    v = float(speed_kmh)
    sampler = dataclasses.replace(base.sampler, ego_speed_mean_kmh=v, ego_speed_sd_kmh=0.0, ego_speed_min_kmh=v,
                                  ego_speed_max_kmh=v)
    if kind is not None:
        own = base.sampler.conflict
        conflict = dataclasses.replace(own, kind=kind, ego_speed_kmh=v) if own is not None else ConflictConfig(kind=kind, ego_speed_kmh=v)
        sampler = dataclasses.replace(sampler, conflict=conflict)
    return dataclasses.replace(base, sampler=sampler, use_camera=camera)


def _conflict_free(scenario: ScenarioSpec) -> ScenarioSpec:
    """The drive of a conflict scenario with its conflict pedestrian taken out: the background
    pedestrians only (taking a pedestrian out cannot make the others collide with anything)."""
    keep = [i for i in range(len(scenario.pedestrians)) if i != scenario.conflict.pedestrian]
    return dataclasses.replace(scenario, pedestrians=tuple(scenario.pedestrians[i] for i in keep),
                               kinds=tuple(scenario.kinds[i] for i in keep), conflict=None)


def _seed(cfg: ClosedLoopConfig, speed_index: int, i: int) -> int:
    """The episode seed of scenario ``i`` at speed ``speed_index``, the same for every policy."""
    return int(np.random.SeedSequence([cfg.seed, speed_index, i]).generate_state(1)[0])


def _episodes(cfg: ClosedLoopConfig) -> list[tuple[int, int, str | None, bool]]:
    """Every episode of the evaluation: (speed index, scenario index, conflict kind or None,
    conflict-free). The scenarios of a speed take the kinds in turn; the conflict-free drives
    follow them, with scenario indices of their own."""
    kinds = cfg.conflicts or (None,)
    return [(j, i, kinds[i % len(kinds)], False) for j in range(len(cfg.speeds_kmh)) for i in range(cfg.scenarios)] + [
        (j, cfg.scenarios + i, kinds[i % len(kinds)], True) for j in range(len(cfg.speeds_kmh)) for i in range(cfg.conflict_free)]


def _mean_interval(values: list[float]) -> list[float]:
    """The mean of ``values`` and its percentile bootstrap interval (NaN: none, or too few)."""
    if not values:
        return [float("nan")] * 3
    return [float(np.mean(values)), *ratio_interval(np.asarray(values, dtype=float), np.ones(len(values)))]


def _summaries(results: dict, cfg: ClosedLoopConfig) -> dict:
    """Per policy and metric, the value per speed (km/h); see the module docstring."""
    out: dict = {}
    extra = ("collision_interval", "paired_p", "impact_interval", "warning_lead_interval", "false_brakings_interval",
             "warning_lead_scenarios", "episodes", "collisions", "km", "free_drives", "free_km")
    for policy, by_speed in results.items():
        out[policy] = o = {m: {} for m in (*METRICS, *extra)}
        for speed, every in by_speed.items():
            key = f"{speed:g}"
            eps = [e for e in every if e.kind != FREE]
            free = [e for e in every if e.kind == FREE]
            base = [e for e in results.get("los_only", {}).get(speed, []) if e.kind != FREE]
            km, free_km = sum(e.distance for e in every) / 1000.0, sum(e.distance for e in free) / 1000.0
            leads = [b.first_warning - e.first_warning for e, b in zip(eps, base)
                     if e.first_warning is not None and b.first_warning is not None]
            collided = np.array([e.collided for e in eps], dtype=bool)
            impact_kmh = np.where(collided, [e.impact_speed * 3.6 for e in eps], 0.0)
            o["collision_rate"][key] = float(np.mean(collided)) if len(eps) else float("nan")
            o["collision_interval"][key] = list(wilson_interval(int(collided.sum()), len(eps)))
            o["paired_p"][key] = _paired_p(collided, base)
            o["impact_speed_kmh"][key], *o["impact_interval"][key] = _mean_interval(impact_kmh[collided].tolist())
            o["ncap_score"][key] = ncap.score(speed, impact_kmh)
            o["min_ttc_s"][key] = float(np.mean([e.min_ttc for e in eps])) if eps else float("nan")
            o["warning_lead_s"][key], *o["warning_lead_interval"][key] = _mean_interval(leads)
            o["warning_lead_scenarios"][key] = len(leads)
            o["false_warnings_per_km"][key] = sum(e.false_warnings for e in every) / km if km > 0 else float("nan")
            false = sum(e.false_brakings for e in free)
            o["false_brakings_per_km"][key] = false / free_km if free_km > 0 else float("nan")
            o["false_brakings_interval"][key] = list(poisson_interval(false, free_km))
            o["episodes"][key] = len(eps)
            o["collisions"][key] = int(collided.sum())
            o["km"][key] = km
            o["free_drives"][key] = len(free)
            o["free_km"][key] = free_km
    return out


def _cell(summary: dict, metric: str, speed: float):
    """One table cell: a metric with an interval as an :class:`Interval`, any other as it is."""
    key = f"{speed:g}"
    interval = INTERVALS.get(metric)
    if interval is None:
        return summary[metric][key]
    return Interval(summary[metric][key], *summary[interval][key])


def _paired_p(collided: np.ndarray, base: list[EpisodeResult]) -> float:
    """The exact McNemar p-value of a policy's collisions against LOS-only's on the same
    scenarios (NaN without LOS-only)."""
    if len(base) != len(collided):
        return float("nan")
    theirs = np.array([e.collided for e in base], dtype=bool)
    return mcnemar_exact(int((theirs & ~collided).sum()), int((collided & ~theirs).sum()))


def _plot(out: Path, summary: dict, speeds: tuple[float, ...]) -> list[str]:
    """One PNG per metric: each policy against the ego speed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    for metric in METRICS:
        fig, ax = plt.subplots(figsize=(5, 3.4))
        for policy, o in summary.items():
            values = np.array([o[metric][f"{v:g}"] for v in speeds], dtype=float)
            if metric in INTERVALS:
                lo, hi = np.array([o[INTERVALS[metric]][f"{v:g}"] for v in speeds], dtype=float).T
                ax.errorbar(speeds, values, yerr=[values - lo, hi - values], marker="o", capsize=3, label=policy)
            else:
                ax.plot(speeds, values, marker="o", label=policy)
        ax.set_xlabel("ego speed (km/h)")
        ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        name = f"closed_loop_{metric}.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        names.append(name)
    return names


def run_closed_loop(run: str | Path | None, out: str | Path | None, cfg: ClosedLoopConfig = ClosedLoopConfig(),
                    scenes: list | None = None, families: tuple[str, ...] = (), progress: Progress = silent) -> dict:
    """Every policy of ``cfg.policies`` over the same seeded scenarios at every speed (see the
    module docstring); the tracked policies need ``run`` (a trained run). Writes
    ``OUT/closed_loop.md``, ``.csv``, ``.json`` (the table), ``closed_loop_run.json`` (with every
    episode's :class:`EpisodeResult`, the configuration, commit and versions) and one PNG per metric when ``out`` is given; returns the
    figures: per policy and metric, a value per speed (km/h), plus ``tracking`` and ``steps_per_s``
    (closed-loop steps per second of each policy, perception included)."""
    git_commit()  # the code this run starts on is what its record names
    needs_model = any(p in TRACKED for p in cfg.policies)
    if needs_model and run is None:
        raise ConfigError("the los_only and nlos_aware policies need a trained run (--run)")
    model, train_cfg, _ = load_fusion_run(run, "the closed loop") if needs_model else (None, None, None)
    camera = bool(needs_model and train_cfg.uses_camera)
    localizer = OnlineLocalizer(model, train_cfg, cfg.tracer, cfg.env.camera if camera else None) if needs_model else None
    results: dict = {p: {v: [] for v in cfg.speeds_kmh} for p in cfg.policies}
    wall: dict = {p: [0.0, 0] for p in cfg.policies}
    envs: dict = {}
    scores = TrackingScores(cfg.gate)
    episodes = _episodes(cfg)
    start = time.perf_counter()
    for j, i, kind, free in progress(episodes, total=len(episodes), desc="closed loop"):
        speed = cfg.speeds_kmh[j]
        if (j, kind) not in envs:
            envs[j, kind] = RadarEnv(scenes, families, config=_env_config(cfg.env, speed, camera, kind))
        env, seed = envs[j, kind], _seed(cfg, j, i)
        scenario = _conflict_free(env.scenario_for(seed)) if free else None
        # a conflict-free drive is driven as the conflict scenario it comes from
        paired = run_paired(env, seed, cfg.policies, cfg, localizer, scores, scenario, hold_speed=kind is not None)
        for p, e in paired.items():
            results[p][speed].append(dataclasses.replace(e, kind=FREE) if free else e)
            wall[p][0] += e.wall_s
            wall[p][1] += e.steps
    elapsed = time.perf_counter() - start
    summary = _summaries(results, cfg)
    figures = {**summary, "tracking": scores.result() if "nlos_aware" in cfg.policies else {},
               "steps_per_s": {p: (n / s if s > 0 else float("nan")) for p, (s, n) in wall.items()},
               "paired_policy_steps_per_s": sum(n for _, n in wall.values()) / elapsed if elapsed > 0 else float("nan")}
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        columns = ["policy", "speed (km/h)", *METRICS, "paired p (vs LOS-only)", "episodes"]
        rows = [[p, v, *(_cell(summary[p], m, v) for m in METRICS), summary[p]["paired_p"][f"{v:g}"],
                 summary[p]["episodes"][f"{v:g}"]] for p in cfg.policies for v in cfg.speeds_kmh]
        write_table(out, "closed_loop", f"Closed loop: AEB policies, {cfg.scenarios} scenarios per speed, seed {cfg.seed}",
                    columns, rows, f"warning lead: of the first true warning, over LOS-only, where both gave one; min TTC "
                    f"capped at {cfg.horizon:g} s; collision rates with their 95 % Wilson intervals; paired p: exact McNemar "
                    f"test of the policy's collisions against LOS-only's on the same scenarios; impact speed: mean over the "
                    f"collisions; NCAP score: Euro NCAP 2026 bands of the impact speeds.")
        figures["figures"] = _plot(out, summary, cfg.speeds_kmh)
        episodes = {p: {f"{v:g}": [dataclasses.asdict(e) for e in eps] for v, eps in by_speed.items()}
                    for p, by_speed in results.items()}
        record = jsonable({**figures, "episodes": episodes, "run": str(run) if run else None, "config": to_dict(cfg),
                           "git_commit": git_commit(), "versions": versions()})
        (out / "closed_loop_run.json").write_text(json.dumps(record, indent=1) + "\n")
    return jsonable(figures)

