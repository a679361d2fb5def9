"""Result tables as Markdown, CSV and JSON: one writer for the benchmark, the sweeps and the
closed loop, and the conversion of figures to plain JSON values."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["Interval", "jsonable", "write_table"]


@dataclass(frozen=True)
class Interval:
    """A figure with its 95 % interval: one Markdown cell, three CSV/JSON columns."""

    value: float
    low: float
    high: float

    @staticmethod
    def of(result: dict, key: str) -> "Interval":
        """``result[key]`` with ``result["ci95"][key]``."""
        lo, hi = result["ci95"][key]
        return Interval(result[key], lo, hi)


def _fmt(v) -> str:
    if isinstance(v, Interval):
        ci = "" if math.isnan(v.low) else f" [{v.low:.3f}, {v.high:.3f}]"
        return _fmt(v.value) + ci
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.3f}"
    return str(v)


def jsonable(x):
    """Plain JSON values: NaN as null, numpy scalars as Python numbers, tuples as lists."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if math.isnan(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def write_table(out: Path, name: str, title: str, columns: list[str], rows: list[list], note: str = "") -> str:
    """Write ``name.md``, ``name.csv`` and ``name.json``; returns the Markdown. A column holding
    :class:`Interval` cells becomes three in CSV and JSON (``X``, ``X ci95 low``, ``X ci95 high``)."""
    md = [f"### {title}", "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    md += ["| " + " | ".join(_fmt(v) for v in r) + " |" for r in rows]
    if note:
        md += ["", note]
    text = "\n".join(md) + "\n"
    (out / f"{name}.md").write_text(text)
    wide = [any(isinstance(r[j], Interval) for r in rows) for j in range(len(columns))]
    flat_columns = [c for j, c in enumerate(columns) for c in ((c, f"{c} ci95 low", f"{c} ci95 high") if wide[j] else (c,))]

    def flat(row):
        for j, v in enumerate(row):
            if wide[j]:
                yield from (v.value, v.low, v.high) if isinstance(v, Interval) else (v, math.nan, math.nan)
            else:
                yield v

    flat_rows = [jsonable(list(flat(r))) for r in rows]
    with open(out / f"{name}.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(flat_columns)
        w.writerows(flat_rows)
    (out / f"{name}.json").write_text(json.dumps({"title": title, "columns": flat_columns, "rows": flat_rows, "note": note},
                                                 indent=1) + "\n")
    return text
