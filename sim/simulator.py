"""One scenario in motion: actors, scatterers and the radar, frame by frame.

:class:`Simulator` holds what does not change during a scenario (the scene's Embree geometry,
wall patches, ground clutter) and computes a :class:`RadarFrame` for any time from a seeded
generator; frames do not depend on each other, so any subset can be computed in any order.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace

import numpy as np

from .actors import BodyState, Ego, OdometryConfig, Pedestrian, body_mesh, scatter_points
from .geometry import rowdot
from .detection import Detections, detect
from .radar import RadarConfig
from .raytrace import Tracer, is_nlos
from .occluder import Occluder
from .paths import Kind, Returns, Scatterers
from .scenario import ScenarioSpec
from .scene import OBJECT_KINDS
from .meshing import build_scene
from .schema import ArgumentError, Schema, spec

__all__ = ["SimulationConfig", "PedestrianTruth", "RadarFrame", "Simulator"]


@dataclass(frozen=True)
class SimulationConfig(Schema):
    """Fidelity knobs of the simulation besides the sensor itself.

    ``patch_spacing``: wall surfaces are sampled into diffuse patches this far apart (m);
    ``points_per_part``: scatter points along each body part; ``body_bistatic_exponent`` and
    ``surface_bistatic_exponent``: a body or wall patch scatters ``((1 + cos beta) / 2)^b`` of its
    monostatic RCS at bistatic angle beta (it returns most towards where it is lit from; ground
    clutter is isotropic); ``max_order``: returns with up to this many interactions are traced
    (orders above 3 become unlabelled ghosts).
    """

    radar: RadarConfig = spec(factory=RadarConfig)
    odometry: OdometryConfig = spec(factory=OdometryConfig)
    patch_spacing: float = spec(0.1, min=0.01, max=5.0)
    points_per_part: int = spec(8, min=1, max=50)
    body_bistatic_exponent: float = spec(16.0, min=0.0, max=100.0)
    surface_bistatic_exponent: float = spec(40.0, min=0.0, max=100.0)
    max_order: int = spec(4, min=1, max=5)


@dataclass(frozen=True)
class PedestrianTruth:
    """Ground truth of every pedestrian at one time (P rows, world frame).

    ``position`` is the hip centre projected on the ground (m), ``velocity`` its velocity (m/s),
    ``nlos`` the paper's rule (the radar-to-pedestrian ray crosses a reflector), ``los`` whether
    the radar sees part of the body: a straight, unobstructed line from the radar to one of its
    scatter points inside the azimuth field of view, at any range (None where not computed).
    """

    position: np.ndarray
    velocity: np.ndarray
    heading: np.ndarray
    nlos: np.ndarray
    los: np.ndarray | None = None


@dataclass(frozen=True)
class RadarFrame:
    """Everything the simulator knows about one radar frame.

    ``ego_pose`` ``[x, y, yaw]`` is the true pose; ``radar_pose`` ``[x, y, z, yaw]`` the radar's
    in the world (m, rad); ``returns`` all traced returns before detection; ``bodies`` the
    pedestrians' poses (for the camera and lidar).
    """

    time: float
    ego_pose: np.ndarray
    radar_pose: np.ndarray
    radar_velocity: np.ndarray
    detections: Detections
    pedestrians: PedestrianTruth
    returns: Returns
    bodies: tuple[BodyState, ...]


class Simulator:
    """Simulates one scenario.

    Args:
        scenario: scene, ego and pedestrians. config: fidelity and sensor; a configured radar
            mount replaces the ego's (``scenario`` then holds the scenario as simulated).
        seed: seeds the static clutter layout (the same for every frame of the scenario).
        source: where the scene came from; relative mesh paths are resolved next to it.
    """

    def __init__(self, scenario: ScenarioSpec, config: SimulationConfig, seed: int, source: str = "<scenario>"):
        self.scene = build_scene(scenario.scene, source=source)
        if config.radar.mount is not None:
            scenario = replace(scenario, ego=replace(scenario.ego, radar_mount=config.radar.mount))
        self.scenario = scenario
        self.config = config
        self.tracer = Tracer(self.scene)
        self.ego = Ego(scenario.ego)
        self.pedestrians = [Pedestrian(p) for p in scenario.pedestrians]
        self.radar_height = scenario.ego.radar_mount[2]
        self._patches = self._wall_patches()
        self._patch_scatterers = self._surface(self._patches)
        self._clutter = self._static_clutter(np.random.default_rng([seed, 1]))

    # --- static scatterers ---------------------------------------------------------------------

    def _wall_patches(self) -> dict[str, np.ndarray]:
        """Diffuse patches at radar height along every reflecting face."""
        r = self.scene.reflectors
        n = np.maximum(np.ceil(r.length / self.config.patch_spacing).astype(np.int64), 1)
        face = np.repeat(np.arange(len(r)), n)
        within = np.arange(len(face)) - np.repeat(np.cumsum(n) - n, n)
        frac = (within + 0.5) / n[face]
        xy = r.p0[face] + frac[:, None] * (r.p1[face] - r.p0[face])
        z = np.clip(self.radar_height, r.zmin[face], r.zmax[face])
        params = self.scene.material_params[r.material_id[face]]
        return dict(
            position=np.column_stack([xy, z]),
            normal=r.normal[face],
            width=r.length[face] / n[face],
            height=r.zmax[face] - r.zmin[face],
            sigma0=params[:, 1],
            exponent=params[:, 2],
            object_id=r.object_id[face],
        )

    def _surface(self, pt: dict[str, np.ndarray]) -> Scatterers:
        """Every wall patch as a scatterer; its RCS depends on the range and is set per frame."""
        m = len(pt["position"])
        return Scatterers(
            position=pt["position"],
            velocity=np.zeros((m, 3)),
            rcs=np.zeros(m),
            normal=pt["normal"],
            exponent=pt["exponent"],
            bistatic=np.full(m, self.config.surface_bistatic_exponent),
            kind=np.full(m, Kind.SURFACE, dtype=np.int8),
            object_id=pt["object_id"].astype(np.int64),
            instance=np.full(m, -1, dtype=np.int64),
            part=np.full(m, -1, dtype=np.int64),
            clearance=np.zeros(m),
        )

    def _ground_height(self, xy: np.ndarray) -> np.ndarray:
        """Height (m) of the road or sidewalk surface under each point (k, 2)."""
        origin = np.column_stack([xy, np.full(len(xy), 50.0)])
        down = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
        _, prim = self.tracer.static.first_hit(origin, down)
        kinds = self.scene.object_kind_ids()[self.scene.face_object[np.maximum(prim, 0)]]
        ground = (prim >= 0) & np.isin(kinds, [OBJECT_KINDS.index("road"), OBJECT_KINDS.index("sidewalk")])
        # the height on the hit triangle's plane in float64: Embree's float32 distance from 50 m up
        # would quantise it by microns, which the body's velocity (no slope term) does not follow
        a, b, c = (self.scene.vertices[self.scene.faces[np.maximum(prim, 0), k]] for k in range(3))
        n = np.cross(b - a, c - a)
        safe = np.where(np.abs(n[:, 2]) > 1e-12, n[:, 2], 1.0)
        z = a[:, 2] - (n[:, 0] * (xy[:, 0] - a[:, 0]) + n[:, 1] * (xy[:, 1] - a[:, 1])) / safe
        return np.where(ground & (np.abs(n[:, 2]) > 1e-12), z, 0.0)

    def _static_clutter(self, rng: np.random.Generator) -> Scatterers:
        """Ground scatterers scattered over the scene and point scatterers along the curbs."""
        cl = self.config.radar.clutter
        x0, y0, x1, y1 = self.scene.bounds
        count = rng.poisson(cl.ground_density * (x1 - x0) * (y1 - y0))
        xy = np.column_stack([rng.uniform(x0, x1, count), rng.uniform(y0, y1, count)])
        ground_rcs = 10 ** (cl.ground_rcs_dbsm / 10) * rng.exponential(1.0, count)
        curbs = self.scene.curbs
        seg_len = np.linalg.norm(curbs[:, 1] - curbs[:, 0], axis=1)
        n = np.maximum(np.floor(seg_len / cl.curb_spacing).astype(np.int64), 0)
        seg = np.repeat(np.arange(len(curbs)), n)
        within = np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n)
        frac = (within + 0.5) / np.maximum(n[seg], 1)
        curb_xy = curbs[seg, 0] + frac[:, None] * (curbs[seg, 1] - curbs[seg, 0])
        # a hair on the road side of the curb face, so the point is not inside the sidewalk slab
        d = curbs[seg, 1] - curbs[seg, 0]
        outward = np.column_stack([d[:, 1], -d[:, 0]]) / np.maximum(np.linalg.norm(d, axis=1), 1e-12)[:, None]
        probe = curb_xy + 0.02 * outward
        flip = self._ground_height(probe) > 0.5 * self.scene.curb_height
        curb_xy = curb_xy + np.where(flip[:, None], -0.02, 0.02) * outward
        curb_rcs = 10 ** (cl.curb_rcs_dbsm / 10) * cl.curb_spacing * np.ones(len(curb_xy))
        all_xy = np.vstack([xy, curb_xy])
        z = np.concatenate([self._ground_height(xy) + 0.02, np.full(len(curb_xy), 0.5 * self.scene.curb_height)])
        m = len(all_xy)
        road_id = next(i for i, o in enumerate(self.scene.objects) if o.kind == "road")
        return Scatterers(
            position=np.column_stack([all_xy, z]),
            velocity=np.zeros((m, 3)),
            rcs=np.concatenate([ground_rcs, curb_rcs]),
            normal=np.zeros((m, 2)),
            exponent=np.zeros(m),
            bistatic=np.zeros(m),
            kind=np.full(m, Kind.GROUND, dtype=np.int8),
            object_id=np.full(m, road_id, dtype=np.int64),
            instance=np.full(m, -1, dtype=np.int64),
            part=np.full(m, -1, dtype=np.int64),
            clearance=np.zeros(m),
        )

    # --- frames --------------------------------------------------------------------------------

    def frame_times(self) -> np.ndarray:
        """Frame timestamps (s) of the whole scenario at the radar's frame rate."""
        n = int(math.floor(self.scenario.duration * self.config.radar.frame_rate_hz + 1e-9))
        return np.arange(n) / self.config.radar.frame_rate_hz

    def pedestrian_truth(self, t: float, radar_xy: np.ndarray) -> PedestrianTruth:
        """Ground-truth pedestrian positions, velocities and LOS/NLOS at time ``t``."""
        states = [p.trajectory.state(np.array(float(t))) for p in self.pedestrians]
        pos = np.array([s[0] for s in states]).reshape(-1, 2)
        return PedestrianTruth(
            position=pos,
            velocity=np.array([s[2] for s in states]).reshape(-1, 2),
            heading=np.array([float(s[1]) for s in states]),
            nlos=is_nlos(radar_xy, pos, self.scene.reflectors),
        )

    def bodies(self, t: float) -> list[BodyState]:
        """Every pedestrian's pose at ``t``, standing on the road or sidewalk under it."""
        bodies = [p.state(t) for p in self.pedestrians]
        if not bodies:
            return bodies
        ground = self._ground_height(np.array([b.centre[0, :2] for b in bodies]))
        return [_lift(b, g) for b, g in zip(bodies, ground)]

    def scatterers(self, t: float, radar: np.ndarray, bodies: list[BodyState] | None = None) -> tuple[Scatterers, Occluder]:
        """The frame's scatterers (wall patches near the radar, clutter, then the bodies: the static
        ones first) and body occluder."""
        radar_cfg = self.config.radar
        pt = self._patches
        rel = pt["position"] - radar
        dist = np.sqrt(rowdot(rel, rel))
        near = np.flatnonzero(dist < radar_cfg.max_range)
        footprint = 2 * dist[near] * math.tan(math.radians(radar_cfg.elevation_beamwidth_deg) / 2)
        area = pt["width"][near] * np.minimum(pt["height"][near], footprint)
        walls = replace(self._patch_scatterers.take(near), rcs=pt["sigma0"][near] * area)
        rel = self._clutter.position - radar
        clutter_near = np.flatnonzero(np.sqrt(rowdot(rel, rel)) < radar_cfg.max_range)
        parts = [walls, self._clutter.take(clutter_near)]
        if bodies is None:
            bodies = self.bodies(t)
        n_obj = len(self.scene.objects)
        for i, (ped, body) in enumerate(zip(self.pedestrians, bodies)):
            pos, vel, rcs, part, clear = scatter_points(body, ped.rcs, self.config.points_per_part)
            k = len(pos)
            parts.append(
                Scatterers(
                    position=pos,
                    velocity=vel,
                    rcs=rcs,
                    normal=np.zeros((k, 2)),
                    exponent=np.zeros(k),
                    bistatic=np.full(k, self.config.body_bistatic_exponent),
                    kind=np.full(k, Kind.PEDESTRIAN, dtype=np.int8),
                    object_id=np.full(k, n_obj + i, dtype=np.int64),
                    instance=np.full(k, i, dtype=np.int64),
                    part=part.astype(np.int64),
                    clearance=clear,
                )
            )
        verts, faces, _ = body_mesh(bodies)
        return Scatterers.concat(parts), Occluder(verts, faces)

    def fork(self) -> "Simulator":
        """The same simulator with a tracer of its own (:meth:`sim.raytrace.Tracer.fork`): for
        a copy of an episode that goes on from here independently."""
        twin = copy.copy(self)
        twin.tracer = self.tracer.fork()
        return twin

    def frame(self, t: float, rng: np.random.Generator, ego: Ego | None = None) -> RadarFrame:
        """Trace and detect the radar frame at time ``t`` (s); all noise is drawn from ``rng``.

        ``ego``: the ego's motion, when it is not the scenario's own (a closed-loop controller
        drives the scenario's route at speeds of its choosing, :mod:`sim.env`).
        """
        # the last frame of a closed-loop episode may fall up to a frame period past the duration
        latest = self.scenario.duration + 1.0 / self.config.radar.frame_rate_hz
        if not 0.0 <= t <= latest:
            raise ArgumentError("t", f"expected a time in [0, {latest:g}] s (the scenario's {self.scenario.duration:g} s and "
                                f"a frame), got {t}")
        ego = self.ego if ego is None else ego
        radar, yaw, v_radar = ego.radar_state(t)
        bodies = self.bodies(t)
        sc, occluder = self.scatterers(t, radar, bodies)
        fixed = int(np.count_nonzero(sc.kind != Kind.PEDESTRIAN))
        cfg = self.config
        returns = self.tracer.returns(
            radar,
            v_radar,
            sc,
            max_order=cfg.max_order,
            max_length=2 * cfg.radar.max_range,
            dynamic=occluder,
            fixed=fixed,
        )
        detections = detect(returns, radar, yaw, cfg.radar, rng)
        truth = replace(self.pedestrian_truth(t, radar[:2]), los=self.line_of_sight(radar, yaw, sc, occluder))
        return RadarFrame(
            time=float(t),
            ego_pose=ego.pose(np.array(float(t))),
            radar_pose=np.array([radar[0], radar[1], radar[2], yaw]),
            radar_velocity=v_radar,
            detections=detections,
            pedestrians=truth,
            returns=returns,
            bodies=tuple(bodies),
        )

    def line_of_sight(self, radar: np.ndarray, yaw: float, sc: Scatterers, occluder: Occluder) -> np.ndarray:
        """(P,) whether each pedestrian has a scatter point of ``sc`` that the radar at ``radar``
        (3,) with boresight ``yaw`` (rad, world) sees straight and unobstructed by the scene and the
        other bodies (its own body's clearance excepted, as for a direct return), inside the azimuth
        field of view, at any range."""
        body = np.flatnonzero(sc.kind == Kind.PEDESTRIAN)
        start = np.broadcast_to(radar, (len(body), 3))
        end = sc.position[body]
        blocked = self.tracer.static.blocked(start, end, sc.clearance[body]) | occluder.blocked(start, end, sc.clearance[body])
        rel = end[:, :2] - radar[:2]
        azimuth = np.arctan2(rel[:, 1], rel[:, 0]) - yaw
        inside = np.abs(np.angle(np.exp(1j * azimuth))) <= math.radians(self.config.radar.fov_deg)
        seen = np.zeros(len(self.pedestrians), dtype=bool)
        seen[sc.instance[body[~blocked & inside]]] = True
        return seen


def _lift(body: BodyState, dz: float) -> BodyState:
    """The same body standing ``dz`` metres higher."""
    return replace(body, centre=body.centre + np.array([0.0, 0.0, dz]))
