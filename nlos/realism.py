"""The realism report of a dataset from any reader, beside the paper's figures (``nlos stats``):
:func:`sim.stats.realism_report` over its sequences, by family and layout where the data mixes
them, what the readers left out, and the physical NLOS lead where the files hold its truth."""

from __future__ import annotations

from sim.labels import LABEL_NAMES
from sim.stats import PAPER, realism_report, window_report

from .datasets.base import Recording

__all__ = ["dataset_report", "report_text"]


def dataset_report(sequences: list[Recording]) -> dict:
    """The realism report of the sequences with ``groups`` (by family/layout, where there are
    several), ``ignored_by_reader`` (points or frames by reason: nothing is dropped silently) and
    ``nlos_window`` (by family and ego speed)."""
    report = realism_report(sequences)
    groups: dict[str, list] = {}
    for seq in sequences:
        groups.setdefault(f"{seq.family or '-'}/{seq.layout or '-'}", []).append(seq)
    report["groups"] = ({name: realism_report(group) for name, group in sorted(groups.items())}
                        if len(groups) > 1 else {})
    ignored: dict[str, int] = {}
    for seq in sequences:
        for reason, n in seq.extra.get("ignored", {}).items():
            ignored[reason] = ignored.get(reason, 0) + int(n)
    report["ignored_by_reader"] = ignored
    windows: dict[str, list] = {}
    for seq in sequences:
        if "window" in seq.extra:
            windows.setdefault(f"{seq.family or '-'} @ {seq.extra['window']['speed_kmh']:g} km/h", []).append(seq.extra["window"])
    report["nlos_window"] = {name: window_report(w) for name, w in sorted(windows.items())}
    return report


def _number(v: float) -> str:
    return f"{v:.1f}" if v == v else "-"


def report_text(report: dict, name: str) -> str:
    """The report as text: the paper's figures beside the dataset's, then the groups and the
    NLOS lead."""
    unlabelled = f" (and {report['unlabelled_points']} unlabelled)" if report["unlabelled_points"] else ""
    lines = [f"{name}: {report['scenarios']} sequences, {report['frames']} frames, {report['points']} labelled points{unlabelled}"]
    ignored = report["ignored_by_reader"]
    if any(ignored.values()):
        lines.append("ignored by the reader: " + ", ".join(f"{reason} {n}" for reason, n in ignored.items() if n))
    lines.append(f"{'figure':<34}{'this dataset':>14}{'paper (real)':>14}")
    lines.append(f"{'points per frame':<34}{report['points_per_frame']:>14.1f}{PAPER['points_per_frame']:>14.1f}")
    for i, label in enumerate(LABEL_NAMES):
        lines.append(f"{'class share: ' + label:<34}{100 * report['class_share'][str(i)]:>13.1f}%"
                     f"{100 * PAPER['class_share'][str(i)]:>13.1f}%")
    for key, label, pct in (("clutter_ratio", "clutter ratio", True), ("surface_coverage", "surface coverage", False),
                            ("surface_concentration", "surface concentration", False)):
        for ego in ("static", "dynamic"):
            ours, theirs = report[key][ego], PAPER[key][ego]
            fmt = (lambda v: f"{100 * v:>13.1f}%") if pct else (lambda v: f"{v:>14.3f}")
            lines.append(f"{label + ' (ego-' + ego + ')':<34}{fmt(ours)}{fmt(theirs)}")
    if report["groups"]:
        lines.append(f"\n{'family/layout':<34}{'sequences':>10}{'frames':>8}{'points/frame':>14}{'clutter static':>16}"
                     f"{'clutter dynamic':>17}")
        for group, g in report["groups"].items():
            cs, cd = (f"{100 * g['clutter_ratio'][e]:.1f}%" if g['clutter_ratio'][e] == g['clutter_ratio'][e] else "-"
                      for e in ("static", "dynamic"))
            lines.append(f"{group:<34}{g['scenarios']:>10}{g['frames']:>8}{g['points_per_frame']:>14.1f}{cs:>16}{cd:>17}")
    if report["nlos_window"]:
        lines.append("\nphysical NLOS lead of the hidden pedestrians (s: from the first NLOS observation to the first line of sight)")
        lines.append(f"{'family @ ego speed':<30}{'scenarios':>10}{'pedestrians':>12}{'NLOS frames':>12}{'median':>8}{'p10':>7}"
                     f"{'p90':>7}{'never observed':>16}")
        for group, w in report["nlos_window"].items():
            never = f"{100 * w['never_observed']:.0f}%" if w["never_observed"] == w["never_observed"] else "-"
            lines.append(f"{group:<30}{w['scenarios']:>10}{w['count']:>12}{w['nlos_pedestrian_frames']:>12}"
                         f"{_number(w['median']):>8}{_number(w['p10']):>7}{_number(w['p90']):>7}{never:>16}")
    return "\n".join(lines)
