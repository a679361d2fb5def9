"""Parameter sweeps: the same seeded scenarios generated again at each value of one parameter and
scored with a trained run (the physics-guided tracer and the geometric baselines).

For every value, ``OUT/data/<param>=<value>`` holds the scenarios (scenario ``i`` draws the same
random numbers at every value, so only the swept parameter differs; with ``min_nlos_frames`` a
value grows past the others until its scenarios hold that many NLOS pedestrian-frames), and the
run scores them, next to the physical NLOS window of the value's scenarios:
LOS/NLOS error, NLOS recall, false positives per frame, early detection and point macro-F1, each
with a 95 % bootstrap interval over scenarios. ``OUT/sweep_<param>.md``, ``.csv`` and ``.json`` hold
one row per value, ``OUT/sweep_<param>_run.json`` adds the configuration, commit and versions, and
``OUT/sweep_<param>_<metric>.png`` draws each metric against the parameter.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from sim.families import FamilySpec, builtin_family, load_family
from sim.dataset import MANIFEST, read_manifest
from sim.generate import GenerationConfig, generate
from sim.labels import N_CLASSES
from sim.provenance import git_commit, versions
from sim.plan import EgoCycle
from sim.progress import Progress, prefixed, silent
from sim.scene import BUILTIN_MATERIALS
from sim.stats import window_report
from sim.schema import ConfigError, FieldError, spec, to_dict

from .bench.config import BenchConfig, Growth
from .bench.localize import localize, scored_nlos_frames
from .tables import Interval, jsonable, write_table
from .datasets.base import Recording
from .datasets.synthetic import read_synthetic
from .metrics import macro_f1_interval, point_metrics
from .train import load_fusion_run

__all__ = ["PARAMETERS", "SweepConfig", "run_sweep", "variant"]

#: Sweepable parameters and their units.
PARAMETERS = {
    "ego_speed": "km/h",
    "road_width": "m",
    "frontal_angle": "deg",
    "frontal_distance": "m",
    "wall_material": "",
    "pedestrian_speed": "m/s",
    "pedestrians": "",
    "clutter": "x default",
}
#: Metrics of every row, the method's and the baselines'.
METRICS = ("los_error_m", "nlos_error_m", "nlos_recall", "false_positives_per_frame")


@dataclass(frozen=True)
class SweepConfig(Growth):
    """:class:`~nlos.bench.config.Growth`: the scenarios per value (alternately ego-static and
    ego-dynamic, or all of ``ego``); ``bench``: how frames are localized and scored (gate,
    ``min_points``, tracer and baselines)."""

    seed: int = spec(0, min=0, doc="seed of the scenarios, the same at every value")
    workers: int = spec(1, min=1, max=256, doc="worker processes for the generation")
    ego: str = spec("both", choices=("both", "static", "dynamic"))
    generation: GenerationConfig = spec(factory=GenerationConfig)
    bench: BenchConfig = spec(factory=lambda: BenchConfig(figure_frames=0))


#: How much a value's scenarios may grow in one step towards ``min_nlos_frames`` (the first
#: estimate of frames per scenario comes from few scenarios).
GROWTH = 4.0


def _plan(cfg: SweepConfig, param: str, total: int) -> EgoCycle:
    """Held-out scenarios of the sweep (a speed sweep drives every ego; 0 km/h parks it)."""
    egos = ("dynamic",) if param == "ego_speed" or cfg.ego == "dynamic" else ("static",) if cfg.ego == "static" else \
        ("static", "dynamic")
    return EgoCycle(total, egos, "eval")


def _grown(total: int, frames: int, cfg: SweepConfig) -> int:
    """The scenarios a value needs next to reach ``cfg.min_nlos_frames`` from ``frames`` in
    ``total`` (at most :data:`GROWTH` times as many, at most ``cfg.max_scenarios``)."""
    # in integers, with a tenth to spare: the ceiling of 1.1 * target / (frames / total)
    need = -(-11 * cfg.min_nlos_frames * total // (10 * frames)) if frames else math.inf
    return int(min(cfg.max_scenarios, max(total + 1, min(need, math.ceil(GROWTH * total)))))


def _parsed(param: str, values: Sequence) -> list:
    """The sweep's values as the parameter takes them: counts, numbers or material names."""
    kind = int if param == "pedestrians" else str if param == "wall_material" else float
    out = []
    for v in values:
        try:
            out.append(kind(v))
        except (TypeError, ValueError):
            what = "an integer" if kind is int else "a number"
            raise ConfigError(f"--values: expected {what} for the {param} sweep, got {v!r}") from None
    if kind is float and not all(math.isfinite(v) for v in out):
        raise ConfigError(f"--values: expected finite numbers for the {param} sweep, got {list(values)}")
    return out


def variant(param: str, value, family: FamilySpec, generation: GenerationConfig) -> tuple[FamilySpec, GenerationConfig]:
    """The family and generation configuration with ``param`` set to ``value``."""
    sampler = generation.sampler
    if sampler.conflict is not None and param in ("pedestrians", "pedestrian_speed"):
        raise ConfigError(f"the {param} sweep does not apply to conflict scenarios (one conflict pedestrian, its speed the "
                          "protocol's); sweep it on the paper's scenarios")
    if param == "ego_speed" and sampler.conflict is not None:
        sampler = dataclasses.replace(sampler, conflict=dataclasses.replace(sampler.conflict, ego_speed_kmh=float(value)))
    elif param == "ego_speed":
        v = float(value)
        sampler = dataclasses.replace(sampler, ego_speed_mean_kmh=v, ego_speed_sd_kmh=0.0, ego_speed_min_kmh=v,
                                      ego_speed_max_kmh=max(v, 0.1))
    elif param == "road_width":
        family = dataclasses.replace(family, approach_width=(float(value),) * 2, branch_width=(float(value),) * 2)
    elif param in ("frontal_angle", "frontal_distance"):
        if family.family != "t_junction":
            raise ConfigError(f"the {param} sweep needs the t_junction family (a far wall), not {family.family!r}")
        key = "frontal_angle_deg" if param == "frontal_angle" else "frontal_distance"
        family = dataclasses.replace(family, **{key: (float(value),) * 2})
    elif param == "wall_material":
        if value not in BUILTIN_MATERIALS:
            raise ConfigError(f"--values: unknown material {value!r}; known: {', '.join(sorted(BUILTIN_MATERIALS))}")
        family = dataclasses.replace(family, wall_materials=(str(value),))
    elif param == "pedestrian_speed":
        sampler = dataclasses.replace(sampler, pedestrian_speed=(float(value),) * 2)
    elif param == "pedestrians":
        sampler = dataclasses.replace(sampler, pedestrians=int(value))
    elif param == "clutter":
        base = generation.simulation.radar.clutter
        clutter = dataclasses.replace(base, false_alarms=base.false_alarms * float(value),
                                      ground_density=base.ground_density * float(value))
        radar = dataclasses.replace(generation.simulation.radar, clutter=clutter)
        generation = dataclasses.replace(generation, simulation=dataclasses.replace(generation.simulation, radar=radar))
    else:
        raise ConfigError(f"unknown sweep parameter {param!r}; expected one of {', '.join(PARAMETERS)}")
    return family, dataclasses.replace(generation, sampler=sampler)


def _row(value, loc, early, sequences) -> dict:
    """One value's figures: the physical NLOS window of its scenarios (:func:`sim.stats.window_report`),
    the method's and the baselines' localization, early detection and point macro-F1, each with
    its interval."""
    window = window_report(seq.extra["window"] for seq in sequences if "window" in seq.extra)
    row: dict = {"value": value, "scenarios": len(sequences), "window.nlos_pedestrian_frames": window["nlos_pedestrian_frames"],
                 "window.hidden_pedestrians": window["count"], "window.never_observed": window["never_observed"],
                 "window.lead_median_s": window["median"], "window.lead_p10_s": window["p10"], "window.lead_p90_s": window["p90"]}
    for method in ("proposed", "scheiner", "park"):
        for ego in ("static", "dynamic"):
            r = loc.scores[method][ego]
            for key in METRICS:
                row[f"{method}.{ego}.{key}"] = Interval.of(r, key)
            row[f"{method}.{ego}.nlos_pedestrian_frames"] = r["nlos_pedestrian_frames"]
    row["proposed.early_detection_s"] = Interval.of(early, "early_detection_s")
    for ego in ("static", "dynamic", "all"):
        cms = np.array([cm for e, cm in loc.confusions.values() if ego in ("all", e)] or [np.zeros((N_CLASSES, N_CLASSES))])
        lo, hi = macro_f1_interval(cms)
        row[f"proposed.{ego}.macro_f1"] = Interval(point_metrics(cms.sum(axis=0))["macro_f1"], lo, hi)
    return row


def _plot(out: Path, param: str, rows: list[dict]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    numeric = all(isinstance(r["value"], (int, float)) for r in rows)
    x = np.array([r["value"] for r in rows], dtype=float) if numeric else np.arange(len(rows))
    names = []
    for metric in (*METRICS, "macro_f1", "early_detection_s"):
        fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
        keys = [k for k in rows[0] if k.endswith(f".{metric}") and (metric != "macro_f1" or ".all." not in k)]
        for key in keys:
            v = np.array([r[key].value for r in rows], dtype=float)
            lo = np.array([r[key].low for r in rows], dtype=float)
            hi = np.array([r[key].high for r in rows], dtype=float)
            err = np.vstack([np.where(np.isfinite(lo), v - lo, 0.0), np.where(np.isfinite(hi), hi - v, 0.0)])
            ax.errorbar(x, v, yerr=np.maximum(err, 0.0), marker="o", capsize=3, label=key.rsplit(".", 1)[0])
        ax.set_xlabel(f"{param} ({PARAMETERS[param]})" if PARAMETERS[param] else param)
        if not numeric:
            ax.set_xticks(x, [str(r["value"]) for r in rows])
        ax.set_ylabel(metric.replace("_", " "))
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        name = f"sweep_{param}_{metric}.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        names.append(name)
    return names


def run_sweep(param: str, values: list, run: str | Path, out: str | Path, cfg: SweepConfig = SweepConfig(),
              family: str | Sequence[str] = "t_junction", progress: Progress = silent,
              log: Callable[[str], None] = print) -> dict:
    """Generate and score every value (see the module docstring) on the junction ``family`` (a
    built-in name or a .toml file; several: each scenario draws from all of them); returns the JSON written."""
    if param not in PARAMETERS:
        raise ConfigError(f"unknown sweep parameter {param!r}; expected one of {', '.join(PARAMETERS)}")
    values = _parsed(param, values)
    out = Path(out)
    git_commit()  # the code this sweep starts on is what its record names
    names = [family] if isinstance(family, (str, Path)) else list(family)
    bases = [load_family(f) if str(f).endswith(".toml") else builtin_family(f) for f in names]
    model, tcfg, _ = load_fusion_run(run, "the sweep")
    variants = []  # every value checked before any work
    for v in values:
        try:
            changed = [variant(param, v, base, cfg.generation) for base in bases]
        except FieldError as exc:  # the value breaks a field rule of the family or the generation
            raise ConfigError(f"--values {v}: out of range for the {param} sweep ({exc})") from None
        variants.append(({fam.family: fam for fam, _ in changed}, changed[0][1]))
    out.mkdir(parents=True, exist_ok=True)
    counted = "NLOS-observed pedestrian-frames" if cfg.grow_on == "observed" else "scored NLOS pedestrian-frames"
    rows = []
    for value, (families, generation) in progress(list(zip(values, variants)), total=len(values), desc=f"sweep {param}"):
        data = out / "data" / f"{param}={value}"
        total = cfg.scenarios
        # a re-run replays the growth on the scenarios already there, so it scores what a fresh run would
        made = int(read_manifest(data, require_complete=False)["total"]) if (data / MANIFEST).exists() else 0
        read: dict[str, Recording] = {}  # each file is read once, however often the value grows
        while True:
            made = max(made, total)
            generate(data, families, _plan(cfg, param, made), generation, cfg.seed, workers=cfg.workers,
                     header={"created_by": "nlos sweep"},
                     progress=prefixed(progress, f"{param}={value} "))
            files = [e["file"] for e in read_manifest(data)["scenarios"] if e["index"] < total]
            read.update((seq.name, seq) for seq in read_synthetic(data, files={f for f in files if f not in read}))
            sequences = [read[f] for f in files]
            frames = (scored_nlos_frames(sequences, cfg.bench.min_points) if cfg.grow_on == "scored" else
                      window_report(seq.extra["window"] for seq in sequences if "window" in seq.extra)["nlos_pedestrian_frames"])
            if frames >= cfg.min_nlos_frames or total >= cfg.max_scenarios:
                break
            total = _grown(total, frames, cfg)
            log(f"{param} = {value}: {frames} {counted} of the {cfg.min_nlos_frames} asked for; "
                f"growing to {total} scenarios")
        loc = localize(model, tcfg, sequences, cfg.bench, prefixed(progress, f"{param}={value} "),
                       cluster="scenario")
        rows.append(_row(value, loc, loc.early, sequences))
        r = loc.scores["proposed"]
        scored = frames if cfg.grow_on == "scored" else scored_nlos_frames(sequences, cfg.bench.min_points)
        log(f"{param} = {value}: {len(sequences)} scenarios, {rows[-1]['window.nlos_pedestrian_frames']} NLOS-observed and "
            f"{scored} scored NLOS pedestrian-frames"
            f"{' (fewer than asked for: max_scenarios reached)' if frames < cfg.min_nlos_frames else ''}, physical lead "
            f"{rows[-1]['window.lead_median_s']:.2f} s (median), NLOS recall {r['static']['nlos_recall']:.2f} static / {r['dynamic']['nlos_recall']:.2f} dynamic, "
            f"NLOS error {r['static']['nlos_error_m']:.2f} / {r['dynamic']['nlos_error_m']:.2f} m, "
            f"macro-F1 {rows[-1]['proposed.all.macro_f1'].value:.3f}")
    columns = list(rows[0])
    where = ", ".join(sorted({b.family for b in bases}))
    count = (f"{cfg.scenarios} scenarios per value" if not cfg.min_nlos_frames else
             f"{cfg.scenarios}-{cfg.max_scenarios} scenarios per value to reach {cfg.min_nlos_frames} {counted}")
    conflict = cfg.generation.sampler.conflict
    kind = f" {conflict.kind} conflicts" + (f" (NLOS lead in [{conflict.nlos_lead_s[0]:g}, {conflict.nlos_lead_s[1]:g}] s)"
                                           if conflict.nlos_lead_s else "") if conflict is not None else ""
    write_table(out, f"sweep_{param}", f"Sweep of {param} ({PARAMETERS[param] or 'value'}) on{kind} {where}, "
                f"{count}, seed {cfg.seed}", columns, [[r[c] for c in columns] for r in rows],
                "95 % bootstrap intervals over scenarios in brackets.")
    figures = _plot(out, param, rows)
    result = jsonable({"parameter": param, "unit": PARAMETERS[param], "values": values, "family": where, "run": str(run),
                       "config": to_dict(cfg), "git_commit": git_commit(), "versions": versions(), "figures": figures,
                       "rows": [{k: ([v.value, v.low, v.high] if isinstance(v, Interval) else v) for k, v in r.items()} for r in rows]})
    (out / f"sweep_{param}_run.json").write_text(json.dumps(result, indent=1) + "\n")
    return result
