"""What NLOS sensing buys: closed-loop emergency braking on the conflict scenarios, per radar preset.

Run: ``python benchmarks/nlos_value.py [--run benchmarks/runs/quick] [--scenarios 10]`` (the quick
run; ``--scenarios 100`` is the full one). For every radar preset, every policy of
:mod:`nlos.closedloop` (no AEB, LOS-only, NLOS-aware, the oracle, the physical limit) drives the
same seeded conflict scenarios (the kinds in turn: by default the obstructed child ``cpnco`` and
the corner case) at every ego speed, sharing the simulation and the perception until their
actions first differ (:func:`nlos.closedloop.run_paired`), plus ``--conflict-free`` drives per
speed with the conflict pedestrian taken out (the false brakings). Writes
``benchmarks/results/nlos_value.json`` (per preset: per policy and speed the collision rate with
its Wilson interval and the exact McNemar p against LOS-only, the impact speed and the warning
lead with bootstrap intervals, the Euro NCAP 2026 score, the false brakings per km with their
Poisson interval, the counts; the throughput with perception), the tables and every episode under
``benchmarks/results/nlos_value/PRESET/``, and three PNGs: collision rate, impact speed and warning
lead against ego speed.

The trained run is the default radar's (the quick bench's model): under another preset its
perception is out of its training distribution, which the figures include.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time

import numpy as np
import torch
from tqdm import tqdm

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import RESULTS, ROOT, write_result  # noqa: E402

from nlos.closedloop import POLICIES, ClosedLoopConfig, run_closed_loop  # noqa: E402
from sim.generate import with_radar  # noqa: E402
from sim.radar import RADAR_PRESETS, radar_preset  # noqa: E402
from sim.schema import to_dict  # noqa: E402

#: What each picture shows: (figure key, interval key, axis label).
PANELS = {
    "collision": ("collision_rate", "collision_interval", "collision rate"),
    "impact": ("impact_speed_kmh", "impact_interval", "impact speed (km/h, collisions)"),
    "lead": ("warning_lead_s", "warning_lead_interval", "warning lead over LOS-only (s)"),
}


def plot(record: dict, speeds: tuple[float, ...], path_stem) -> list[str]:
    """One PNG per panel: every policy against the ego speed, one column per radar preset."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    presets = list(record["presets"])
    for name, (key, interval, label) in PANELS.items():
        fig, axes = plt.subplots(1, len(presets), figsize=(4.6 * len(presets), 3.6), squeeze=False, sharey=True)
        for ax, preset in zip(axes[0], presets):
            for k, policy in enumerate(record["presets"][preset]["policies"]):
                o = record["presets"][preset]["policies"][policy]
                v = np.array([o[key][f"{s:g}"] for s in speeds], dtype=float)
                lo, hi = np.array([o[interval][f"{s:g}"] for s in speeds], dtype=float).T
                x = np.array(speeds) + 0.6 * (k - 2)  # side by side, so the intervals stay apart
                ax.errorbar(x, v, yerr=[np.nan_to_num(v - lo), np.nan_to_num(hi - v)], marker="o", capsize=3, label=policy)
            ax.set_title(f"radar: {preset}")
            ax.set_xlabel("ego speed (km/h)")
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel(label)
        axes[0][-1].legend(fontsize=7)
        fig.tight_layout()
        path = f"{path_stem}_{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        names.append(os.path.relpath(path, RESULTS))
    return names


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", default=str(ROOT / "benchmarks" / "runs" / "quick"), help="trained run (nlos train)")
    parser.add_argument("--presets", nargs="+", default=["paper", "mrr"], choices=list(RADAR_PRESETS), help="radar presets")
    parser.add_argument("--speeds", type=float, nargs="+", default=[10.0, 20.0, 30.0, 40.0, 50.0, 60.0], help="ego speeds, km/h")
    parser.add_argument("--conflicts", nargs="+", default=["cpnco", "corner"], help="conflict kinds, taken in turn")
    parser.add_argument("--scenarios", type=int, default=10, help="conflict scenarios per speed (the full run: 100)")
    parser.add_argument("--conflict-free", type=int, default=4, help="conflict-free drives per speed")
    parser.add_argument("--family", nargs="+", default=["t_junction", "cross"], help="junction families")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    base = dataclasses.replace(ClosedLoopConfig(), speeds_kmh=tuple(args.speeds), scenarios=args.scenarios, seed=args.seed,
                               conflicts=tuple(args.conflicts), conflict_free=args.conflict_free)
    presets, configs = {}, {}
    for preset in args.presets:
        cfg = dataclasses.replace(base, env=with_radar(base.env, radar_preset(preset)))
        t0 = time.perf_counter()
        figures = run_closed_loop(args.run, RESULTS / "nlos_value" / preset, cfg, families=tuple(args.family),
                                  progress=lambda it, total, desc, p=preset: tqdm(it, total=total, desc=f"{desc} ({p})"))
        presets[preset] = {
            "policies": {p: figures[p] for p in cfg.policies},
            "tracking": figures["tracking"],
            "steps_per_s": figures["steps_per_s"],
            "paired_policy_steps_per_s": figures["paired_policy_steps_per_s"],
            "wall_s": time.perf_counter() - t0,
        }
        configs[preset] = to_dict(cfg)
    record = {"presets": presets, "speeds_kmh": list(args.speeds), "policies": list(POLICIES)}
    record["figures"] = plot(record, tuple(args.speeds), str(RESULTS / "nlos_value"))
    path = write_result("nlos_value", record, {"run": os.path.relpath(os.path.abspath(args.run), ROOT), "families": args.family,
                                               "closed_loop": configs, "threads": args.threads})
    print(path)
    for preset, r in presets.items():
        print(f"radar {preset}: {r['paired_policy_steps_per_s']:.1f} policy-steps/s with perception (paired)")
        for policy, o in r["policies"].items():
            cells = []
            for s in args.speeds:
                k = f"{s:g}"
                lo, hi = o["collision_interval"][k]
                cells.append(f"{k}: {o['collision_rate'][k]:.2f} [{lo:.2f}, {hi:.2f}]")
            print(f"  {policy:>14}: " + ", ".join(cells))
        fb = [o["false_brakings_per_km"][f"{s:g}"] for o in r["policies"].values() for s in args.speeds]
        print(f"  false brakings per km (conflict-free drives): {', '.join('n/a' if math.isnan(v) else f'{v:.2f}' for v in fb)}")


if __name__ == "__main__":
    main()
