"""Closed loop (issue 14): collision warning and automatic emergency braking in the gymnasium
environment, and the environment's speed.

Run: ``python benchmarks/closed_loop.py --run RUN [--speeds 10 20 30 40 50] [--scenarios 3]``, for
example with the run of ``nlos train --data /tmp/d --out /tmp/run --quick``. Every policy of
:mod:`nlos.closedloop` (no AEB, LOS-only, NLOS-aware, oracle) drives the same seeded B1
scenarios at each ego speed (:func:`nlos.closedloop.run_closed_loop`; the table and one PNG per
metric go to ``benchmarks/results/closed_loop/``). ``benchmarks/results/closed_loop.json`` holds,
per policy, ``collision_rate``, ``min_ttc_s``, ``warning_lead_s`` and ``false_warnings_per_km``
keyed by ego speed (km/h); ``tracking``: frame-level and tracked NLOS recall and ID switches of
the NLOS-aware episodes; ``env_steps_per_s``: steps per second of the bare environment (radar
only, no camera, zero action, one thread) over a few episodes, and ``closed_loop_steps_per_s``
of each policy, perception included.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np
import torch
from tqdm import tqdm

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import RESULTS, write_result  # noqa: E402

from nlos.closedloop import ClosedLoopConfig, run_closed_loop  # noqa: E402
from sim.env import RadarEnv  # noqa: E402
from sim.schema import to_dict  # noqa: E402


def env_speed(episodes: int, seed: int) -> dict:
    """Steps per second of the bare environment (default configuration: B1, radar only) at zero
    acceleration, and the mean reset time (s)."""
    env = RadarEnv()
    steps, step_s, reset_s = 0, 0.0, []
    for i in range(episodes):
        t0 = time.perf_counter()
        env.reset(seed=seed + i)
        reset_s.append(time.perf_counter() - t0)
        done = False
        t0 = time.perf_counter()
        while not done:
            _, _, term, trunc, _ = env.step(np.zeros(1, dtype=np.float32))
            steps += 1
            done = term or trunc
        step_s += time.perf_counter() - t0
    return {"steps_per_s": steps / step_s, "steps": steps, "reset_s": float(np.mean(reset_s)), "episodes": episodes}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", required=True, help="trained run directory (nlos train: RUN/best.pt)")
    parser.add_argument("--speeds", type=float, nargs="+", default=[10.0, 20.0, 30.0, 40.0, 50.0], help="ego speeds, km/h")
    parser.add_argument("--scenarios", type=int, default=3, help="scenarios per speed")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--env-episodes", type=int, default=3, help="episodes of the bare environment's speed measurement")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cfg = dataclasses.replace(ClosedLoopConfig(), speeds_kmh=tuple(args.speeds), scenarios=args.scenarios, seed=args.seed)
    speed = env_speed(args.env_episodes, args.seed)
    print(f"environment: {speed['steps_per_s']:.1f} steps/s (radar only, one thread), reset {speed['reset_s']:.2f} s")
    figures = run_closed_loop(args.run, RESULTS / "closed_loop", cfg,
                              progress=lambda it, total, desc: tqdm(it, total=total, desc=desc))
    record = {**{k: v for k, v in figures.items() if k not in ("steps_per_s", "figures")},
              "env_steps_per_s": speed["steps_per_s"], "env": speed, "closed_loop_steps_per_s": figures["steps_per_s"],
              "figures": [f"closed_loop/{f}" for f in figures["figures"]]}
    path = write_result("closed_loop", record, {"run": os.path.abspath(args.run), "closed_loop": to_dict(cfg),
                                                "threads": args.threads})
    print(path)
    for policy in cfg.policies:
        o = figures[policy]
        print(f"{policy:>11}: collision rate " + ", ".join(f"{k} km/h {v:.2f}" for k, v in o["collision_rate"].items()))
    t = figures["tracking"]
    recall = [f"{t[k]:.3f}" if t[k] is not None else "n/a" for k in ("nlos_recall_frame", "nlos_recall_tracked")]
    print(f"tracking (NLOS-aware episodes): NLOS recall {recall[0]} frame-level -> {recall[1]} tracked over "
          f"{t['nlos_pedestrian_frames']} NLOS pedestrian-frames; ID switches {t['id_switches']}")


if __name__ == "__main__":
    main()
