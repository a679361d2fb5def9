"""Dataset generation speed with 1 and 2 worker processes and on a local Ray instance of 2 CPUs
(radar + camera), in one run; every run must write the same bytes.

Ray's frames/s leave out starting the instance (``ray_start_s``, paid once per run of
``nlos generate --ray``, not per scenario).

Run: ``python benchmarks/generate_scaling.py`` (writes ``benchmarks/results/generate_scaling.json``;
the Ray run needs ``pip install 'nlos-radar[ray]'``).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import write_result  # noqa: E402

from sim.generate import GenerationConfig, RayCluster, Summary, generate  # noqa: E402
from sim.plan import split_plan  # noqa: E402
from sim.sampler import SamplerConfig  # noqa: E402
from sim.meshing import load_scenes  # noqa: E402
from sim.schema import to_dict  # noqa: E402


def _run(run, label: str) -> tuple[Summary, dict[str, str]]:
    """One generation into a fresh directory: its summary and the SHA-256 of every file."""
    with tempfile.TemporaryDirectory() as out:
        summary = run(out)
        hashes = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(Path(out).iterdir())}
    print(f"{label}: {summary.frames_per_s:.1f} frames/s ({summary.frames} frames, {summary.seconds:.1f} s)")
    return summary, hashes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenarios", type=int, default=8)
    parser.add_argument("--duration", type=float, default=3.0, help="seconds per scenario")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--ray-cpus", type=int, default=2, help="CPUs of the local Ray instance (0: no Ray run)")
    args = parser.parse_args()
    scenes = load_scenes()
    config = dataclasses.replace(GenerationConfig(), sampler=SamplerConfig(duration=args.duration))
    plan = split_plan(args.scenarios)
    rates, files = {}, []
    for w in args.workers:
        summary, hashes = _run(lambda out: generate(out, scenes, plan, config, seed=0, workers=w), f"{w} worker(s)")
        rates[str(w)] = summary.frames_per_s
        files.append(hashes)
    figures: dict = {}
    if args.ray_cpus:
        import ray

        t0 = time.perf_counter()
        ray.init(address="local", num_cpus=args.ray_cpus, include_dashboard=False, logging_level=logging.WARNING)
        figures["ray_start_s"] = time.perf_counter() - t0
        try:
            # generate runs on the instance this process is connected to
            summary, hashes = _run(lambda out: generate(out, scenes, plan, config, seed=0, ray=RayCluster()),
                                   f"Ray, {args.ray_cpus} CPUs")
        finally:
            ray.shutdown()
        rates[f"ray_{args.ray_cpus}"] = summary.frames_per_s
        files.append(hashes)
        print(f"starting the Ray instance: {figures['ray_start_s']:.1f} s")
    base = rates[str(args.workers[0])]
    figures = {"frames_per_s": rates, "speedup": {k: v / base for k, v in rates.items()},
               "identical_files": all(h == files[0] for h in files), **figures, "cpus": os.cpu_count()}
    out = write_result("generate_scaling", figures, {"scenarios": args.scenarios, "duration_s": args.duration,
                                                     "generation": to_dict(config)})
    print(f"speed-up over {args.workers[0]} worker(s): {', '.join(f'{k} {v:.2f}x' for k, v in figures['speedup'].items())}; "
          f"same files in every run: {figures['identical_files']}; wrote {out}")


if __name__ == "__main__":
    main()
