"""The specular tracer's records: one-way paths, diffuse scatterers and radar returns, and the
class label a return's provenance gives it. World frame, metres, seconds."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from .labels import Label

__all__ = ["Kind", "SpecularPaths", "Scatterers", "Returns", "label_from_chain", "take_rows"]


class Kind(IntEnum):
    """What a scatterer is; decides the label of the returns through it."""

    PEDESTRIAN = 0
    SURFACE = 1  # diffuse patch of a wall or static object
    GROUND = 2  # curb or road clutter
    LOOP = 3  # no diffuse scatterer: a pure specular loop back to the radar


def take_rows(a: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``a[index]`` along the first axis (a slice, integer or boolean index); numpy's ``take``
    copies rows of 2-D arrays many times faster than fancy indexing."""
    if isinstance(index, slice):
        return a[index]
    index = np.asarray(index)
    return np.take(a, np.flatnonzero(index) if index.dtype == bool else index, axis=0)


# label by kind (rows: Kind, then any other kind) and order (columns 0 .. 4, 4 meaning > 3)
_LABELS = np.array(
    [
        [Label.NONE, Label.FIRST, Label.SECOND, Label.THIRD, Label.NONE],
        [Label.NONE, Label.FIRST_SURFACE, Label.NONE, Label.THIRD_SURFACE, Label.NONE],
        [Label.NONE] * 5,
        [Label.NONE, Label.FIRST_SURFACE, Label.NONE, Label.THIRD_SURFACE, Label.NONE],
        [Label.NONE] * 5,
    ],
    dtype=np.int8,
)


def label_from_chain(order: np.ndarray, kind: np.ndarray) -> np.ndarray:
    """Class id from the number of interactions and the scatterer kind, broadcast.

    Pedestrian chains of order 1-3 are bounces 1-3; static chains of order 1 are 1st-bounce
    surface, order 3 3rd-bounce surface; static order 2, ground clutter and order > 3 are none.
    """
    order = np.clip(np.asarray(order), 0, 4)
    kind = np.asarray(kind)
    return _LABELS[np.where((kind >= 0) & (kind < len(Kind)), kind, len(Kind)), order]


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
        names = [f for f in SpecularPaths.__dataclass_fields__ if f != "rays"]
        return SpecularPaths(**{f: take_rows(getattr(self, f), index) for f in names}, rays=self.rays)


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
        return Scatterers(**{f: take_rows(getattr(self, f), index) for f in Scatterers.__dataclass_fields__})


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
        return Returns(**{f: take_rows(getattr(self, f), index) for f in names}, rays=self.rays)
