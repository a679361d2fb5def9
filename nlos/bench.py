"""The main job: the paper's whole evaluation on simulated data, from scenes to tables.

``run_bench`` generates the dataset when missing, trains the fusion model and the learned
baselines, runs the ablations, localizes every held-out frame with the physics-guided tracer, its
fixed-geometry variant and the geometric baselines, and writes each table of the paper as
Markdown, CSV and JSON, ``summary.json`` with every figure and the command and configuration that
made it, and PNG figures in the style of the paper's Fig. 4.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from sim.geometry import to_local
from sim.generate import GenerationConfig, generate
from sim.scenario import split_plan
from sim.scene import load_scene
from sim.schema import spec, to_dict
from sim.stats import PAPER, realism_report

from .baselines.park import ParkConfig, park
from .baselines.scheiner import ScheinerConfig, scheiner
from .data import FrameDataset, camera_rays, collate
from .datasets import Sequence, open_dataset
from .labels import radar_poses, radar_velocity
from .metrics import EarlyDetection, LocalizationScore, reflector_errors
from .model import FusionModel, count_parameters, macs_per_frame
from .train import HELD_OUT, QUICK, TRAIN_SPLITS, TrainConfig, ablation_configs, load_run, train, uses_camera
from .tracer import SOURCE_MIRRORED, TracerConfig, trace, trace_with_walls

__all__ = ["BenchConfig", "QUICK_BENCH", "FULL_BENCH", "run_bench"]

ROOT = Path(__file__).resolve().parents[1]
EGOS = ("static", "dynamic")


@dataclass(frozen=True)
class BenchConfig:
    """One benchmark run. ``scenarios``: how many to generate (None: the paper's 124); the learned
    baselines and the ablations train with their own epochs and frame strides, the ablations with
    ``ablation_model`` (default: the main configuration) as the paper's simplified setup; ``gate``: matching distance (m) of the localization;
    ``min_points``: a pedestrian is scored in a frame when the radar returned at least this many
    points from it (fewer cannot form a cluster for any method), and counts as directly observed
    (early detection) from the first frame with this many 1st-bounce points."""

    scenarios: int | None = 16
    seed: int = 0
    workers: int = 2
    generation: GenerationConfig = spec(factory=GenerationConfig)
    train: TrainConfig = spec(factory=lambda: QUICK)
    baseline_epochs: int = 3
    baseline_frame_stride: int = 2
    ablation_epochs: int = 2
    ablation_frame_stride: int = 4
    ablation_model: TrainConfig | None = None
    tracer: TracerConfig = spec(factory=TracerConfig)
    scheiner: ScheinerConfig = spec(factory=ScheinerConfig)
    park: ParkConfig = spec(factory=ParkConfig)
    gate: float = 2.0
    min_points: int = 3
    figure_frames: int = 2


QUICK_BENCH = BenchConfig()
FULL_BENCH = BenchConfig(
    scenarios=None,
    train=dataclasses.replace(TrainConfig(), epochs=4, train_frame_stride=4, eval_frame_stride=2),
    baseline_epochs=3,
    baseline_frame_stride=4,
    ablation_epochs=2,
    ablation_frame_stride=8,
    ablation_model=QUICK,
)


# --- tables -----------------------------------------------------------------------------------


def _fmt(v) -> str:
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.3f}"
    return str(v)


def _clean(x):
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if math.isnan(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def write_table(out: Path, name: str, title: str, columns: list[str], rows: list[list], note: str = "") -> str:
    """Write ``name.md``, ``name.csv`` and ``name.json``; returns the Markdown."""
    md = [f"### {title}", "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    md += ["| " + " | ".join(_fmt(v) for v in r) + " |" for r in rows]
    if note:
        md += ["", note]
    text = "\n".join(md) + "\n"
    (out / f"{name}.md").write_text(text)
    with open(out / f"{name}.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        w.writerows([[_clean(v) for v in r] for r in rows])
    (out / f"{name}.json").write_text(json.dumps({"title": title, "columns": columns, "rows": _clean(rows), "note": note}, indent=1) + "\n")
    return text


# --- localization over held-out frames -------------------------------------------------------


def _supported(instance: np.ndarray, mask: np.ndarray, n: int, min_points: int) -> np.ndarray:
    """(n,) whether each pedestrian has at least ``min_points`` of the masked points."""
    return np.bincount(instance[mask & (instance >= 0)], minlength=n)[:n] >= min_points


def _walls_in_radar(seq: Sequence, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reflector segments (r, 4) and normals (r, 2) in the radar frame of ``pose`` ``[x, y, z, yaw]``."""
    walls = to_local(seq.reflectors.reshape(-1, 2), pose[:2], pose[3]).reshape(-1, 4)
    return walls, to_local(seq.extra["reflector_normal"], np.zeros(2), pose[3])


@dataclass
class _Frame:
    """What the figures need of one localized frame."""

    seq: int
    k: int
    xy: np.ndarray
    pred: np.ndarray
    surface: np.ndarray
    estimates: object
    truth: np.ndarray
    nlos: np.ndarray


def localize(model: FusionModel, cfg: TrainConfig, sequences: list[Sequence], bench: BenchConfig, progress: Callable) -> dict:
    """Run every localizer on every held-out frame; scores, reflector errors, timings, frames."""
    dataset = FrameDataset(sequences, cfg.data, use_camera=uses_camera(cfg))
    methods = ("proposed", "fixed_geometry", "scheiner", "park")
    scores = {m: {e: LocalizationScore(bench.gate) for e in EGOS} for m in methods}
    reflect = {e: {"B1": ([], []), "B2": ([], [])} for e in EGOS}
    early = EarlyDetection()
    learn_s, trace_s = [], []
    kept: list[_Frame] = []
    fallback: list[_Frame] = []
    torch.set_num_threads(cfg.threads)
    model.eval()
    rays_cache = {}
    for i in progress(range(len(dataset)), total=len(dataset), desc="localization"):
        si, k = dataset.index[i]
        seq = sequences[si]
        batch = collate([dataset[i]])
        t0 = time.perf_counter()
        with torch.no_grad():
            out = model(batch)
        learn_s.append(time.perf_counter() - t0)
        sl = seq.frame(k)
        xy, doppler = seq.points[sl, :2].astype(np.float64), seq.points[sl, 2].astype(np.float64)
        pred = out.point_logits.argmax(1).numpy()
        surface = torch.sigmoid(out.surface_logits[0]).numpy()
        t0 = time.perf_counter()
        est = trace(xy, pred, surface, cfg.data.bev, bench.tracer)
        trace_s.append(time.perf_counter() - t0)

        pose = seq.extra["radar_pose"][k]
        walls, normals = _walls_in_radar(seq, pose)
        odo_poses = radar_poses(seq.odometry, seq.radar_mount)
        v = radar_velocity(odo_poses, k, seq.time)
        if si not in rays_cache:
            rays_cache[si] = camera_rays(seq, 4) if seq.images is not None else None
        results = {
            "proposed": est,
            "fixed_geometry": trace_with_walls(xy, pred, walls, normals, bench.tracer),
            "scheiner": scheiner(xy, doppler, v, walls, normals, bench.scheiner),
        }
        if rays_cache[si] is not None:
            results["park"] = park(xy, doppler, v, seq.semantic[k], rays_cache[si], seq.cam_to_radar[:3, 3],
                                   -seq.radar_height, bench.park)
        truth = to_local(seq.ped_position[k].astype(np.float64), pose[:2], pose[3])
        nlos = seq.ped_nlos[k]
        inst = seq.extra["radar_instance"][sl]
        lab = seq.labels[sl]
        # a pedestrian counts where the radar returned at least min_points from it this frame
        observed = _supported(inst, (lab >= 1) & (lab <= 3), len(truth), bench.min_points)
        # directly observed: as many 1st-bounce points as any localizer needs for a cluster (a
        # single limb return past a wall end is not yet an observation a LOS detector could use)
        direct = _supported(inst, lab == 1, len(truth), bench.min_points)
        located = set()
        for name, e in results.items():
            matched = scores[name][seq.ego].add(e.position, truth, nlos, observed)
            if name == "proposed":
                located = set(matched)
        for p in range(len(truth)):
            early.add((seq.name, p), float(seq.time[k]), bool(observed[p]), bool(nlos[p]), bool(direct[p]), p in located)
        mir = est.source == SOURCE_MIRRORED
        rpe, rae = reflector_errors(est.reflector_point[mir], est.reflector_normal[mir], est.cluster[mir], walls)
        if seq.layout in reflect[seq.ego]:
            reflect[seq.ego][seq.layout][0].extend(rpe[np.isfinite(rpe)].tolist())
            reflect[seq.ego][seq.layout][1].extend(rae[np.isfinite(rae)].tolist())
        # figure candidates: hidden pedestrians found through a mirror first, else any estimate
        interesting = np.any(mir) and np.any(nlos & observed)
        spare = len(est) and sum(sequences[f.seq].ego == seq.ego for f in fallback) < bench.figure_frames
        if interesting or spare:
            (kept if interesting else fallback).append(_Frame(si, k, xy, pred, surface, est, truth, nlos))
    return {
        "scores": {m: {e: s.result() for e, s in per.items()} for m, per in scores.items()},
        "reflectors": {e: {lay: {"rpe_m": float(np.mean(v[0])) if v[0] else float("nan"),
                                 "rae_deg": float(np.mean(v[1])) if v[1] else float("nan"),
                                 "reflectors": len(v[0])} for lay, v in d.items()} for e, d in reflect.items()},
        "early": early.result(),
        "runtime_ms": {"learning": 1e3 * float(np.mean(learn_s)), "tracing": 1e3 * float(np.mean(trace_s))},
        "frames": kept + fallback,
    }


# --- figures ---------------------------------------------------------------------------------


def _figure(path: Path, frame: _Frame, cfg: TrainConfig, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.plot import LABEL_COLOURS
    from sim.raytrace import LABEL_NAMES

    bev = cfg.data.bev
    fig, axes = plt.subplots(1, 4, figsize=(20, 5.2), layout="constrained")

    def base(ax, name):
        ax.set_title(name)
        # x forward points up; y (left) is drawn to the left, as seen from above
        ax.set_xlim(bev.y_max, bev.y_min)
        ax.set_ylim(bev.x_min, bev.x_max)
        ax.set_aspect("equal")
        ax.set_xlabel("y (m, radar frame, left positive)")
        ax.plot([0], [0], "k^", ms=8)

    ax = axes[0]
    base(ax, "point segmentation (predicted)")
    for lab in range(6):
        m = frame.pred == lab
        if m.any():
            ax.scatter(frame.xy[m, 1], frame.xy[m, 0], s=8, color=LABEL_COLOURS[lab], label=LABEL_NAMES[lab])
    ax.legend(fontsize=7, loc="lower left")
    ax.set_ylabel("x (m, radar frame)")
    ax = axes[1]
    base(ax, "reflective surface heatmap")
    ax.imshow(frame.surface, origin="lower", extent=(bev.y_min, bev.y_max, bev.x_min, bev.x_max), cmap="magma", vmin=0, vmax=1)
    ax.set_xlim(bev.y_max, bev.y_min)
    ax = axes[2]
    base(ax, "physics-guided ray tracing")
    ax.imshow(frame.surface, origin="lower", extent=(bev.y_min, bev.y_max, bev.x_min, bev.x_max), cmap="Greys", vmin=0, vmax=2)
    ax.set_xlim(bev.y_max, bev.y_min)
    e = frame.estimates
    for pos, src, cl, rp, rn in zip(e.position, e.source, e.cluster, e.reflector_point, e.reflector_normal):
        if src == SOURCE_MIRRORED:
            ax.plot([0, cl[1]], [0, cl[0]], color="#9467bd", lw=1)
            t = np.array([-rn[1], rn[0]])
            seg = np.array([rp - 1.5 * t, rp + 1.5 * t])
            ax.plot(seg[:, 1], seg[:, 0], color="#17becf", lw=3)
            ax.annotate("", xy=(pos[1], pos[0]), xytext=(cl[1], cl[0]), arrowprops=dict(arrowstyle="->", color="#d62728"))
            ax.scatter([cl[1]], [cl[0]], color="#9467bd", s=30)
    ax = axes[3]
    base(ax, "localization (estimates vs ground truth)")
    ax.scatter(frame.xy[:, 1], frame.xy[:, 0], s=3, color="#cccccc")
    for t, hidden in zip(frame.truth, frame.nlos):
        ax.add_patch(plt.Rectangle((t[1] - 0.3, t[0] - 0.3), 0.6, 0.6, fill=False, color="#d62728", lw=2))
        ax.text(t[1] - 0.4, t[0] + 0.4, "NLOS" if hidden else "LOS", color="#d62728", fontsize=7)
    for pos, src in zip(e.position, e.source):
        ax.add_patch(plt.Rectangle((pos[1] - 0.3, pos[0] - 0.3), 0.6, 0.6, fill=False, color="#2ca02c", lw=2,
                                   ls="-" if src == SOURCE_MIRRORED else "--"))
    fig.suptitle(title)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


# --- the run ---------------------------------------------------------------------------------


def _table2_row(name: str, ego: str, r: dict) -> list:
    third = r["per_class"]["3"]
    return [name, f"ego-{ego}", r["accuracy"], r["macro_f1"], third["precision"], third["recall"], third["f1"]]


def _macro(r: dict, key: str) -> float:
    return float(np.mean([r["per_class"][str(c)][key] for c in range(6) if r["per_class"][str(c)]["support"] > 0]))


def _nan_for_none(x):
    """Checkpoint metrics with the NaNs that JSON stored as null back, as a fresh run has them."""
    if isinstance(x, dict):
        return {k: _nan_for_none(v) for k, v in x.items()}
    return float("nan") if x is None else x


def _finished(run: Path, cfg: TrainConfig, data: str) -> bool:
    """Whether ``run`` holds a completed training of exactly this configuration on this data
    (``data``: the fingerprint the bench wrote beside the run)."""
    try:
        same = json.loads((run / "config.json").read_text()) == json.loads(json.dumps(to_dict(cfg)))
        same = same and (run / "data.txt").read_text() == data
        epochs = sum(1 for line in (run / "metrics.jsonl").read_text().splitlines() if line.strip())
    except (OSError, ValueError):
        return False
    if not (same and epochs == cfg.epochs and (run / "best.pt").exists()):
        return False
    # the checkpoint itself must come from this configuration (a retraining may have died early)
    saved = torch.load(run / "best.pt", weights_only=True).get("config")
    return json.loads(json.dumps(saved)) == json.loads(json.dumps(to_dict(cfg)))


def run_bench(out: str | Path, cfg: BenchConfig, data: str | Path | None = None, progress: Callable | None = None, log=print,
              reuse: bool = False) -> dict:
    """The whole evaluation; returns the summary (also written to ``out/summary.json``).

    ``reuse``: runs under ``out/runs`` that finished with the same configuration on the same data
    (manifest) are loaded instead of trained again (an interrupted bench resumes; changed scoring re-runs in minutes).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    wrap = progress or (lambda it, total, desc: it)
    t_start = time.perf_counter()
    stages = {}

    data = Path(data) if data is not None else out / "data"
    scenes = {"B1": load_scene(ROOT / "scenes" / "b1.toml").spec, "B2": load_scene(ROOT / "scenes" / "b2.toml").spec}
    t0 = time.perf_counter()
    plan = split_plan(cfg.scenarios)
    gen = generate(data, scenes, plan, cfg.generation, cfg.seed, workers=cfg.workers,
                   progress=lambda it, total: wrap(it, total=total, desc="generate"))
    stages["generate_s"] = time.perf_counter() - t0
    log(f"data: {data} ({gen.scenarios} scenarios, {gen.generated} generated, {gen.frames} frames)")
    sequences = open_dataset(data)
    quality = realism_report(seq.recording() for seq in sequences)
    held = [s for s in sequences if s.split in HELD_OUT]
    # the manifest lists every scenario with its seed and configuration hash: the data's identity
    fingerprint = hashlib.sha256((data / "manifest.json").read_bytes()).hexdigest()

    def fit(name: str, tcfg: TrainConfig) -> tuple[torch.nn.Module, TrainConfig, dict]:
        t = time.perf_counter()
        run = out / "runs" / name
        if reuse and _finished(run, tcfg, fingerprint):
            model, loaded, meta = load_run(run)
            train_set = FrameDataset([s for s in sequences if s.split in TRAIN_SPLITS], loaded.data, use_camera=uses_camera(loaded))
            summary = {"held_out": _nan_for_none(meta["metrics"]), "params": count_parameters(model),
                       "macs_per_frame": macs_per_frame(model, collate([train_set[i] for i in range(min(2, len(train_set)))]))}
            log(f"[{name}] reusing the finished run {run} (best epoch {meta['epoch']})")
        else:
            summary = train(sequences, run, tcfg, progress=lambda it, total, desc: wrap(it, total=total, desc=f"{name} {desc}"),
                            log=lambda msg: log(f"[{name}] {msg}"))
            (run / "data.txt").write_text(fingerprint)
            model, loaded, _ = load_run(run)
        stages[f"train_{name}_s"] = time.perf_counter() - t
        return model, loaded, summary

    model, tcfg, fusion_summary = fit("proposed", cfg.train)
    points = {"proposed": fusion_summary["held_out"]}
    for arch in ("pointnet2", "point_transformer"):
        bcfg = dataclasses.replace(cfg.train, architecture=arch, epochs=cfg.baseline_epochs,
                                   train_frame_stride=cfg.baseline_frame_stride, eval_frame_stride=2)
        _, _, s = fit(arch, bcfg)
        points[arch] = s["held_out"]

    ablation_base = dataclasses.replace(cfg.ablation_model or cfg.train, epochs=cfg.ablation_epochs,
                                        train_frame_stride=cfg.ablation_frame_stride, eval_frame_stride=4)
    ablations = {}
    for name, acfg in ablation_configs(ablation_base, ("table4", "table6")).items():
        _, _, s = fit(f"ablation_{name}", acfg)
        ablations[name] = s["held_out"]

    t0 = time.perf_counter()
    loc = localize(model, tcfg, held, cfg, wrap)
    stages["localize_s"] = time.perf_counter() - t0
    figures = []
    for ego in EGOS:
        frames = [f for f in loc["frames"] if held[f.seq].ego == ego][: cfg.figure_frames]
        for f in frames:
            path = out / f"fig4_{ego}_{held[f.seq].name.removesuffix('.npz')}_frame{f.k:03d}.png"
            _figure(path, f, tcfg, f"ego-{ego}, {held[f.seq].layout}, {held[f.seq].name} frame {f.k}")
            figures.append(path.name)

    # --- tables ---
    md = []
    names = {"proposed": "Proposed", "pointnet2": "Kraus et al. (PointNet++)", "point_transformer": "Wu et al. (point transformer)"}
    rows = [_table2_row(names[m], e, points[m][e]) for m in ("pointnet2", "point_transformer", "proposed") for e in EGOS if e in points[m]]
    md.append(write_table(out, "table2_points", "Table 2: point-wise reflection path classification",
                          ["method", "scenario", "accuracy", "macro-F1", "3rd-bounce precision", "3rd-bounce recall", "3rd-bounce F1"], rows,
                          "Paper (real data), accuracy / macro-F1: Kraus 0.686 / 0.661 static, 0.677 / 0.635 dynamic; "
                          "Wu 0.930 / 0.890, 0.610 / 0.481; proposed 0.946 / 0.915, 0.899 / 0.814."))
    refl = loc["reflectors"]
    rows = [[f"ego-{e}", lay, refl[e][lay]["rpe_m"], refl[e][lay]["rae_deg"], refl[e][lay]["reflectors"]] for e in EGOS for lay in ("B1", "B2")]
    md.append(write_table(out, "table3_reflectors", "Table 3: reflective surface estimation (reflectors chosen by the tracer vs true walls)",
                          ["ego status", "layout", "RPE (m)", "RAE (deg)", "reflectors"], rows,
                          "Paper: static B1 0.280 m / 7.2 deg, B2 0.415 / 6.7; dynamic B1 0.285 / 7.2, B2 0.357 / 6.0."))
    rt = loc["runtime_ms"]
    total = rt["learning"] + rt["tracing"]
    rows = [["reflection-aware learning (ms)", rt["learning"]], ["physics-guided ray tracing (ms)", rt["tracing"]],
            ["total (ms)", total], ["FPS", 1e3 / total], ["early detection (s)", loc["early"]["early_detection_s"]],
            ["pedestrians with early-detection events", loc["early"]["pedestrians"]]]
    md.append(write_table(out, "table4_system", "Table 4: system performance (2-core CPU, batch of one)", ["metric", "value"], rows,
                          "Paper (RTX 3090): learning 55.22 ms, tracing 16.80 ms, 13.85 FPS, early detection 0.77 s."))
    method_names = {"scheiner": "Scheiner et al. (known walls)", "park": "Park et al. (camera layout)", "proposed": "Proposed"}
    rows = []
    for m in ("scheiner", "park", "proposed"):
        for e in EGOS:
            r = loc["scores"][m][e]
            rows.append([method_names[m], f"ego-{e}", r["los_error_m"], r["nlos_error_m"], r["los_recall"], r["nlos_recall"], r["false_positives_per_frame"]])
    md.append(write_table(out, "table5_localization", f"Table 5: pedestrian localization (Hungarian matching within {cfg.gate} m)",
                          ["method", "ego status", "LOS error (m)", "NLOS error (m)", "LOS recall", "NLOS recall", "false positives / frame"], rows,
                          "Paper (LOS / NLOS error, m): Scheiner 1.02 / 2.36 static, 1.36 / 4.74 dynamic; Park 0.89 / 1.69, "
                          "1.41 / 3.23; proposed 0.44 / 1.01, 0.54 / 1.23. A pedestrian is scored in a frame when the radar "
                          f"returned at least {cfg.min_points} points from it."))
    rows = [[k.replace("_", " "), quality[k][e], PAPER[k][e], f"ego-{e}"]
            for k in ("clutter_ratio", "surface_coverage", "surface_concentration") for e in EGOS]
    md.append(write_table(out, "supp_table3_pcd", "supp. Table 3: radar PCD quality", ["metric", "this dataset", "paper (real)", "condition"], rows))
    rows = []
    for name in ("proposed", "no_camera", "no_aux_loss"):
        for e in EGOS:
            r = ablations[name].get(e)
            if r:
                rows.append([name, f"ego-{e}", r["accuracy"], r["macro_f1"], r.get("surface_iou", float("nan"))])
    md.append(write_table(out, "supp_table4_ablation", "supp. Table 4: ablations (simplified training)",
                          ["variant", "scenario", "point accuracy", "macro-F1", "surface IoU"], rows))
    rows = []
    for name, r in ablations.items():
        if name.startswith("qkv_"):
            a = r["all"]
            q, k, v = (("Radar" if ch == "r" else "Camera") for ch in name[4:])
            rows.append([q, k, v, a["accuracy"], _macro(a, "precision"), _macro(a, "recall"), a.get("surface_mae", float("nan")), a.get("surface_dice", float("nan"))])
    md.append(write_table(out, "supp_table6_qkv", "supp. Table 6: query / key / value modality assignments (simplified training)",
                          ["query", "key", "value", "accuracy", "precision", "recall", "surface MAE", "surface Dice"], rows))
    rows = [[f"ego-{e}", loc["scores"]["fixed_geometry"][e]["los_error_m"], loc["scores"]["fixed_geometry"][e]["nlos_error_m"],
             loc["scores"]["fixed_geometry"][e]["nlos_recall"]] for e in EGOS]
    md.append(write_table(out, "supp_table7_fixed_geometry", "supp. Table 7: fixed-geometry variant (true walls instead of the learned surface map)",
                          ["setting", "LOS error (m)", "NLOS error (m)", "NLOS recall"], rows,
                          "Paper: LOS / NLOS 0.375 / 0.840 m static, 0.535 / 1.230 m dynamic."))

    keys = ("los_error_m", "nlos_error_m", "nlos_recall", "false_positives_per_frame", "los_recall")
    summary = {
        "command": " ".join(["nlos", *sys.argv[1:]]) if Path(sys.argv[0]).name in ("nlos", "__main__.py") else " ".join(sys.argv),
        "config": to_dict(cfg),
        "data": str(data),
        "localization": {e: {k: loc["scores"]["proposed"][e][k] for k in keys} for e in EGOS},
        "early_detection_s": loc["early"]["early_detection_s"],
        "runtime_ms": {**rt, "total": total, "fps": 1e3 / total},
        "points": {e: {"accuracy": points["proposed"][e]["accuracy"], "macro_f1": points["proposed"][e]["macro_f1"],
                       "surface_iou": points["proposed"][e].get("surface_iou")} for e in EGOS if e in points["proposed"]},
        "reflectors": refl,
        "baselines": {
            **{m: {e: {k: loc["scores"][m][e][k] for k in keys} for e in EGOS} for m in ("scheiner", "park")},
            **{m: {e: {"accuracy": points[m][e]["accuracy"], "macro_f1": points[m][e]["macro_f1"]} for e in EGOS if e in points[m]}
               for m in ("pointnet2", "point_transformer")},
        },
        "fixed_geometry": {e: {k: loc["scores"]["fixed_geometry"][e][k] for k in keys} for e in EGOS},
        "ablations": ablations,
        "pcd_quality": quality,
        "model": {"params": fusion_summary["params"], "macs_per_frame": fusion_summary["macs_per_frame"]},
        "stages_s": {**stages, "total_s": time.perf_counter() - t_start},
        "figures": figures,
    }
    (out / "summary.json").write_text(json.dumps(_clean(summary), indent=1) + "\n")
    (out / "tables.md").write_text("\n".join(md))
    return summary
