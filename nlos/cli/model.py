"""The model commands: ``nlos train`` (or resume, or fine-tune from ``--init``), ``nlos
evaluate`` (a run's point and surface scores) and ``nlos ablate`` (the ablation variants)."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from sim.dataset import DatasetError
from sim.schema import ConfigError

from ..checkpoint import RunDir
from ..finetune import InitConfig
from .args import (Interrupted, config_flag, config_values, data_arguments, directory, existing_file, new_or_directory,
                   run_or_checkpoint, threads_argument)
from .data import open_data

__all__ = ["COMMANDS"]


def _train_arguments(p: argparse.ArgumentParser) -> None:
    data_arguments(p)
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--out", type=new_or_directory, help="run directory")
    where.add_argument("--resume", type=directory, metavar="RUN",
                       help="continue an interrupted run after its last finished epoch, with its configuration and data")
    p.add_argument("--config", type=existing_file, help="training configuration (TOML), over the defaults or --quick")
    p.add_argument("--quick", action="store_true", help="the small configuration that trains in minutes")
    p.add_argument("--force", action="store_true", help="replace a run that OUT already holds")
    config_flag(p, InitConfig, "source", "--init", type=run_or_checkpoint, metavar="RUN_OR_CHECKPOINT",
                help="start from a run's weights (its best.pt, or a .pt file of nlos train): layers that fit by name "
                     "and shape are loaded, the rest start fresh (listed in the log)")
    config_flag(p, InitConfig, "freeze", metavar="PART", help="with --init: keep these loaded parts as they are")
    config_flag(p, InitConfig, "lr_scale", "--init-lr-scale", metavar="S",
                help="with --init: the loaded layers learn at S times the learning rate")
    threads_argument(p)


def _progress(prefix: str = ""):
    from tqdm import tqdm

    return lambda it, total, desc: tqdm(it, total=total, desc=f"{prefix}{desc}", leave=False)


def train(args: argparse.Namespace) -> int:
    from ..checkpoint import claim_run
    from ..train import load_train_config, summary_text, train as run_training

    run = args.out or args.resume
    start = config_values(args, InitConfig)
    if args.resume:
        flags = {"source": "--init", "freeze": "--freeze", "lr_scale": "--init-lr-scale"}
        clash = [flags[k] for k in start] + (["--force"] if args.force else [])
        if clash:
            raise ConfigError(f"--resume continues {run} as it was started: {', '.join(clash)} cannot change it")
        cfg = load_train_config(args.config, quick=args.quick) if args.config or args.quick else None
    else:
        cfg = load_train_config(args.config, quick=args.quick)
        if start:
            # a new source is a new start: the configuration's expected hash was the old source's
            sha = {"sha256": ""} if "source" in start else {}
            cfg = dataclasses.replace(cfg, init=dataclasses.replace(cfg.init, **start, **sha))
        claim_run(run, args.force)
    try:
        summary = run_training(open_data(args), run, cfg, progress=_progress(), force=args.force, resume=bool(args.resume))
    except KeyboardInterrupt:
        if not RunDir(run).last.exists():
            raise Interrupted(f"no epoch of {run} finished: nothing to resume") from None
        reader = f" --source-config {args.source_config}" if args.source_config else ""
        raise Interrupted(f"{RunDir(run).last} holds the last finished epoch; continue with: nlos train --data {args.data}"
                          f"{reader} --resume {run}") from None
    print(summary_text(run, summary, json.loads(RunDir(run).config.read_text())["epochs"]))
    return 0


def _evaluate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", type=directory, required=True, help="run directory written by nlos train (its best.pt and configuration)")
    data_arguments(p)
    p.add_argument("--all", action="store_true", help="every scenario, not only the held-out ones")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    threads_argument(p)


def evaluate(args: argparse.Namespace) -> int:
    from ..data import FrameDataset
    from ..metrics import report_text
    from ..tables import jsonable
    from ..train import HELD_OUT, evaluate_model, load_run

    model, cfg, _ = load_run(args.run)
    sequences = open_data(args)
    if not args.all:
        sequences = [s for s in sequences if s.split in HELD_OUT]
        if not sequences:
            raise DatasetError(f"{args.data}: no held-out sequences (splits {', '.join(HELD_OUT)}); --all scores every "
                               "sequence, the training ones included")
    report = evaluate_model(model, FrameDataset(sequences, cfg.data, use_camera=cfg.uses_camera), cfg.batch_size)
    if args.json:
        print(json.dumps(jsonable(report)))
    else:
        print(f"{args.run} on {args.data} ({'all' if args.all else 'held-out'} scenarios):")
        print(report_text(report))
    return 0


def _ablate_arguments(p: argparse.ArgumentParser) -> None:
    data_arguments(p)
    p.add_argument("--out", type=new_or_directory, required=True, help="directory of the runs, one per variant, and ablations.json")
    p.add_argument("--which", nargs="+", default=["table4", "table6"], choices=["table4", "table6"],
                   help="table4: w/o camera, w/o aux loss; table6: the Q/K/V modality assignments (default both)")
    p.add_argument("--config", type=existing_file, help="training configuration (TOML) of the variants' base, over the defaults or --quick")
    p.add_argument("--quick", action="store_true", help="the small configuration that trains in minutes")
    p.add_argument("--force", action="store_true", help="replace the variants' runs that OUT already holds")
    threads_argument(p)


def ablate(args: argparse.Namespace) -> int:
    from ..checkpoint import claim_run
    from ..ablations import ablation_configs, ablation_text
    from ..tables import jsonable
    from ..train import load_train_config, train as run_training

    variants = ablation_configs(load_train_config(args.config, quick=args.quick), args.which)
    for name in variants:
        claim_run(Path(args.out) / name, args.force)
    sequences = open_data(args)
    rows = {}
    for name, cfg in variants.items():
        print(f"== {name}")
        rows[name] = run_training(sequences, Path(args.out) / name, cfg, force=args.force, progress=_progress(f"{name} "))["held_out"]
    out = Path(args.out) / "ablations.json"
    out.write_text(json.dumps(jsonable(rows), indent=1) + "\n")
    print(ablation_text(rows))
    print(f"wrote {out}")
    return 0


#: name: (help, arguments, handler)
COMMANDS = {
    "train": ("train the fusion model", _train_arguments, train),
    "evaluate": ("score a trained run: points and surface, ego-static and ego-dynamic", _evaluate_arguments, evaluate),
    "ablate": ("train the ablation variants (supp. Tables 4 and 6)", _ablate_arguments, ablate),
}
