"""Simulator and inference speed on one process: labelled radar frames, their Embree share, the
camera, cluttered scenes, the `nlos paths` query and the model + tracer latency per frame.

Run: ``python benchmarks/sim_speed.py [--threads 2]`` (writes ``benchmarks/results/sim_speed.json``
and ``benchmarks/results/sim_speed_complexity.png``). Every figure comes from one run on one
process, and the ratios (frame time against its own Embree time, cluttered against plain B1) are
what to compare across machines: on a shared machine absolute times drift. ``--threads`` is
torch's thread count for inference only; the simulator runs on one core.
"""

from __future__ import annotations

import os

# one core: numpy's BLAS would otherwise spread its small products over every core
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import cProfile  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import pstats  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import RESULTS, ROOT, write_result  # noqa: E402

from sim.provenance import git_commit  # noqa: E402

from sim.actors import body_mesh  # noqa: E402
from sim.camera import Appearance, Camera, CameraConfig, Lighting  # noqa: E402
from sim.occluder import Occluder  # noqa: E402
from sim.sampler import demo_scenario  # noqa: E402
from sim.scene import ObjectSpec, SceneSpec  # noqa: E402
from sim.meshing import load_scene  # noqa: E402
from sim.schema import to_dict  # noqa: E402
from sim.simulator import SimulationConfig, Simulator  # noqa: E402

#: Boxes of the cluttered scenes: (length, width, height, share) of parked cars, vans, bollards, pillars.
BOX_KINDS = ((4.3, 1.8, 1.5, 0.25), (5.2, 2.0, 2.4, 0.1), (0.25, 0.25, 1.0, 0.4), (0.5, 0.5, 3.0, 0.25))

#: The `nlos paths` query on the simulator's side, as a separate process.
PATHS_QUERY = (
    "import numpy as np; from sim.meshing import load_scene; from sim.raytrace import Tracer; "
    "t = Tracer(load_scene('scenes/b1.toml')); "
    "p = t.specular_paths(np.array([-6.0, -1.0, 0.6]), np.array([[3.0, 10.0, 0.6]]), 2); print(len(p))"
)


#: Rates of one code tree in a fresh process (``argv``: tree, frames, env steps): labelled radar
#: frames/s on B1 with a standing and a driving ego, and radar-only environment steps/s; and the
#: first frame's time against a later one's (what compiling or loading kernels costs).
RATE_SCRIPT = """
import json, sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
from sim.env import EnvConfig, RadarEnv
from sim.meshing import load_scene
from sim.sampler import demo_scenario
from sim.simulator import SimulationConfig, Simulator
scene = load_scene(sys.argv[1] + '/scenes/b1.toml')
out = {}
for name, speed in (('standing', 0.0), ('driving', 10.8)):
    sim = Simulator(demo_scenario(scene.spec, np.random.default_rng(0), ego_speed_kmh=speed), SimulationConfig(), seed=0)
    times = sim.frame_times()[: int(sys.argv[2])]
    t0 = time.perf_counter(); sim.frame(times[0], np.random.default_rng(0)); first = time.perf_counter() - t0
    t0 = time.perf_counter()
    for i, t in enumerate(times):
        sim.frame(t, np.random.default_rng([0, i]))
    out[name] = len(times) / (time.perf_counter() - t0)
    out.setdefault('first_frame_s', first)
    out.setdefault('later_frame_s', 1 / out[name])
env = RadarEnv()
env.reset(seed=0)
t0 = time.perf_counter()
for k in range(int(sys.argv[3])):
    if env.step(np.zeros(1, dtype=np.float32))[2:4] != (False, False):
        env.reset(seed=k)
out['env_steps_per_s'] = int(sys.argv[3]) / (time.perf_counter() - t0)
print(json.dumps(out))
"""


def tree_rates(tree: Path, frames: int, steps: int, cache: Path) -> dict:
    """:data:`RATE_SCRIPT` on ``tree`` in a fresh process, numba's cache in ``cache``."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    done = subprocess.run([sys.executable, "-c", RATE_SCRIPT, str(tree), str(frames), str(steps)], cwd=tree, env=env,
                          check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def paired_rates(baseline: Path | None, frames: int, steps: int, runs: int) -> dict:
    """Radar frames/s (standing and driving ego) and environment steps/s of this tree, each in a
    fresh process, alternating with ``baseline`` (another checkout: the commit before a change)
    run for run, with their medians and the median of the run-by-run ratios; and the first
    frame's cost with an empty kernel cache (compiling) and a filled one (loading)."""
    keys = ("standing", "driving", "env_steps_per_s")
    mine, theirs = [], []
    with tempfile.TemporaryDirectory() as cold, tempfile.TemporaryDirectory() as warm:
        compiling = tree_rates(ROOT, 2, 1, Path(cold))
        loading = tree_rates(ROOT, 2, 1, Path(cold))
        for _ in range(runs):
            mine.append(tree_rates(ROOT, frames, steps, Path(warm)))
            if baseline is not None:
                theirs.append(tree_rates(baseline, frames, steps, Path(warm)))
    out = {
        "radar_frames_per_s_standing": float(np.median([r["standing"] for r in mine])),
        "radar_frames_per_s_driving": float(np.median([r["driving"] for r in mine])),
        "env_steps_per_s_radar_only": float(np.median([r["env_steps_per_s"] for r in mine])),
        "kernel_compile_s": compiling["first_frame_s"] - compiling["later_frame_s"],
        "kernel_load_s": loading["first_frame_s"] - loading["later_frame_s"],
        "runs": runs,
    }
    if theirs:
        out["baseline"] = {
            "tree": str(baseline),
            "commit": git_commit(baseline),
            **{k: float(np.median([r[k] for r in theirs])) for k in keys},
            "ratio_median": {k: float(np.median([a[k] / b[k] for a, b in zip(mine, theirs)])) for k in keys},
        }
    return out


def cluttered(base: SceneSpec, n: int, rng: np.random.Generator) -> SceneSpec:
    """B1 with ``n`` boxes that do not overlap: in the ego road's left lane, the left branch and
    the right branch's far lane (the demo ego drives in the others), aligned with the road +-10 deg."""
    lay = base.layout
    w, wc, he = lay.road_width, lay.cross_road_width, lay.half_extent
    regions = np.array([[-lay.approach_length + 1, -1.0, 0.2, w / 2], [0.0, wc, w / 2 + 0.5, he], [wc / 2 + 0.3, wc, -he, -w / 2 - 0.5]])
    area = (regions[:, 1] - regions[:, 0]) * (regions[:, 3] - regions[:, 2])
    share = np.array([k[3] for k in BOX_KINDS])
    objects, centres, radii = [], np.zeros((0, 2)), np.zeros(0)
    while len(objects) < n:
        x0, x1, y0, y1 = regions[rng.choice(len(regions), p=area / area.sum())]
        length, width, height, _ = BOX_KINDS[rng.choice(len(BOX_KINDS), p=share / share.sum())]
        yaw = (0.0 if x1 - x0 > y1 - y0 else 90.0) + rng.uniform(-10, 10)
        c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        radius = 0.5 * math.hypot(length, width)
        if len(centres) and np.min(np.linalg.norm(centres - c, axis=1) - radii) < radius:
            continue
        centres, radii = np.vstack([centres, c]), np.append(radii, radius)
        objects.append(ObjectSpec(name=f"box{len(objects)}", position=(c[0], c[1], 0.0), size=(length, width, height), yaw_deg=yaw, material="metal"))
    return dataclasses.replace(base, name=f"{base.name} + {n} boxes", objects=tuple(objects))


@contextlib.contextmanager
def recorded_rays():
    """Every ray batch the Embree scenes answer for visibility inside the block: (scene, rays)."""
    calls = []
    original = Occluder.occluded

    def occluded(self, origin, unit, tfar):
        calls.append((self, origin, unit, tfar))
        return original(self, origin, unit, tfar)

    Occluder.occluded = occluded
    try:
        yield calls
    finally:
        Occluder.occluded = original


def radar_figures(sim: Simulator, times: np.ndarray) -> dict:
    """Labelled radar frames per second, and each frame against the Embree time of its own rays."""
    sim.frame(times[0], np.random.default_rng(0))  # warm up
    frame_s, embree_s, rays = [], [], 0
    for i, t in enumerate(times):
        with recorded_rays() as calls:
            t0 = time.perf_counter()
            sim.frame(t, np.random.default_rng([0, i]))
            frame_s.append(time.perf_counter() - t0)
        # replay the frame's visibility queries on Embree alone (its float32 rays are ready)
        t0 = time.perf_counter()
        for occ, origin, unit, tfar in calls:
            occ._scene.run(origin, unit, dists=tfar, query="OCCLUDED")
        embree_s.append(time.perf_counter() - t0)
        rays += sum(len(c[1]) for c in calls)
    frame_s, embree_s = np.array(frame_s), np.array(embree_s)
    return {
        "radar_frames_per_s": len(times) / frame_s.sum(),
        "embree_occlusion_rays_per_s": rays / embree_s.sum(),
        "frame_to_embree_ratio": float(np.median(frame_s / embree_s)),
        "embree_rays_per_frame": rays / len(times),
        "frames": len(times),
    }


def radar_profile(sim: Simulator, times: np.ndarray) -> dict:
    """Share (%) of a radar frame's time in each stage (cumulative, from cProfile)."""
    stages = {
        "beam tracing": "trace_beams", "targets in beams": "beam_members", "back-trace": "_back_trace",
        "legs": "_legs", "Embree occlusion": "occluded", "visibility (numpy)": "_visible", "pairing": "_combine",
        "detect": "detect", "scatterers": "scatterers", "bodies": "bodies", "ground truth": "pedestrian_truth",
    }
    profile = cProfile.Profile()
    profile.enable()
    for i, t in enumerate(times):
        sim.frame(t, np.random.default_rng([0, i]))
    profile.disable()
    stats = pstats.Stats(profile).stats
    total = sum(v[2] for v in stats.values())
    cumulative = {name: sum(v[3] for (_, _, fn), v in stats.items() if fn == func) for name, func in stages.items()}
    # each step's own work: without the Embree calls and the beam tests it makes
    cumulative["visibility (numpy)"] -= cumulative["Embree occlusion"]
    cumulative["back-trace"] -= cumulative["targets in beams"]
    return {name: round(100 * s / total, 1) for name, s in cumulative.items()}


def self_time_profile(fn, top: int = 8) -> dict:
    """Share (%) of ``fn()``'s time spent in the code of each of its ``top`` heaviest functions
    (own time, callees excluded), keyed ``module:function``."""
    profile = cProfile.Profile()
    profile.enable()
    fn()
    profile.disable()
    stats = pstats.Stats(profile).stats
    total = sum(v[2] for v in stats.values())
    heaviest = sorted(stats.items(), key=lambda kv: -kv[1][2])[:top]
    return {f"{Path(file).stem}:{func}": round(100 * v[2] / total, 1) for (file, _, func), v in heaviest}


def camera_figures(sim: Simulator, times: np.ndarray) -> dict:
    """Camera frames per second (default 320 x 160 pinhole) with three pedestrians in view."""
    config = CameraConfig()
    camera = Camera(sim.scene, config)
    lighting = Lighting.sample(np.random.default_rng(1))
    look = Appearance.sample(len(sim.pedestrians), np.random.default_rng(2))
    frames = [(sim.ego.pose(np.array(t)), body_mesh(sim.bodies(t))) for t in times]
    camera.render(*frames[0], lighting, look)
    t0 = time.perf_counter()
    for pose, mesh in frames:
        camera.render(pose, mesh, lighting, look)
    rate = len(frames) / (time.perf_counter() - t0)
    profile = self_time_profile(lambda: [camera.render(pose, mesh, lighting, look) for pose, mesh in frames[:20]])
    return {"camera_frames_per_s": rate, "camera_resolution": [config.width, config.height], "camera_profile_percent": profile}


def complexity_figures(base: SceneSpec, boxes: list[int], orders: list[int], frames: int) -> dict:
    """Frame time of B1 with more and more boxes, per reflection order, as ratios to plain B1, and
    the peak memory (numpy and Python allocations) of one frame."""
    rows = []
    # one ego and set of pedestrians for every box count (the boxes stay out of their lanes), so
    # the ratios compare the scenes alone
    demo = demo_scenario(base, np.random.default_rng(0), ego_speed_kmh=10.8)
    for order in orders:
        for n in boxes:
            spec = cluttered(base, n, np.random.default_rng(n)) if n else base
            sim = Simulator(dataclasses.replace(demo, scene=spec), SimulationConfig(max_order=order), seed=0)
            times = np.linspace(0.5, 9.5, frames)
            sim.frame(times[0], np.random.default_rng(0))
            t0 = time.perf_counter()
            for i, t in enumerate(times):
                sim.frame(t, np.random.default_rng([0, i]))
            frame_s = (time.perf_counter() - t0) / frames
            tracemalloc.start()
            sim.frame(times[frames // 2], np.random.default_rng(0))
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            rows.append({"order": order, "boxes": n, "reflectors": len(sim.scene.reflectors), "frame_s": frame_s, "peak_mib": peak / 2**20})
            print(f"  order {order}, {n:4d} boxes ({rows[-1]['reflectors']:4d} reflectors): {1e3 * frame_s:8.1f} ms/frame, peak {peak / 2**20:7.1f} MiB")
    for row in rows:
        plain = next(r for r in rows if r["order"] == row["order"] and r["boxes"] == 0)
        row["ratio_to_b1"] = row["frame_s"] / plain["frame_s"]
    return {"complexity": rows}


def plot_complexity(rows: list[dict], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for order in sorted({r["order"] for r in rows}):
        mine = [r for r in rows if r["order"] == order]
        ax.plot([r["reflectors"] for r in mine], [r["ratio_to_b1"] for r in mine], "o-", label=f"order {order}")
    ax.set_xlabel("reflectors (B1 with 0 .. n boxes)")
    ax.set_ylabel("frame time / plain B1")
    ax.set_title("Radar frame time against scene complexity")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)


def paths_figures(runs: int) -> dict:
    """Wall time (s) of the `nlos paths` query on B1 run by the simulator alone, as a process."""
    wall = []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", PATHS_QUERY], cwd=ROOT, check=True, capture_output=True)
        wall.append(time.perf_counter() - t0)
    return {"paths_cli_s": float(np.median(wall))}


def inference_figures(threads: int, frames: int) -> dict:
    """Milliseconds per frame at batch 1 of the default model (``TrainConfig()``, eval mode, untrained
    weights: the cost does not depend on them) and of the tracer, on the frames of a small freshly
    generated B1 dataset. The tracer gets each frame's true classes and pseudo ground-truth surface
    map, what a trained model's outputs approximate (an untrained model's would cluster nothing)."""
    import torch

    from nlos.data import FrameDataset, collate
    from nlos.datasets import open_dataset
    from nlos.models import FusionModel, count_parameters
    from nlos.tracer import trace
    from nlos.train import TrainConfig
    from sim.generate import GenerationConfig, generate
    from sim.plan import split_plan
    from sim.sampler import SamplerConfig

    torch.set_num_threads(threads)
    cfg = TrainConfig()
    with tempfile.TemporaryDirectory() as tmp:
        gen = dataclasses.replace(GenerationConfig(), sampler=SamplerConfig(duration=math.ceil(frames / 10) + 1.0))
        generate(tmp, {"B1": load_scene(ROOT / "scenes" / "b1.toml").spec}, split_plan(1), gen, seed=3, workers=1)
        sequences = open_dataset(tmp)
        dataset = FrameDataset(sequences, cfg.data)
        picks = range(cfg.data.history, min(len(dataset), cfg.data.history + frames))
        batches = [collate([dataset[i]]) for i in picks]
        inputs = []
        for i in picks:
            si, k = dataset.index[i]
            seq, sl = sequences[si], sequences[si].frame(k)
            inputs.append((seq.points[sl, :2].astype(np.float64), seq.labels[sl].astype(np.int64), dataset.surface(si, k).astype(np.float32)))
    torch.manual_seed(0)
    model = FusionModel(cfg.data.bev, cfg.model).eval()
    with torch.no_grad():
        model(batches[0])  # warm up
        t0 = time.perf_counter()
        for b in batches:
            model(b)
        model_ms = 1e3 * (time.perf_counter() - t0) / len(batches)
    # where the model's time goes: each top-level part's forward, timed by hooks
    parts: dict[str, float] = {}
    starts: dict[str, float] = {}
    hooks = []
    for name, part in model.named_children():
        hooks.append(part.register_forward_pre_hook(lambda m, a, name=name: starts.__setitem__(name, time.perf_counter())))
        hooks.append(part.register_forward_hook(
            lambda m, a, o, name=name: parts.__setitem__(name, parts.get(name, 0.0) + time.perf_counter() - starts[name])))
    with torch.no_grad():
        t0 = time.perf_counter()
        for b in batches:
            model(b)
        hooked_s = time.perf_counter() - t0
    for h in hooks:
        h.remove()
    model_parts = {name: round(100 * v / hooked_s, 1) for name, v in sorted(parts.items(), key=lambda kv: -kv[1])}
    trace(*inputs[0], cfg.data.bev)
    t0 = time.perf_counter()
    for xy, labels, surface in inputs:
        trace(xy, labels, surface, cfg.data.bev)
    tracer_ms = 1e3 * (time.perf_counter() - t0) / len(inputs)
    return {
        "inference_ms_per_frame": {"model": model_ms, "tracer": tracer_ms, "total": model_ms + tracer_ms},
        "model_profile_percent": model_parts,
        "inference": {"threads": threads, "frames": len(batches), "parameters": count_parameters(model),
                      "points_per_sample": float(np.mean([len(b.points) for b in batches]))},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=100, help="radar and camera frames to time")
    parser.add_argument("--boxes", type=int, nargs="+", default=[0, 10, 50, 100, 200, 250], help="box counts of the cluttered scenes")
    parser.add_argument("--orders", type=int, nargs="+", default=[3, 4], help="reflection orders of the cluttered scenes")
    parser.add_argument("--complexity-frames", type=int, default=4, help="frames per cluttered scene")
    parser.add_argument("--threads", type=int, default=2, help="torch threads for the inference figures")
    parser.add_argument("--inference-frames", type=int, default=30, help="frames of the inference figures")
    parser.add_argument("--baseline", type=Path, help="a checkout of the commit to compare with (git worktree add ...): "
                        "its radar and environment rates run alternately with this tree's")
    parser.add_argument("--rate-frames", type=int, default=100, help="frames per ego of the paired radar rates")
    parser.add_argument("--env-steps", type=int, default=100, help="environment steps of the paired rates")
    parser.add_argument("--rate-runs", type=int, default=3, help="fresh processes per tree of the paired rates")
    args = parser.parse_args()

    scene = load_scene(ROOT / "scenes" / "b1.toml")
    config = SimulationConfig()
    sim = Simulator(demo_scenario(scene.spec, np.random.default_rng(0), ego_speed_kmh=10.8), config, seed=0)
    times = sim.frame_times()[: args.frames]

    figures = radar_figures(sim, times)
    figures["paired"] = paired_rates(args.baseline, args.rate_frames, args.env_steps, args.rate_runs)
    figures["radar_profile_percent"] = radar_profile(sim, times[:20])
    figures.update(camera_figures(sim, times))
    figures.update(complexity_figures(scene.spec, args.boxes, args.orders, args.complexity_frames))
    figures.update(paths_figures(5))
    figures.update(inference_figures(args.threads, args.inference_frames))
    plot = RESULTS / "sim_speed_complexity.png"
    plot_complexity(figures["complexity"], plot)
    out = write_result(
        "sim_speed",
        figures,
        {
            "scene": "scenes/b1.toml",
            "scenario": "demo_scenario seed 0, 3 pedestrians, ego 10.8 km/h",
            "simulation": to_dict(config),
            "cluttered_boxes": {"counts": args.boxes, "orders": args.orders, "frames": args.complexity_frames, "kinds": BOX_KINDS},
            "paths_query": PATHS_QUERY,
            "threads": f"numpy's BLAS limited to one thread; torch {args.threads} threads for inference",
            "inference": "TrainConfig() model at batch 1 on a generated B1 scenario (seed 3); tracer on true classes and pseudo-GT surfaces",
        },
    )
    print(f"labelled radar frames: {figures['radar_frames_per_s']:.1f} frames/s on one process, "
          f"{figures['frame_to_embree_ratio']:.1f} x the Embree time of their own visibility rays "
          f"({figures['embree_occlusion_rays_per_s'] / 1e6:.1f} M rays/s)")
    print(f"camera frames ({figures['camera_resolution'][0]}x{figures['camera_resolution'][1]}): {figures['camera_frames_per_s']:.1f} frames/s")
    inf = figures["inference_ms_per_frame"]
    print(f"inference ({args.threads} threads, batch 1): model {inf['model']:.1f} ms + tracer {inf['tracer']:.1f} ms = {inf['total']:.1f} ms per frame")
    print(f"`nlos paths` query (simulator side): {figures['paths_cli_s']:.2f} s; wrote {out} and {plot}")


if __name__ == "__main__":
    main()
