"""Moving actors: articulated walking pedestrians and the ego vehicle with wheel odometry.

Pedestrians are low-poly bodies of ten rigid parts (torso, head, upper arms, forearms, thighs,
shins) driven by a sinusoidal gait whose joint angles have closed-form time derivatives, so every
part's velocity (micro-Doppler) is exact. World frame throughout unless stated; body frame: x
forward along the walking direction, y left, z up, origin on the ground below the hips.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geometry import to_world
from .poses import Mount
from .route import Route, SpeedProfile, Trajectory
from .schema import FieldError, Schema, spec

__all__ = [
    "PART_NAMES",
    "PedestrianSpec",
    "Pedestrian",
    "BodyState",
    "scatter_points",
    "body_mesh",
    "EgoSpec",
    "Ego",
    "OdometryConfig",
    "odometry",
]

PART_NAMES = (
    "torso",
    "head",
    "upper_arm_l",
    "upper_arm_r",
    "forearm_l",
    "forearm_r",
    "thigh_l",
    "thigh_r",
    "shin_l",
    "shin_r",
)
#: Share of the body's mean RCS per part (sums to 1): larger, flatter parts scatter more.
_RCS_SHARE = np.array([0.35, 0.07, 0.06, 0.06, 0.04, 0.04, 0.09, 0.09, 0.10, 0.10])


@dataclass(frozen=True)
class PedestrianSpec(Schema):
    """A pedestrian walking ``waypoints`` (world, m) at ``speed`` from ``start_time`` (s).

    ``accel_distance``: the first metres of the walk are covered at a constant acceleration from
    standstill up to ``speed`` (the Euro NCAP targets' acceleration distance G); 0 steps off at
    full speed.
    """

    waypoints: tuple[tuple[float, float], ...] = spec(min_length=2)
    speed: float = spec(1.3, min=0.1, max=4.0)
    start_time: float = spec(0.0, min=0.0)
    height: float = spec(1.75, min=1.0, max=2.2)
    rcs_dbsm: float = spec(-3.0, min=-30.0, max=10.0)
    gait_phase: float = spec(0.0, min=-10.0, max=10.0)
    corner_radius: float = spec(0.8, min=0.0, max=10.0)
    accel_distance: float = spec(0.0, min=0.0, max=20.0)

    def speed_profile(self) -> SpeedProfile:
        """Speed (m/s) over time: standing until ``start_time``, accelerating over
        ``accel_distance`` (constant acceleration: ``2 G / v`` seconds), then walking at ``speed``."""
        if self.accel_distance == 0:
            return SpeedProfile.constant(self.speed, self.start_time)
        ramp = 2 * self.accel_distance / self.speed
        if self.start_time <= 0:
            return SpeedProfile(np.array([0.0, ramp]), np.array([0.0, self.speed]))
        return SpeedProfile(np.array([0.0, self.start_time, self.start_time + ramp]), np.array([0.0, 0.0, self.speed]))

    def _check(self) -> None:
        pts = np.asarray(self.waypoints, dtype=float)
        if np.any(np.linalg.norm(np.diff(pts, axis=0), axis=1) < 1e-6):
            raise FieldError("waypoints", "consecutive waypoints must differ")


@dataclass(frozen=True)
class BodyState:
    """Pose of one pedestrian's parts at one time.

    Attributes:
        centre: (10, 3) part centres, world, m. velocity: (10, 3) m/s.
        axis: (10, 3) unit vector from each part's proximal joint to its distal end;
            axis_rate its time derivative (1/s).
        length: (10,) part lengths, m. width, depth: (10,) cross-section, m.
        heading: walking direction, rad. yaw_rate: its rate, rad/s.
    """

    centre: np.ndarray
    velocity: np.ndarray
    axis: np.ndarray
    axis_rate: np.ndarray
    length: np.ndarray
    width: np.ndarray
    depth: np.ndarray
    heading: float
    yaw_rate: float = 0.0


class Pedestrian:
    """Kinematics of one walking pedestrian (anthropometric proportions of its height)."""

    def __init__(self, spec_: PedestrianSpec):
        self.spec = spec_
        h = spec_.height
        self.trajectory = Trajectory(
            Route.from_waypoints(np.asarray(spec_.waypoints), spec_.corner_radius),
            spec_.speed_profile(),
        )
        self.hip_height = 0.53 * h
        self.thigh = 0.245 * h
        self.shin = 0.285 * h
        self.torso = 0.288 * h
        self.upper_arm = 0.186 * h
        self.forearm = 0.22 * h
        self.hip_half_width = 0.095 * h
        self.shoulder_half_width = 0.13 * h
        self.head_radius = 0.065 * h
        # full gait cycle length grows with speed (about 1.5 m at 1.4 m/s)
        self.stride = 0.8 + 0.5 * spec_.speed
        self.rcs = 10 ** (spec_.rcs_dbsm / 10) * _RCS_SHARE

    def phase(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gait phase (rad) and its rate (rad/s); the phase only advances while walking."""
        walked = self.trajectory.arc_length(t)
        rate = 2 * np.pi * self.trajectory.moving_speed(t) / self.stride
        return self.spec.gait_phase + 2 * np.pi * walked / self.stride, rate

    def envelope(self, t: float, ramp: float = 0.4) -> tuple[float, float]:
        """Gait amplitude (0-1) and its rate: limbs start and stop swinging over ``ramp`` seconds.

        The walking speed itself switches at once, but the pose stays continuous.
        """
        spec_ = self.spec
        walked = t - spec_.start_time
        remaining = (self.trajectory.route.total_length - float(self.trajectory.arc_length(np.array(t)))) / spec_.speed
        if walked <= 0 or remaining <= 0:
            return 0.0, 0.0
        a, da = _smoothstep(walked / ramp)
        b, db = _smoothstep(remaining / ramp)
        return a * b, (da * b - a * db) / ramp

    def state(self, t: float) -> BodyState:
        """Pose and velocity of every part at time ``t`` (s)."""
        t = float(t)
        pos, heading, vel, yaw_rate = self.trajectory.state(np.array(t))
        heading, yaw_rate = float(heading), float(yaw_rate)
        phi, dphi = (float(x) for x in self.phase(np.array(t)))
        env, denv = self.envelope(t)
        base = min(1.0, self.spec.speed / 1.4) ** 0.5
        ang, dang, bob, dbob = _gait_angles(phi, dphi, base * env, base * denv)
        body_c, body_v, body_u, body_du = self._parts(ang, dang, bob, dbob)
        c, s = math.cos(heading), math.sin(heading)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        world_c = body_c @ rot.T + np.array([pos[0], pos[1], 0.0])
        rel = body_c @ rot.T
        spin = yaw_rate * np.column_stack([-rel[:, 1], rel[:, 0], np.zeros(len(rel))])
        world_v = body_v @ rot.T + np.array([vel[0], vel[1], 0.0]) + spin
        world_u = body_u @ rot.T
        axis_spin = yaw_rate * np.column_stack([-world_u[:, 1], world_u[:, 0], np.zeros(len(rel))])
        world_du = body_du @ rot.T + axis_spin
        h = self.spec.height
        return BodyState(
            centre=world_c,
            velocity=world_v,
            axis=world_u,
            axis_rate=world_du,
            length=np.array(
                [self.torso, 2 * self.head_radius, self.upper_arm, self.upper_arm, self.forearm, self.forearm,
                 self.thigh, self.thigh, self.shin, self.shin]
            ),
            width=np.array([0.2, 0.13, 0.08, 0.08, 0.07, 0.07, 0.12, 0.12, 0.1, 0.1]) * h / 1.75,
            depth=np.array([0.13, 0.15, 0.08, 0.08, 0.07, 0.07, 0.13, 0.13, 0.1, 0.1]) * h / 1.75,
            heading=heading,
            yaw_rate=yaw_rate,
        )

    def _parts(self, ang: dict, dang: dict, bob: float, dbob: float) -> tuple[np.ndarray, ...]:
        """Centres, velocities, axes and axis rates of the ten parts (torso, head, upper arms,
        forearms, thighs, shins; left before right) in the body frame: x forward, z up, metres,
        the origin on the ground below the hips."""

        def link(j, dj, length, a, da):
            """Centre, distal end and their velocities of a link hanging from joint j."""
            u = np.array([math.sin(a), 0.0, -math.cos(a)])
            du = np.array([math.cos(a), 0.0, math.sin(a)]) * da
            return j + 0.5 * length * u, dj + 0.5 * length * du, j + length * u, dj + length * du, u, du

        hip_z = self.hip_height + bob
        dz = np.array([0.0, 0.0, dbob])
        centres = [np.array([0.0, 0.0, hip_z + self.torso / 2]),
                   np.array([0.0, 0.0, hip_z + self.torso + 0.03 * self.spec.height + self.head_radius])]
        vels = [dz, dz]
        axes = [np.array([0.0, 0.0, -1.0])] * 2
        axis_rates = [np.zeros(3)] * 2
        shoulders = {s: np.array([0.0, y, hip_z + self.torso]) for s, y in (("l", self.shoulder_half_width), ("r", -self.shoulder_half_width))}
        hips = {s: np.array([0.0, y, hip_z]) for s, y in (("l", self.hip_half_width), ("r", -self.hip_half_width))}
        for roots, upper, lower, upper_len, lower_len in ((shoulders, "sh", "fore", self.upper_arm, self.forearm),
                                                          (hips, "hip", "shin", self.thigh, self.shin)):
            ends = {}
            for s in ("l", "r"):
                c, dc, e, de, u, du = link(roots[s], dz, upper_len, ang[f"{upper}_{s}"], dang[f"{upper}_{s}"])
                centres.append(c), vels.append(dc), axes.append(u), axis_rates.append(du)
                ends[s] = (e, de)
            for s in ("l", "r"):
                c, dc, _, _, u, du = link(*ends[s], lower_len, ang[f"{lower}_{s}"], dang[f"{lower}_{s}"])
                centres.append(c), vels.append(dc), axes.append(u), axis_rates.append(du)
        return np.array(centres), np.array(vels), np.array(axes), np.array(axis_rates)


def _gait_angles(phi: float, dphi: float, amp: float, damp: float) -> tuple[dict, dict, float, float]:
    """Joint angles from the vertical (forward positive, rad) and their rates at gait phase
    ``phi`` (rad, rate ``dphi``) and stride amplitude ``amp`` (rate ``damp``); with the hips' bob
    (m) and its rate."""

    def osc(a, p, offset=0.0, k=1):
        """``a amp sin(k p + offset)`` and its time derivative."""
        x = k * p + offset
        return a * amp * math.sin(x), a * (damp * math.sin(x) + amp * math.cos(x) * k * dphi)

    ang, dang = {}, {}
    for side, off in (("l", 0.0), ("r", np.pi)):
        p = phi + off
        ang[f"hip_{side}"], dang[f"hip_{side}"] = osc(0.38, p)
        knee_s, dknee_s = osc(0.325, p, 1.2)
        knee, dknee = 0.325 * amp + knee_s, 0.325 * damp + dknee_s
        ang[f"shin_{side}"] = ang[f"hip_{side}"] - knee
        dang[f"shin_{side}"] = dang[f"hip_{side}"] - dknee
        ang[f"sh_{side}"], dang[f"sh_{side}"] = osc(-0.32, p)
        ang[f"fore_{side}"] = 1.3 * ang[f"sh_{side}"] - 0.35 * (0.5 + amp)
        dang[f"fore_{side}"] = 1.3 * dang[f"sh_{side}"] - 0.35 * damp
    bob, dbob = osc(0.02, phi, np.pi / 2, k=2)
    return ang, dang, bob, dbob


def _smoothstep(x: float) -> tuple[float, float]:
    """C1 step from 0 to 1 on [0, 1] and its derivative."""
    if x >= 1.0:
        return 1.0, 0.0
    return x * x * (3 - 2 * x), 6 * x * (1 - x)


def _lattice(n: int) -> np.ndarray:
    """n fixed points spread evenly over [-1/2, 1/2]^3 (an additive recurrence, no randomness)."""
    alpha = np.array([0.8191725134, 0.6710436067, 0.5497004779])  # 1 / plastic-number powers
    return (0.5 + np.outer(np.arange(n), alpha)) % 1.0 - 0.5


def scatter_points(body: BodyState, rcs: np.ndarray, per_part: int) -> tuple[np.ndarray, ...]:
    """Point scatterers spread through each part's box, with exact rigid-body velocities.

    Args:
        body: the pose of one pedestrian. rcs: (10,) mean RCS per part (m^2).
        per_part: points per part, laid out by the same fixed lattice in every part.
    Returns:
        position (10 k, 3), velocity (10 k, 3) m/s, rcs (10 k,) m^2, part index (10 k,),
        clearance (10 k,): the radius around each point that belongs to its own part.
    """
    lat = _lattice(per_part) if per_part > 1 else np.zeros((1, 3))
    # part frame: along the axis, across (lateral) and the front normal f = axis x lateral
    lateral = np.array([-math.sin(body.heading), math.cos(body.heading), 0.0])
    u, du = body.axis, body.axis_rate
    front = np.cross(u, lateral)
    spin = np.array([0.0, 0.0, body.yaw_rate])
    du_pitch = du - np.cross(spin, u)  # the axis's swing within the body, yaw spin removed
    pitch_rate = np.sum(du_pitch * front, axis=1)
    dfront = -pitch_rate[:, None] * u + np.cross(spin, front)
    dlateral = np.cross(spin, lateral)
    a = 0.8 * lat[None, :, 0:1] * body.length[:, None, None]
    b = lat[None, :, 1:2] * body.width[:, None, None]
    d = lat[None, :, 2:3] * body.depth[:, None, None]
    # parts x points x 3
    pos = body.centre[:, None] + a * u[:, None] + b * lateral + d * front[:, None]
    vel = body.velocity[:, None] + a * du[:, None] + b * dlateral + d * dfront[:, None]
    part = np.repeat(np.arange(len(body.centre)), per_part)
    clearance = 0.5 * np.maximum(body.width, body.depth)[part] + 0.02
    return (
        pos.reshape(-1, 3),
        vel.reshape(-1, 3),
        np.repeat(rcs / per_part, per_part),
        part,
        clearance,
    )


def body_mesh(states: list[BodyState]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boxes for every part of the given bodies.

    Returns:
        vertices (8 * P, 3), faces (12 * P, 3), part index (12 * P,) into the flattened parts.
    """
    if not states:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int32), np.zeros(0, dtype=np.int32)
    centre = np.concatenate([b.centre for b in states])
    axis = np.concatenate([b.axis for b in states])
    length = np.concatenate([b.length for b in states])
    width = np.concatenate([b.width for b in states])
    depth = np.concatenate([b.depth for b in states])
    heading = np.concatenate([np.full(len(b.centre), b.heading) for b in states])
    lateral = np.column_stack([-np.sin(heading), np.cos(heading), np.zeros_like(heading)])
    forward = np.cross(lateral, axis)
    corners = np.array([[sx, sy, sz] for sz in (-1, 1) for sy in (-1, 1) for sx in (-1, 1)]) * 0.5
    # P x 8 x 3: box corners spanned by the part's own axes
    verts = (
        centre[:, None]
        + corners[None, :, 0:1] * depth[:, None, None] * forward[:, None]
        + corners[None, :, 1:2] * width[:, None, None] * lateral[:, None]
        + corners[None, :, 2:3] * length[:, None, None] * axis[:, None]
    )
    box_faces = np.array(
        [[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
         [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]]
    )
    n = len(centre)
    faces = (box_faces[None] + 8 * np.arange(n)[:, None, None]).reshape(-1, 3)
    return verts.reshape(-1, 3), faces.astype(np.int32), np.repeat(np.arange(n), 12).astype(np.int32)


# --- ego vehicle ------------------------------------------------------------------------------


@dataclass(frozen=True)
class EgoSpec(Schema):
    """The ego vehicle: a route and a speed profile; static when every speed is zero.

    ``speed_knots`` are ``[time_s, speed_mps]`` pairs, linear in between. The ego reference point
    is the rear-axle centre on the ground; ``radar_mount`` is ``[x, y, z, yaw_deg]`` of the radar
    in the ego frame (x forward, y left, z up).
    """

    waypoints: tuple[tuple[float, float], ...] = spec(min_length=2)
    speed_knots: tuple[tuple[float, float], ...] = spec(((0.0, 0.0),), min_length=1)
    corner_radius: float = spec(6.0, min=0.0, max=100.0)
    radar_mount: tuple[float, float, float, float] = (3.6, 0.0, 0.6, 0.0)
    length: float = spec(4.5, gt=0.0)
    width: float = spec(1.8, gt=0.0)

    @property
    def mount(self) -> Mount:
        """The radar's mount (radians inside)."""
        return Mount.from_config(self.radar_mount)

    def _check(self) -> None:
        knots = np.asarray(self.speed_knots, float)
        if knots[0, 0] < 0:
            raise FieldError("speed_knots", f"times start at 0 s or later, got {knots[0, 0]}")
        if np.any(np.diff(knots[:, 0]) <= 0):
            raise FieldError("speed_knots", "times must increase strictly")
        if np.any(knots[:, 1] < 0):
            raise FieldError("speed_knots", "speeds must be >= 0 m/s")


class Ego:
    """The ego vehicle's true motion and its radar's pose.

    ``spec``: what the scenario says of the ego; its speed knots are the plan, which a driven
    ego (:meth:`driven`) leaves for its ``trajectory.speed``.
    """

    def __init__(self, spec_: EgoSpec, trajectory: Trajectory | None = None):
        self.spec = spec_
        if trajectory is None:
            knots = np.asarray(spec_.speed_knots, dtype=np.float64)
            route = Route.from_waypoints(np.asarray(spec_.waypoints), spec_.corner_radius)
            trajectory = Trajectory(route, SpeedProfile(knots[:, 0], knots[:, 1]))
        self.trajectory = trajectory

    def driven(self, speed_knots: tuple[tuple[float, float], ...]) -> "Ego":
        """The same ego on the same route at other speed knots ``(time s, speed m/s)``: what a
        closed-loop controller makes of it, step by step (:mod:`sim.env`). The route is not
        rebuilt, nor the spec validated again: the controller's integration keeps the knots valid."""
        knots = np.asarray(speed_knots, dtype=np.float64)
        return Ego(self.spec, Trajectory(self.trajectory.route, SpeedProfile(knots[:, 0], knots[:, 1])))

    @property
    def is_static(self) -> bool:
        return bool(np.all(self.trajectory.speed.speeds == 0))

    def pose(self, t: np.ndarray) -> np.ndarray:
        """True ego pose ``[x, y, yaw]`` (..., 3) in the world at times ``t``."""
        pos, heading, _, _ = self.trajectory.state(np.asarray(t, float))
        return np.concatenate([pos, np.asarray(heading)[..., None]], -1)

    def radar_state(self, t: float) -> tuple[np.ndarray, float, np.ndarray]:
        """Radar position (3,) world, boresight yaw (rad, world) and velocity (3,) at ``t``."""
        pos, heading, vel, yaw_rate = self.trajectory.state(np.array(float(t)))
        heading, yaw_rate = float(heading), float(yaw_rate)
        mount = self.spec.mount
        offset = to_world(np.array([mount.x, mount.y]), np.zeros(2), heading)  # the mount in world axes
        radar_xy = pos + offset
        radar_v = vel + yaw_rate * np.array([-offset[1], offset[0]])
        return np.array([radar_xy[0], radar_xy[1], mount.z]), heading + mount.yaw, np.array([radar_v[0], radar_v[1], 0.0])


@dataclass(frozen=True)
class OdometryConfig(Schema):
    """Wheel-odometry errors: speed scale and noise, yaw-rate noise and a drifting yaw-rate bias."""

    rate_hz: float = spec(100.0, min=1.0, max=1000.0)
    speed_scale_sd: float = spec(0.01, min=0.0, max=0.5)
    speed_noise_sd: float = spec(0.05, min=0.0, max=5.0)
    yaw_rate_noise_sd: float = spec(0.005, min=0.0, max=1.0)
    yaw_rate_bias_sd: float = spec(0.002, min=0.0, max=1.0)
    yaw_rate_bias_walk: float = spec(0.0005, min=0.0, max=1.0)


def odometry(ego: Ego, times: np.ndarray, config: OdometryConfig, rng: np.random.Generator) -> np.ndarray:
    """Dead-reckoned ego poses ``[x, y, yaw]`` (n, 3) at ``times`` (s, increasing, >= 0).

    Integrates wheel travel and yaw change per ``1 / rate_hz`` step, with a speed scale error,
    white noise on both and a random-walk yaw-rate bias, from the true pose at t = 0. A vehicle
    at standstill reads exactly nothing (the wheels do not turn).
    """
    times = np.asarray(times, dtype=np.float64)
    if len(times) == 0:
        return np.zeros((0, 3))
    dt = 1.0 / config.rate_hz
    n_steps = int(math.ceil(times.max() / dt)) + 1
    grid = np.arange(n_steps + 1) * dt
    # per step: the true distance and heading change, read with wheel-speed and gyro errors
    arc = ego.trajectory.arc_length(grid)
    truth = ego.pose(grid)
    ds = np.diff(arc)
    dyaw = np.diff(truth[:, 2])
    moving = ds > 0
    scale = 1.0 + config.speed_scale_sd * rng.standard_normal()
    bias0 = config.yaw_rate_bias_sd * rng.standard_normal()
    walk = np.cumsum(config.yaw_rate_bias_walk * math.sqrt(dt) * rng.standard_normal(n_steps))
    ds_meas = np.where(moving, ds * scale + config.speed_noise_sd * dt * rng.standard_normal(n_steps), 0.0)
    dyaw_meas = np.where(
        moving, dyaw + (bias0 + walk + config.yaw_rate_noise_sd * rng.standard_normal(n_steps)) * dt, 0.0
    )
    yaw = truth[0, 2] + np.concatenate([[0.0], np.cumsum(dyaw_meas)])
    # exact for steps on a straight or a circular arc: chord = ds sinc(dyaw / 2)
    chord = ds_meas * np.sinc(dyaw_meas / (2 * np.pi))
    yaw_mid = yaw[:-1] + dyaw_meas / 2
    x = truth[0, 0] + np.concatenate([[0.0], np.cumsum(chord * np.cos(yaw_mid))])
    y = truth[0, 1] + np.concatenate([[0.0], np.cumsum(chord * np.sin(yaw_mid))])
    return np.column_stack([np.interp(times, grid, x), np.interp(times, grid, y), np.interp(times, grid, yaw)])
