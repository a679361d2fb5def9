"""How well the paper's LiDAR-based labelling rule (supp. 1.3) reproduces the simulator's exact labels.

Run: ``python benchmarks/autolabel_agreement.py [--scenarios 8]``. Scenarios in the paper's
proportions are generated with a lidar scan every frame under ``benchmarks/data/autolabel``; the
labeller extracts the walls from each scan and labels the radar points from them and the annotated
pedestrian positions. Writes ``benchmarks/results/autolabel_agreement.json`` (per-class precision /
recall of the labeller against the exact labels, confusion matrix, per ego condition) and
``autolabel_confusion.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import RESULTS, ROOT, write_result  # noqa: E402

from nlos.autolabel import AutolabelConfig, label_sequence  # noqa: E402
from nlos.datasets import open_dataset  # noqa: E402
from nlos.metrics import confusion, point_metrics  # noqa: E402
from sim.generate import GenerationConfig, generate  # noqa: E402
from sim.labels import LABEL_NAMES, N_CLASSES  # noqa: E402
from sim.plan import split_plan  # noqa: E402
from sim.meshing import load_scenes  # noqa: E402
from sim.schema import to_dict  # noqa: E402


def plot_confusion(matrices: dict[str, np.ndarray], path) -> None:
    """Row-normalised confusion matrices (true rows, labeller columns), one panel per condition."""
    fig, axes = plt.subplots(1, len(matrices), figsize=(5.2 * len(matrices), 4.6), squeeze=False)
    for ax, (name, cm) in zip(axes[0], matrices.items()):
        rows = cm / np.maximum(cm.sum(axis=1, keepdims=True), 1)
        ax.imshow(rows, cmap="Blues", vmin=0, vmax=1)
        for i in range(N_CLASSES):
            for j in range(N_CLASSES):
                ax.text(j, i, f"{rows[i, j]:.2f}\n{cm[i, j]}", ha="center", va="center", fontsize=7,
                        color="white" if rows[i, j] > 0.5 else "black")
        ax.set_xticks(range(N_CLASSES), LABEL_NAMES, rotation=40, ha="right", fontsize=8)
        ax.set_yticks(range(N_CLASSES), LABEL_NAMES, fontsize=8)
        ax.set_xlabel("LiDAR labeller")
        ax.set_ylabel("simulator (exact)")
        ax.set_title(f"ego-{name}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenarios", type=int, default=8)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    data = ROOT / "benchmarks" / "data" / "autolabel"
    scenes = load_scenes()
    gen = dataclasses.replace(GenerationConfig(), lidar_every=1)
    generate(data, scenes, split_plan(args.scenarios), gen, seed=0, workers=args.workers, force=True)  # the benchmark's own
    cfg = AutolabelConfig()
    matrices = {ego: np.zeros((N_CLASSES, N_CLASSES), dtype=np.int64) for ego in ("static", "dynamic")}
    t0 = time.perf_counter()
    frames = 0
    for seq in tqdm(open_dataset(data), desc="autolabel", unit="scenario"):
        labels, labelled = label_sequence(seq, cfg)
        matrices[seq.ego] += confusion(labels[labelled], seq.labels[labelled], N_CLASSES)
        frames += seq.n_frames
    seconds = time.perf_counter() - t0
    figures = {"frames": frames, "labeller_ms_per_frame": 1e3 * seconds / max(frames, 1)}
    for ego, cm in matrices.items():
        figures[ego] = {**point_metrics(cm), "confusion": cm.tolist()}
    write_result("autolabel_agreement", figures, {"scenarios": args.scenarios, "autolabel": to_dict(cfg),
                                                  "generation": to_dict(gen)})
    plot_confusion(matrices, RESULTS / "autolabel_confusion.png")
    print(f"{frames} frames, {figures['labeller_ms_per_frame']:.1f} ms/frame")
    for ego in matrices:
        m = figures[ego]
        per = ", ".join(f"{LABEL_NAMES[int(c)]} P {v['precision']:.2f} R {v['recall']:.2f}"
                        for c, v in m["per_class"].items() if v["support"])
        print(f"ego-{ego}: accuracy {m['accuracy']:.3f}, macro-F1 {m['macro_f1']:.3f}; {per}")


if __name__ == "__main__":
    main()
