"""Dataset generation speed with 1 and 2 worker processes (radar + camera), in one run.

Run: ``python benchmarks/generate_scaling.py`` (writes ``benchmarks/results/generate_scaling.json``).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import write_result  # noqa: E402

from sim.generate import GenerationConfig, generate  # noqa: E402
from sim.scenario import SamplerConfig, split_plan  # noqa: E402
from sim.scene import load_scenes  # noqa: E402
from sim.schema import to_dict  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenarios", type=int, default=8)
    parser.add_argument("--duration", type=float, default=3.0, help="seconds per scenario")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    scenes = load_scenes()
    config = dataclasses.replace(GenerationConfig(), sampler=SamplerConfig(duration=args.duration))
    plan = split_plan(args.scenarios)
    rates = {}
    for w in args.workers:
        with tempfile.TemporaryDirectory() as out:
            summary = generate(out, scenes, plan, config, seed=0, workers=w)
        rates[str(w)] = summary.frames_per_s
        print(f"{w} worker(s): {summary.frames_per_s:.1f} frames/s ({summary.frames} frames, {summary.seconds:.1f} s)")
    base = rates[str(args.workers[0])]
    figures = {"frames_per_s": rates, "speedup": {k: v / base for k, v in rates.items()}, "cpus": os.cpu_count()}
    out = write_result("generate_scaling", figures, {"scenarios": args.scenarios, "duration_s": args.duration,
                                                     "generation": to_dict(config)})
    print(f"speed-up: {', '.join(f'{k} workers {v:.2f}x' for k, v in figures['speedup'].items())}; wrote {out}")


if __name__ == "__main__":
    main()
