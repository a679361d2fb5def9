"""The quick training configuration end to end: data, training, evaluation, trivial baselines.

Run: ``python benchmarks/train_quick.py`` (writes ``benchmarks/results/train_quick.json``). The
dataset (16 scenarios in the paper's proportions) is generated under ``benchmarks/data/quick``
when missing; the run goes to ``benchmarks/runs/quick``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import ROOT, write_result  # noqa: E402

from nlos.baselines.point_mlp import current_points, majority_class, train_point_mlp  # noqa: E402
from nlos.data import FrameDataset, collate  # noqa: E402
from sim.labels import N_CLASSES  # noqa: E402
from nlos.datasets import open_dataset  # noqa: E402
from nlos.metrics import confusion, point_metrics  # noqa: E402
from nlos.train import HELD_OUT, QUICK, TRAIN_SPLITS, evaluate_model, load_run, train  # noqa: E402
from sim.generate import GenerationConfig, generate  # noqa: E402
from sim.plan import split_plan  # noqa: E402
from sim.meshing import load_scenes  # noqa: E402
from sim.schema import to_dict  # noqa: E402


def by_ego(sequences, predict) -> dict:
    """Point metrics of a per-point predictor ``predict(points (n, 4)) -> labels`` per condition."""
    out = {}
    for ego in ("static", "dynamic"):
        seqs = [s for s in sequences if s.ego == ego]
        if seqs:
            pts, lab = current_points(seqs)
            out[ego] = point_metrics(confusion(predict(pts), lab, N_CLASSES))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenarios", type=int, default=16)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (training and inference)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    data = ROOT / "benchmarks" / "data" / "quick"
    run = ROOT / "benchmarks" / "runs" / "quick"
    scenes = load_scenes()
    # both directories are this benchmark's own: data made with another configuration and the
    # previous run are replaced, not refused
    gen = generate(data, scenes, split_plan(args.scenarios), GenerationConfig(), seed=0, workers=args.workers, force=True)
    print(f"data: {gen.scenarios} scenarios ({gen.generated} generated), {gen.frames} frames")

    summary = train(data, run, QUICK, force=True)
    model, cfg, _ = load_run(run)
    sequences = open_dataset(data)
    held = [s for s in sequences if s.split in HELD_OUT]
    train_seqs = [s for s in sequences if s.split in TRAIN_SPLITS]
    held_set = FrameDataset(held, cfg.data, use_camera=cfg.uses_camera)
    report = evaluate_model(model, held_set, cfg.batch_size)

    # inference latency per frame (batch of one, data preparation excluded)
    samples = [collate([held_set[i]]) for i in range(0, len(held_set), max(1, len(held_set) // 40))]
    with torch.no_grad():
        model(samples[0])
        t0 = time.perf_counter()
        for b in samples:
            model(b)
    inference_ms = (time.perf_counter() - t0) / len(samples) * 1e3

    train_pts, train_lab = current_points(train_seqs)
    majority = majority_class(train_lab)
    mlp = train_point_mlp(train_pts, train_lab, seed=0)
    with torch.no_grad():
        mlp_predict = lambda p: mlp(torch.from_numpy(p)).argmax(1).numpy()  # noqa: E731
    baselines = {
        "majority": {"class": majority, **by_ego(held, lambda p: np.full(len(p), majority))},
        "point_mlp": by_ego(held, mlp_predict),
    }
    figures = {
        "params": summary["params"],
        "macs_per_frame": summary["macs_per_frame"],
        "train_seconds": summary["train_seconds"],
        "best_epoch": summary["best_epoch"],
        "inference_ms_per_frame": inference_ms,
        "static": report.get("static"),
        "dynamic": report.get("dynamic"),
        "baselines": baselines,
    }
    out = write_result("train_quick", figures, {"train": to_dict(cfg), "scenarios": args.scenarios, "data": str(data),
                                               "threads": args.threads})
    for ego in ("static", "dynamic"):
        r = report.get(ego)
        if r:
            print(f"ego-{ego}: model accuracy {r['accuracy']:.3f} macro-F1 {r['macro_f1']:.3f} surface IoU {r['surface_iou']:.3f} | "
                  f"majority {baselines['majority'][ego]['accuracy']:.3f} / {baselines['majority'][ego]['macro_f1']:.3f} | "
                  f"point MLP {baselines['point_mlp'][ego]['accuracy']:.3f} / {baselines['point_mlp'][ego]['macro_f1']:.3f}")
    print(f"{summary['params']:,} parameters, {summary['macs_per_frame'] / 1e9:.2f} GMACs/frame, trained in "
          f"{summary['train_seconds']:.0f} s, {inference_ms:.1f} ms/frame inference; wrote {out}")


if __name__ == "__main__":
    main()
