"""The data commands: ``nlos generate`` (a labelled synthetic dataset) and ``nlos stats`` (its
realism report), and how every command opens ``--data``."""

from __future__ import annotations

import argparse
import json

from .args import (config_flag, config_values, data_arguments, existing_file, integer, new_or_directory, radar_argument,
                   ray_address, seed_argument)

__all__ = ["COMMANDS", "open_data"]


def open_data(args: argparse.Namespace, splits: tuple[str, ...] | None = None) -> list:
    """The sequences of ``--data`` with the reader configuration of ``--source-config``."""
    from ..datasets import load_source_config, open_dataset

    return open_dataset(args.data, splits, load_source_config(args.data, args.source_config))


def conflict_flags(p: argparse.ArgumentParser, kind_help: str, speed: bool) -> None:
    """``--conflict KIND`` (and ``--ego-speed``), read by :func:`sim.generate.with_conflict`."""
    from sim.conflict import ConflictConfig

    config_flag(p, ConflictConfig, "kind", "--conflict", help=kind_help)
    if speed:
        config_flag(p, ConflictConfig, "ego_speed_kmh", "--ego-speed", metavar="KMH",
                    help="with --conflict: the ego's set speed (0: standing; else 10-60 km/h, cpta 10-20; default 30, cpta 15)")


def _generate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=new_or_directory, required=True,
                   help="dataset directory (created; a re-run resumes, a larger --scenarios grows it)")
    p.add_argument("--scenes", nargs="+", type=existing_file,
                   help="scene files to draw from (default: the built-in B1 and B2, unless --family is given)")
    p.add_argument("--family", nargs="+", metavar="NAME",
                   help="junction families to draw a new member from for every scenario: t_junction, l_junction, "
                        "cross, y_junction, or a family file (.toml)")
    p.add_argument("--scenarios", type=integer(1),
                   help="this many scenarios in the paper's proportions (default: the paper's split, 124)")
    seed_argument(p, "seed of every random draw (default 0)")
    p.add_argument("--workers", type=integer(1, 256), default=1,
                   help="worker processes (with --ray and no ADDRESS: the CPUs of the local Ray instance)")
    p.add_argument("--ray", nargs="?", const="local", type=ray_address, metavar="ADDRESS",
                   help="run the scenarios as Ray tasks: on a local instance with --workers CPUs (no ADDRESS), or on "
                        "the cluster at ADDRESS (HOST:6379; every node must see --out at the same path); needs "
                        "pip install 'nlos-radar[ray]'")
    p.add_argument("--config", type=existing_file,
                   help="generation configuration (TOML: [simulation], [sampler], [camera], [lidar], ...)")
    conflict_flags(p, "conflict scenarios of this kind (Euro NCAP AEB VRU: cpnco, cpna, cpfa; the paper's corner case; "
                      "cpta, the turning case) instead of the paper's configurations", speed=True)
    radar_argument(p)
    p.add_argument("--force", action="store_true",
                   help="replace the dataset files of an OUT made with another seed, configuration or plan (other files "
                        "stay), and start even where the estimated size exceeds the free space")


def generate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from sim.conflict import ConflictConfig
    from sim.executors import RayCluster
    from sim.families import scene_sources
    from sim.generate import estimate_bytes, generate as run, load_generation_config, with_conflict, with_radar
    from sim.plan import split_plan
    from sim.scene import BUILTIN_SCENES

    scenes = scene_sources(args.scenes, args.family or ())
    conflict = config_values(args, ConflictConfig)
    config = with_conflict(with_radar(load_generation_config(args.config), args.radar), conflict.get("kind"),
                           conflict.get("ego_speed_kmh"))
    # the held-out scenarios score every layout given (each once, then in the paper's proportions)
    plan = split_plan(args.scenarios, tuple(sorted(scenes)))
    print(f"{args.out}: {len(plan)} scenarios, about {estimate_bytes(config, len(plan)) / 1e9:.2f} GB", flush=True)
    header = {"created_by": "nlos generate",
              "split": "paper" if args.scenarios is None else f"paper proportions, {args.scenarios} scenarios",
              "scene_files": [str(p) for p in args.scenes] if args.scenes else ([] if args.family else
                                                                                  [f"built-in {n}" for n in BUILTIN_SCENES]),
              "families": list(args.family or [])}
    summary = run(args.out, scenes, plan, config, args.seed, workers=args.workers, header=header, force=args.force,
                  progress=lambda it, total, desc: tqdm(it, total=total, desc="scenarios", unit="scenario"),
                  ray=None if args.ray is None else RayCluster(None if args.ray == "local" else args.ray))
    print(f"{args.out}: {summary.describe()}")
    return 0


def _stats_arguments(p: argparse.ArgumentParser) -> None:
    data_arguments(p, positional=True)
    p.add_argument("--json", action="store_true", help="print the report as JSON")


def stats(args: argparse.Namespace) -> int:
    from ..realism import dataset_report, report_text
    from ..tables import jsonable

    report = dataset_report(open_data(args))
    print(json.dumps(jsonable(report)) if args.json else report_text(report, args.data))
    return 0


#: name: (help, arguments, handler)
COMMANDS = {
    "generate": ("generate a labelled dataset of sampled scenarios", _generate_arguments, generate),
    "stats": ("the realism report of a dataset beside the paper's figures", _stats_arguments, stats),
}
