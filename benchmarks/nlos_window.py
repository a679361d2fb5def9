"""The physical NLOS window of the conflict scenarios, by ego speed, conflict kind and radar preset.

Run: ``python benchmarks/nlos_window.py [--scenarios 20] [--workers 2]`` (writes
``benchmarks/results/nlos_window.json`` and ``nlos_window.png``).

For every conflict kind and ego speed, ``--scenarios`` seeded scenarios are drawn from the
testbeds and the four junction families (a kind takes the members that can hold it), and each is
simulated with every radar preset: the same scenarios for every preset (a paired design). Per
scenario the conflict pedestrian's window is measured by :func:`sim.window.measure_window` (line of
sight in every frame, the full radar chain where it may be NLOS-observed) and its pre-check
:func:`sim.window.window_limit` is recorded (which limit, range, field of view or SNR, rules a
window out). Per cell: the physical NLOS lead (``t_emerge - t_first_nlos``, or to the end of the
run where it is never seen directly; median, p10, p90 with a bootstrap interval of the median),
the share never NLOS-observed while hidden (Wilson 95 % interval), the NLOS pedestrian-frames and
how many scenarios each limit rules out.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import sys
import time

import numpy as np
from tqdm import tqdm

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import RESULTS, write_result  # noqa: E402

from sim.conflict import CONFLICT_KINDS, TURN_SPEED_RANGE, ConflictConfig  # noqa: E402
from sim.families import BUILTIN_FAMILIES, builtin_family  # noqa: E402
from sim.generate import GenerationConfig, sample_planned  # noqa: E402
from sim.radar import RADAR_PRESETS, radar_preset  # noqa: E402
from sim.plan import PlannedScenario  # noqa: E402
from sim.sampler import SamplerConfig  # noqa: E402
from sim.scenario import ScenarioError  # noqa: E402
from sim.meshing import load_scenes  # noqa: E402
from sim.schema import to_dict  # noqa: E402
from sim.simulator import SimulationConfig, Simulator  # noqa: E402
from sim.window import lead_summary, measure_window, sight, window_limit  # noqa: E402

SPEEDS = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0)
TURN_SPEEDS = (0.0, 10.0, 15.0, 20.0)


def _scenes() -> dict:
    return {**load_scenes(), **{f: builtin_family(f) for f in BUILTIN_FAMILIES}}


def _window(scenario, radar, seed: int, index: int) -> dict:
    """The conflict pedestrian's window in one scenario with one radar (the dataset's seeds)."""
    sim = Simulator(scenario, SimulationConfig(radar=radar), seed=seed * 100_003 + index)
    i = scenario.conflict.pedestrian
    seen = sight(sim, i)
    w = measure_window(sim, i, lambda k: np.random.default_rng([seed, index, 1, k]), known=seen)
    return {"lead": w.lead, "t_first_nlos": w.t_first_nlos, "t_emerge": w.t_emerge, "nlos_frames": w.nlos_frames,
            "frames": w.frames, "traced": w.traced, "limit": window_limit(sim, i, known=seen)}


def _task(job: tuple[str, float, int, int]) -> dict:
    """One scenario of one cell, simulated with every preset."""
    kind, speed, index, seed = job
    cfg = GenerationConfig(sampler=SamplerConfig(conflict=ConflictConfig(kind=kind, ego_speed_kmh=speed)))
    cell_seed = seed * 10_000 + CONFLICT_KINDS.index(kind) * 100 + int(speed)
    plan = PlannedScenario(index, "static" if speed == 0 else "dynamic", "eval")
    try:
        scenario, info = sample_planned(plan, _scenes(), cfg, cell_seed)
    except ScenarioError as exc:
        return {"kind": kind, "speed": speed, "index": index, "error": str(exc)}
    out = {"kind": kind, "speed": speed, "index": index, "family": info["family"], "source": info["source"],
           "conflict_time": scenario.conflict.time}
    for name in RADAR_PRESETS:
        out[name] = _window(scenario, radar_preset(name), cell_seed, index)
    return out


def _wilson(k: int, n: int) -> tuple[float, float]:
    if n == 0:
        return float("nan"), float("nan")
    z, p = 1.959964, k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _median_interval(lead: np.ndarray, rng: np.random.Generator, draws: int = 2000) -> tuple[float, float]:
    """95 % bootstrap interval of the median lead (NaN for fewer than 3 observed)."""
    if len(lead) < 3:
        return float("nan"), float("nan")
    boot = np.median(rng.choice(lead, size=(draws, len(lead))), axis=1)
    return float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))


def summarise(rows: list[dict], seed: int) -> list[dict]:
    """One record per (preset, kind, speed) cell."""
    cells = []
    rng = np.random.default_rng(seed)
    keys = sorted({(r["kind"], r["speed"]) for r in rows}, key=lambda ks: (CONFLICT_KINDS.index(ks[0]), ks[1]))
    for preset in RADAR_PRESETS:
        for kind, speed in keys:
            done = [r for r in rows if r["kind"] == kind and r["speed"] == speed and "error" not in r]
            failed = sum(1 for r in rows if r["kind"] == kind and r["speed"] == speed and "error" in r)
            lead = np.array([r[preset]["lead"] for r in done])
            s = lead_summary(lead)
            never = s["count"] - s["observed"]
            seen = lead[np.isfinite(lead)]
            cells.append({"preset": preset, "kind": kind, "speed_kmh": speed, "scenarios": len(done), "unplaceable": failed,
                          **s, "never_observed_interval": list(_wilson(never, s["count"])),
                          "median_interval": list(_median_interval(seen, rng)),
                          "nlos_pedestrian_frames": int(sum(r[preset]["nlos_frames"] for r in done)),
                          "ruled_out_by": {k: sum(1 for r in done if r[preset]["limit"] == k)
                                           for k in ("never hidden", "range", "field of view", "SNR")},
                          "frames": int(sum(r[preset]["frames"] for r in done)),
                          "families": sorted({r["family"] for r in done})})
    return cells


def _plot(cells: list[dict], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    presets = list(RADAR_PRESETS)
    fig, axes = plt.subplots(2, len(presets), figsize=(6 * len(presets), 8), sharex=True, layout="constrained")
    for col, preset in enumerate(presets):
        for kind in CONFLICT_KINDS:
            c = [x for x in cells if x["preset"] == preset and x["kind"] == kind]
            if not c:
                continue
            v = np.array([x["speed_kmh"] for x in c])
            med = np.array([x["median"] for x in c])
            line, = axes[0, col].plot(v, med, marker="o", label=kind)
            axes[0, col].fill_between(v, [x["p10"] for x in c], [x["p90"] for x in c], color=line.get_color(), alpha=0.15)
            never = np.array([x["never_observed"] for x in c])
            lo, hi = np.array([x["never_observed_interval"] for x in c]).T
            axes[1, col].errorbar(v, 100 * never, yerr=100 * np.vstack([never - lo, hi - never]), marker="o", capsize=3, label=kind)
        axes[0, col].set_title(f"radar preset {preset}")
        axes[0, col].set_ylabel("physical NLOS lead (s): median, p10-p90")
        axes[1, col].set_ylabel("never NLOS-observed while hidden (%)")
        axes[1, col].set_xlabel("ego speed (km/h)")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", type=int, default=20, help="scenarios per kind and speed (default 20)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--kinds", nargs="+", default=list(CONFLICT_KINDS), choices=CONFLICT_KINDS)
    args = parser.parse_args()
    jobs = [(kind, speed, i, args.seed) for kind in args.kinds
            for speed in (TURN_SPEEDS if kind == "cpta" else SPEEDS) for i in range(args.scenarios)]
    assert all(s == 0 or TURN_SPEED_RANGE[0] <= s <= TURN_SPEED_RANGE[1] for k, s, _, _ in jobs if k == "cpta")
    t0 = time.perf_counter()
    # a forked process that has traced rays can hang in Embree's thread pool: fresh interpreters
    with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
        rows = list(tqdm(pool.imap_unordered(_task, jobs), total=len(jobs), desc="scenarios", unit="scenario"))
    rows.sort(key=lambda r: (CONFLICT_KINDS.index(r["kind"]), r["speed"], r["index"]))
    seconds = time.perf_counter() - t0
    cells = summarise(rows, args.seed)
    png = RESULTS / "nlos_window.png"
    _plot(cells, png)
    for c in cells:
        print(f"{c['preset']:<6}{c['kind']:<8}{c['speed_kmh']:>5.0f} km/h  n={c['scenarios']:>3}  lead median {c['median']:5.2f} s "
              f"(p10 {c['p10']:.2f}, p90 {c['p90']:.2f})  never {100 * c['never_observed']:5.1f} %  "
              f"NLOS frames {c['nlos_pedestrian_frames']}")
    out = write_result("nlos_window", {"cells": cells, "scenarios": rows, "seconds": seconds, "figure": png.name},
                       {"scenarios_per_cell": args.scenarios, "seed": args.seed, "kinds": args.kinds, "speeds_kmh": list(SPEEDS),
                        "turn_speeds_kmh": list(TURN_SPEEDS), "radar_presets": {n: to_dict(radar_preset(n)) for n in RADAR_PRESETS},
                        "sampler": to_dict(SamplerConfig(conflict=ConflictConfig())), "sources": sorted(_scenes())})
    print(f"wrote {out} and {png} in {seconds / 60:.1f} min")


if __name__ == "__main__":
    main()
