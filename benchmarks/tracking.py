"""Multi-target tracking over the localizer's per-frame estimates on held-out scenarios (issue 14).

Run: ``python benchmarks/tracking.py --data DIR --run RUN [--bench bench.toml] [--tracker tracker.toml]``,
for example after ``nlos generate --out /tmp/d --scenarios 16 --seed 0`` and ``nlos train --data
/tmp/d --out /tmp/run --quick``. Every held-out frame is localized as the benchmark does
(:func:`nlos.bench.localize.localized_frames`: the model, then the physics-guided tracer); per
scenario one :class:`nlos.tracking.Tracker` runs over the estimates in the odometry frame, and its
reported tracks (the confirmed ones and the tentative ones updated in that frame), moved back into each frame's radar frame with the same odometry pose, are scored
exactly like the raw estimates (:class:`nlos.metrics.LocalizationScore`: same gate, same evaluable
pedestrians) and for identity (:class:`nlos.metrics.TrackScore`). Writes
``benchmarks/results/tracking.json``: frame-level and tracked recall, error and false positives,
the recall lift (:func:`nlos.metrics.recall_lift`), ID switches and fragmentations per ego
condition, and the tracked NLOS figures under a few one-field changes of the tracker's settings.
``--frames PATH`` keeps the localized frames, so that other tracker settings are scored in seconds.
``--splits train,val,eval`` scores other splits: of a dataset generated with another seed than
the run's training data, every split is unseen.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import write_result  # noqa: E402

from nlos.bench.config import load_bench_config  # noqa: E402
from nlos.bench.localize import localized_frames  # noqa: E402
from nlos.bench.runs import data_fingerprint  # noqa: E402
from nlos.checkpoint import RunDir  # noqa: E402
from nlos.datasets import open_dataset  # noqa: E402
from sim.poses import sensor_poses  # noqa: E402
from nlos.metrics import LocalizationScore, TrackScore, recall_lift  # noqa: E402
from nlos.tracking import Tracker, TrackerConfig  # noqa: E402
from nlos.train import HELD_OUT, load_run  # noqa: E402
from sim.geometry import to_local  # noqa: E402
from sim.scenario import EGO_KINDS  # noqa: E402
from sim.schema import load_over, to_dict  # noqa: E402

#: The issue's target: tracked NLOS recall on both ego conditions, at unchanged error.
TARGET_NLOS_RECALL = 0.9


@dataclass(frozen=True)
class Frame:
    """What tracking and scoring need of one localized frame (radar frame of that frame, m)."""

    seq: int
    k: int
    position: np.ndarray
    source: np.ndarray
    truth: np.ndarray
    nlos: np.ndarray
    observed: np.ndarray


def localize_all(model, train_cfg, sequences, bench, progress) -> list[Frame]:
    """The proposed method's estimates on every frame of ``sequences``, in time order."""
    return [Frame(lf.seq, lf.k, lf.estimates.position, lf.estimates.source, lf.truth, lf.nlos, lf.observed)
            for lf in localized_frames(model, train_cfg, sequences, bench, progress)]


def save_frames(path: Path, frames: list[Frame], key: str) -> None:
    """Frames as ragged arrays in one ``.npz`` (numpy alone reads it back), tagged with ``key``."""
    def ragged(name: str):
        parts = [getattr(f, name) for f in frames]
        return np.concatenate(parts) if parts else np.zeros(0), np.cumsum([0] + [len(a) for a in parts])

    arrays = {"key": np.array(key), "seq": np.array([f.seq for f in frames]), "k": np.array([f.k for f in frames])}
    for name in ("position", "source", "truth", "nlos", "observed"):
        arrays[name], arrays[f"{name}_offsets"] = ragged(name)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)


def load_frames(path: Path, key: str) -> list[Frame] | None:
    """The frames :func:`save_frames` wrote with the same ``key``; None when missing or made otherwise."""
    if not path.exists():
        return None
    with np.load(path, allow_pickle=False) as z:
        if str(z["key"]) != key:
            return None
        cols = {name: (z[name], z[f"{name}_offsets"]) for name in ("position", "source", "truth", "nlos", "observed")}
        return [Frame(int(si), int(k), *(a[o[i]:o[i + 1]] for a, o in cols.values())) for i, (si, k) in enumerate(zip(z["seq"], z["k"]))]


def evaluate(frames: list[Frame], sequences, gate: float, tracker_cfg: TrackerConfig) -> dict:
    """Frame-level and tracked scores per ego condition: one tracker per sequence, fed its frames
    in order; what it reports (:attr:`nlos.tracking.TrackFrame.reported`) is scored."""
    frame = {e: LocalizationScore(gate) for e in EGO_KINDS}
    tracked = {e: LocalizationScore(gate) for e in EGO_KINDS}
    identity = {e: TrackScore(gate) for e in EGO_KINDS}
    current, tracker, odometry = None, None, None
    step_s = []
    for f in frames:
        seq = sequences[f.seq]
        if f.seq != current:
            current, tracker = f.seq, Tracker(tracker_cfg)
            # the ego moves by its odometry, as the data pipeline compensates it; none: standing still
            odometry = sensor_poses(seq.odometry, seq.radar_mount) if seq.odometry is not None else np.zeros((seq.n_frames, 3))
        pose = odometry[f.k]
        t0 = time.perf_counter()
        tracks = tracker.step(float(seq.time[f.k]), pose, f.position, f.source)
        step_s.append(time.perf_counter() - t0)
        shown = tracks.reported
        local = to_local(tracks.position[shown], pose[:2], pose[2])  # back into this frame's radar frame
        ids = [(seq.name, p) for p in range(len(f.truth))]
        frame[seq.ego].add(f.position, f.truth, f.nlos, f.observed, ids=ids, group=seq.name)
        tracked[seq.ego].add(local, f.truth, f.nlos, f.observed, ids=ids, group=seq.name)
        identity[seq.ego].add([(seq.name, int(t)) for t in tracks.ids[shown]], local, f.truth, f.observed, ids)
    out: dict = {"tracker_ms_per_frame": 1e3 * float(np.mean(step_s)) if step_s else float("nan")}
    for ego in EGO_KINDS:
        fr, tr = frame[ego].result(), tracked[ego].result()
        if not fr["frames"]:
            continue
        out[ego] = {"nlos": recall_lift(fr, tr, "nlos"), "los": recall_lift(fr, tr, "los"), **identity[ego].result(),
                    "scenarios": fr["groups"], "frames": fr["frames"], "nlos_pedestrian_frames": fr["nlos_pedestrian_frames"],
                    "nlos_pedestrians": fr["nlos_pedestrians"], "frame_level": fr, "tracked": tr}
    return out


def sensitivity(frames: list[Frame], sequences, gate: float, base: TrackerConfig) -> list[dict]:
    """The tracked NLOS figures under a few one-field changes of ``base`` (not how it was chosen:
    a picture of how much each setting matters)."""
    variants = [{}, {"max_misses": 3}, {"max_misses": 10}, {"confirm_hits": 1, "confirm_window": 1},
                {"confirm_hits": 3, "confirm_window": 4}, {"sigma_direct": base.sigma_direct / 2, "sigma_mirrored": base.sigma_mirrored / 2},
                {"acceleration_psd": base.acceleration_psd * 4}]
    rows = []
    for change in variants:
        r = evaluate(frames, sequences, gate, dataclasses.replace(base, **change))
        rows.append({"change": change, **{ego: {k: r[ego]["nlos"][k] for k in ("nlos_recall_tracked", "nlos_error_tracked_m",
                                                                               "false_positives_per_frame_tracked")}
                                           | {"id_switches": r[ego]["id_switches"], "fragmentations": r[ego]["fragmentations"]}
                                           for ego in EGO_KINDS if ego in r}})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True, type=Path, help="dataset directory (nlos generate)")
    parser.add_argument("--run", required=True, type=Path, help="trained run directory (nlos train: RUN/best.pt)")
    parser.add_argument("--bench", type=Path, help="TOML overriding the benchmark's gate, min_points and tracer")
    parser.add_argument("--tracker", type=Path, help="TOML overriding TrackerConfig fields")
    parser.add_argument("--splits", default=",".join(HELD_OUT), help="comma-separated splits to score (default: held out)")
    parser.add_argument("--name", default="tracking", help="results file benchmarks/results/NAME.json")
    parser.add_argument("--frames", type=Path, help="cache of the localized frames (.npz): written after localizing, read "
                        "instead of localizing when made from the same data, run and localizer settings")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    bench = load_bench_config(args.bench)
    tracker_cfg = load_over(TrackerConfig, TrackerConfig(), args.tracker)
    model, train_cfg, meta = load_run(args.run)
    splits = tuple(s for s in args.splits.split(",") if s)
    sequences = open_dataset(args.data, splits=splits)
    # the localization's identity: the data, the checkpoint, the splits and the localizer settings
    key = hashlib.sha256(json.dumps([data_fingerprint(args.data), hashlib.sha256(RunDir(args.run).best.read_bytes()).hexdigest(),
                                     splits, bench.gate, bench.min_points, to_dict(bench.tracer)]).encode()).hexdigest()
    frames = load_frames(args.frames, key) if args.frames else None
    if frames is None:
        frames = localize_all(model, train_cfg, sequences, bench, lambda it, total, desc: tqdm(it, total=total, desc=desc, unit="frame"))
        if args.frames:
            save_frames(args.frames, frames, key)
    figures = evaluate(frames, sequences, bench.gate, tracker_cfg)
    figures["sensitivity"] = sensitivity(frames, sequences, bench.gate, tracker_cfg)
    figures["target"] = {"nlos_recall_tracked": TARGET_NLOS_RECALL, "at": "unchanged NLOS error, both ego conditions",
                         "frame_level_full_bench": {"static": 0.79, "dynamic": 0.62}}
    config = {"data": str(args.data.resolve()), "run": str(args.run.resolve()), "splits": list(splits),
              "scenarios": [s.name for s in sequences], "tracker": to_dict(tracker_cfg),
              "bench": {"gate": bench.gate, "min_points": bench.min_points, "tracer": to_dict(bench.tracer)},
              "run_epoch": meta.get("epoch")}
    path = write_result(args.name, figures, config)
    print(f"{path}: tracker {figures['tracker_ms_per_frame']:.2f} ms/frame")
    for ego in EGO_KINDS:
        if ego not in figures:
            continue
        r, n = figures[ego], figures[ego]["nlos"]
        print(f"ego-{ego} ({r['scenarios']} scenarios, {r['nlos_pedestrian_frames']} NLOS pedestrian-frames): NLOS recall "
              f"{n['nlos_recall_frame']:.3f} -> {n['nlos_recall_tracked']:.3f}, error {n['nlos_error_frame_m']:.3f} -> "
              f"{n['nlos_error_tracked_m']:.3f} m ({'unchanged' if n['error_unchanged'] else 'worse'}); false positives/frame "
              f"{n['false_positives_per_frame_frame']:.3f} -> {n['false_positives_per_frame_tracked']:.3f}; "
              f"ID switches {r['id_switches']}, fragmentations {r['fragmentations']}")


if __name__ == "__main__":
    main()
