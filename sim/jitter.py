"""Per-scenario scene variation: the same layout with its walls, road widths and materials varied."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .scene import BUILTIN_MATERIALS, Material, SceneSpec, TJunction, WallOverride
from .schema import Schema, spec

__all__ = ["JitterConfig", "jitter_scene"]


@dataclass(frozen=True)
class JitterConfig(Schema):
    """Per-scenario scene variation: uniform in +/- these ranges (m, deg, absolute, dB)."""

    wall_offset: float = spec(0.25, min=0.0, max=5.0)
    wall_angle_deg: float = spec(0.5, min=0.0, max=30.0)
    road_width: float = spec(0.3, min=0.0, max=5.0)
    reflection: float = spec(0.08, min=0.0, max=1.0)
    backscatter_db: float = spec(2.0, min=0.0, max=30.0)


def jitter_scene(base: SceneSpec, cfg: JitterConfig, rng: np.random.Generator) -> SceneSpec:
    """The same layout with wall offsets, angles, road widths and materials varied."""
    lay = base.layout if base.layout is not None else base.junction
    changes: dict = {}
    used: set[str] = set()
    if lay is not None:
        overrides = {}
        for name in lay._wall_names():
            old = lay.walls.get(name, WallOverride())
            overrides[name] = dataclasses.replace(
                old,
                offset=old.offset + float(rng.uniform(-cfg.wall_offset, cfg.wall_offset)),
                angle_deg=old.angle_deg + float(rng.uniform(-cfg.wall_angle_deg, cfg.wall_angle_deg)),
            )
        if isinstance(lay, TJunction):
            widths = {f: getattr(lay, f) + float(rng.uniform(-cfg.road_width, cfg.road_width))
                      for f in ("road_width", "cross_road_width", "far_road_width")}
            changes["layout"] = dataclasses.replace(lay, walls=overrides, **widths)
        else:
            arms = tuple(dataclasses.replace(a, width=a.width + float(rng.uniform(-cfg.road_width, cfg.road_width)))
                         for a in lay.arms)
            changes["junction"] = dataclasses.replace(lay, walls=overrides, arms=arms)
        used = {lay.wall_material, *(o.material for o in lay.walls.values() if o.material)}
    used |= {w.material for w in base.walls}
    materials = dict(base.materials)
    for name in sorted(used):
        m: Material = materials.get(name, BUILTIN_MATERIALS.get(name))
        materials[name] = dataclasses.replace(
            m,
            reflection=float(np.clip(m.reflection + rng.uniform(-cfg.reflection, cfg.reflection), 0.0, 1.0)),
            backscatter_db=m.backscatter_db + float(rng.uniform(-cfg.backscatter_db, cfg.backscatter_db)),
        )
    return dataclasses.replace(base, materials=materials, **changes)
