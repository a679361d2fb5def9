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
            changes["layout"] = _fitted_gaps(dataclasses.replace(lay, walls=overrides, **widths))
        else:
            arms = tuple(dataclasses.replace(a, width=a.width + float(rng.uniform(-cfg.road_width, cfg.road_width)))
                         for a in lay.arms)
            changes["junction"] = _fitted_gaps(dataclasses.replace(lay, walls=overrides, arms=arms))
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


def _fitted_gaps(lay):
    """The jittered layout without the wall gaps (driveways) that no longer fit on their walls:
    wider roads shorten the walls between them, a lot where arms meet at a narrow angle."""
    walls = dict(lay.walls)
    for line in lay.wall_lines():
        ov = walls.get(line.name)
        if ov is None or not ov.gaps:
            continue
        length = float(np.linalg.norm(np.subtract(line.b, line.a))) - ov.trim_start - ov.trim_end
        # the meshing's own rule: a gap may end at the wall's end
        kept = tuple(g for g in ov.gaps if g[1] <= length + 1e-9)
        if kept != ov.gaps:
            walls[line.name] = dataclasses.replace(ov, gaps=kept)
    return dataclasses.replace(lay, walls=walls)
