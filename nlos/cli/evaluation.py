"""The evaluation commands: ``nlos bench`` (the paper's whole evaluation), ``nlos sweep`` (a
trained run across one parameter) and ``nlos closedloop`` (collision warning and AEB)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from sim.schema import ConfigError

from .args import (Interrupted, config_flag, config_values, directory, existing_file, new_or_directory, radar_argument,
                   threads_argument)
from .data import conflict_flags

__all__ = ["COMMANDS"]


def _progress(keep: str, **options):
    """A tqdm progress bar per stage; the bars whose description starts with ``keep`` stay."""
    from tqdm import tqdm

    return lambda it, total, desc: tqdm(it, total=total, desc=desc, leave=desc.startswith(keep), **options)


def _bench_arguments(p: argparse.ArgumentParser) -> None:
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="16 scenarios and the quick model (the default)")
    size.add_argument("--full", action="store_true", help="the paper-sized split and the default model")
    p.add_argument("--config", type=existing_file, help="benchmark configuration (TOML: BenchConfig fields), over --quick or --full")
    p.add_argument("--out", type=new_or_directory, default=Path("results"), help="output directory (default: results/)")
    p.add_argument("--data", type=new_or_directory,
                   help="a dataset directory: used read-only when it is exactly the one this benchmark needs, generated "
                        "when missing (default: OUT/data)")
    p.add_argument("--reuse", action="store_true",
                   help="keep the runs in OUT/runs that finished with the same configuration (resume, re-score)")
    radar_argument(p)
    threads_argument(p)


def bench(args: argparse.Namespace) -> int:
    from sim.generate import with_radar

    from ..bench import load_bench_config, run_bench
    from ..bench.report import summary_text

    cfg = load_bench_config(args.config, full=args.full)
    cfg = dataclasses.replace(cfg, generation=with_radar(cfg.generation, args.radar))
    try:
        summary = run_bench(args.out, cfg, data=args.data, reuse=args.reuse, progress=_progress("bench"))
    except KeyboardInterrupt:
        raise Interrupted(f"finished runs are kept in {Path(args.out) / 'runs'}; the same command with --reuse continues") from None
    print((Path(args.out) / "tables.md").read_text())
    print(summary_text(summary, args.out))
    return 0


def _sweep_arguments(p: argparse.ArgumentParser) -> None:
    from ..sweep import SweepConfig

    p.add_argument("param", help="ego_speed (km/h), road_width (m), frontal_angle (deg), frontal_distance (m), wall_material, "
                                 "pedestrian_speed (m/s), pedestrians (count) or clutter (x the default)")
    p.add_argument("--values", nargs="+", required=True, help="the values to generate and score")
    p.add_argument("--run", type=directory, required=True, help="a trained run (nlos train, or OUT/runs/proposed of nlos bench)")
    p.add_argument("--family", nargs="+", default=["t_junction"], metavar="NAME",
                   help="junction families (built-in names or .toml; several: each scenario draws from all; default t_junction)")
    config_flag(p, SweepConfig, "scenarios")
    config_flag(p, SweepConfig, "min_nlos_frames", metavar="N")
    config_flag(p, SweepConfig, "max_scenarios", metavar="N")
    config_flag(p, SweepConfig, "grow_on")
    config_flag(p, SweepConfig, "seed")
    config_flag(p, SweepConfig, "workers")
    p.add_argument("--config", type=existing_file, help="sweep configuration (TOML: SweepConfig fields: [generation], [bench], ego, ...)")
    conflict_flags(p, "sweep conflict scenarios of this kind (see nlos generate)", speed=False)
    radar_argument(p)
    p.add_argument("--out", type=new_or_directory, default=Path("sweeps"), help="output directory (default: sweeps/)")
    threads_argument(p)


def sweep(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from sim.conflict import ConflictConfig
    from sim.generate import with_conflict, with_radar
    from sim.schema import load_over

    from ..sweep import PARAMETERS, SweepConfig, run_sweep

    if args.param not in PARAMETERS:
        raise ConfigError(f"unknown sweep parameter {args.param!r}; expected one of {', '.join(PARAMETERS)}")
    cfg = dataclasses.replace(load_over(SweepConfig, SweepConfig(), args.config), **config_values(args, SweepConfig))
    kind = config_values(args, ConflictConfig).get("kind")
    cfg = dataclasses.replace(cfg, generation=with_conflict(with_radar(cfg.generation, args.radar), kind, None))
    result = run_sweep(args.param, args.values, args.run, args.out, cfg, family=args.family, progress=_progress("sweep"),
                       log=lambda msg: tqdm.write(msg))
    print((Path(args.out) / f"sweep_{args.param}.md").read_text())
    print(f"wrote {args.out}/sweep_{args.param}.csv, .json, _run.json and {len(result['figures'])} figures")
    return 0


def _closedloop_arguments(p: argparse.ArgumentParser) -> None:
    from ..closedloop import ClosedLoopConfig

    p.add_argument("--run", type=directory, help="a trained run (nlos train); needed by the los_only and nlos_aware policies")
    p.add_argument("--family", nargs="+", metavar="NAME",
                   help="junction families to draw the scenes from: t_junction, l_junction, cross, y_junction, or a family file (.toml)")
    p.add_argument("--scenes", type=existing_file, nargs="+", metavar="FILE",
                   help="scene files to draw from (default: the built-in B1, unless --family is given)")
    config_flag(p, ClosedLoopConfig, "speeds_kmh", "--speeds", metavar="KMH")
    config_flag(p, ClosedLoopConfig, "scenarios")
    config_flag(p, ClosedLoopConfig, "policies")
    config_flag(p, ClosedLoopConfig, "seed")
    config_flag(p, ClosedLoopConfig, "conflicts", metavar="KIND")
    config_flag(p, ClosedLoopConfig, "conflict_free", metavar="N")
    p.add_argument("--config", type=existing_file, help="closed-loop configuration (TOML: ClosedLoopConfig fields: warning_ttc, "
                                                        "brake_margin, [tracker], [tracer], [env], ...)")
    p.add_argument("--out", type=new_or_directory, default=Path("closedloop"), help="output directory (default: closedloop/)")
    radar_argument(p)
    threads_argument(p)


def closedloop(args: argparse.Namespace) -> int:
    from sim.generate import with_radar
    from sim.schema import load_over

    from ..closedloop import ClosedLoopConfig, run_closed_loop

    cfg = dataclasses.replace(load_over(ClosedLoopConfig, ClosedLoopConfig(), args.config), **config_values(args, ClosedLoopConfig))
    cfg = dataclasses.replace(cfg, env=with_radar(cfg.env, args.radar))
    result = run_closed_loop(args.run, args.out, cfg, scenes=args.scenes, families=tuple(args.family or ()),
                             progress=_progress("", unit="episode"))
    print((Path(args.out) / "closed_loop.md").read_text())
    print(f"wrote {args.out}/closed_loop.csv, .json, _run.json and {len(result['figures'])} figures")
    return 0


#: name: (help, arguments, handler)
COMMANDS = {
    "bench": ("the paper's whole evaluation: data, training, baselines, tracer, tables", _bench_arguments, bench),
    "sweep": ("score a trained run across one parameter: the same seeded scenarios at every value", _sweep_arguments, sweep),
    "closedloop": ("collision warning and AEB in the gymnasium environment: LOS-only, NLOS-aware and oracle braking over "
                   "the same seeded scenarios (conflict kinds and conflict-free drives), against ego speed",
                   _closedloop_arguments, closedloop),
}
