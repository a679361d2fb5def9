"""The main job: the paper's whole evaluation on simulated data, from scenes to tables.

Stages: :mod:`.config` (what a run does), :mod:`.runs` (training and reuse of finished runs),
:mod:`.localize` (every localizer on every held-out frame), :mod:`.report` (tables and
``summary.json`` with the commit and package versions), :mod:`.figures` (Fig. 4-style pictures);
:func:`run_bench` runs them in order.
"""

from .config import FULL_BENCH, QUICK_BENCH, BenchConfig, load_bench_config
from .run import run_bench

__all__ = ["BenchConfig", "QUICK_BENCH", "FULL_BENCH", "load_bench_config", "run_bench"]
