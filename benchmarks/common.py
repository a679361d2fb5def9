"""Shared helpers of the benchmark scripts: where results go and what every result records."""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from sim.provenance import git_commit, versions

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
#: The commit of the code a benchmark runs, read when it starts: the figures and plots it writes
#: on the way must not mark their own run "+dirty".
COMMIT = git_commit(ROOT)


def best_of(fn, repeats: int) -> float:
    """Shortest wall time (s) of ``repeats`` calls: the least disturbed by other load."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def write_result(name: str, figures: dict, config: dict) -> Path:
    """Write ``benchmarks/results/<name>.json`` with the figures, configuration, command and commit."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / f"{name}.json"
    record = {
        **figures,
        "config": config,
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "git_commit": COMMIT,
        "versions": versions(),
        "machine": {"processor": platform.processor() or platform.machine()},
    }
    out.write_text(json.dumps(record, indent=2) + "\n")
    return out
