"""Command-line interface: ``nlos <command>`` (also ``python -m nlos``).

Every argument is checked when parsed (ranges, finiteness, file kinds). Known errors (bad
configuration, data or runs, files that cannot be read or written) print one line and exit with
status 2; Ctrl-C exits with 130 after saying how to resume; a closed pipe (``| head``) exits
quietly. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import sys
from pathlib import Path

import numpy as np

from sim.dataset import DatasetError
from sim.labels import LABEL_NAMES
from sim.schema import ConfigError

from .checkpoint import RunDir, RunError
from .finetune import PARTS

__all__ = ["main", "build_parser", "MAX_REFLECTIONS"]

#: The most specular reflections ``nlos paths`` searches: the reflector sequences grow as n^k.
MAX_REFLECTIONS = 4
#: Picture formats ``nlos view`` writes.
PICTURES = (".png", ".pdf", ".svg")


class _Parser(argparse.ArgumentParser):
    """argparse, with a usage error as one line (and status 2, as argparse's)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _integer(lo: int, hi: int | None = None):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < lo or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got {value}" if hi is not None
                                             else f"expected an integer >= {lo}, got {value}")
        return value
    return parse


def _number(lo: float, hi: float, unit: str, lo_open: bool = False):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number ({unit}), got {text!r}") from None
        if not math.isfinite(value) or value > hi or value < lo or (lo_open and value == lo):
            raise argparse.ArgumentTypeError(f"expected a finite number in {'(' if lo_open else '['}{lo}, {hi}] {unit}, got {text}")
        return value
    return parse


def _point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"expected finite X,Y in metres, got {text!r}")
    return x, y


def _picture(text: str) -> Path:
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a directory; expected a picture file ({', '.join(PICTURES)})")
    if path.suffix.lower() not in PICTURES:
        raise argparse.ArgumentTypeError(f"expected a picture file ending in {', '.join(PICTURES)}, got {text!r}")
    return path


def _file(text: str) -> Path:
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text}: not a file")
    return path


def _directory(text: str) -> Path:
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: no such directory")
    return path


def _run_or_checkpoint(text: str) -> Path:
    path = Path(text)
    if path.is_dir():
        if not RunDir(path).best.is_file():
            raise argparse.ArgumentTypeError(f"{text}: no {RunDir(path).best.name} in it: not a run of nlos train")
        return path
    return _file(text)


#: What ``--ray ADDRESS`` takes: a cluster's ``HOST:PORT`` (the head's GCS, or ``ray://`` for Ray
#: Client), ``auto`` (the cluster this machine belongs to) or ``local`` (a new local instance).
_RAY_ADDRESS = re.compile(r"auto|local|(ray://)?[A-Za-z0-9.\-]+:(?P<port>\d{1,5})")


def _ray_address(text: str) -> str:
    match = _RAY_ADDRESS.fullmatch(text)
    if not match or not 0 < int(match["port"] or 1) < 65536:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, ray://HOST:PORT, auto or local, got {text!r}")
    return text


def _radar(text: str):
    """A radar preset by name or a TOML file with a ``[radar]`` table (sim.radar.load_radar)."""
    from sim.radar import load_radar

    try:
        return load_radar(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _with_radar(config, radar):
    """A configuration with a ``simulation`` table (generation, environment) with the simulated
    radar replaced (None: as it is)."""
    if radar is None:
        return config
    return dataclasses.replace(config, simulation=dataclasses.replace(config.simulation, radar=radar))


def _with_conflict(generation, kind: str | None, speed: float | None):
    """The generation configuration drawing ``kind`` conflict scenarios at ``speed`` km/h (None:
    the configuration's own, else the kind's default: 15 km/h for cpta, 30 for the others)."""
    from sim.conflict import DEFAULT_SPEED_KMH, ConflictConfig

    if kind is None and speed is None:
        return generation
    base = generation.sampler.conflict
    if base is None and kind is None:
        raise ConfigError("--ego-speed sets a conflict kind's speed: give --conflict KIND (or a [sampler.conflict] table)")
    if base is None and speed is None:
        speed = DEFAULT_SPEED_KMH.get(kind)
    changes = {k: v for k, v in (("kind", kind), ("ego_speed_kmh", speed)) if v is not None}
    conflict = dataclasses.replace(base, **changes) if base is not None else ConflictConfig(**changes)
    return dataclasses.replace(generation, sampler=dataclasses.replace(generation.sampler, conflict=conflict))


def _new_or_directory(text: str) -> Path:
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: exists and is not a directory")
    return path


def _cmd_scene(args: argparse.Namespace) -> int:
    from sim.scene import load_scene

    scene = load_scene(args.scene)
    refl = scene.reflectors
    if args.json:
        print(json.dumps({"reflectors": np.round(refl.segments, 6).tolist(), "bounds": np.round(scene.bounds, 6).tolist()}))
        return 0
    x0, y0, x1, y1 = scene.bounds
    print(f"scene {scene.name} ({args.scene}): bounds x [{x0:.2f}, {x1:.2f}] m, y [{y0:.2f}, {y1:.2f}] m")
    print(f"{len(scene.objects)} objects, {len(scene.faces)} triangles, {len(refl)} reflectors")
    for i, seg in enumerate(refl.segments):
        obj = scene.objects[refl.object_id[i]]
        print(f"  [{i:3d}] {obj.name:<16} ({seg[0]:8.3f}, {seg[1]:8.3f}) -> ({seg[2]:8.3f}, {seg[3]:8.3f})  "
              f"normal ({refl.normal[i, 0]:+.3f}, {refl.normal[i, 1]:+.3f})  {scene.materials[refl.material_id[i]]}")
    return 0


def _cmd_paths(args: argparse.Namespace) -> int:
    from sim.raytrace import Tracer
    from sim.scene import load_scene

    scene = load_scene(args.scene)
    tracer = Tracer(scene)
    origin = np.array([*args.origin, args.height])
    target = np.array([[*args.target, args.height]])
    paths = tracer.specular_paths(origin, target, args.max_reflections)
    order = np.lexsort((paths.length, paths.n_reflections))
    out = []
    for i in order:
        k = int(paths.n_reflections[i])
        out.append(
            {
                "reflectors": [int(r) for r in paths.reflector[i, :k]],
                "points": np.round(paths.points[i, :k, :2], 6).tolist(),
                "length": round(float(paths.length[i]), 6),
            }
        )
    if args.json:
        print(json.dumps({"paths": out}))
        return 0
    print(f"{len(out)} specular paths from {args.origin} to {args.target} (height {args.height} m):")
    for p in out:
        via = " -> ".join(f"#{r} {scene.objects[scene.reflectors.object_id[r]].name}" for r in p["reflectors"]) or "direct"
        print(f"  {p['length']:9.4f} m  {via}")
    return 0


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    return path


def _cmd_view(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.plot import draw_bev, draw_semantic

    if Path(args.file).suffix == ".toml":
        from sim.sampler import demo_scenario
        from sim.scene import load_scene
        from sim.simulator import SimulationConfig, Simulator

        scene = load_scene(args.file)
        scenario = demo_scenario(scene.spec, np.random.default_rng(args.seed), ego_speed_kmh=args.ego_speed)
        if args.time > scenario.duration:
            raise ConfigError(f"{args.file}: --time {args.time} s is past the end of the demo scenario ({scenario.duration} s)")
        config = SimulationConfig()
        sim = Simulator(scenario, config, seed=args.seed, source=scene.source)
        frame = sim.frame(args.time, np.random.default_rng([args.seed, int(round(args.time * 1000))]))
        det = frame.detections
        kinds = sim.scene.object_kind_ids()[sim.scene.face_object]
        fig, ax = plt.subplots(figsize=(9, 9))
        draw_bev(ax, reflectors=sim.scene.reflectors.segments, radar_pose=frame.radar_pose, ego_pose=frame.ego_pose,
                 points=det.points[:, :2], labels=det.label, scatterers=det.scatterer_position,
                 peds_xy=frame.pedestrians.position, peds_heading=frame.pedestrians.heading,
                 peds_nlos=frame.pedestrians.nlos, max_range=config.radar.max_range, fov_deg=config.radar.fov_deg,
                 walls=sim.scene.vertices[sim.scene.faces[kinds <= 1]][:, :, :2], curbs=sim.scene.curbs)
        ax.set_title(f"{scene.name}  t = {args.time:.2f} s  seed {args.seed}: {len(det)} points, {len(frame.returns)} returns")
        labels = det.label
    else:
        from sim.dataset import read_scenario

        with read_scenario(args.file) as f:
            k = args.frame
            if not 0 <= k < f.n_frames:
                raise ConfigError(f"{args.file}: --frame {k} is out of range (the file has {f.n_frames} frames)")
            sl = slice(*f["radar_offsets"][k : k + 2])
            labels = f["radar_label"][sl]
            camera = f.meta.get("camera")
            fig, axes = plt.subplots(1, 3 if camera else 1, figsize=(20 if camera else 9, 7),
                                     gridspec_kw={"width_ratios": [1.4, 1.4, 1]} if camera else None)
            axes = np.atleast_1d(axes)
            if camera:
                axes[0].imshow(f["camera_rgb"][k])
                axes[0].set_title(f"camera ({camera['model']}, {camera['width']}x{camera['height']})")
                axes[0].set_axis_off()
                draw_semantic(axes[1], f["camera_semantic"][k], camera["semantic_classes"])
                axes[1].set_title("semantic mask")
            radar = f.meta["radar"]
            draw_bev(axes[-1], reflectors=f["reflectors"], radar_pose=f["radar_pose"][k], ego_pose=f["ego_pose"][k],
                     points=f["radar_points"][sl, :2], labels=labels, scatterers=f["radar_scatterer"][sl],
                     peds_xy=f["ped_position"][k], peds_heading=f["ped_heading"][k], peds_nlos=f["ped_nlos"][k],
                     max_range=radar["max_range"], fov_deg=radar["fov_deg"])
            axes[-1].set_title(f"{Path(args.file).name} frame {k} (t = {f['time'][k]:.1f} s, {f.meta['layout']}, "
                               f"ego-{f.meta['ego']}): {len(labels)} points")
    out = _save(fig, args.out)
    plt.close(fig)
    print(f"wrote {out}: {len(labels)} points, class counts {np.bincount(labels, minlength=6).tolist()}")
    return 0


def _cmd_generate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from sim.generate import RayCluster, generate, load_generation_config
    from sim.plan import split_plan
    from sim.families import scene_sources
    from sim.scene import BUILTIN_SCENES

    scenes = scene_sources(args.scenes, args.family or ())
    config = _with_conflict(_with_radar(load_generation_config(args.config), args.radar), args.conflict, args.ego_speed)
    # the held-out scenarios score every layout given (each once, then in the paper's proportions)
    plan = split_plan(args.scenarios, tuple(sorted(scenes)))
    header = {"created_by": "nlos generate",
              "split": "paper" if args.scenarios is None else f"paper proportions, {args.scenarios} scenarios",
              "scene_files": [str(p) for p in args.scenes] if args.scenes else ([] if args.family else
                                                                                  [f"built-in {n}" for n in BUILTIN_SCENES]),
              "families": list(args.family or [])}
    summary = generate(args.out, scenes, plan, config, args.seed, workers=args.workers, header=header, force=args.force,
                       progress=lambda it, total: tqdm(it, total=total, desc="scenarios", unit="scenario"),
                       ray=None if args.ray is None else RayCluster(None if args.ray == "local" else args.ray))
    print(f"{args.out}: {summary.scenarios} scenarios ({summary.generated} generated, {summary.skipped} already complete), "
          f"{summary.frames} frames, {summary.points} points ({summary.points / max(summary.frames, 1):.0f} per frame), "
          f"{summary.seconds:.1f} s, {summary.frames_per_s:.1f} frames/s")
    return 0


def _open(args: argparse.Namespace, splits: tuple[str, ...] | None = None) -> list:
    """The sequences of ``--data`` with the reader configuration of ``--source-config``."""
    from .datasets import load_source_config, open_dataset

    return open_dataset(args.data, splits, load_source_config(args.data, args.source_config))


def _cmd_stats(args: argparse.Namespace) -> int:
    from sim.stats import PAPER, realism_report, window_report

    sequences = _open(args)
    report = realism_report(seq.recording() for seq in sequences)
    # by family and layout where the data mixes them
    groups: dict[str, list] = {}
    for seq in sequences:
        groups.setdefault(f"{seq.family or '-'}/{seq.layout or '-'}", []).append(seq)
    report["groups"] = ({name: realism_report(s.recording() for s in group) for name, group in sorted(groups.items())}
                        if len(groups) > 1 else {})
    # what the readers left out or marked unknown, by reason (nothing is dropped silently)
    ignored: dict[str, int] = {}
    for seq in sequences:
        for reason, n in seq.extra.get("ignored", {}).items():
            ignored[reason] = ignored.get(reason, 0) + int(n)
    report["ignored_by_reader"] = ignored
    # the physical NLOS lead by family and ego speed, where the files hold the window's truth
    windows: dict[str, list] = {}
    for seq in sequences:
        if "window" in seq.extra:
            windows.setdefault(f"{seq.family or '-'} @ {seq.extra['window']['speed_kmh']:g} km/h", []).append(seq.extra["window"])
    report["nlos_window"] = {name: window_report(w) for name, w in sorted(windows.items())}
    if args.json:
        print(json.dumps(report))
        return 0
    unlabelled = f" (and {report['unlabelled_points']} unlabelled)" if report["unlabelled_points"] else ""
    print(f"{args.data}: {report['scenarios']} sequences, {report['frames']} frames, {report['points']} labelled points{unlabelled}")
    if any(ignored.values()):
        print("ignored by the reader: " + ", ".join(f"{reason} {n}" for reason, n in ignored.items() if n))
    print(f"{'figure':<34}{'this dataset':>14}{'paper (real)':>14}")
    print(f"{'points per frame':<34}{report['points_per_frame']:>14.1f}{PAPER['points_per_frame']:>14.1f}")
    for i, name in enumerate(LABEL_NAMES):
        print(f"{'class share: ' + name:<34}{100 * report['class_share'][str(i)]:>13.1f}%{100 * PAPER['class_share'][str(i)]:>13.1f}%")
    for key, label, pct in (("clutter_ratio", "clutter ratio", True), ("surface_coverage", "surface coverage", False),
                            ("surface_concentration", "surface concentration", False)):
        for ego in ("static", "dynamic"):
            ours, theirs = report[key][ego], PAPER[key][ego]
            fmt = (lambda v: f"{100 * v:>13.1f}%") if pct else (lambda v: f"{v:>14.3f}")
            print(f"{label + ' (ego-' + ego + ')':<34}{fmt(ours)}{fmt(theirs)}")
    if report["groups"]:
        print(f"\n{'family/layout':<34}{'sequences':>10}{'frames':>8}{'points/frame':>14}{'clutter static':>16}{'clutter dynamic':>17}")
        for name, g in report["groups"].items():
            cs, cd = (f"{100 * g['clutter_ratio'][e]:.1f}%" if g['clutter_ratio'][e] == g['clutter_ratio'][e] else "-"
                      for e in ("static", "dynamic"))
            print(f"{name:<34}{g['scenarios']:>10}{g['frames']:>8}{g['points_per_frame']:>14.1f}{cs:>16}{cd:>17}")
    if report["nlos_window"]:
        print("\nphysical NLOS lead of the hidden pedestrians (s: from the first NLOS observation to the first line of sight)")
        print(f"{'family @ ego speed':<30}{'scenarios':>10}{'pedestrians':>12}{'NLOS frames':>12}{'median':>8}{'p10':>7}{'p90':>7}"
              f"{'never observed':>16}")
        def num(v):
            return f"{v:.1f}" if v == v else "-"

        for name, w in report["nlos_window"].items():
            never = f"{100 * w['never_observed']:.0f}%" if w["never_observed"] == w["never_observed"] else "-"
            print(f"{name:<30}{w['scenarios']:>10}{w['count']:>12}{w['nlos_pedestrian_frames']:>12}{num(w['median']):>8}"
                  f"{num(w['p10']):>7}{num(w['p90']):>7}{never:>16}")
    return 0


def _with_init(args: argparse.Namespace, cfg):
    """``cfg`` with the start that ``--init``, ``--freeze`` and ``--init-lr-scale`` give (over its ``[init]``)."""
    given = {k: v for k, v in (("source", args.init and str(args.init)), ("freeze", args.freeze and tuple(args.freeze)),
                               ("lr_scale", args.init_lr_scale)) if v is not None}
    if not given:
        return cfg
    # a new source is a new start: the configuration's expected hash was the old source's
    sha = {"sha256": ""} if "source" in given else {}
    return dataclasses.replace(cfg, init=dataclasses.replace(cfg.init, **given, **sha))


def _cmd_train(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .checkpoint import claim_run
    from .train import load_train_config, train

    run = args.out or args.resume
    if args.resume:
        clash = [flag for flag, on in (("--init", args.init), ("--freeze", args.freeze), ("--init-lr-scale", args.init_lr_scale),
                                       ("--force", args.force)) if on]
        if clash:
            raise ConfigError(f"--resume continues {run} as it was started: {', '.join(clash)} cannot change it")
        cfg = load_train_config(args.config, quick=args.quick) if args.config or args.quick else None
    else:
        cfg = _with_init(args, load_train_config(args.config, quick=args.quick))
        claim_run(run, args.force)
    try:
        summary = train(_open(args), run, cfg, progress=lambda it, total, desc: tqdm(it, total=total, desc=desc, leave=False),
                        force=args.force, resume=bool(args.resume))
    except KeyboardInterrupt:
        if not RunDir(run).last.exists():
            raise _Interrupted(f"no epoch of {run} finished: nothing to resume") from None
        reader = f" --source-config {args.source_config}" if args.source_config else ""
        raise _Interrupted(f"{RunDir(run).last} holds the last finished epoch; continue with: nlos train --data {args.data}"
                           f"{reader} --resume {run}") from None
    held = summary["held_out"]["all"]
    epochs = json.loads(RunDir(run).config.read_text())["epochs"]
    print(f"{run}: best epoch {summary['best_epoch']} of {epochs}, {summary['scored_on']}: accuracy {held['accuracy']:.3f}, "
          f"macro-F1 {held['macro_f1']:.3f}, surface IoU {held.get('surface_iou', float('nan')):.3f}; "
          f"{summary['params']:,} parameters, {summary['macs_per_frame'] / 1e9:.2f} GMACs per frame, "
          f"{summary['train_seconds']:.0f} s")
    return 0


def _print_report(report: dict) -> None:
    for ego in ("static", "dynamic"):
        r = report.get(ego)
        if r is None:
            continue
        print(f"ego-{ego}: {r['points']} points, accuracy {r['accuracy']:.3f}, macro-F1 {r['macro_f1']:.3f}, "
              f"surface IoU {r.get('surface_iou', float('nan')):.3f}, Dice {r.get('surface_dice', float('nan')):.3f}, "
              f"MAE {r.get('surface_mae', float('nan')):.3f}")
        print(f"  {'class':<20}{'precision':>10}{'recall':>10}{'F1':>8}{'support':>9}")
        for c, name in enumerate(LABEL_NAMES):
            pc = r["per_class"][str(c)]
            print(f"  {name:<20}{pc['precision']:>10.3f}{pc['recall']:>10.3f}{pc['f1']:>8.3f}{pc['support']:>9d}")


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from .data import FrameDataset
    from .train import HELD_OUT, evaluate_model, load_run

    model, cfg, _ = load_run(args.run)
    sequences = _open(args)
    if not args.all:
        sequences = [s for s in sequences if s.split in HELD_OUT]
        if not sequences:
            raise DatasetError(f"{args.data}: no held-out sequences (splits {', '.join(HELD_OUT)}); --all scores every "
                               "sequence, the training ones included")
    report = evaluate_model(model, FrameDataset(sequences, cfg.data, use_camera=cfg.uses_camera), cfg.batch_size)
    if args.json:
        print(json.dumps(report))
    else:
        print(f"{args.run} on {args.data} ({'all' if args.all else 'held-out'} scenarios):")
        _print_report(report)
    return 0


def _cmd_ablate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .checkpoint import claim_run
    from .train import ablation_configs, load_train_config, train

    base = load_train_config(args.config, quick=args.quick)
    variants = ablation_configs(base, args.which)
    for name in variants:
        claim_run(Path(args.out) / name, args.force)
    sequences = _open(args)
    rows = {}
    for name, cfg in variants.items():
        print(f"== {name}")
        summary = train(sequences, Path(args.out) / name, cfg, force=args.force,
                        progress=lambda it, total, desc: tqdm(it, total=total, desc=f"{name} {desc}", leave=False))
        rows[name] = summary["held_out"]
    out = Path(args.out) / "ablations.json"
    out.write_text(json.dumps(rows, indent=1) + "\n")
    print(f"{'variant':<14}{'ego':<9}{'acc':>7}{'macro-F1':>10}{'IoU':>7}{'Dice':>7}{'MAE':>7}")
    for name, held in rows.items():
        for ego in ("static", "dynamic"):
            r = held.get(ego)
            if r:
                print(f"{name:<14}{ego:<9}{r['accuracy']:>7.3f}{r['macro_f1']:>10.3f}{r.get('surface_iou', float('nan')):>7.3f}"
                      f"{r.get('surface_dice', float('nan')):>7.3f}{r.get('surface_mae', float('nan')):>7.3f}")
    print(f"wrote {out}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .bench import load_bench_config, run_bench

    cfg = load_bench_config(args.config, full=args.full)
    if args.radar is not None:
        cfg = dataclasses.replace(cfg, generation=_with_radar(cfg.generation, args.radar))
    try:
        summary = run_bench(args.out, cfg, data=args.data, reuse=args.reuse,
                            progress=lambda it, total, desc: tqdm(it, total=total, desc=desc, leave=desc.startswith("bench")))
    except KeyboardInterrupt:
        raise _Interrupted(f"finished runs are kept in {Path(args.out) / 'runs'}; the same command with --reuse continues") from None
    print((Path(args.out) / "tables.md").read_text())
    loc, rt = summary["localization"], summary["runtime_ms"]

    def num(v, digits=2):
        return "-" if v is None else f"{v:.{digits}f}"

    for ego in ("static", "dynamic"):
        r = loc[ego]
        print(f"ego-{ego}: LOS error {num(r['los_error_m'])} m, NLOS error {num(r['nlos_error_m'])} m, NLOS recall "
              f"{num(r['nlos_recall'])}, false positives {num(r['false_positives_per_frame'])}/frame")
    print(f"runtime: learning {rt['learning']:.1f} ms + tracing {rt['tracing']:.1f} ms = {rt['total']:.1f} ms "
          f"({rt['fps']:.1f} FPS); early detection {num(summary['early_detection_s'])} s; "
          f"wrote {args.out}/summary.json in {summary['stages_s']['total_s'] / 60:.1f} min")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from sim.schema import load_over

    from .sweep import PARAMETERS, SweepConfig, run_sweep

    if args.param not in PARAMETERS:
        raise ConfigError(f"unknown sweep parameter {args.param!r}; expected one of {', '.join(PARAMETERS)}")
    cfg = load_over(SweepConfig, SweepConfig(), args.config)
    cfg = dataclasses.replace(cfg, **{k: v for k, v in (("scenarios", args.scenarios), ("seed", args.seed), ("workers", args.workers),
                                                         ("min_nlos_frames", args.min_nlos_frames),
                                                         ("max_scenarios", args.max_scenarios),
                                                         ("grow_on", args.grow_on)) if v is not None})
    cfg = dataclasses.replace(cfg, generation=_with_conflict(_with_radar(cfg.generation, args.radar), args.conflict, None))
    result = run_sweep(args.param, args.values, args.run, args.out, cfg, family=args.family,
                       progress=lambda it, total, desc: tqdm(it, total=total, desc=desc, leave=desc.startswith("sweep")),
                       log=lambda msg: tqdm.write(msg))
    print((Path(args.out) / f"sweep_{args.param}.md").read_text())
    print(f"wrote {args.out}/sweep_{args.param}.csv, .json, _run.json and {len(result['figures'])} figures")
    return 0


def _cmd_closedloop(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from sim.schema import load_over

    from .closedloop import ClosedLoopConfig, run_closed_loop

    cfg = load_over(ClosedLoopConfig, ClosedLoopConfig(), args.config)
    cfg = dataclasses.replace(cfg, **{k: v for k, v in (("speeds_kmh", tuple(args.speeds) if args.speeds else None),
                                                         ("scenarios", args.scenarios), ("seed", args.seed),
                                                         ("policies", tuple(args.policies) if args.policies else None))
                                      if v is not None})
    cfg = dataclasses.replace(cfg, env=_with_radar(cfg.env, args.radar))
    result = run_closed_loop(args.run, args.out, cfg, scenes=args.scenes, families=tuple(args.family or ()),
                             progress=lambda it, total, desc: tqdm(it, total=total, desc=desc, unit="policy x speed"))
    print((Path(args.out) / "closed_loop.md").read_text())
    print(f"wrote {args.out}/closed_loop.csv, .json, _run.json and {len(result['figures'])} figures")
    return 0


def _data_arguments(p: argparse.ArgumentParser, positional: bool = False) -> None:
    """The dataset spec and its reader configuration, read by :func:`_open`."""
    text = "dataset directory or spec (synthetic:, ghost:, radarscenes:, rosbag:)"
    if positional:
        p.add_argument("data", help=text)
    else:
        p.add_argument("--data", required=True, help=text)
    p.add_argument("--source-config", type=_file,
                   help="reader configuration (TOML: GhostConfig, RadarScenesConfig or RosbagConfig fields)")


def _radar_argument(p: argparse.ArgumentParser) -> None:
    from sim.radar import RADAR_PRESETS

    p.add_argument("--radar", type=_radar, metavar="NAME|FILE",
                   help=f"the simulated radar: a preset ({', '.join(RADAR_PRESETS)}; docs/radar.md) or a TOML file with a "
                        "[radar] table (default: the configuration's, the paper's)")


def _threads_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--threads", type=_integer(1, 256), default=1,
                   help="torch threads (default 1: fastest when other work shares the cores; try the number of cores on a "
                        "quiet machine)")


def _seed_argument(p: argparse.ArgumentParser, text: str) -> None:
    p.add_argument("--seed", type=_integer(0, 2**63 - 1), default=0, help=text)


def build_parser() -> argparse.ArgumentParser:
    from sim.conflict import CONFLICT_KINDS

    from . import __version__

    parser = _Parser(prog="nlos", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"nlos-radar {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("scene", help="print a scene's reflector segments and bounds")
    p.add_argument("scene", type=_file, help="scene file (TOML)")
    p.add_argument("--json", action="store_true", help='print {"reflectors": [[x0, y0, x1, y1], ...], "bounds": [...]}')
    p.set_defaults(func=_cmd_scene)

    p = sub.add_parser("paths", help="every one-way specular path between two points")
    p.add_argument("scene", type=_file, help="scene file (TOML)")
    p.add_argument("--from", dest="origin", type=_point, required=True, metavar="X,Y",
                   help="start point in the scene's world frame (m), e.g. --from -8,-1")
    p.add_argument("--to", dest="target", type=_point, required=True, metavar="X,Y", help="end point in the world frame (m)")
    p.add_argument("--max-reflections", type=_integer(0, MAX_REFLECTIONS), default=2, metavar="K",
                   help=f"most specular reflections per path, 0-{MAX_REFLECTIONS} (default 2; 0: the direct path only)")
    p.add_argument("--height", type=_number(0.0, 100.0, "m", lo_open=True), default=0.6,
                   help="height of both points above the ground (m), default the radar's")
    p.add_argument("--json", action="store_true", help='print {"paths": [{"reflectors", "points", "length"}, ...]}')
    p.set_defaults(func=_cmd_paths)

    p = sub.add_parser("view", help="draw one frame: a scene's demo scenario, or a dataset file's frame")
    p.add_argument("file", type=_file, help="scene file (.toml: simulates its demo scenario) or scenario file (.npz)")
    p.add_argument("--frame", type=_integer(0), default=0, help="frame of a scenario file")
    _seed_argument(p, "scene mode: demo scenario seed")
    p.add_argument("--time", type=_number(0.0, 3600.0, "s"), default=3.0, help="scene mode: time in the demo scenario (s)")
    p.add_argument("--ego-speed", type=_number(0.0, 200.0, "km/h"), default=0.0,
                   help="scene mode: ego speed (km/h), 0 for ego-static")
    p.add_argument("--out", type=_picture, default=Path("frame.png"), help="picture to write (.png, .pdf or .svg; default frame.png)")
    p.set_defaults(func=_cmd_view)

    p = sub.add_parser("generate", help="generate a labelled dataset of sampled scenarios")
    p.add_argument("--out", type=_new_or_directory, required=True,
                   help="dataset directory (created; a re-run resumes, a larger --scenarios grows it)")
    p.add_argument("--scenes", nargs="+", type=_file,
                   help="scene files to draw from (default: the built-in B1 and B2, unless --family is given)")
    p.add_argument("--family", nargs="+", metavar="NAME",
                   help="junction families to draw a new member from for every scenario: t_junction, l_junction, "
                        "cross, y_junction, or a family file (.toml)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--split", choices=["paper"], default="paper", help="the paper's split (124 scenarios)")
    group.add_argument("--scenarios", type=_integer(1), help="this many scenarios in the paper's proportions")
    _seed_argument(p, "seed of every random draw (default 0)")
    p.add_argument("--workers", type=_integer(1, 256), default=1,
                   help="worker processes (with --ray and no ADDRESS: the CPUs of the local Ray instance)")
    p.add_argument("--ray", nargs="?", const="local", type=_ray_address, metavar="ADDRESS",
                   help="run the scenarios as Ray tasks: on a local instance with --workers CPUs (no ADDRESS), or on "
                        "the cluster at ADDRESS (HOST:6379; every node must see --out at the same path); needs "
                        "pip install 'nlos-radar[ray]'")
    p.add_argument("--config", type=_file, help="generation configuration (TOML: [simulation], [sampler], [camera], [lidar], ...)")
    p.add_argument("--conflict", choices=CONFLICT_KINDS,
                   help="conflict scenarios of this kind (Euro NCAP AEB VRU: cpnco, cpna, cpfa; the paper's corner case; "
                        "cpta, the turning case) instead of the paper's configurations")
    p.add_argument("--ego-speed", type=_number(0.0, 60.0, "km/h"), metavar="KMH",
                   help="with --conflict: the ego's set speed (0: standing; else 10-60 km/h, cpta 10-20)")
    _radar_argument(p)
    p.add_argument("--force", action="store_true",
                   help="replace the dataset files of an OUT made with another seed, configuration or plan (other files stay)")
    p.set_defaults(func=_cmd_generate)

    p = sub.add_parser("train", help="train the fusion model")
    _data_arguments(p)
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--out", type=_new_or_directory, help="run directory")
    where.add_argument("--resume", type=_directory, metavar="RUN",
                       help="continue an interrupted run after its last finished epoch, with its configuration and data")
    p.add_argument("--config", type=_file, help="training configuration (TOML), over the defaults or --quick")
    p.add_argument("--quick", action="store_true", help="the small configuration that trains in minutes")
    p.add_argument("--force", action="store_true", help="replace a run that OUT already holds")
    p.add_argument("--init", type=_run_or_checkpoint, metavar="RUN_OR_CHECKPOINT",
                   help="start from a run's weights (its best.pt, or a .pt file of nlos train): layers that fit by name "
                        "and shape are loaded, the rest start fresh (listed in the log)")
    p.add_argument("--freeze", nargs="+", choices=list(PARTS), metavar="PART",
                   help=f"with --init: keep these loaded parts as they are ({', '.join(PARTS)})")
    p.add_argument("--init-lr-scale", type=_number(0.0, 100.0, "(times --lr)", lo_open=True), metavar="S",
                   help="with --init: the loaded layers learn at S times the learning rate (default 1)")
    _threads_argument(p)
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("evaluate", help="score a trained run: points and surface, ego-static and ego-dynamic")
    p.add_argument("--run", type=_directory, required=True, help="run directory written by nlos train (its best.pt and configuration)")
    _data_arguments(p)
    p.add_argument("--all", action="store_true", help="every scenario, not only the held-out ones")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    _threads_argument(p)
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("ablate", help="train the ablation variants (supp. Tables 4 and 6)")
    _data_arguments(p)
    p.add_argument("--out", type=_new_or_directory, required=True, help="directory of the runs, one per variant, and ablations.json")
    p.add_argument("--which", nargs="+", default=["table4", "table6"], choices=["table4", "table6"],
                   help="table4: w/o camera, w/o aux loss; table6: the Q/K/V modality assignments (default both)")
    p.add_argument("--config", type=_file, help="training configuration (TOML) of the variants' base, over the defaults or --quick")
    p.add_argument("--quick", action="store_true", help="the small configuration that trains in minutes")
    p.add_argument("--force", action="store_true", help="replace the variants' runs that OUT already holds")
    _threads_argument(p)
    p.set_defaults(func=_cmd_ablate)

    p = sub.add_parser("bench", help="the paper's whole evaluation: data, training, baselines, tracer, tables")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="16 scenarios and the quick model (the default)")
    size.add_argument("--full", action="store_true", help="the paper-sized split and the default model")
    p.add_argument("--config", type=_file, help="benchmark configuration (TOML: BenchConfig fields), over --quick or --full")
    p.add_argument("--out", type=_new_or_directory, default=Path("results"), help="output directory (default: results/)")
    p.add_argument("--data", type=_new_or_directory,
                   help="a dataset directory: used read-only when it is exactly the one this benchmark needs, generated "
                        "when missing (default: OUT/data)")
    p.add_argument("--reuse", action="store_true",
                   help="keep the runs in OUT/runs that finished with the same configuration (resume, re-score)")
    _radar_argument(p)
    _threads_argument(p)
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("sweep", help="score a trained run across one parameter: the same seeded scenarios at every value")
    p.add_argument("param", help="ego_speed (km/h), road_width (m), frontal_angle (deg), frontal_distance (m), wall_material, "
                                 "pedestrian_speed (m/s), pedestrians (count) or clutter (x the default)")
    p.add_argument("--values", nargs="+", required=True, help="the values to generate and score")
    p.add_argument("--run", type=_directory, required=True, help="a trained run (nlos train, or OUT/runs/proposed of nlos bench)")
    p.add_argument("--family", nargs="+", default=["t_junction"], metavar="NAME",
                   help="junction families (built-in names or .toml; several: each scenario draws from all; default t_junction)")
    p.add_argument("--scenarios", type=_integer(1), help="scenarios per value (default 8)")
    p.add_argument("--min-nlos-frames", type=_integer(0), metavar="N",
                   help="grow each value's scenarios until they hold N NLOS pedestrian-frames (up to --max-scenarios)")
    p.add_argument("--max-scenarios", type=_integer(1), metavar="N", help="with --min-nlos-frames: at most N scenarios per value (default 400)")
    p.add_argument("--grow-on", choices=("observed", "scored"),
                   help="what --min-nlos-frames counts: frames a hidden pedestrian is NLOS-observed in (one detection; "
                        "the default) or those the localization scores (min_points points or more)")
    _seed_argument(p, "seed of the scenarios, the same at every value (default 0)")
    p.add_argument("--workers", type=_integer(1, 256), help="worker processes for the generation")
    p.add_argument("--config", type=_file, help="sweep configuration (TOML: SweepConfig fields: [generation], [bench], ego, ...)")
    p.add_argument("--conflict", choices=CONFLICT_KINDS, help="sweep conflict scenarios of this kind (see nlos generate)")
    _radar_argument(p)
    p.add_argument("--out", type=_new_or_directory, default=Path("sweeps"), help="output directory (default: sweeps/)")
    _threads_argument(p)
    p.set_defaults(func=_cmd_sweep, seed=None)

    p = sub.add_parser("closedloop", help="collision warning and AEB in the gymnasium environment: LOS-only, NLOS-aware "
                                          "and oracle braking over the same seeded scenarios, against ego speed")
    p.add_argument("--run", type=_directory, help="a trained run (nlos train); needed by the los_only and nlos_aware policies")
    p.add_argument("--family", nargs="+", metavar="NAME",
                   help="junction families to draw the scenes from: t_junction, l_junction, cross, y_junction, or a family file (.toml)")
    p.add_argument("--scenes", type=_file, nargs="+", metavar="FILE",
                   help="scene files to draw from (default: the built-in B1, unless --family is given)")
    p.add_argument("--speeds", type=_number(1.0, 130.0, "km/h"), nargs="+", metavar="KMH",
                   help="ego speeds in km/h (default 10 20 30 40 50)")
    p.add_argument("--scenarios", type=_integer(1), help="scenarios per speed (default 4)")
    p.add_argument("--policies", nargs="+", choices=("no_aeb", "los_only", "nlos_aware", "oracle"),
                   help="the policies to run (default: all)")
    _seed_argument(p, "seed of the scenarios, the same for every policy (default 0)")
    p.add_argument("--config", type=_file, help="closed-loop configuration (TOML: ClosedLoopConfig fields: warning_ttc, "
                                                 "brake_margin, [tracker], [tracer], [env], ...)")
    p.add_argument("--out", type=_new_or_directory, default=Path("closedloop"), help="output directory (default: closedloop/)")
    _radar_argument(p)
    _threads_argument(p)
    p.set_defaults(func=_cmd_closedloop, seed=None)

    p = sub.add_parser("stats", help="the realism report of a dataset beside the paper's figures")
    _data_arguments(p, positional=True)
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=_cmd_stats)
    return parser


def _glue_coordinates(argv: list[str]) -> list[str]:
    """Let ``--from -8,-1`` through: argparse would take ``-8,-1`` for an option."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in ("--from", "--to") and i + 1 < len(argv):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


class _Interrupted(Exception):
    """Ctrl-C, with what to do next."""


#: Errors of the input, not of the program: one line, status 2.
_KNOWN = (ConfigError, DatasetError, RunError, FileNotFoundError, PermissionError, IsADirectoryError, NotADirectoryError)


def _known() -> tuple[type, ...]:
    from sim.generate import ClusterError
    from sim.scenario import ScenarioError

    return (*_KNOWN, ClusterError, ScenarioError)


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    return " ".join(str(exc).split())


def main(argv: list[str] | None = None) -> int:
    from sim.generate import GenerationInterrupted

    parser = build_parser()
    try:
        args = parser.parse_args(_glue_coordinates(sys.argv[1:] if argv is None else list(argv)))
    except SystemExit as exc:  # a usage error (its line is printed), --help or --version
        return int(exc.code or 0)
    if getattr(args, "threads", None) is not None:
        import torch

        torch.set_num_threads(args.threads)
    try:
        status = args.func(args)
        sys.stdout.flush()
        return status
    except (GenerationInterrupted, _Interrupted) as exc:
        print(f"interrupted: {_one_line(exc)}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (`| head`): nothing more to say, and nothing left to flush at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except Exception as exc:
        if not isinstance(exc, _known()):
            raise
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return 2
