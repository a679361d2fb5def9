"""The scene commands: ``nlos scene`` (reflectors and bounds), ``nlos paths`` (specular paths
between two points) and ``nlos view`` (one frame drawn)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sim.schema import ConfigError

from .args import existing_file, integer, number, picture, point, seed_argument

__all__ = ["COMMANDS", "MAX_REFLECTIONS"]

#: The most specular reflections ``nlos paths`` searches: the reflector sequences grow as n^k.
MAX_REFLECTIONS = 4


def _scene_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", type=existing_file, help="scene file (TOML)")
    p.add_argument("--json", action="store_true", help='print {"reflectors": [[x0, y0, x1, y1], ...], "bounds": [...]}')


def scene(args: argparse.Namespace) -> int:
    from sim.meshing import load_scene

    built = load_scene(args.scene)
    refl = built.reflectors
    if args.json:
        print(json.dumps({"reflectors": np.round(refl.segments, 6).tolist(), "bounds": np.round(built.bounds, 6).tolist()}))
        return 0
    x0, y0, x1, y1 = built.bounds
    print(f"scene {built.name} ({args.scene}): bounds x [{x0:.2f}, {x1:.2f}] m, y [{y0:.2f}, {y1:.2f}] m")
    print(f"{len(built.objects)} objects, {len(built.faces)} triangles, {len(refl)} reflectors")
    for i, seg in enumerate(refl.segments):
        obj = built.objects[refl.object_id[i]]
        print(f"  [{i:3d}] {obj.name:<16} ({seg[0]:8.3f}, {seg[1]:8.3f}) -> ({seg[2]:8.3f}, {seg[3]:8.3f})  "
              f"normal ({refl.normal[i, 0]:+.3f}, {refl.normal[i, 1]:+.3f})  {built.materials[refl.material_id[i]]}")
    return 0


def _paths_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", type=existing_file, help="scene file (TOML)")
    p.add_argument("--from", dest="origin", type=point, required=True, metavar="X,Y",
                   help="start point in the scene's world frame (m), e.g. --from -8,-1")
    p.add_argument("--to", dest="target", type=point, required=True, metavar="X,Y", help="end point in the world frame (m)")
    p.add_argument("--max-reflections", type=integer(0, MAX_REFLECTIONS), default=2, metavar="K",
                   help=f"most specular reflections per path, 0-{MAX_REFLECTIONS} (default 2; 0: the direct path only)")
    p.add_argument("--height", type=number(0.0, 100.0, "m", lo_open=True), default=0.6,
                   help="height of both points above the ground (m), default the radar's")
    p.add_argument("--json", action="store_true", help='print {"paths": [{"reflectors", "points", "length"}, ...]}')


def paths(args: argparse.Namespace) -> int:
    from sim.meshing import load_scene
    from sim.raytrace import Tracer

    built = load_scene(args.scene)
    origin = np.array([*args.origin, args.height])
    target = np.array([[*args.target, args.height]])
    found = Tracer(built).specular_paths(origin, target, args.max_reflections)
    out = []
    for i in np.lexsort((found.length, found.n_reflections)):
        k = int(found.n_reflections[i])
        out.append({"reflectors": [int(r) for r in found.reflector[i, :k]],
                    "points": np.round(found.points[i, :k, :2], 6).tolist(),
                    "length": round(float(found.length[i]), 6)})
    if args.json:
        print(json.dumps({"paths": out}))
        return 0
    print(f"{len(out)} specular paths from {args.origin} to {args.target} (height {args.height} m):")
    for p in out:
        via = " -> ".join(f"#{r} {built.objects[built.reflectors.object_id[r]].name}" for r in p["reflectors"]) or "direct"
        print(f"  {p['length']:9.4f} m  {via}")
    return 0


def _view_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", type=existing_file, help="scene file (.toml: simulates its demo scenario) or scenario file (.npz)")
    p.add_argument("--frame", type=integer(0), default=0, help="frame of a scenario file")
    seed_argument(p, "scene mode: demo scenario seed")
    p.add_argument("--time", type=number(0.0, 3600.0, "s"), default=3.0, help="scene mode: time in the demo scenario (s)")
    p.add_argument("--ego-speed", type=number(0.0, 200.0, "km/h"), default=0.0,
                   help="scene mode: ego speed (km/h), 0 for ego-static")
    p.add_argument("--out", type=picture, default=Path("frame.png"), help="picture to write (.png, .pdf or .svg; default frame.png)")


def _demo_frame(args: argparse.Namespace, plt):
    """The figure of the scene file's demo scenario at ``--time``; with its points' labels."""
    from sim.meshing import load_scene
    from sim.plot import draw_bev
    from sim.sampler import demo_scenario
    from sim.simulator import SimulationConfig, Simulator

    built = load_scene(args.file)
    scenario = demo_scenario(built.spec, np.random.default_rng(args.seed), ego_speed_kmh=args.ego_speed)
    if args.time > scenario.duration:
        raise ConfigError(f"{args.file}: --time {args.time} s is past the end of the demo scenario ({scenario.duration} s)")
    config = SimulationConfig()
    sim = Simulator(scenario, config, seed=args.seed, source=built.source)
    frame = sim.frame(args.time, np.random.default_rng([args.seed, int(round(args.time * 1000))]))
    det = frame.detections
    kinds = sim.scene.object_kind_ids()[sim.scene.face_object]
    fig, ax = plt.subplots(figsize=(9, 9))
    draw_bev(ax, reflectors=sim.scene.reflectors.segments, radar_pose=frame.radar_pose, ego_pose=frame.ego_pose,
             points=det.points[:, :2], labels=det.label, scatterers=det.scatterer_position,
             peds_xy=frame.pedestrians.position, peds_heading=frame.pedestrians.heading,
             peds_nlos=frame.pedestrians.nlos, max_range=config.radar.max_range, fov_deg=config.radar.fov_deg,
             walls=sim.scene.vertices[sim.scene.faces[kinds <= 1]][:, :, :2], curbs=sim.scene.curbs)
    ax.set_title(f"{built.name}  t = {args.time:.2f} s  seed {args.seed}: {len(det)} points, {len(frame.returns)} returns")
    return fig, det.label


def _file_frame(args: argparse.Namespace, plt):
    """The figure of frame ``--frame`` of a scenario file (camera, semantic mask, bird's eye);
    with its points' labels."""
    from sim.dataset import read_scenario
    from sim.plot import draw_bev, draw_semantic

    with read_scenario(args.file) as f:
        k = args.frame
        if not 0 <= k < f.n_frames:
            raise ConfigError(f"{args.file}: --frame {k} is out of range (the file has {f.n_frames} frames)")
        sl = slice(*f["radar_offsets"][k : k + 2])
        labels = f["radar_label"][sl]
        camera = f.meta.get("camera")
        fig, axes = plt.subplots(1, 3 if camera else 1, figsize=(20 if camera else 9, 7),
                                 gridspec_kw={"width_ratios": [1.4, 1.4, 1]} if camera else None)
        axes = np.atleast_1d(axes)
        if camera:
            axes[0].imshow(f["camera_rgb"][k])
            axes[0].set_title(f"camera ({camera['model']}, {camera['width']}x{camera['height']})")
            axes[0].set_axis_off()
            draw_semantic(axes[1], f["camera_semantic"][k], camera["semantic_classes"])
            axes[1].set_title("semantic mask")
        radar = f.meta["radar"]
        draw_bev(axes[-1], reflectors=f["reflectors"], radar_pose=f["radar_pose"][k], ego_pose=f["ego_pose"][k],
                 points=f["radar_points"][sl, :2], labels=labels, scatterers=f["radar_scatterer"][sl],
                 peds_xy=f["ped_position"][k], peds_heading=f["ped_heading"][k], peds_nlos=f["ped_nlos"][k],
                 max_range=radar["max_range"], fov_deg=radar["fov_deg"])
        axes[-1].set_title(f"{Path(args.file).name} frame {k} (t = {f['time'][k]:.1f} s, {f.meta['layout']}, "
                           f"ego-{f.meta['ego']}): {len(labels)} points")
    return fig, labels


def view(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, labels = (_demo_frame if Path(args.file).suffix == ".toml" else _file_frame)(args, plt)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=130, bbox_inches="tight")
    plt.close(fig)
    print(f"wrote {args.out}: {len(labels)} points, class counts {np.bincount(labels, minlength=6).tolist()}")
    return 0


#: name: (help, arguments, handler)
COMMANDS = {
    "scene": ("print a scene's reflector segments and bounds", _scene_arguments, scene),
    "paths": ("every one-way specular path between two points", _paths_arguments, paths),
    "view": ("draw one frame: a scene's demo scenario, or a dataset file's frame", _view_arguments, view),
}
