"""The paper's tables from the benchmark's figures (Markdown, CSV, JSON) and ``summary.json``.

Every localization and reflector table shows its sample sizes (pedestrian-frames, distinct
pedestrians, scenarios) and 95 % bootstrap intervals (:func:`nlos.metrics.ratio_interval`).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from sim.labels import N_CLASSES
from sim.provenance import git_commit, versions
from sim.scenario import EGO_KINDS
from sim.schema import to_dict
from sim.stats import PAPER

from .config import BenchConfig
from ..metrics import macro_f1_interval, point_metrics
from ..tables import Interval, jsonable, write_table
from .localize import LAYOUTS, Localization

__all__ = ["write_tables", "summary", "summary_text"]

#: The paper's figures (real data) shown under each table.
PAPER_NOTES = {
    "table2": "Paper (real data), accuracy / macro-F1: Kraus 0.686 / 0.661 static, 0.677 / 0.635 dynamic; "
              "Wu 0.930 / 0.890, 0.610 / 0.481; proposed 0.946 / 0.915, 0.899 / 0.814.",
    "table3": "Paper: static B1 0.280 m / 7.2 deg, B2 0.415 / 6.7; dynamic B1 0.285 / 7.2, B2 0.357 / 6.0.",
    "table4": "Paper (RTX 3090): learning 55.22 ms, tracing 16.80 ms, 13.85 FPS, early detection 0.77 s.",
    "table5": "Paper (LOS / NLOS error, m): Scheiner 1.02 / 2.36 static, 1.36 / 4.74 dynamic; Park 0.89 / 1.69, "
              "1.41 / 3.23; proposed 0.44 / 1.01, 0.54 / 1.23.",
    "supp_table7": "Paper: LOS / NLOS 0.375 / 0.840 m static, 0.535 / 1.230 m dynamic.",
}
_INTERVALS = ("95 % bootstrap intervals in brackets: errors and recalls resample pedestrians, false positives "
              "scenarios, reflector errors scenarios; '-' where fewer than two clusters.")
METHOD_NAMES = {"proposed": "Proposed", "pointnet2": "Kraus et al. (PointNet++)", "point_transformer": "Wu et al. (point transformer)",
                "scheiner": "Scheiner et al. (known walls)", "park": "Park et al. (camera layout)"}


def _macro(r: dict, key: str) -> float:
    present = [c for c in range(N_CLASSES) if r["per_class"][str(c)]["support"] > 0]
    return float(np.mean([r["per_class"][str(c)][key] for c in present]))


def _points_table(out: Path, points: dict) -> str:
    rows = []
    for m in ("pointnet2", "point_transformer", "proposed"):
        for e in EGO_KINDS:
            if e in points[m]:
                r = points[m][e]
                third = r["per_class"]["3"]
                rows.append([METHOD_NAMES[m], f"ego-{e}", r["accuracy"], r["macro_f1"], third["precision"], third["recall"], third["f1"]])
    return write_table(out, "table2_points", "Table 2: point-wise reflection path classification",
                       ["method", "scenario", "accuracy", "macro-F1", "3rd-bounce precision", "3rd-bounce recall", "3rd-bounce F1"],
                       rows, PAPER_NOTES["table2"])


def _reflector_table(out: Path, loc: Localization) -> str:
    rows = []
    for e in EGO_KINDS:
        for lay in LAYOUTS:
            r = loc.reflectors[e][lay]
            rows.append([f"ego-{e}", lay, Interval.of(r, "rpe_m"), Interval.of(r, "rae_deg"), r["reflectors"], r["scenarios"]])
    return write_table(out, "table3_reflectors", "Table 3: reflective surface estimation (reflectors chosen by the tracer vs true walls)",
                       ["ego status", "layout", "RPE (m)", "RAE (deg)", "reflectors", "scenarios"], rows,
                       f"{PAPER_NOTES['table3']} {_INTERVALS}")


def _system_table(out: Path, loc: Localization) -> str:
    rt = loc.runtime_ms
    total = rt["learning"] + rt["tracing"]
    rows = [["reflection-aware learning (ms)", rt["learning"]], ["physics-guided ray tracing (ms)", rt["tracing"]],
            ["total (ms)", total], ["FPS", 1e3 / total], ["early detection (s)", Interval.of(loc.early, "early_detection_s")],
            ["pedestrians with early-detection events", loc.early["pedestrians"]]]
    return write_table(out, "table4_system", "Table 4: system performance (CPU, batch of one)", ["metric", "value"], rows,
                       f"{PAPER_NOTES['table4']} Early detection: interval over pedestrians.")


def _sizes(r: dict) -> list:
    return [r["los_pedestrian_frames"], r["nlos_pedestrian_frames"], r["los_pedestrians"], r["nlos_pedestrians"]]


_SIZE_COLUMNS = ["LOS pedestrian-frames", "NLOS pedestrian-frames", "LOS pedestrians", "NLOS pedestrians"]


def _localization_table(out: Path, loc: Localization, cfg: BenchConfig) -> str:
    rows = []
    for m in ("scheiner", "park", "proposed"):
        for e in EGO_KINDS:
            r = loc.scores[m][e]
            rows.append([METHOD_NAMES[m], f"ego-{e}", *(Interval.of(r, k) for k in
                         ("los_error_m", "nlos_error_m", "los_recall", "nlos_recall", "false_positives_per_frame")), *_sizes(r)])
    return write_table(out, "table5_localization", f"Table 5: pedestrian localization (Hungarian matching within {cfg.gate} m)",
                       ["method", "ego status", "LOS error (m)", "NLOS error (m)", "LOS recall", "NLOS recall",
                        "false positives / frame", *_SIZE_COLUMNS], rows,
                       f"{PAPER_NOTES['table5']} A pedestrian is scored in a frame when the radar returned at least "
                       f"{cfg.min_points} points from it. {_INTERVALS}")


def _fixed_geometry_table(out: Path, loc: Localization) -> str:
    rows = []
    for e in EGO_KINDS:
        r = loc.scores["fixed_geometry"][e]
        rows.append([f"ego-{e}", *(Interval.of(r, k) for k in ("los_error_m", "nlos_error_m", "nlos_recall")), *_sizes(r)])
    return write_table(out, "supp_table7_fixed_geometry", "supp. Table 7: fixed-geometry variant (true walls instead of the learned surface map)",
                       ["setting", "LOS error (m)", "NLOS error (m)", "NLOS recall", *_SIZE_COLUMNS], rows,
                       f"{PAPER_NOTES['supp_table7']} {_INTERVALS}")


def _pcd_table(out: Path, quality: dict) -> str:
    rows = [[k.replace("_", " "), quality[k][e], PAPER[k][e], f"ego-{e}"]
            for k in ("clutter_ratio", "surface_coverage", "surface_concentration") for e in EGO_KINDS]
    return write_table(out, "supp_table3_pcd", "supp. Table 3: radar PCD quality", ["metric", "this dataset", "paper (real)", "condition"], rows)


def _ablation_tables(out: Path, ablations: dict) -> list[str]:
    rows = []
    for name in ("proposed", "no_camera", "no_aux_loss"):
        for e in EGO_KINDS:
            r = ablations[name].get(e)
            if r:
                rows.append([name, f"ego-{e}", r["accuracy"], r["macro_f1"], r.get("surface_iou", float("nan"))])
    table4 = write_table(out, "supp_table4_ablation", "supp. Table 4: ablations (simplified training)",
                         ["variant", "scenario", "point accuracy", "macro-F1", "surface IoU"], rows)
    rows = []
    for name, r in ablations.items():
        if name.startswith("qkv_"):
            a = r["all"]
            q, k, v = (("Radar" if ch == "r" else "Camera") for ch in name[4:])
            rows.append([q, k, v, a["accuracy"], _macro(a, "precision"), _macro(a, "recall"), a.get("surface_mae", float("nan")),
                         a.get("surface_dice", float("nan"))])
    table6 = write_table(out, "supp_table6_qkv", "supp. Table 6: query / key / value modality assignments (simplified training)",
                         ["query", "key", "value", "accuracy", "precision", "recall", "surface MAE", "surface Dice"], rows)
    return [table4, table6]


def _ood_table(out: Path, ood: dict[str, Localization], cfg: BenchConfig) -> str:
    rows = []
    for family, loc in ood.items():
        for e in EGO_KINDS:
            r = loc.scores["proposed"][e]
            cms = np.array([cm for ego, cm in loc.confusions.values() if ego == e] or [np.zeros((N_CLASSES, N_CLASSES))])
            lo, hi = macro_f1_interval(cms)
            rows.append([family, f"ego-{e}", *(Interval.of(r, k) for k in ("los_error_m", "nlos_error_m", "los_recall", "nlos_recall",
                                                                       "false_positives_per_frame")),
                         Interval(point_metrics(cms.sum(axis=0))["macro_f1"], lo, hi), len(cms), *_sizes(r)])
    return write_table(out, "table5_ood", "Out of distribution: the model trained on B1/B2, scored on held-out junctions of "
                       "each family (Table 5 columns)",
                       ["family", "ego status", "LOS error (m)", "NLOS error (m)", "LOS recall", "NLOS recall",
                        "false positives / frame", "point macro-F1", "scenarios", *_SIZE_COLUMNS], rows,
                       f"{cfg.ood_scenarios} scenarios per family, alternately ego-static and ego-dynamic; members drawn from "
                       f"each family's ranges (scenes/<family>.toml). {_INTERVALS}")


def write_tables(out: Path, cfg: BenchConfig, points: dict, loc: Localization, ablations: dict, quality: dict,
                 ood: dict[str, Localization], closed_loop: dict | None = None, stress: dict | None = None) -> str:
    """Every table of the paper's evaluation into ``out``; returns them as one Markdown text.
    ``closed_loop``: given when :func:`nlos.closedloop.run_closed_loop` wrote its table into ``out``;
    ``stress``: when :func:`nlos.sweep.run_sweep` wrote the stress test's into ``out/stress``."""
    md = [_points_table(out, points), _reflector_table(out, loc), _system_table(out, loc),
          _localization_table(out, loc, cfg), _pcd_table(out, quality), *_ablation_tables(out, ablations),
          _fixed_geometry_table(out, loc)]
    if ood:
        md.append(_ood_table(out, ood, cfg))
    if closed_loop is not None:
        md.append((out / "closed_loop.md").read_text())
    if stress is not None:
        md.append((out / "stress" / "sweep_ego_speed.md").read_text())
    text = "\n".join(md)
    (out / "tables.md").write_text(text)
    return text


_LOCALIZATION_KEYS = ("los_error_m", "nlos_error_m", "nlos_recall", "false_positives_per_frame", "los_recall",
                      "los_pedestrian_frames", "nlos_pedestrian_frames", "los_pedestrians", "nlos_pedestrians", "ci95")


def _command() -> str:
    if Path(sys.argv[0]).name in ("nlos", "__main__.py"):
        return " ".join(["nlos", *sys.argv[1:]])
    return " ".join(sys.argv)


def summary(cfg: BenchConfig, data: Path, points: dict, fusion: dict, loc: Localization, ablations: dict, quality: dict,
            figures: list[str], stages: dict, ood: dict[str, Localization], closed_loop: dict | None = None,
            stress: dict | None = None) -> dict:
    """Every figure of the run with the command, configuration, code commit and package versions."""
    rt = loc.runtime_ms
    total = rt["learning"] + rt["tracing"]

    def scores(method):
        return {e: {k: loc.scores[method][e][k] for k in _LOCALIZATION_KEYS} for e in EGO_KINDS}

    return jsonable({
        "command": _command(),
        "git_commit": git_commit(),
        "versions": versions(),
        "config": to_dict(cfg),
        "data": str(data),
        "localization": scores("proposed"),
        "early_detection_s": loc.early["early_detection_s"],
        "early_detection": loc.early,
        "runtime_ms": {**rt, "total": total, "fps": 1e3 / total},
        "points": {e: {"accuracy": points["proposed"][e]["accuracy"], "macro_f1": points["proposed"][e]["macro_f1"],
                       "surface_iou": points["proposed"][e].get("surface_iou")} for e in EGO_KINDS if e in points["proposed"]},
        "reflectors": loc.reflectors,
        "baselines": {
            **{m: scores(m) for m in ("scheiner", "park")},
            **{m: {e: {"accuracy": points[m][e]["accuracy"], "macro_f1": points[m][e]["macro_f1"]} for e in EGO_KINDS if e in points[m]}
               for m in ("pointnet2", "point_transformer")},
        },
        "fixed_geometry": scores("fixed_geometry"),
        "out_of_distribution": {family: {e: {k: o.scores["proposed"][e][k] for k in _LOCALIZATION_KEYS} for e in EGO_KINDS}
                                for family, o in ood.items()},
        "closed_loop": {k: v for k, v in (closed_loop or {}).items() if k != "figures"},
        "ablations": ablations,
        "pcd_quality": quality,
        "model": fusion,
        "stages_s": stages,
        "stress": {k: v for k, v in (stress or {}).items() if k in ("values", "unit", "family", "rows")},
        "figures": figures + list((closed_loop or {}).get("figures", [])) + [f"stress/{f}" for f in (stress or {}).get("figures", [])],
    })


def summary_text(summary: dict, out: Path) -> str:
    """The localization and runtime lines of a bench summary (what ``nlos bench`` prints after
    its tables)."""
    loc, rt = summary["localization"], summary["runtime_ms"]

    def num(v, digits=2):
        return "-" if v is None else f"{v:.{digits}f}"

    lines = [f"ego-{ego}: LOS error {num(r['los_error_m'])} m, NLOS error {num(r['nlos_error_m'])} m, NLOS recall "
             f"{num(r['nlos_recall'])}, false positives {num(r['false_positives_per_frame'])}/frame"
             for ego, r in ((e, loc[e]) for e in ("static", "dynamic"))]
    lines.append(f"runtime: learning {rt['learning']:.1f} ms + tracing {rt['tracing']:.1f} ms = {rt['total']:.1f} ms "
                 f"({rt['fps']:.1f} FPS); early detection {num(summary['early_detection_s'])} s; "
                 f"wrote {out}/summary.json in {summary['stages_s']['total_s'] / 60:.1f} min")
    return "\n".join(lines)
