"""Embree-backed specular multipath tracer: one-way image-source paths and radar returns.

The scene's reflecting faces are vertical planes, so every specular path is found exactly by the
image-source method in the horizontal plane (heights follow linearly along the unfolded path).
Beam tracing (:mod:`sim.beams`) yields the reflector sequences that can be seen from the origin,
each with the windows through which it is seen; each target inside a beam is back-traced in bulk
with numpy, and every leg of every surviving path is checked for visibility with Embree in one
call per occluder scene. Radar returns chain an outbound path, one diffuse scatterer (pedestrian
part, wall patch, ground clutter) and a return path; pure specular loops from the radar back to
itself are returns too.

Frames: world, metres, seconds. Each return keeps its provenance (the ordered interactions from
the transmitter to the receiver) and its class label is derived from it
(:func:`sim.paths.label_from_chain`); the records are in :mod:`sim.paths`, the Embree visibility
queries in :mod:`sim.occluder`.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace

import numpy as np
from .beams import GROW, Beams, Blockers, Mirrors, Targets, beam_members, trace_beams
from .geometry import WORLD_EXTENT, crosses_any, rowdot
from .occluder import EPS, Occluder
from .paths import Kind, Returns, Scatterers, SpecularPaths, label_from_chain, take_rows
from .scene import Reflectors, Scene
from .schema import ArgumentError, ConfigError

__all__ = ["Tracer", "is_nlos", "MAX_REFLECTORS"]

#: The most reflector faces a scene may have: the path search keeps an (n, n) table of which face
#: lies in front of which (at most 400 MB).
MAX_REFLECTORS = 20_000

def is_nlos(origin_xy: np.ndarray, targets_xy: np.ndarray, reflectors: Reflectors) -> np.ndarray:
    """The paper's rule: a target is NLOS when the ray from the radar to it crosses a reflector.

    Args:
        origin_xy: (2,) radar position. targets_xy: (n, 2). Returns (n,) bool.
    """
    targets_xy = np.asarray(targets_xy, dtype=np.float64).reshape(-1, 2)
    starts = np.broadcast_to(np.asarray(origin_xy, dtype=np.float64)[:2], targets_xy.shape)
    return crosses_any(starts, targets_xy, reflectors.p0, reflectors.p1)


def _points3(value, name: str, single: bool) -> np.ndarray:
    """A finite point (3,) (``single``) or points (n, 3), world frame (m); anything else is a
    ValueError naming the argument."""
    try:
        points = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ArgumentError(name, f"expected {'a point (3,)' if single else 'points (n, 3)'} in metres, got {value!r}") from None
    if single and points.shape != (3,) or not single and (points.ndim != 2 or points.shape[1] != 3):
        raise ArgumentError(name, f"expected {'a point of shape (3,)' if single else 'points of shape (n, 3)'} in metres, "
                            f"got shape {points.shape}")
    bad = ~(np.abs(points) <= WORLD_EXTENT).all(axis=-1)  # NaN included
    if bad.any():
        raise ArgumentError(name, f"expected finite coordinates within {WORLD_EXTENT:g} m of the origin, got "
                            f"{points[bad][:1] if points.ndim == 2 else points}")
    return points


@dataclass(frozen=True)
class _Legs:
    """Candidate paths of one order m (p of them) with their m + 1 legs.

    ``nodes``: x, y, z columns (p, m + 2) from the origin to the target; ``delta``: the legs'
    vectors as columns (p, m + 1); ``length``, ``clear``: (p, m + 1) metres.
    """

    target: np.ndarray
    reflector: np.ndarray
    points: np.ndarray
    nodes: list
    delta: tuple
    length: np.ndarray
    clear: np.ndarray

    @property
    def order(self) -> int:
        return self.reflector.shape[1]

    def rays(self):
        """Embree rays of every leg (as :func:`segment_rays`), path-major."""
        n = self.length.size
        length = self.length.ravel()
        scale = 1.0 / np.maximum(length, 1e-12)
        origin, unit = np.empty((n, 3), dtype=np.float32), np.empty((n, 3), dtype=np.float32)
        for k in range(3):
            u = self.delta[k].ravel() * scale
            unit[:, k] = u
            origin[:, k] = self.nodes[k][:, :-1].ravel() + EPS * u
        tfar = length - 2 * EPS - self.clear.ravel()
        return origin, unit, np.maximum(tfar, 0.0).astype(np.float32), tfar > 0

    def unit(self, index: np.ndarray, leg: int) -> np.ndarray:
        """(k, 3) unit vectors of one leg of the paths ``index``."""
        return np.column_stack([d[index, leg] for d in self.delta]) / self.length[index, leg : leg + 1]

    def padded(self, index: np.ndarray, R: int) -> tuple[np.ndarray, np.ndarray]:
        """Reflector ids (k, R) and points (k, R, 3) of the paths ``index``, -1 / nan padded."""
        refl = np.full((len(index), R), -1, dtype=np.int64)
        refl[:, : self.order] = np.take(self.reflector, index, axis=0)
        pts = np.full((len(index), R, 3), np.nan)
        pts[:, : self.order] = np.take(self.points, index, axis=0)
        return refl, pts


@dataclass(frozen=True)
class _Open:
    """Paths that the static scene leaves open, with the Embree rays (origin, unit, tfar, test;
    path-major) of their legs and the path each leg belongs to (``owner``), for the occluders
    that move."""

    paths: SpecularPaths
    rays: tuple
    owner: np.ndarray

    def unblocked(self, dynamic: Occluder | None) -> tuple[np.ndarray, int]:
        """Indices of the paths whose legs ``dynamic`` leaves open too, and the rays it took."""
        if dynamic is None or not dynamic.n_triangles:
            return np.arange(len(self.paths)), 0
        origin, unit, tfar, test = self.rays
        hit = dynamic.occluded(origin, unit, tfar) & test
        blocked = np.zeros(len(self.paths), dtype=bool)
        blocked[self.owner[hit]] = True
        return np.flatnonzero(~blocked), len(origin)

    def by_target(self) -> "_Open":
        """The same paths in stable order of their targets."""
        order = np.argsort(self.paths.target, kind="stable")
        rank = np.empty(len(order), dtype=np.int64)
        rank[order] = np.arange(len(order))
        # the rays stay where they are: each leg follows its path to its new place
        return _Open(self.paths.take(order), self.rays, rank[self.owner])

    def through(self, dynamic: Occluder | None) -> SpecularPaths:
        """The paths that ``dynamic`` leaves open too."""
        keep, rays = self.unblocked(dynamic)
        return replace(self.paths.take(keep), rays=self.paths.rays + rays)


@dataclass(frozen=True)
class _Still:
    """What a radar that stands still sees of the static scatterers: their paths and the radar's
    loops that the static scene leaves open (by target, loops last), the returns through the
    scatterers with the paths each takes out and back, and the loops' returns."""

    open: _Open
    combos: Returns
    out: np.ndarray
    back: np.ndarray
    loops: Returns


def _return_targets(sc: Scatterers, radar: np.ndarray, max_length: float, radar_last: bool):
    """The one-way targets of :meth:`Tracer.returns`: the scatterers ``sc`` and, with
    ``radar_last``, the radar itself; their clearances, the longest one-way path that can still
    come back within ``max_length`` and the normals of surface targets."""
    last = 1 if radar_last else 0
    dist = np.linalg.norm(sc.position - radar, axis=1)
    return (np.vstack([sc.position, np.tile(radar, (last, 1))]), np.append(sc.clearance, np.zeros(last)),
            np.append(max_length - dist, np.full(last, max_length)), np.vstack([sc.normal, np.zeros((last, 2))]))


def _same_scatterers(a: Scatterers, b: Scatterers) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in Scatterers.__dataclass_fields__)


class Tracer:
    """Specular path finder and return tracer for one scene (static geometry built once)."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.reflectors = scene.reflectors
        n = len(scene.reflectors)
        if n > MAX_REFLECTORS:
            raise ConfigError(f"{scene.source}: the scene has {n} reflector faces, more than the {MAX_REFLECTORS} the path "
                              f"search can hold (it keeps which face lies in front of which: {n * n / 2**30:.1f} GiB)")
        self.static = Occluder(scene.vertices, scene.faces)
        self.mirrors = Mirrors.of(scene.reflectors)
        self.blockers = Blockers(scene.solids)
        self._gain = scene.material_params[scene.reflectors.material_id, 0]
        r = scene.reflectors
        self._p1x, self._p1y = np.ascontiguousarray(r.p1[:, 0]), np.ascontiguousarray(r.p1[:, 1])
        self._zmin, self._zmax = r.zmin, r.zmax
        self._beam_memo: tuple | None = None
        self._last_call: tuple | None = None
        self._still: _Still | None = None

    def fork(self) -> "Tracer":
        """A tracer of the same scene (its geometry and Embree scene shared) that keeps what it
        reuses between calls (beams, a standing radar's static share) apart from this one's."""
        return copy.copy(self)

    # --- one-way paths ---------------------------------------------------------------------

    def beams(self, origin: np.ndarray, max_reflections: int, heights: tuple[float, float], max_length: float = np.inf) -> list[Beams]:
        """The beams (:mod:`sim.beams`) of orders 1 .. ``max_reflections`` seen from ``origin`` (3,),
        hidden by the solids that cover every height in ``heights`` (zlo, zhi), metres."""
        use = self.blockers.covering(*heights)
        return trace_beams(np.asarray(origin, dtype=np.float64)[:2], self.mirrors, self.blockers, use, max_reflections, max_length)

    def specular_paths(
        self,
        origin: np.ndarray,
        targets: np.ndarray,
        max_reflections: int,
        *,
        dynamic: Occluder | None = None,
        clearance: np.ndarray | None = None,
        max_length: np.ndarray | float = np.inf,
    ) -> SpecularPaths:
        """Every specular path from ``origin`` (3,) to each of ``targets`` (t, 3).

        Args:
            max_reflections: at most this many wall reflections per path (0: direct only).
            dynamic: extra occluders of this frame (pedestrian bodies).
            clearance: (t,) metres before each target that are not tested for occlusion.
            max_length: (t,) or scalar; longer paths are dropped before visibility tests.
        """
        origin, targets = _points3(origin, "origin", single=True), _points3(targets, "targets", single=False)
        if isinstance(max_reflections, bool) or not isinstance(max_reflections, (int, np.integer)) or max_reflections < 0:
            raise ArgumentError("max_reflections", f"expected an integer >= 0, got {max_reflections!r}")
        max_length = np.broadcast_to(np.asarray(max_length, dtype=np.float64), (len(targets),))
        z = np.append(targets[:, 2], origin[2])
        reach = float(max_length.max(initial=0.0))
        beams = self.beams(origin, max_reflections, (z.min(), z.max()), reach)
        return self._paths(origin, targets, max_reflections, [(b, None) for b in beams], dynamic, clearance, max_length)

    def _paths(self, origin, targets, R, orders, dynamic, clearance, max_length, facing=None) -> SpecularPaths:
        """:meth:`specular_paths` through precomputed beams (computed for these heights or wider);
        the arguments as for :meth:`_candidates`."""
        return self._visible(self._candidates(origin, targets, R, orders, clearance, max_length, facing), R, dynamic)

    def _candidates(self, origin, targets, R, orders, clearance, max_length, facing=None) -> list[_Legs]:
        """The candidate paths of :meth:`_paths`, one :class:`_Legs` per order (direct first),
        before any visibility test.

        Args:
            R: reflections per path at most (the width of the result's reflector arrays).
            orders: per order 1, 2, ...: its beams and the targets (indices) they serve, or None
                for all.
            facing: (t, 2) normals of surface targets, which only take paths arriving from their
                front side (zero for targets lit from anywhere).
        """
        nt = len(targets)
        clearance = np.zeros(nt) if clearance is None else np.asarray(clearance, dtype=np.float64)
        max_length = np.broadcast_to(np.asarray(max_length, dtype=np.float64), (nt,))
        tx, ty, tz = (np.ascontiguousarray(targets[:, k]) for k in range(3))
        dz = tz - origin[2]
        direct_len = np.linalg.norm(targets - origin, axis=1)
        direct = np.flatnonzero((direct_len <= max_length) & (direct_len > 1e-9))
        parts = [self._legs(origin, (tx, ty, tz), direct, np.zeros((len(direct), 0), dtype=np.int64), np.zeros((len(direct), 0, 3)), clearance, facing)]
        grids = {None: Targets(tx, ty)}
        for level, only in orders[:R]:
            key = None if only is None else id(only)
            if key not in grids:
                grids[key] = Targets(tx[only], ty[only])
            ti, refl, pts = self._back_trace(origin, (tx, ty), grids[key], only, level, dz, max_length, facing)
            parts.append(self._legs(origin, (tx, ty, tz), ti, refl, pts, clearance, facing))
        return parts

    def _back_trace(self, origin, coords, grid: Targets, only, level: Beams, dz, max_length, facing):
        """Reflection points of every (target, sequence) of one order whose target lies in one of
        the sequence's beams: targets (p,), reflectors (p, m), points (p, m, 3), target-major.

        ``coords``: the targets' x and y; ``grid``: those of them with indices ``only`` (None: all);
        ``facing``: as for :meth:`_paths`.
        """
        m = level.reflector.shape[1]
        r = self.mirrors
        ti, bi = beam_members(r, level, grid)
        if only is not None:
            ti = only[ti]
        if facing is not None:
            # a surface target is only lit from its front: some of the window must lie there
            last = level.reflector[bi, m - 1]
            fx, fy = facing[ti, 0], facing[ti, 1]
            px, py = coords[0][ti], coords[1][ti]
            w0x, w0y = r.at(last, level.lo[bi])
            w1x, w1y = r.at(last, level.hi[bi])
            front = ((w0x - px) * fx + (w0y - py) * fy > -GROW) | ((w1x - px) * fx + (w1y - py) * fy > -GROW)
            keep = np.flatnonzero(front | ((fx == 0) & (fy == 0)))
            ti, bi = ti[keep], bi[keep]
        # one candidate per (target, sequence), in target-major lexicographic order
        key = ti * level.n_sequences + level.sequence[bi]
        order = np.argsort(key, kind="stable")
        key = key[order]
        first = np.ones(len(key), dtype=bool)
        first[1:] = key[1:] != key[:-1]
        order = order[first]
        ti, bi = ti[order], bi[order]
        # inside the wedge from the final image through the whole last reflector, whose tolerance
        # (a cross product) the beams' tests are looser than
        xx, xy = coords[0][ti], coords[1][ti]
        images = level.image[:, :, 0], level.image[:, :, 1]
        ix, iy = images[0][bi, m - 1], images[1][bi, m - 1]
        last = level.reflector[bi, m - 1]
        ax_, ay_ = r.px[last] - ix, r.py[last] - iy
        bx_, by_ = self._p1x[last] - ix, self._p1y[last] - iy
        sign = np.sign(ax_ * by_ - ay_ * bx_)
        side_a = (xy * ax_ - xx * ay_ - (ax_ * iy - ay_ * ix)) * sign
        side_b = (xx * by_ - xy * bx_ + (bx_ * iy - by_ * ix)) * sign
        dx, dy = xx - ix, xy - iy
        l2d_pair = np.sqrt(dx * dx + dy * dy)
        dzt = dz[ti]
        keep = np.flatnonzero((side_a >= -1e-9) & (side_b >= -1e-9) & (np.sqrt(l2d_pair**2 + dzt**2) <= max_length[ti]))
        ti, bi, l2d_pair, dzt, xx, xy = ti[keep], bi[keep], l2d_pair[keep], dzt[keep], xx[keep], xy[keep]
        pts = np.empty((len(ti), m, 3))
        ok = np.ones(len(ti), dtype=bool)
        for k in range(m - 1, -1, -1):
            refl = level.reflector[bi, k]
            ix, iy = images[0][bi, k], images[1][bi, k]
            n_x, n_y, off_k = r.nx[refl], r.ny[refl], r.offset[refl]
            d_x = (xx * n_x + xy * n_y) - off_k
            d_i = (ix * n_x + iy * n_y) - off_k
            ok &= d_x > 1e-9
            lam = d_i / np.where(ok, d_i - d_x, 1.0)
            qx, qy = ix + lam * (xx - ix), iy + lam * (xy - iy)
            u = (qx - r.px[refl]) * r.tx[refl] + (qy - r.py[refl]) * r.ty[refl]
            ok &= (u >= -1e-9) & (u <= r.length[refl] + 1e-9)
            # height along the unfolded path: origin-to-q distance equals |image - q|
            frac = np.hypot(qx - ix, qy - iy) / np.maximum(l2d_pair, 1e-12)
            zq = origin[2] + frac * dzt
            ok &= (zq >= self._zmin[refl] - 1e-9) & (zq <= self._zmax[refl] + 1e-9)
            pts[:, k, 0] = qx
            pts[:, k, 1] = qy
            pts[:, k, 2] = zq
            xx, xy = qx, qy
        keep = np.flatnonzero(ok)
        return ti[keep], np.take(level.reflector, bi[keep], axis=0), np.take(pts, keep, axis=0)

    def _legs(self, origin, targets, ti, refl, pts, clearance, facing) -> _Legs:
        """The legs of candidate paths of one order (targets ``ti``, reflectors, points), without
        those arriving at the back of a surface target."""
        p, m = refl.shape
        # nodes of each path: origin, reflection points, target; one column per coordinate (p x m + 2)
        nodes = [np.empty((p, m + 2)) for _ in range(3)]
        for k in range(3):
            nodes[k][:, 0] = origin[k]
            nodes[k][:, 1 : m + 1] = pts[:, :, k]
            nodes[k][:, m + 1] = targets[k][ti]
        dx, dy, dz = (c[:, 1:] - c[:, :-1] for c in nodes)
        length = np.sqrt(dx * dx + dy * dy + dz * dz)  # p x m + 1
        if facing is not None:
            # a patch is only lit (and only radiates) on its front side
            ux, uy = dx[:, m] / length[:, m], dy[:, m] / length[:, m]
            fx, fy = facing[ti, 0], facing[ti, 1]
            lit = np.flatnonzero(((fx == 0) & (fy == 0)) | (ux * fx + uy * fy < -1e-9))
            ti, refl, pts, dx, dy, dz, length = ti[lit], refl[lit], pts[lit], dx[lit], dy[lit], dz[lit], length[lit]
            nodes = [c[lit] for c in nodes]
        clear = np.zeros(length.shape)
        clear[:, m] = clearance[ti]
        return _Legs(ti, refl, pts, nodes, (dx, dy, dz), length, clear)

    def _visible(self, parts: list[_Legs], R: int, dynamic: Occluder | None) -> SpecularPaths:
        """Keep the candidate paths (one :class:`_Legs` per order) whose every leg is unobstructed;
        every leg is tested in one Embree call per scene."""
        return self._open(parts, R).through(dynamic)

    def _open(self, parts: list[_Legs], R: int) -> _Open:
        """The candidate paths (one :class:`_Legs` per order) that the static scene leaves open,
        all their legs tested in one Embree call."""
        rays = [q.rays() for q in parts]
        legs = np.cumsum([0] + [len(r[0]) for r in rays])
        origin, unit, tfar, test = (np.concatenate([r[k] for r in rays]) for k in range(4))
        blocked = self.static.occluded(origin, unit, tfar) & test
        open_path = [~blocked[a:b].reshape(q.length.shape).any(axis=1) for q, a, b in zip(parts, legs[:-1], legs[1:])]
        rest = np.flatnonzero(np.concatenate([np.repeat(o, q.order + 1) for q, o in zip(parts, open_path)]))
        good = [np.flatnonzero(o) for o in open_path]
        target = np.concatenate([q.target[g] for q, g in zip(parts, good)])
        reflector = np.concatenate([q.padded(g, R)[0] for q, g in zip(parts, good)])
        gain = np.prod(np.where(reflector >= 0, self._gain[np.maximum(reflector, 0)], 1.0), axis=1)
        n_reflections = np.concatenate([np.full(len(g), q.order) for q, g in zip(parts, good)])
        paths = SpecularPaths(
            target=target,
            n_reflections=n_reflections,
            reflector=reflector,
            points=np.concatenate([q.padded(g, R)[1] for q, g in zip(parts, good)]),
            length=np.concatenate([np.sum(q.length[g], axis=1) for q, g in zip(parts, good)]),
            depart=np.concatenate([q.unit(g, 0) for q, g in zip(parts, good)]),
            arrive=np.concatenate([q.unit(g, q.order) for q, g in zip(parts, good)]),
            gain=gain,
            rays=len(origin),
        )
        owner = np.repeat(np.arange(len(target)), n_reflections + 1)
        return _Open(paths, (origin[rest], unit[rest], tfar[rest], test[rest]), owner)

    # --- radar returns -----------------------------------------------------------------------

    def returns(
        self,
        radar: np.ndarray,
        radar_velocity: np.ndarray,
        scatterers: Scatterers,
        *,
        max_order: int = 3,
        max_length: float = np.inf,
        dynamic: Occluder | None = None,
        fixed: int = 0,
    ) -> Returns:
        """All returns up to ``max_order`` interactions with total length <= ``max_length``.

        Args:
            radar: (3,) radar phase centre, world. radar_velocity: (3,) m/s.
            scatterers: the frame's diffuse scatterers.
            dynamic: occluders that move (pedestrian bodies).
            fixed: the first ``fixed`` scatterers belong to the static scene (wall patches,
                clutter). While the radar stands still and they stay the same from call to call,
                their paths and returns are found once and only tested against ``dynamic`` again
                (the returns are the same; their ``rays`` count what this call cast).
        """
        radar = np.asarray(radar, dtype=np.float64)
        radar_velocity = np.asarray(radar_velocity, dtype=np.float64)
        if isinstance(fixed, bool) or not isinstance(fixed, (int, np.integer)) or not 0 <= fixed <= len(scatterers):
            raise ArgumentError("fixed", f"expected a count of scatterers in [0, {len(scatterers)}], got {fixed!r}")
        # two reflections each way reach every labelled class; longer one-way chains would only add
        # weak order-4 ghosts at a high cost
        one_way = min(max(max_order - 1, 0), 2)
        z = np.append(scatterers.position[:, 2], radar[2])
        # the heights only matter through the solids that hide
        use = self.blockers.covering(float(z.min()), float(z.max()))
        key = (radar.tobytes(), radar_velocity.tobytes(), use.tobytes(), one_way, max_order, float(max_length), fixed)
        beams = self._return_beams(key, radar, use, one_way, max_order, max_length)
        still = self._standing(key, scatterers.take(slice(0, fixed)), radar, radar_velocity, beams, max_order, max_length)
        if still is None:
            return self._traced(radar, radar_velocity, scatterers, beams, max_order, max_length, dynamic)
        moving = self._traced(radar, radar_velocity, scatterers, beams, max_order, max_length, dynamic, first=fixed, loops=False)
        keep, rays = still.open.unblocked(dynamic)
        ok = np.zeros(len(still.open.paths), dtype=bool)
        ok[keep] = True
        parts = [still.combos.take(np.flatnonzero(ok[still.out] & ok[still.back])), moving,
                 still.loops.take(np.flatnonzero(ok[len(still.open.paths) - len(still.loops):]))]
        return replace(Returns.concat(parts), rays=rays + moving.rays)

    def _traced(self, radar, v_radar, sc: Scatterers, beams, max_order, max_length, dynamic, first: int = 0,
                loops: bool = True) -> Returns:
        """The returns through scatterers ``first`` .. of ``sc``, and the radar's own loops
        (``loops``), from the beams of :meth:`_return_beams`."""
        part = sc.take(slice(first, None))
        n = len(part)
        # the radar is the last target (with ``loops``): its loops are the paths that come back to it
        orders = [(b, None if one_way else np.array([n])) for b, one_way in beams if one_way or loops]
        targets, clearance, reach, facing = _return_targets(part, radar, max_length, loops)
        paths = self._paths(radar, targets, max_order, orders, dynamic, clearance, reach, facing)
        # by target, stable: the radar's own paths come last, in their order
        paths = paths.take(np.argsort(paths.target, kind="stable"))
        split = int(np.searchsorted(paths.target, n))
        ends = replace(paths.take(slice(0, split)), target=paths.target[:split] + first)
        combos = self._combine(ends, sc, v_radar, max_order, max_length)[0]
        return Returns.concat([combos, self._loops(paths.take(slice(split, None)), v_radar, max_order)])

    def _standing(self, key: tuple, fixed: Scatterers, radar, v_radar, beams, max_order, max_length) -> "_Still | None":
        """The static scatterers' share of the returns when this call repeats the last one
        (``key``: the radar's pose and motion and the settings; ``fixed``: the same static
        scatterers), built on the first repeat; None while the radar moves."""
        last, self._last_call = self._last_call, (key, fixed)
        if last is None or last[0] != key or not _same_scatterers(last[1], fixed):
            self._still = None
            return None
        if self._still is None:
            n = len(fixed)
            orders = [(b, None if one_way else np.array([n])) for b, one_way in beams]
            targets, clearance, reach, facing = _return_targets(fixed, radar, max_length, True)
            parts = self._candidates(radar, targets, max_order, orders, clearance, reach, facing)
            found = self._open(parts, max_order).by_target()
            split = int(np.searchsorted(found.paths.target, n))
            combos, out, back = self._combine(found.paths.take(slice(0, split)), fixed, v_radar, max_order, max_length)
            self._still = _Still(found, combos, out, back, self._loops(found.paths.take(slice(split, None)), v_radar, max_order))
        return self._still

    def _return_beams(self, key: tuple, radar, use, one_way, max_order, max_length) -> list[tuple[Beams, bool]]:
        """The beams of :meth:`returns` from ``radar`` (3,) past the solids ``use``: those of every
        target up to ``one_way`` reflections (flag True), then those of the radar's own loops up to
        ``max_order`` (False). A radar that stands still asks for the same beams (``key``) every
        frame, so the last answer is kept."""
        if self._beam_memo is not None and self._beam_memo[0] == key:
            return self._beam_memo[1]
        beams = trace_beams(radar[:2], self.mirrors, self.blockers, use, one_way, max_length)
        orders = [(b, True) for b in beams]
        if len(beams) == one_way and max_order > one_way:
            # the loops stay at the radar's height, where lower solids hide too
            at_radar = self.blockers.covering(radar[2], radar[2])
            start = beams[-1] if beams else None
            loops = trace_beams(radar[:2], self.mirrors, self.blockers, at_radar, max_order, max_length, radar[:2], start)
            orders += [(b, False) for b in loops]
        self._beam_memo = (key, orders)
        return orders

    def _combine(self, paths, sc: Scatterers, v_radar, max_order, max_length) -> tuple[Returns, np.ndarray, np.ndarray]:
        """Pair outbound and return paths (sorted by scatterer) through the same scatterer: the
        returns and the indices of their out and back paths."""
        from .kernels import chain_rows, pair_paths  # numba loads with the first radar frame, not with the package

        out_i, back_i, order, length = pair_paths(paths.target, paths.n_reflections, paths.length, len(sc), max_order, max_length)
        j = paths.target[out_i]

        d_out, d_back = take_rows(paths.depart, out_i), take_rows(paths.depart, back_i)
        a_out, a_back = take_rows(paths.arrive, out_i), take_rows(paths.arrive, back_i)
        v_sc = take_rows(sc.velocity, j)
        dldt = -rowdot(d_out + d_back, v_radar) + rowdot(a_out + a_back, v_sc)

        # diffuse pattern: wall patches by incidence/exit angles, bodies by bistatic angle beta
        normal = take_rows(sc.normal, j)
        n3 = (normal[:, 0], normal[:, 1], 0.0)
        cos_in = np.clip(-rowdot(a_out, n3), 0.0, 1.0)
        cos_out = np.clip(-rowdot(a_back, n3), 0.0, 1.0)
        lobe = (cos_in * cos_out) ** (sc.exponent[j] / 2)
        bistatic = ((1.0 + rowdot(a_out, a_back)) / 2) ** sc.bistatic[j]
        rcs = sc.rcs[j] * lobe * bistatic

        # each interaction from TX to RX as a row of one table: the out path's reflections, the
        # scatterer, the back path's reflections in reverse, then padding
        R = paths.reflector.shape[1]
        row = chain_rows(out_i, back_i, j, paths.n_reflections.astype(np.int64), R, max(max_order, 1), len(paths), len(sc))
        refl = paths.reflector.ravel()
        chain_refl = np.concatenate([refl, np.full(len(sc) + 1, -1)])[row]
        refl_obj = np.where(refl >= 0, self.reflectors.object_id[np.maximum(refl, 0)], -1)
        chain_obj = np.concatenate([refl_obj, sc.object_id, [-1]])[row]
        table = np.concatenate([paths.points.reshape(-1, 3), sc.position, np.full((1, 3), np.nan)])
        return Returns(
            scatterer=j,
            kind=sc.kind[j].astype(np.int8),
            order=order.astype(np.int8),
            label=label_from_chain(order, sc.kind[j]),
            chain_object=chain_obj.astype(np.int64),
            chain_reflector=chain_refl,
            chain_point=np.take(table, row, axis=0),
            length=length,
            range_rate=dldt / 2,
            out_length=paths.length[out_i],
            in_length=paths.length[back_i],
            depart=d_out,
            arrive=d_back,
            rcs=rcs,
            gain=paths.gain[out_i] * paths.gain[back_i],
            instance=sc.instance[j],
            scatterer_position=take_rows(sc.position, j),
            rays=paths.rays,
        ), out_i, back_i

    def _loops(self, paths, v_radar, max_order) -> Returns:
        """Pure specular loops radar -> wall(s) -> radar (normal incidence and corners), from the
        paths that lead back to the radar.

        Their RCS is that of the mirror image: a flat plane at range L/2 has RCS pi (L/2)^2.
        """
        n = len(paths)
        C = max(max_order, 1)
        chain_refl = np.full((n, C), -1, dtype=np.int64)
        R = paths.reflector.shape[1]
        chain_refl[:, : min(R, C)] = paths.reflector[:, :C]
        chain_obj = np.where(chain_refl >= 0, self.reflectors.object_id[np.maximum(chain_refl, 0)], -1)
        chain_pt = np.full((n, C, 3), np.nan)
        chain_pt[:, : min(R, C)] = paths.points[:, :C]
        dldt = np.sum((paths.arrive - paths.depart) * v_radar, axis=1)
        order = paths.n_reflections
        half = paths.length / 2
        kind = np.full(n, Kind.LOOP, dtype=np.int8)
        return Returns(
            scatterer=np.full(n, -1, dtype=np.int64),
            kind=kind,
            order=order.astype(np.int8),
            label=label_from_chain(order, kind),
            chain_object=chain_obj,
            chain_reflector=chain_refl,
            chain_point=chain_pt,
            length=paths.length,
            range_rate=dldt / 2,
            out_length=half,
            in_length=half,
            depart=paths.depart,
            arrive=-paths.arrive,
            rcs=math.pi * half**2,
            gain=paths.gain,
            instance=np.full(n, -1, dtype=np.int64),
            scatterer_position=np.full((n, 3), np.nan),
        )
