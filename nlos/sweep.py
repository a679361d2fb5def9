"""Parameter sweeps: the same seeded scenarios generated again at each value of one parameter and
scored with a trained run (the physics-guided tracer and the geometric baselines).

For every value, ``OUT/data/<param>=<value>`` holds the scenarios (scenario ``i`` draws the same
random numbers at every value, so only the swept parameter differs), and the run scores them:
LOS/NLOS error, NLOS recall, false positives per frame, early detection and point macro-F1, each
with a 95 % bootstrap interval over scenarios. ``OUT/sweep_<param>.md``, ``.csv`` and ``.json`` hold
one row per value, ``OUT/sweep_<param>_run.json`` adds the configuration, commit and versions, and
``OUT/sweep_<param>_<metric>.png`` draws each metric against the parameter.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from sim.families import FamilySpec, builtin_family, load_family
from sim.generate import GenerationConfig, generate
from sim.labels import N_CLASSES
from sim.provenance import git_commit, versions
from sim.scenario import PlannedScenario
from sim.scene import BUILTIN_MATERIALS
from sim.stats import window_report
from sim.schema import ConfigError, Schema, spec, to_dict

from .bench.config import BenchConfig
from .bench.localize import localize
from .tables import Interval, jsonable, write_table
from .datasets import open_dataset
from .metrics import macro_f1_interval, point_metrics
from .train import load_run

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
class SweepConfig(Schema):
    """``scenarios`` per value (alternately ego-static and ego-dynamic, or all of ``ego``);
    ``bench``: how frames are localized and scored (gate, ``min_points``, tracer and baselines)."""

    scenarios: int = spec(8, min=1, max=100_000)
    seed: int = spec(0, min=0)
    workers: int = spec(1, min=1, max=256)
    ego: str = spec("both", choices=("both", "static", "dynamic"))
    generation: GenerationConfig = spec(factory=GenerationConfig)
    bench: BenchConfig = spec(factory=lambda: BenchConfig(figure_frames=0))


def _plan(cfg: SweepConfig, param: str) -> list[PlannedScenario]:
    """Held-out scenarios of the sweep (a speed sweep drives every ego; 0 km/h parks it)."""
    egos = ("dynamic",) if param == "ego_speed" or cfg.ego == "dynamic" else ("static",) if cfg.ego == "static" else \
        ("static", "dynamic")
    return [PlannedScenario(i, egos[i % len(egos)], "eval") for i in range(cfg.scenarios)]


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
    row: dict = {"value": value, "window.nlos_pedestrian_frames": window["nlos_pedestrian_frames"],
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
              family: str = "t_junction", progress: Callable | None = None, log: Callable[[str], None] = print) -> dict:
    """Generate and score every value (see the module docstring); returns the JSON written."""
    if param not in PARAMETERS:
        raise ConfigError(f"unknown sweep parameter {param!r}; expected one of {', '.join(PARAMETERS)}")
    if param in ("pedestrians",):
        values = [int(v) for v in values]
    elif param != "wall_material":
        values = [float(v) for v in values]
    out = Path(out)
    wrap = progress or (lambda it, total, desc: it)
    git_commit()  # the code this sweep starts on is what its record names
    base = load_family(family) if str(family).endswith(".toml") else builtin_family(family)
    model, tcfg, _ = load_run(run)
    variants = [variant(param, v, base, cfg.generation) for v in values]  # every value checked before any work
    out.mkdir(parents=True, exist_ok=True)
    plan = _plan(cfg, param)
    rows = []
    for value, (fam, generation) in wrap(list(zip(values, variants)), total=len(values), desc=f"sweep {param}"):
        data = out / "data" / f"{param}={value}"
        generate(data, {fam.family: fam}, plan, generation, cfg.seed, workers=cfg.workers, header={"created_by": "nlos sweep"},
                 progress=lambda it, total: wrap(it, total=total, desc=f"{param}={value} generate"))
        sequences = open_dataset(data)
        loc = localize(model, tcfg, sequences, cfg.bench, lambda it, total, desc: wrap(it, total=total, desc=f"{param}={value} {desc}"),
                       cluster="scenario")
        rows.append(_row(value, loc, loc.early, sequences))
        r = loc.scores["proposed"]
        log(f"{param} = {value}: {rows[-1]['window.nlos_pedestrian_frames']} NLOS pedestrian-frames, physical lead "
            f"{rows[-1]['window.lead_median_s']:.2f} s (median), NLOS recall {r['static']['nlos_recall']:.2f} static / {r['dynamic']['nlos_recall']:.2f} dynamic, "
            f"NLOS error {r['static']['nlos_error_m']:.2f} / {r['dynamic']['nlos_error_m']:.2f} m, "
            f"macro-F1 {rows[-1]['proposed.all.macro_f1'].value:.3f}")
    columns = list(rows[0])
    write_table(out, f"sweep_{param}", f"Sweep of {param} ({PARAMETERS[param] or 'value'}) on {base.family}, "
                f"{cfg.scenarios} scenarios per value, seed {cfg.seed}", columns, [[r[c] for c in columns] for r in rows],
                "95 % bootstrap intervals over scenarios in brackets.")
    figures = _plot(out, param, rows)
    result = jsonable({"parameter": param, "unit": PARAMETERS[param], "values": values, "family": base.family, "run": str(run),
                       "config": to_dict(cfg), "git_commit": git_commit(), "versions": versions(), "figures": figures,
                       "rows": [{k: ([v.value, v.low, v.high] if isinstance(v, Interval) else v) for k, v in r.items()} for r in rows]})
    (out / f"sweep_{param}_run.json").write_text(json.dumps(result, indent=1) + "\n")
    return result
