"""Embree-backed specular multipath tracer: one-way image-source paths and radar returns.

The scene's reflecting faces are vertical planes, so every specular path is found exactly by the
image-source method in the horizontal plane (heights follow linearly along the unfolded path).
Candidate reflector sequences are enumerated once per origin and pruned by facing tests; each
(target, sequence) pair is back-traced in bulk with numpy, and every leg of every surviving path
is checked for visibility with Embree in one call per occluder scene. Radar returns chain an
outbound path, one diffuse scatterer (pedestrian part, wall patch, ground clutter) and a return
path; pure specular loops from the radar back to itself are returns too.

Frames: world, metres, seconds. Each return keeps its provenance (the ordered interactions from
the transmitter to the receiver) and its class label is derived from it (:func:`label_from_chain`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from .geometry import crosses_any, mirror
from .labels import Label
from .scene import Reflectors, Scene

__all__ = [
    "Kind",
    "Occluder",
    "SpecularPaths",
    "Scatterers",
    "Returns",
    "Tracer",
    "label_from_chain",
    "is_nlos",
]

_EPS = 1e-4  # metres kept clear of a leg's end points in visibility queries


class Kind(IntEnum):
    """What a scatterer is; decides the label of the returns through it."""

    PEDESTRIAN = 0
    SURFACE = 1  # diffuse patch of a wall or static object
    GROUND = 2  # curb or road clutter
    LOOP = 3  # no diffuse scatterer: a pure specular loop back to the radar


def label_from_chain(order: np.ndarray, kind: np.ndarray) -> np.ndarray:
    """Class id from the number of interactions and the scatterer kind, broadcast.

    Pedestrian chains of order 1-3 are bounces 1-3; static chains of order 1 are 1st-bounce
    surface, order 3 3rd-bounce surface; static order 2, ground clutter and order > 3 are none.
    """
    order = np.asarray(order)
    kind = np.asarray(kind)
    ped = np.where((order >= 1) & (order <= 3), order, Label.NONE)
    static = np.select([order == 1, order == 3], [Label.FIRST_SURFACE, Label.THIRD_SURFACE], Label.NONE)
    out = np.where(kind == Kind.PEDESTRIAN, ped, np.where((kind == Kind.SURFACE) | (kind == Kind.LOOP), static, Label.NONE))
    return out.astype(np.int8)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def is_nlos(origin_xy: np.ndarray, targets_xy: np.ndarray, reflectors: Reflectors) -> np.ndarray:
    """The paper's rule: a target is NLOS when the ray from the radar to it crosses a reflector.

    Args:
        origin_xy: (2,) radar position. targets_xy: (n, 2). Returns (n,) bool.
    """
    targets_xy = np.asarray(targets_xy, dtype=np.float64).reshape(-1, 2)
    starts = np.broadcast_to(np.asarray(origin_xy, dtype=np.float64)[:2], targets_xy.shape)
    return crosses_any(starts, targets_xy, reflectors.p0, reflectors.p1)


class Occluder:
    """An Embree scene of triangles answering visibility queries (float32 inside)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self._scene = rtcore_scene.EmbreeScene()
        self.n_triangles = len(faces)
        if len(faces):
            TriangleMesh(
                scene=self._scene,
                vertices=np.ascontiguousarray(vertices, dtype=np.float32),
                indices=np.ascontiguousarray(faces, dtype=np.int32),
            )

    def blocked(self, start: np.ndarray, end: np.ndarray, clear_end: np.ndarray | float = 0.0) -> np.ndarray:
        """Whether each segment ``start -> end`` (k, 3) hits a triangle.

        The first and last ``_EPS`` metres, plus ``clear_end`` (k,) metres at the end, are not
        tested, so legs that start or end on a surface do not hit it.
        """
        if self.n_triangles == 0 or len(start) == 0:
            return np.zeros(len(start), dtype=bool)
        d = end - start
        length = np.linalg.norm(d, axis=1)
        unit = d / np.maximum(length, 1e-12)[:, None]
        tfar = length - 2 * _EPS - clear_end
        origin = start + _EPS * unit
        hit = self._scene.run(
            np.ascontiguousarray(origin, dtype=np.float32),
            np.ascontiguousarray(unit, dtype=np.float32),
            dists=np.ascontiguousarray(np.maximum(tfar, 0.0), dtype=np.float32),
            query="OCCLUDED",
        )
        return (hit != -1) & (tfar > 0)

    def first_hit(self, origin: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (k,) to the first hit (inf for none) and the triangle index (k,) (-1 none)."""
        if self.n_triangles == 0 or len(origin) == 0:
            return np.full(len(origin), np.inf), np.full(len(origin), -1, dtype=np.int64)
        out = self._scene.run(
            np.ascontiguousarray(origin, dtype=np.float32),
            np.ascontiguousarray(direction, dtype=np.float32),
            output=True,
        )
        prim = out["primID"].astype(np.int64)
        dist = np.where(prim >= 0, out["tfar"].astype(np.float64), np.inf)
        return dist, prim


@dataclass(frozen=True)
class SpecularPaths:
    """One-way specular paths from one origin to many targets.

    Attributes:
        target: (p,) index of the target each path ends at.
        n_reflections: (p,) number of reflections.
        reflector: (p, R) reflector ids in order from the origin, -1 padded.
        points: (p, R, 3) reflection points, world, m (nan padded).
        length: (p,) total length, m.
        depart: (p, 3) unit direction leaving the origin.
        arrive: (p, 3) unit direction of travel on the last leg, arriving at the target.
        gain: (p,) product of the reflections' power coefficients.
        rays: number of visibility rays cast to find them.
    """

    target: np.ndarray
    n_reflections: np.ndarray
    reflector: np.ndarray
    points: np.ndarray
    length: np.ndarray
    depart: np.ndarray
    arrive: np.ndarray
    gain: np.ndarray
    rays: int

    def __len__(self) -> int:
        return len(self.target)

    def take(self, index: np.ndarray) -> "SpecularPaths":
        return SpecularPaths(
            target=self.target[index],
            n_reflections=self.n_reflections[index],
            reflector=self.reflector[index],
            points=self.points[index],
            length=self.length[index],
            depart=self.depart[index],
            arrive=self.arrive[index],
            gain=self.gain[index],
            rays=self.rays,
        )


@dataclass(frozen=True)
class Scatterers:
    """Diffuse point scatterers of one frame.

    Attributes:
        position, velocity: (m, 3) world, m and m/s.
        rcs: (m,) mean monostatic RCS at normal incidence, m^2 (wall patches: sigma0 x area).
        normal: (m, 2) surface normal of a wall patch, zeros for an isotropic scatterer.
        exponent: (m,) cosine-lobe exponent n of a wall patch, which scatters
            ``cos(theta_in)^(n/2) cos(theta_out)^(n/2)`` (0 for other scatterers).
        bistatic: (m,) exponent b of the bistatic factor ``((1 + cos(beta)) / 2)^b`` every
            scatterer applies at bistatic angle beta: rough surfaces and bodies return most
            towards where they are lit from (0: no preference).
        kind: (m,) :class:`Kind`. object_id: (m,) scene object id; pedestrian ``i`` has id
            ``len(scene.objects) + i``.
        instance: (m,) pedestrian instance id, -1 for static. part: (m,) body part, -1 static.
        clearance: (m,) radius around the point that belongs to its own body (not an occluder).
    """

    position: np.ndarray
    velocity: np.ndarray
    rcs: np.ndarray
    normal: np.ndarray
    exponent: np.ndarray
    bistatic: np.ndarray
    kind: np.ndarray
    object_id: np.ndarray
    instance: np.ndarray
    part: np.ndarray
    clearance: np.ndarray

    def __len__(self) -> int:
        return len(self.position)

    @staticmethod
    def concat(items: list["Scatterers"]) -> "Scatterers":
        fields = Scatterers.__dataclass_fields__
        return Scatterers(**{f: np.concatenate([getattr(s, f) for s in items]) for f in fields})

    def take(self, index: np.ndarray) -> "Scatterers":
        return Scatterers(**{f: getattr(self, f)[index] for f in Scatterers.__dataclass_fields__})


@dataclass(frozen=True)
class Returns:
    """Radar returns of one frame with their provenance (all arrays have r rows).

    Attributes:
        scatterer: index into the frame's :class:`Scatterers`, -1 for specular loops.
        kind: the scatterer's :class:`Kind`. order: number of interactions.
        label: class id from :func:`label_from_chain`.
        chain_object: (r, C) object id of each interaction from TX to RX, -1 padded.
        chain_reflector: (r, C) reflector id of each interaction, -1 at the diffuse one.
        chain_point: (r, C, 3) interaction points (nan padded).
        length: total path length (m). range_rate: d(length)/dt / 2 (m/s).
        out_length, in_length: unfolded lengths before and after the scatterer (m).
        depart, arrive: (r, 3) unit directions leaving the radar and arriving back at it
            (``arrive`` points from the radar towards the last interaction).
        rcs: scatterer RCS including its bistatic/diffuse pattern (m^2), before fluctuation.
        gain: product of specular power coefficients.
        instance: pedestrian instance id, -1 static. scatterer_position: (r, 3) true position.
    """

    scatterer: np.ndarray
    kind: np.ndarray
    order: np.ndarray
    label: np.ndarray
    chain_object: np.ndarray
    chain_reflector: np.ndarray
    chain_point: np.ndarray
    length: np.ndarray
    range_rate: np.ndarray
    out_length: np.ndarray
    in_length: np.ndarray
    depart: np.ndarray
    arrive: np.ndarray
    rcs: np.ndarray
    gain: np.ndarray
    instance: np.ndarray
    scatterer_position: np.ndarray
    rays: int = 0

    def __len__(self) -> int:
        return len(self.scatterer)

    @staticmethod
    def concat(items: list["Returns"]) -> "Returns":
        names = [f for f in Returns.__dataclass_fields__ if f != "rays"]
        out = {f: np.concatenate([getattr(r, f) for r in items]) for f in names}
        return Returns(**out, rays=sum(r.rays for r in items))

    def take(self, index: np.ndarray) -> "Returns":
        names = [f for f in Returns.__dataclass_fields__ if f != "rays"]
        return Returns(**{f: getattr(self, f)[index] for f in names}, rays=self.rays)


@dataclass(frozen=True)
class _Sequences:
    """Reflector sequences of one length with the origin's successive images."""

    reflector: np.ndarray  # (S, m)
    image: np.ndarray  # (S, m, 2): image after each reflection


class Tracer:
    """Specular path finder and return tracer for one scene (static geometry built once)."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.reflectors = scene.reflectors
        self.static = Occluder(scene.vertices, scene.faces)
        r = scene.reflectors
        self._tangent = (r.p1 - r.p0) / np.maximum(r.length, 1e-12)[:, None]
        self._offset = np.sum(r.p0 * r.normal, axis=1)
        self._gain = scene.material_params[r.material_id, 0]

    # --- one-way paths ---------------------------------------------------------------------

    def sequences(self, origin_xy: np.ndarray, max_reflections: int) -> list[_Sequences]:
        """Reflector sequences that can carry a path from ``origin_xy``, by length 1..max.

        Pruned by facing: each image lies in front of the next reflector, and the next
        reflector lies at least partly in front of the previous one.
        """
        r = self.reflectors
        n = len(r)
        out = []
        if n == 0 or max_reflections < 1:
            return out
        side_of = r.p0 @ r.normal.T - self._offset[None]  # (n, n): p0 of row vs plane of column
        side_of1 = r.p1 @ r.normal.T - self._offset[None]
        ahead = (side_of > 1e-9) | (side_of1 > 1e-9)  # reflector i partly in front of j
        front = (origin_xy @ r.normal.T - self._offset) > 1e-9
        seq = np.nonzero(front)[0][:, None]
        img = mirror(origin_xy[None], r.p0[seq[:, 0]], r.normal[seq[:, 0]])[:, None]
        out.append(_Sequences(seq, img))
        for _ in range(1, max_reflections):
            last = seq[:, -1]
            img_last = img[:, -1]
            # (S, n): the previous image in front of candidate k, k in front of the last reflector
            img_front = img_last @ r.normal.T - self._offset[None] > 1e-9
            ok = img_front & ahead.T[last] & (np.arange(n)[None] != last[:, None])
            si, k = np.nonzero(ok)
            new_img = mirror(img_last[si], r.p0[k], r.normal[k])
            seq = np.concatenate([seq[si], k[:, None]], axis=1)
            img = np.concatenate([img[si], new_img[:, None]], axis=1)
            out.append(_Sequences(seq, img))
            if len(seq) == 0:
                break
        return out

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
        origin = np.asarray(origin, dtype=np.float64)
        targets = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
        nt = len(targets)
        clearance = np.zeros(nt) if clearance is None else np.asarray(clearance, dtype=np.float64)
        max_length = np.broadcast_to(np.asarray(max_length, dtype=np.float64), (nt,))
        R = max(max_reflections, 0)
        r = self.reflectors
        dz = targets[:, 2] - origin[2]

        cand_t, cand_refl, cand_pts = [], [], []
        # direct paths
        direct_len = np.linalg.norm(targets - origin, axis=1)
        keep = np.nonzero((direct_len <= max_length) & (direct_len > 1e-9))[0]
        cand_t.append(keep)
        cand_refl.append(np.full((len(keep), R), -1, dtype=np.int64))
        cand_pts.append(np.full((len(keep), R, 3), np.nan))

        for seqs in self.sequences(origin[:2], R):
            m = seqs.reflector.shape[1]
            last = seqs.reflector[:, -1]
            img = seqs.image[:, -1]
            # (t, S) tests linear in the target: in front of the last reflector and inside the
            # wedge from the final image through that reflector's segment
            xy = targets[:, :2]
            front = xy @ r.normal[last].T - self._offset[last][None] > 1e-9
            a, b = r.p0[last] - img, r.p1[last] - img
            sign = np.sign(_cross(a, b))
            side_a = (xy @ np.stack([-a[:, 1], a[:, 0]]) - _cross(a, img)[None]) * sign
            side_b = (xy @ np.stack([b[:, 1], -b[:, 0]]) + _cross(b, img)[None]) * sign
            ti, si = np.nonzero(front & (side_a >= -1e-9) & (side_b >= -1e-9))
            diff = xy[ti] - img[si]
            l2d_pair = np.sqrt(np.einsum("ij,ij->i", diff, diff))
            near = np.sqrt(l2d_pair**2 + dz[ti] ** 2) <= max_length[ti]
            ti, si, l2d_pair = ti[near], si[near], l2d_pair[near]
            if len(ti) == 0:
                continue
            x = targets[ti, :2]
            pts = np.full((len(ti), R, 3), np.nan)
            ok = np.ones(len(ti), dtype=bool)
            for k in range(m - 1, -1, -1):
                refl = seqs.reflector[si, k]
                img = seqs.image[si, k]
                n_k, off_k = r.normal[refl], self._offset[refl]
                d_x = np.einsum("ij,ij->i", x, n_k) - off_k
                d_i = np.einsum("ij,ij->i", img, n_k) - off_k
                ok &= d_x > 1e-9
                lam = d_i / np.where(ok, d_i - d_x, 1.0)
                q = img + lam[:, None] * (x - img)
                u = np.einsum("ij,ij->i", q - r.p0[refl], self._tangent[refl])
                ok &= (u >= -1e-9) & (u <= r.length[refl] + 1e-9)
                # height along the unfolded path: origin-to-q distance equals |image - q|
                frac = np.hypot(q[:, 0] - img[:, 0], q[:, 1] - img[:, 1]) / np.maximum(l2d_pair, 1e-12)
                z = origin[2] + frac * dz[ti]
                ok &= (z >= r.zmin[refl] - 1e-9) & (z <= r.zmax[refl] + 1e-9)
                pts[:, k, :2] = q
                pts[:, k, 2] = z
                x = q
            keep = np.nonzero(ok)[0]
            refl = np.full((len(keep), R), -1, dtype=np.int64)
            refl[:, :m] = seqs.reflector[si[keep]]
            cand_t.append(ti[keep])
            cand_refl.append(refl)
            cand_pts.append(pts[keep])

        tgt = np.concatenate(cand_t)
        refl = np.concatenate(cand_refl)
        pts = np.concatenate(cand_pts)
        return self._visible(origin, targets, tgt, refl, pts, clearance, dynamic)

    def _visible(self, origin, targets, tgt, refl, pts, clearance, dynamic) -> SpecularPaths:
        """Keep the candidate paths whose every leg is unobstructed; fill in their geometry."""
        p, R = refl.shape
        nref = np.sum(refl >= 0, axis=1)
        # chain of nodes per path: origin, reflection points, target (p, R + 2, 3)
        nodes = np.empty((p, R + 2, 3))
        nodes[:, 0] = origin
        nodes[:, 1 : R + 1] = pts
        nodes[np.arange(p), nref + 1] = targets[tgt]
        leg_path, leg_k = np.nonzero(np.arange(R + 1)[None] <= nref[:, None])
        a = nodes[leg_path, leg_k]
        b = nodes[leg_path, leg_k + 1]
        is_last = leg_k == nref[leg_path]
        clear = np.where(is_last, clearance[tgt[leg_path]], 0.0)
        blocked = self.static.blocked(a, b, clear)
        if dynamic is not None:
            blocked |= dynamic.blocked(a, b, clear)
        bad = np.zeros(p, dtype=bool)
        np.logical_or.at(bad, leg_path, blocked)
        good = ~bad
        leg_vec = b - a
        leg_len = np.linalg.norm(leg_vec, axis=1)
        length = np.zeros(p)
        np.add.at(length, leg_path, leg_len)
        first = leg_k == 0
        depart = np.zeros((p, 3))
        arrive = np.zeros((p, 3))
        depart[leg_path[first]] = leg_vec[first] / leg_len[first, None]
        arrive[leg_path[is_last]] = leg_vec[is_last] / leg_len[is_last, None]
        gain = np.prod(np.where(refl >= 0, self._gain[np.maximum(refl, 0)], 1.0), axis=1)
        idx = np.nonzero(good)[0]
        return SpecularPaths(
            target=tgt[idx],
            n_reflections=nref[idx],
            reflector=refl[idx],
            points=pts[idx],
            length=length[idx],
            depart=depart[idx],
            arrive=arrive[idx],
            gain=gain[idx],
            rays=len(a) * (2 if dynamic is not None else 1),
        )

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
    ) -> Returns:
        """All returns up to ``max_order`` interactions with total length <= ``max_length``.

        Args:
            radar: (3,) radar phase centre, world. radar_velocity: (3,) m/s.
            scatterers: the frame's diffuse scatterers.
            dynamic: occluders that move (pedestrian bodies).
        """
        radar = np.asarray(radar, dtype=np.float64)
        radar_velocity = np.asarray(radar_velocity, dtype=np.float64)
        # two reflections each way reach every labelled class; longer one-way chains would only add
        # weak order-4 ghosts at a high cost
        one_way = min(max(max_order - 1, 0), 2)
        dist = np.linalg.norm(scatterers.position - radar, axis=1)
        paths = self.specular_paths(
            radar,
            scatterers.position,
            one_way,
            dynamic=dynamic,
            clearance=scatterers.clearance,
            max_length=max_length - dist,
        )
        surface = np.linalg.norm(scatterers.normal, axis=1) > 0
        if len(paths):
            # a patch is only lit (and only radiates) on its front side
            n3 = np.column_stack([scatterers.normal, np.zeros(len(scatterers))])
            facing = np.sum(paths.arrive * n3[paths.target], axis=1)
            lit = ~surface[paths.target] | (facing < -1e-9)
            paths = paths.take(np.nonzero(lit)[0])
        combos = self._combine(paths, scatterers, radar_velocity, max_order, max_length)
        loops = self._loops(radar, radar_velocity, max_order, max_length, dynamic)
        return Returns.concat([combos, loops])

    def _combine(self, paths, sc: Scatterers, v_radar, max_order, max_length) -> Returns:
        """Pair outbound and return paths through the same scatterer."""
        order_idx = np.argsort(paths.target, kind="stable")
        paths = paths.take(order_idx)
        counts = np.bincount(paths.target, minlength=len(sc))
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        # every ordered pair (out, back) of paths to the same scatterer
        per_path = counts[paths.target]
        out_i = np.repeat(np.arange(len(paths)), per_path)
        within = np.arange(len(out_i)) - np.repeat(np.cumsum(per_path) - per_path, per_path)
        back_i = starts[paths.target[out_i]] + within
        order = paths.n_reflections[out_i] + paths.n_reflections[back_i] + 1
        length = paths.length[out_i] + paths.length[back_i]
        keep = np.nonzero((order <= max_order) & (length <= max_length))[0]
        out_i, back_i, order, length = out_i[keep], back_i[keep], order[keep], length[keep]
        j = paths.target[out_i]

        a_out, a_back = paths.arrive[out_i], paths.arrive[back_i]
        v_sc = sc.velocity[j]
        dldt = -np.sum((paths.depart[out_i] + paths.depart[back_i]) * v_radar, axis=1) + np.sum((a_out + a_back) * v_sc, axis=1)

        # diffuse pattern: wall patches by incidence/exit angles, bodies by bistatic angle beta
        n3 = np.column_stack([sc.normal[j], np.zeros(len(j))])
        cos_in = np.clip(-np.sum(a_out * n3, axis=1), 0.0, 1.0)
        cos_out = np.clip(-np.sum(a_back * n3, axis=1), 0.0, 1.0)
        lobe = (cos_in * cos_out) ** (sc.exponent[j] / 2)
        bistatic = ((1.0 + np.sum(a_out * a_back, axis=1)) / 2) ** sc.bistatic[j]
        rcs = sc.rcs[j] * lobe * bistatic

        R = paths.reflector.shape[1]
        C = max(max_order, 1)
        nr_out, nr_back = paths.n_reflections[out_i], paths.n_reflections[back_i]
        chain_refl = np.full((len(j), C), -1, dtype=np.int64)
        chain_obj = np.full((len(j), C), -1, dtype=np.int64)
        chain_pt = np.full((len(j), C, 3), np.nan)
        rows = np.arange(len(j))
        refl_obj = self.reflectors.object_id
        for k in range(R):
            on = nr_out > k
            chain_refl[rows[on], k] = paths.reflector[out_i[on], k]
            chain_pt[rows[on], k] = paths.points[out_i[on], k]
        chain_obj[rows, nr_out] = sc.object_id[j]
        chain_pt[rows, nr_out] = sc.position[j]
        for k in range(R):
            on = nr_back > k
            # the return path is traversed backwards: its reflection k sits after the scatterer
            col = nr_out[on] + nr_back[on] - k
            chain_refl[rows[on], col] = paths.reflector[back_i[on], k]
            chain_pt[rows[on], col] = paths.points[back_i[on], k]
        has_refl = chain_refl >= 0
        chain_obj[has_refl] = refl_obj[chain_refl[has_refl]]
        return Returns(
            scatterer=j,
            kind=sc.kind[j].astype(np.int8),
            order=order.astype(np.int8),
            label=label_from_chain(order, sc.kind[j]),
            chain_object=chain_obj,
            chain_reflector=chain_refl,
            chain_point=chain_pt,
            length=length,
            range_rate=dldt / 2,
            out_length=paths.length[out_i],
            in_length=paths.length[back_i],
            depart=paths.depart[out_i],
            arrive=paths.depart[back_i],
            rcs=rcs,
            gain=paths.gain[out_i] * paths.gain[back_i],
            instance=sc.instance[j],
            scatterer_position=sc.position[j],
            rays=paths.rays,
        )

    def _loops(self, radar, v_radar, max_order, max_length, dynamic) -> Returns:
        """Pure specular loops radar -> wall(s) -> radar (normal incidence and corners).

        Their RCS is that of the mirror image: a flat plane at range L/2 has RCS pi (L/2)^2.
        """
        paths = self.specular_paths(radar, radar[None], max_order, dynamic=dynamic, max_length=max_length)
        paths = paths.take(np.nonzero(paths.n_reflections > 0)[0])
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
            rays=paths.rays,
        )
