"""A gymnasium environment: the ego car drives a sampled scenario's route, with the radar in the loop.

``nlos_radar/TJunction-v0`` (registered by ``import sim``) draws, at every reset, a scenario from
the geometry-aware sampler (:func:`sim.generate.sample_planned`: any scene files or junction
families; the built-in B1 testbed by default) with a driving ego. The ego keeps the sampled route
but not its speed profile: the action, a longitudinal acceleration, is integrated along the route
(the speed never goes negative). Pedestrians keep their sampled trajectories (open loop: they
were timed to the ego's nominal motion and do not react to the car).

* **observation** (``Dict``): ``radar`` (N_max, 5) float32 ``[x, y, doppler, rcs_dbsm, snr_db]``
  of the current frame in the radar frame (m, m/s, dBsm, dB), zero padded, with ``radar_mask``
  (N_max,) (1: a point; the N_max strongest by SNR are kept); ``odometry`` (2,) float32: wheel
  speed (m/s) and gyro yaw rate (rad/s) as read, with the errors of
  :class:`sim.actors.OdometryConfig`; with ``use_camera``, ``camera`` (H, W, 3) uint8 RGB.
* **action**: ``Box([-max_brake], [max_accel])`` m/s^2 (default -8 to +2), clipped into it.
* **reward** (:class:`RewardConfig`): ``progress`` per metre driven along the route, minus
  ``harsh_brake`` per second and m/s^2 of deceleration beyond ``harsh_decel``, minus
  ``collision + collision_per_mps * impact speed`` on the step of a collision.
* **terminated** on a collision: the moving car's footprint (:func:`sim.freespace.ego_footprint`)
  touching a pedestrian's body, a disc of the sampler's ``pedestrian_radius``
  (:func:`sim.freespace.touches`: the geometry :func:`sim.scenario.check_scenario` validates
  scenarios with); or once the junction is passed: the car's rear beyond the mouth of the arm it
  leaves by. **truncated** when the scenario's duration is reached.
* **info**: the ground truth, fixed shapes (so that vector environments stack it): ``time``,
  true ``ego_pose`` ``[x, y, yaw]``, ``ego_speed``, ``ego_accel`` (as applied), ``route_s`` (m
  along the route), ``radar_pose`` ``[x, y, z, yaw]`` (world), ``radar_label`` and
  ``radar_instance`` (N_max,) of the observed points (-1 padded), ``radar_dropped`` (points beyond
  N_max), ``collision``, ``collided_with`` (-1: none), ``impact_speed`` (m/s),
  ``junction_passed``, and ``pedestrians``: ``position``, ``velocity`` (P_max, 2), ``heading``,
  ``nlos`` (the paper's rule), ``present`` (P_max,) and ``kinds`` (their roles), world frame,
  padded to ``max_pedestrians``.

``reset(seed=...)`` reproduces an episode byte for byte: every draw of an episode comes from
one integer drawn from the environment's generator. ``reset(options={"scenario": spec})`` runs a
given :class:`sim.scenario.ScenarioSpec` instead of a sampled one. ``render()`` (``render_mode
="rgb_array"``) draws the bird's-eye view around the ego as an RGB array.

The core is pure functions (:func:`advance`, :func:`odometry_reading`, :func:`step_reward`,
:func:`junction_exit`, :func:`render_bev`); :class:`RadarEnv` holds the state.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .actors import Ego, OdometryConfig, body_mesh
from .camera import Appearance, Camera, CameraConfig, Lighting
from .freespace import FreeSpace, ego_footprint, touches
from .route import Route
from .plan import PlannedScenario
from .sampler import SamplerConfig
from .scenario import ScenarioSpec
from .schema import ArgumentError, FieldError, Schema, load_over, spec
from .simulator import RadarFrame, SimulationConfig, Simulator

__all__ = ["ENV_ID", "RewardConfig", "EnvConfig", "load_env_config", "RadarEnv", "advance", "odometry_reading",
           "step_reward", "junction_exit", "render_bev"]

#: The registered id (``gymnasium.make(ENV_ID)`` after ``import sim``).
ENV_ID = "nlos_radar/TJunction-v0"


@dataclass(frozen=True)
class RewardConfig(Schema):
    """Reward per step: ``progress`` per metre driven along the route; minus ``harsh_brake`` per
    second and m/s^2 of deceleration beyond ``harsh_decel`` (m/s^2, the speed actually lost:
    braking at a standstill costs nothing); minus ``collision + collision_per_mps * v`` on the step
    of a collision at ``v`` m/s."""

    progress: float = spec(0.1, min=0.0, max=1e3)
    harsh_decel: float = spec(4.0, min=0.0, max=20.0)
    harsh_brake: float = spec(0.1, min=0.0, max=1e3)
    collision: float = spec(10.0, min=0.0, max=1e6)
    collision_per_mps: float = spec(1.0, min=0.0, max=1e6)


@dataclass(frozen=True)
class EnvConfig(Schema):
    """The environment: simulation and sampler (the ego is always a driving one), the optional
    camera, the observation's sizes, the action's range (m/s^2), the reward, and the rendered
    view (``render_size`` pixels square, ``render_extent`` metres wide around the radar)."""

    simulation: SimulationConfig = spec(factory=SimulationConfig)
    sampler: SamplerConfig = spec(factory=SamplerConfig)
    camera: CameraConfig = spec(factory=CameraConfig)
    use_camera: bool = False
    max_points: int = spec(512, min=1, max=100_000)
    max_pedestrians: int = spec(3, min=1, max=10)
    max_accel: float = spec(2.0, gt=0.0, max=10.0)
    max_brake: float = spec(8.0, gt=0.0, max=15.0)
    reward: RewardConfig = spec(factory=RewardConfig)
    render_size: int = spec(400, min=16, max=4096)
    render_extent: float = spec(40.0, gt=1.0, max=500.0)
    conflict_run_on: float = spec(0.0, min=0.0, max=60.0, unit="s",
                                  doc="how long a conflict scenario runs on past its open-loop end, just before the touch")

    def _check(self) -> None:
        if self.sampler.pedestrians is not None and self.sampler.pedestrians > self.max_pedestrians:
            raise FieldError("max_pedestrians", f"the sampler draws {self.sampler.pedestrians} pedestrians; expected at "
                             f"least that many, got {self.max_pedestrians}")


def load_env_config(path: str | Path | None) -> EnvConfig:
    """Defaults, or a TOML file with any of the fields and sections of :class:`EnvConfig`."""
    return load_over(EnvConfig, EnvConfig(), path)


# --- the pure core ---------------------------------------------------------------------------


def advance(knots: tuple[tuple[float, float], ...], t: float, dt: float,
            accel: float) -> tuple[tuple[tuple[float, float], ...], float]:
    """Speed knots ``(time s, speed m/s)`` continued from ``t`` by ``dt`` seconds at constant
    acceleration ``accel`` (m/s^2): the speed is linear in time, and a car braking to a stop
    stays stopped (an extra knot where it reaches zero). Returns the knots and the speed at
    ``t + dt``."""
    v = knots[-1][1]
    if v + accel * dt >= 0.0:
        end = v + accel * dt
        return knots + ((t + dt, end),), end
    stop = v / -accel  # < dt
    mid = ((t + stop, 0.0),) if 1e-9 < stop < dt - 1e-9 else ()
    return knots + mid + ((t + dt, 0.0),), 0.0


def odometry_reading(speed: float, yaw_rate: float, scale: float, bias: float, config: OdometryConfig,
                     rng: np.random.Generator) -> np.ndarray:
    """(2,) float32 wheel speed (m/s) and gyro yaw rate (rad/s) as read: the true values with a
    speed scale error, a yaw-rate bias and white noise; a standing car reads exactly zero (the
    wheels do not turn, as in :func:`sim.actors.odometry`)."""
    if speed <= 0.0:
        return np.zeros(2, dtype=np.float32)
    noise = rng.standard_normal(2)
    return np.array([speed * scale + config.speed_noise_sd * noise[0],
                     yaw_rate + bias + config.yaw_rate_noise_sd * noise[1]], dtype=np.float32)


def step_reward(cfg: RewardConfig, distance: float, decel: float, dt: float, impact_speed: float | None) -> float:
    """The reward of one step (:class:`RewardConfig`): ``distance`` (m) driven, the speed lost
    per second ``decel`` (m/s^2) over ``dt`` (s), and the impact speed (m/s) of a collision
    (None: none)."""
    r = cfg.progress * distance - cfg.harsh_brake * max(0.0, decel - cfg.harsh_decel) * dt
    if impact_speed is not None:
        r -= cfg.collision + cfg.collision_per_mps * impact_speed
    return float(r)


def junction_exit(fs: FreeSpace, route: Route, length: float, front: float, step: float = 0.1) -> float:
    """Arc length (m) of the ego's reference point along ``route`` at which the whole car (body
    from ``front - length`` to ``front`` m along its heading) has left the junction: its rear
    beyond the mouth (:meth:`FreeSpace.mouth`) of the arm that the route leaves by (the one its
    final heading points along), after its closest approach to the centre; inf if it never does."""
    if len(fs.arms) < 2:
        return math.inf
    s = np.arange(0.0, route.total_length + step / 2, step)
    pos, heading, _ = route.evaluate(s)
    _, end_heading, _ = route.evaluate(np.array(route.total_length))
    dirs = np.array([a.direction for a in fs.arms[1:]])
    k = 1 + int(np.argmax(dirs @ np.array([math.cos(end_heading), math.sin(end_heading)])))
    rear = pos - (length - front) * np.column_stack([np.cos(heading), np.sin(heading)])
    margin = (rear - np.asarray(fs.arms[k].origin)) @ np.asarray(fs.arms[k].direction) - fs.mouth(k)
    closest = int(np.argmin(np.linalg.norm(pos - np.asarray(fs.arms[0].origin), axis=1)))
    out = (margin > 0) & (np.arange(len(s)) >= closest)
    if not out.any():
        return math.inf
    i = int(np.argmax(out))
    if i == 0 or margin[i - 1] > 0:
        return float(s[i])
    # between the samples the margin is close to linear (exact on a straight exit)
    return float(s[i - 1] + (s[i] - s[i - 1]) * -margin[i - 1] / (margin[i] - margin[i - 1]))


def _rgb(hex_colour: str) -> np.ndarray:
    return np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)], dtype=np.uint8)


#: Colours of the bird's-eye view (RGB).
_OFF_ROAD, _ROAD, _SOLID, _FOV = _rgb("#e8e4d8"), _rgb("#8c8c8c"), _rgb("#3a3a3a"), np.array([255, 236, 150])
_EGO, _PED_LOS, _PED_NLOS = _rgb("#2ca02c"), _rgb("#e377c2"), _rgb("#8c564b")


def render_bev(fs: FreeSpace, frame: RadarFrame, footprint: np.ndarray, pedestrian_radius: float, max_range: float,
               fov_deg: float, extent: float, size: int) -> np.ndarray:
    """(size, size, 3) uint8 bird's-eye view, ``extent`` metres wide, centred on the radar, north
    (+y, world) up: road, solids, the radar's field of view, the ego's ``footprint`` (4, 2), the
    pedestrians (NLOS ones darker) and the frame's radar points coloured by their true class."""
    import shapely

    from .plot import LABEL_COLOURS, radar_to_world

    rp = frame.radar_pose
    px = extent / size
    xs = rp[0] - extent / 2 + (np.arange(size) + 0.5) * px
    ys = rp[1] + extent / 2 - (np.arange(size) + 0.5) * px
    gx, gy = np.meshgrid(xs, ys)  # size x size, row 0 at the top
    img = np.empty((size, size, 3), dtype=np.uint8)
    img[:] = _OFF_ROAD
    img[shapely.contains_xy(fs.road, gx, gy)] = _ROAD
    img[fs.in_solid(np.column_stack([gx.ravel(), gy.ravel()])).reshape(size, size)] = _SOLID
    rel_x, rel_y = gx - rp[0], gy - rp[1]
    az = np.angle(np.exp(1j * (np.arctan2(rel_y, rel_x) - rp[3])))
    fov = (np.hypot(rel_x, rel_y) < max_range) & (np.abs(az) <= math.radians(fov_deg))
    img[fov] = (0.7 * img[fov] + 0.3 * _FOV).astype(np.uint8)
    img[shapely.contains_xy(shapely.polygons(footprint), gx, gy)] = _EGO
    for pos, nlos in zip(frame.pedestrians.position, frame.pedestrians.nlos):
        img[np.hypot(gx - pos[0], gy - pos[1]) < pedestrian_radius] = _PED_NLOS if nlos else _PED_LOS
    det = frame.detections
    world = radar_to_world(det.points[:, :2].astype(np.float64), rp)
    col = np.floor((world[:, 0] - xs[0]) / px + 0.5).astype(np.int64)
    row = np.floor((ys[0] - world[:, 1]) / px + 0.5).astype(np.int64)
    colours = np.stack([_rgb(LABEL_COLOURS[k]) for k in sorted(LABEL_COLOURS)])
    for dr in (-1, 0, 1):  # 3 x 3 pixel dots
        for dc in (-1, 0, 1):
            r, c = row + dr, col + dc
            ok = (r >= 0) & (r < size) & (c >= 0) & (c < size)
            img[r[ok], c[ok]] = colours[det.label[ok]]
    return img


# --- the stateful shell ----------------------------------------------------------------------


def _acceleration(action) -> float:
    """The one finite acceleration (m/s^2) of an action of the action space's shape (1,)."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ArgumentError("action", f"expected one acceleration (m/s^2) of shape (1,), got {action!r}") from None
    if a.shape != (1,):
        raise ArgumentError("action", f"expected one acceleration (m/s^2) of shape (1,), got shape {a.shape}")
    if not np.isfinite(a[0]):
        raise ArgumentError("action", f"expected a finite acceleration (m/s^2), got {a[0]}")
    return float(a[0])


@dataclass
class _Episode:
    """What one episode holds: its seed, scenario, simulator, free space, where the junction is
    passed (m along the route), the ego's speed knots so far, the odometry's errors, the step,
    and whether it has ended (terminated or truncated)."""

    seed: int
    scenario: ScenarioSpec
    sim: Simulator
    fs: FreeSpace
    exit_s: float
    knots: tuple[tuple[float, float], ...]
    odo_scale: float
    odo_bias: float
    k: int = 0
    ended: bool = False
    camera: Camera | None = None
    lighting: Lighting | None = None
    appearance: Appearance | None = None


class RadarEnv(gym.Env):
    """The closed-loop radar environment (see the module docstring).

    Args:
        scenes: scene files to draw scenarios from (None: the built-in B1 testbed, unless
            ``families`` are given). families: junction families (built-in names or files).
        config: everything else (:class:`EnvConfig`). render_mode: None or ``"rgb_array"``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenes: Sequence[str | Path] | None = None, families: Sequence[str] = (),
                 config: EnvConfig | None = None, render_mode: str | None = None):
        from .families import scene_sources
        from .scene import builtin_scene

        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.config = config or EnvConfig()
        if scenes is None and not families:
            scenes = [builtin_scene("b1.toml")]
        self.sources = scene_sources(scenes, tuple(families))
        self.render_mode = render_mode
        radar = self.config.simulation.radar
        self.dt = 1.0 / radar.frame_rate_hz
        self.metadata = {**self.metadata, "render_fps": radar.frame_rate_hz}
        n, reach = self.config.max_points, radar.max_range + 1.0  # noise carries a point a little past the range
        low = np.array([-reach, -reach, -radar.max_doppler, -np.inf, -np.inf], dtype=np.float32)
        obs = {
            "radar": spaces.Box(np.tile(low, (n, 1)), np.tile(-low, (n, 1)), dtype=np.float32),
            "radar_mask": spaces.MultiBinary(n),
            "odometry": spaces.Box(-np.inf, np.inf, (2,), dtype=np.float32),
        }
        if self.config.use_camera:
            cam = self.config.camera
            obs["camera"] = spaces.Box(0, 255, (cam.height, cam.width, 3), dtype=np.uint8)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(np.float32(-self.config.max_brake), np.float32(self.config.max_accel), (1,),
                                       dtype=np.float32)
        self._ep: _Episode | None = None
        self._frame: RadarFrame | None = None

    # --- episode -----------------------------------------------------------------------------

    @property
    def scenario(self) -> ScenarioSpec | None:
        """The current episode's scenario (None before the first reset): what a driver knows of
        it is its own route (``scenario.ego``); the pedestrians in it are ground truth."""
        return None if self._ep is None else self._ep.scenario

    def scenario_for(self, seed: int) -> ScenarioSpec:
        """The scenario ``reset(seed=seed)`` plays (without an ``options`` scenario)."""
        rng, _ = gym.utils.seeding.np_random(seed)
        return self._played(self._sample(int(rng.integers(0, 2**63 - 1))))

    def _played(self, scenario: ScenarioSpec) -> ScenarioSpec:
        """A drawn scenario as an episode plays it: a conflict's open-loop scenario ends just
        before the bodies touch, and a closed loop needs the time to stop, or to hit."""
        if scenario.conflict is None or self.config.conflict_run_on == 0:
            return scenario
        return replace(scenario, duration=scenario.duration + self.config.conflict_run_on)

    def _sample(self, seed: int) -> ScenarioSpec:
        from .generate import GenerationConfig, sample_planned

        generation = GenerationConfig(simulation=self.config.simulation, sampler=self.config.sampler, camera_enabled=False)
        scenario, _ = sample_planned(PlannedScenario(0, "dynamic", "env"), self.sources, generation, seed)
        return scenario

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(0, 2**63 - 1))
        scenario = (options or {}).get("scenario") or self._played(self._sample(episode_seed))
        if len(scenario.pedestrians) > self.config.max_pedestrians:
            raise ValueError(f"the scenario has {len(scenario.pedestrians)} pedestrians, more than max_pedestrians "
                             f"({self.config.max_pedestrians})")
        cfg = self.config
        sim = Simulator(scenario, cfg.simulation, seed=episode_seed)
        fs = FreeSpace(sim.scene)
        ego = scenario.ego
        exit_s = junction_exit(fs, sim.ego.trajectory.route, ego.length, ego.radar_mount[0])
        odo = np.random.default_rng([episode_seed, 2]).standard_normal(2)
        v0 = float(sim.ego.trajectory.speed.speed(0.0))
        self._ep = _Episode(episode_seed, scenario, sim, fs, exit_s, ((0.0, v0),),
                            1.0 + cfg.simulation.odometry.speed_scale_sd * odo[0],
                            cfg.simulation.odometry.yaw_rate_bias_sd * odo[1])
        if cfg.use_camera:
            look = np.random.default_rng([episode_seed, 3])
            self._ep.camera = Camera(sim.scene, cfg.camera)
            self._ep.lighting = Lighting.sample(look)
            self._ep.appearance = Appearance.sample(len(scenario.pedestrians), look)
        ego_now = self._ego()
        self._frame = sim.frame(0.0, np.random.default_rng([episode_seed, 1, 0]), ego_now)
        obs = self._observe(ego_now)
        return obs, self._info(ego_now, accel=0.0, collided_with=-1, impact=0.0, passed=False)

    @property
    def episode_seed(self) -> int | None:
        """The seed the current episode's noise streams derive from (None before the first reset)."""
        return None if self._ep is None else self._ep.seed

    @property
    def renders_camera(self) -> bool:
        """Whether the episode's observations hold camera images."""
        return self._ep is not None and self._ep.camera is not None

    def fork(self, camera: bool = True) -> "RadarEnv":
        """A copy of this environment in its current state that steps on independently (the
        scene and its Embree scenes shared, what the simulator reuses between frames its own):
        what one episode's policies share until their actions first differ. ``camera=False``: the
        copy stops rendering the camera."""
        if self._ep is None:
            raise RuntimeError("call reset() before fork()")
        twin = copy.copy(self)
        twin._ep = copy.copy(self._ep)
        # each copy keeps its own frame-to-frame reuse: one that stands still while the other drives
        twin._ep.sim = self._ep.sim.fork()
        if not camera:
            twin._ep.camera = None
        return twin

    def _ego(self) -> Ego:
        """The ego driving the scenario's route at the speeds integrated so far."""
        return self._ep.sim.ego.driven(self._ep.knots)

    def step(self, action):
        ep, cfg = self._ep, self.config
        if ep is None:
            raise RuntimeError("call reset() before step()")
        if ep.ended:
            raise RuntimeError("the episode has ended (terminated or truncated): call reset() before step()")
        accel = float(np.clip(_acceleration(action), -cfg.max_brake, cfg.max_accel))
        t0 = ep.k * self.dt
        ep.k += 1
        t = ep.k * self.dt
        v_before = ep.knots[-1][1]
        ep.knots, v_after = advance(ep.knots, t0, t - t0, accel)
        odo = cfg.simulation.odometry
        ep.odo_bias += odo.yaw_rate_bias_walk * math.sqrt(self.dt) * float(np.random.default_rng([ep.seed, 2, ep.k, 1]).standard_normal())
        ego = self._ego()
        s0, s1 = (float(x) for x in ego.trajectory.arc_length(np.array([t0, t])))
        self._frame = ep.sim.frame(t, np.random.default_rng([ep.seed, 1, ep.k]), ego)
        truth = self._frame.pedestrians
        spec_ = ep.scenario.ego
        foot = ego_footprint(self._frame.ego_pose, spec_.length, spec_.width, spec_.radar_mount[0])
        contact = touches(foot[None], truth.position, cfg.sampler.pedestrian_radius) if len(truth.position) else np.zeros(0, bool)
        moved = s1 > s0
        collided_with = int(np.argmax(contact)) if moved and contact.any() else -1
        impact = v_after if collided_with >= 0 else 0.0
        passed = s1 >= ep.exit_s
        terminated = collided_with >= 0 or passed
        truncated = not terminated and t >= ep.scenario.duration - 1e-9
        reward = step_reward(cfg.reward, s1 - s0, (v_before - v_after) / self.dt, self.dt,
                             impact if collided_with >= 0 else None)
        obs = self._observe(ego)
        info = self._info(ego, accel=accel, collided_with=collided_with, impact=impact, passed=passed)
        ep.ended = terminated or truncated
        return obs, reward, terminated, truncated, info

    # --- observation and info ----------------------------------------------------------------

    def _kept(self) -> np.ndarray:
        """Indices of the frame's points that the observation holds: the max_points strongest by
        SNR, in their original order."""
        snr = self._frame.detections.points[:, 4]
        if len(snr) <= self.config.max_points:
            return np.arange(len(snr))
        return np.sort(np.argsort(-snr, kind="stable")[: self.config.max_points])

    def _observe(self, ego: Ego) -> dict[str, np.ndarray]:
        ep, cfg, frame = self._ep, self.config, self._frame
        n = cfg.max_points
        keep = self._kept()
        radar = np.zeros((n, 5), dtype=np.float32)
        radar[: len(keep)] = frame.detections.points[keep]
        mask = np.zeros(n, dtype=np.int8)
        mask[: len(keep)] = 1
        t = ep.k * self.dt
        _, _, vel, yaw_rate = ego.trajectory.state(np.array(t))
        reading = odometry_reading(float(np.hypot(*vel)), float(yaw_rate), ep.odo_scale, ep.odo_bias, cfg.simulation.odometry,
                                   np.random.default_rng([ep.seed, 2, ep.k, 0]))
        obs = {"radar": radar, "radar_mask": mask, "odometry": reading}
        if ep.camera is not None:
            obs["camera"] = ep.camera.render(frame.ego_pose, body_mesh(list(frame.bodies)), ep.lighting, ep.appearance).rgb
        return obs

    def _info(self, ego: Ego, accel: float, collided_with: int, impact: float, passed: bool) -> dict[str, Any]:
        ep, cfg, frame = self._ep, self.config, self._frame
        n, p_max = cfg.max_points, cfg.max_pedestrians
        keep = self._kept()
        label = np.full(n, -1, dtype=np.int8)
        label[: len(keep)] = frame.detections.label[keep]
        instance = np.full(n, -1, dtype=np.int16)
        instance[: len(keep)] = frame.detections.instance[keep]
        truth = frame.pedestrians
        p = len(truth.position)

        def padded(values: np.ndarray, shape: tuple[int, ...], dtype) -> np.ndarray:
            out = np.zeros((p_max, *shape), dtype=dtype)
            out[:p] = values
            return out

        t = ep.k * self.dt
        return {
            "time": float(t),
            "ego_pose": frame.ego_pose.copy(),
            "ego_speed": float(ego.trajectory.moving_speed(np.array(t))),
            "ego_accel": float(accel),
            "route_s": float(ego.trajectory.arc_length(np.array(t))),
            "radar_pose": frame.radar_pose.copy(),
            "radar_label": label,
            "radar_instance": instance,
            "radar_dropped": int(len(frame.detections) - len(keep)),
            "collision": collided_with >= 0,
            "collided_with": collided_with,
            "impact_speed": float(impact),
            "junction_passed": bool(passed),
            "pedestrians": {
                "position": padded(truth.position, (2,), np.float64),
                "velocity": padded(truth.velocity, (2,), np.float64),
                "heading": padded(truth.heading, (), np.float64),
                "nlos": padded(truth.nlos, (), bool),
                "present": padded(np.ones(p, dtype=bool), (), bool),
                "kinds": tuple(ep.scenario.kinds) + ("",) * (p_max - len(ep.scenario.kinds)),
            },
        }

    # --- rendering ---------------------------------------------------------------------------

    def render(self):
        if self.render_mode is None or self._frame is None:
            return None
        ep, cfg = self._ep, self.config
        e = ep.scenario.ego
        foot = ego_footprint(self._frame.ego_pose, e.length, e.width, e.radar_mount[0])
        radar = cfg.simulation.radar
        return render_bev(ep.fs, self._frame, foot, cfg.sampler.pedestrian_radius, radar.max_range, radar.fov_deg,
                          cfg.render_extent, cfg.render_size)
