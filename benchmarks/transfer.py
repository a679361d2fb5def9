"""Does pretraining on synthetic B1/B2 help on a domain the model never saw? Learning curves on a
target domain (another junction family and another radar) from scratch and from the source run.

Source: the built-in B1 and B2 with the paper's radar (0.07 m x 256 range bins, +/-60 deg).
Target: members of a junction family (default ``l_junction``: the approach turns into one branch,
a topology neither testbed has) seen by a radar with 0.15 m range resolution (128 bins, 19.2 m)
and a +/-75 deg field of view, set in ``[simulation.radar]`` exactly as a generation file sets it
(:data:`TARGET_RADAR`). Both domains are camera-less and the model is the radar-only variant of
the quick configuration, on one BEV grid that covers both radars.

For each fraction of the target's training scenarios (5 %, 20 %, 100 %, nested subsets) two runs
with the same epochs and seed: from scratch, and from the source run (``--init``, every tensor
loaded, nothing frozen). Each is scored on the target's held-out scenarios with the weights of its
last epoch (no epoch chosen on them): point accuracy and macro-F1 over every held-out frame, and
the physics-guided tracer's LOS/NLOS recall and error (:func:`nlos.bench.localize.localize`,
pooled over the ego conditions). Zero-shot: the source run on the same held-out scenarios.

Run: ``python benchmarks/transfer.py`` (writes ``benchmarks/results/transfer.json`` and
``transfer.png``; about 20 minutes on two cores). Data go to ``benchmarks/data/transfer/``
(reused when the configuration is the same), runs to ``benchmarks/runs/transfer/``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import RESULTS, ROOT, write_result  # noqa: E402

from nlos.bench.config import QUICK_BENCH  # noqa: E402
from nlos.bench.localize import localize  # noqa: E402
from nlos.tables import jsonable  # noqa: E402
from nlos.bev import BevConfig  # noqa: E402
from nlos.checkpoint import RunDir, load_checkpoint  # noqa: E402
from nlos.datasets import Recording, open_dataset  # noqa: E402
from nlos.finetune import InitConfig  # noqa: E402
from nlos.metrics import point_metrics  # noqa: E402
from nlos.train import HELD_OUT, QUICK, TRAIN_SPLITS, TrainConfig, load_run, train  # noqa: E402
from sim.families import FAMILIES, FamilySpec, builtin_family, load_family  # noqa: E402
from sim.generate import GenerationConfig, generate  # noqa: E402
from sim.plan import split_plan  # noqa: E402
from sim.meshing import load_scenes  # noqa: E402
from sim.schema import from_dict, to_dict  # noqa: E402

#: Fractions of the target's training scenarios of the learning curves.
FRACTIONS = (0.05, 0.2, 1.0)

#: The target's radar, as the ``[simulation.radar]`` section of a generation file
#: (``nlos generate --family l_junction --config`` a file holding it makes the same sensor).
TARGET_RADAR = """\
[simulation.radar]
range_resolution = 0.15  # m: 128 bins reach 19.2 m
range_bins = 128
fov_deg = 75.0           # +/- deg
"""


def generation(duration: float, target: bool) -> GenerationConfig:
    """Camera-less generation of ``duration``-second scenarios with the source's or the target's radar."""
    table = tomllib.loads(TARGET_RADAR) if target else {}
    return from_dict(GenerationConfig, {**table, "sampler": {"duration": duration}, "camera_enabled": False},
                     source="transfer target radar" if target else "transfer source")


def target_family(name: str) -> FamilySpec:
    """A built-in family by name, or a family file (``.toml``)."""
    return load_family(name) if name.endswith(".toml") else builtin_family(name)


def model_config(epochs: int, seed: int) -> TrainConfig:
    """The quick configuration, radar-only, on a grid holding both radars' fields of view; every
    other frame trained on (10 Hz frames are much alike) and every 4th scored after each epoch
    (only the source run uses that choice of best.pt)."""
    bev = BevConfig(x_min=-1.0, x_max=21.0, y_min=-19.0, y_max=19.0, resolution=0.5)
    model = dataclasses.replace(QUICK.model, use_camera=False, query="radar", key="radar", value="radar")
    return dataclasses.replace(QUICK, data=dataclasses.replace(QUICK.data, bev=bev), model=model, epochs=epochs, seed=seed,
                               train_frame_stride=2, eval_frame_stride=4)


def _final_model(run: Path, cfg: TrainConfig) -> torch.nn.Module:
    """The weights after a run's last epoch (``last.pt``), not the epoch its held-out scores chose."""
    model = cfg.build()
    model.load_state_dict(load_checkpoint(RunDir(run).last)["model"])
    return model.eval()


def _quiet(it, total, desc):
    return it


def _bars(it, total, desc):
    return tqdm(it, total=total, desc=desc, leave=False)


def score(model: torch.nn.Module, cfg: TrainConfig, held: list[Recording]) -> dict:
    """Point metrics and the tracer's localization on every frame of the held-out target scenarios."""
    loc = localize(model, cfg, held, QUICK_BENCH, _bars)
    points = point_metrics(sum(cm for _, cm in loc.confusions.values()))
    out = {"accuracy": points["accuracy"], "macro_f1": points["macro_f1"], "f1_3rd_bounce": points["per_class"]["3"]["f1"]}
    per_ego = loc.scores["proposed"]
    for kind in ("los", "nlos"):
        # pooled over the ego conditions: recall over all pedestrian-frames, error over all matches
        frames = {e: r[f"{kind}_pedestrian_frames"] for e, r in per_ego.items()}
        matched = {e: round(r[f"{kind}_recall"] * frames[e]) if frames[e] else 0 for e, r in per_ego.items()}
        total, hits = sum(frames.values()), sum(matched.values())
        out[f"{kind}_recall"] = hits / total if total else float("nan")
        out[f"{kind}_error_m"] = (sum(per_ego[e][f"{kind}_error_m"] * n for e, n in matched.items() if n) / hits
                                  if hits else float("nan"))
        out[f"{kind}_pedestrian_frames"] = total
    scored = [r for r in per_ego.values() if r["frames"]]
    out["false_positives_per_frame"] = sum(r["false_positives_per_frame"] * r["frames"] for r in scored) / sum(r["frames"] for r in scored)
    return out


def _mean(rows: list[dict]) -> dict:
    """The mean over seeds of every number (NaN where no seed has one), with the per-seed rows."""
    keys = [k for k, v in rows[0].items() if isinstance(v, int | float)]
    means = {}
    for k in keys:
        v = np.array([r[k] for r in rows], dtype=float)
        means[k] = float(v[np.isfinite(v)].mean()) if np.isfinite(v).any() else float("nan")
    return {**means, "per_seed": rows}


def plot(figures: dict, family: str, path: Path) -> None:
    """Learning curves (macro-F1, NLOS recall, NLOS error) against the target's training scenarios."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (("macro_f1", "point macro-F1"), ("nlos_recall", "NLOS recall (tracer)"), ("nlos_error_m", "NLOS error (m)"))
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    for ax, (key, label) in zip(axes, panels):
        for arm, style, name in (("scratch", "o-", "from scratch"), ("pretrained", "s-", "pretrained on B1/B2 (--init)")):
            rows = figures[arm]
            ax.plot([rows[f]["train_scenarios"] for f in rows], [rows[f][key] for f in rows], style, label=name)
        zero = figures["zero_shot"]["0"][key]
        if np.isfinite(zero):
            ax.axhline(zero, color="grey", ls="--", label="zero-shot (source run)")
        ax.set_xscale("log")
        rows = figures["scratch"]
        ax.set_xticks([rows[f]["train_scenarios"] for f in rows], [f"{rows[f]['train_scenarios']:.0f}\n({float(f):.0%})" for f in rows])
        ax.minorticks_off()
        ax.set_xlabel("target training scenarios")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(f"transfer to {family} seen by a 0.15 m, +/-75 deg radar (held-out target scenarios, last epoch)")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def summary_table(figures: dict) -> str:
    """The closing summary: one line per fraction and arm, zero-shot first."""
    head = f"{'':<12}{'fraction':>9}{'scenarios':>10}{'macro-F1':>10}{'NLOS recall':>13}{'NLOS error':>12}{'LOS recall':>12}"
    lines = [head]
    rows = [("zero-shot", "0", figures["zero_shot"]["0"])]
    rows += [(arm, f, figures[arm][f]) for f in figures["scratch"] for arm in ("scratch", "pretrained")]
    for arm, f, r in rows:
        lines.append(f"{arm:<12}{float(f):>9.0%}{r.get('train_scenarios', 0):>10.0f}{r['macro_f1']:>10.3f}"
                     f"{r['nlos_recall']:>13.3f}{r['nlos_error_m']:>10.2f} m{r['los_recall']:>12.3f}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--family", default="l_junction", help=f"the target's junction family ({', '.join(FAMILIES)}, or a .toml)")
    parser.add_argument("--source-scenarios", type=int, default=20)
    parser.add_argument("--target-scenarios", type=int, default=40, help="training and held-out, in the paper's proportions")
    parser.add_argument("--duration", type=float, default=4.0, help="scenario length (s)")
    parser.add_argument("--epochs", type=int, default=5)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="training seeds (each: one source run, 7 target runs)")
    parser.add_argument("--workers", type=int, default=1, help="generation worker processes")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    t_start = time.perf_counter()
    data_root, runs = ROOT / "benchmarks" / "data" / "transfer", ROOT / "benchmarks" / "runs" / "transfer"
    seconds: dict[str, float] = {}

    t = time.perf_counter()
    family = target_family(args.family)
    source_scenes, target_scenes = load_scenes(), {family.family: family}
    # force: a dataset of another configuration is replaced; one of this configuration is reused
    for name, scenes, n, target, seed in (("source", source_scenes, args.source_scenarios, False, 0),
                                          ("target", target_scenes, args.target_scenarios, True, 1)):
        generate(data_root / name, scenes, split_plan(n, tuple(sorted(scenes))), generation(args.duration, target), seed=seed,
                 workers=args.workers, force=True,
                 progress=lambda it, total, desc, name=name: tqdm(it, total=total, desc=f"{name} scenarios", unit="scenario"))
    seconds["generation"] = time.perf_counter() - t
    source_seqs = open_dataset(data_root / "source")
    target = open_dataset(data_root / "target")
    target_train = [s for s in target if s.split in TRAIN_SPLITS]
    held = [s for s in target if s.split in HELD_OUT]
    print(f"source: {len(source_seqs)} B1/B2 scenarios; target: {len(target_train)} training + {len(held)} held-out "
          f"{family.family} scenarios ({seconds['generation']:.0f} s)")

    per_seed: dict = {"scratch": {}, "pretrained": {}, "zero_shot": [], "source": []}
    bar = tqdm(total=len(args.seeds) * (1 + 2 * len(FRACTIONS)), desc="runs", unit="run")
    for seed in args.seeds:
        cfg = model_config(args.epochs, seed)
        t = time.perf_counter()
        source_run = runs / f"source_seed{seed}"
        summary = train(source_seqs, source_run, cfg, progress=_bars, log=lambda m: None, force=True)
        seconds[f"source_seed{seed}"] = time.perf_counter() - t
        bar.update()
        # what --init starts from: the source run's best epoch on its own held-out scenarios
        source_model, _, _ = load_run(source_run)
        per_seed["source"].append({"macro_f1": summary["held_out"]["all"]["macro_f1"], "best_epoch": summary["best_epoch"]})
        per_seed["zero_shot"].append(score(source_model, cfg, held))
        tqdm.write(f"seed {seed}: source run {seconds[f'source_seed{seed}']:.0f} s, macro-F1 on its own held-out B1/B2 "
                   f"{per_seed['source'][-1]['macro_f1']:.3f}; zero-shot on {family.family}: "
                   f"{per_seed['zero_shot'][-1]['macro_f1']:.3f}")
        for fraction in FRACTIONS:
            n = max(1, round(fraction * len(target_train)))
            subset = target_train[:n] + held
            for arm, init in (("scratch", InitConfig()), ("pretrained", InitConfig(source=str(source_run)))):
                t = time.perf_counter()
                run = runs / f"{arm}_{fraction:g}_seed{seed}"
                arm_cfg = dataclasses.replace(cfg, init=init)
                train(subset, run, arm_cfg, progress=_bars, log=lambda m: None, force=True)
                row = {"train_scenarios": n, "train_frames": sum(s.n_frames for s in target_train[:n]),
                       **score(_final_model(run, arm_cfg), arm_cfg, held), "train_seconds": time.perf_counter() - t}
                per_seed[arm].setdefault(f"{fraction:g}", []).append(row)
                bar.update()
                tqdm.write(f"seed {seed} {arm:<10} {fraction:>5.0%} ({n:2d} scenarios): macro-F1 {row['macro_f1']:.3f}, "
                           f"NLOS recall {row['nlos_recall']:.3f}, error {row['nlos_error_m']:.2f} m "
                           f"({row['train_seconds']:.0f} s)")
    bar.close()
    figures: dict = {arm: {f: _mean(rows) for f, rows in per_seed[arm].items()} for arm in ("scratch", "pretrained")}
    figures["zero_shot"] = {"0": _mean(per_seed["zero_shot"])}
    figures["source"] = _mean(per_seed["source"])
    seconds["total"] = time.perf_counter() - t_start
    figures["seconds"] = seconds
    config = {"source": {"scenes": "built-in B1, B2", "scenarios": args.source_scenarios, "seed": 0,
                         "generation": to_dict(generation(args.duration, False))},
              "target": {"family": to_dict(family), "scenarios": args.target_scenarios, "seed": 1,
                         "radar_section": TARGET_RADAR, "generation": to_dict(generation(args.duration, True)),
                         "training_scenarios": len(target_train), "held_out_scenarios": len(held),
                         "held_out_frames": sum(s.n_frames for s in held)},
              "train": to_dict(model_config(args.epochs, args.seeds[0])), "seeds": args.seeds, "fractions": list(FRACTIONS),
              "threads": args.threads,
              "scored": "last epoch (last.pt), every frame of the held-out target scenarios; tracer pooled over ego conditions"}
    out = write_result("transfer", jsonable(figures), jsonable(config))
    plot(figures, family.family, RESULTS / "transfer.png")
    print(f"\n{summary_table(figures)}\n(NLOS pedestrian-frames scored: {figures['zero_shot']['0']['nlos_pedestrian_frames']:.0f}; "
          f"source run's own held-out macro-F1 {figures['source']['macro_f1']:.3f})")
    print(f"wrote {out} and {RESULTS / 'transfer.png'} in {seconds['total'] / 60:.1f} min")


if __name__ == "__main__":
    main()
