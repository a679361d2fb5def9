"""The geometry-aware scenario sampler: how often an attempt is rejected, and why, per family.

Run: ``python benchmarks/sampler.py [--scenarios 200]`` (writes ``benchmarks/results/sampler.json``).
For the testbeds (B1 and B2 together) and each junction family, ``--scenarios`` scenarios
(alternately ego-static and ego-dynamic; a family draws a new member for each) are sampled; the
rejection rate is the share of attempts that broke a constraint, with the reasons counted.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import Counter

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import write_result  # noqa: E402

from sim.families import BUILTIN_FAMILIES, builtin_family, sample_member  # noqa: E402
from sim.sampler import SamplerConfig, sample_scenario  # noqa: E402
from sim.scenario import ScenarioError  # noqa: E402
from sim.meshing import load_scenes  # noqa: E402
from sim.schema import to_dict  # noqa: E402


def measure(scenes_for, n: int, cfg: SamplerConfig) -> dict:
    """Sample ``n`` scenarios from ``scenes_for(i)``; attempts, rejections by reason, speed."""
    reasons: Counter = Counter()
    failed = 0
    t0 = time.perf_counter()
    for i in range(n):
        ego = ("static", "dynamic")[i % 2]
        try:
            sample_scenario(scenes_for(i), ego, cfg, np.random.default_rng([7, i]),
                            rejected=lambda why: reasons.update([why.split(" at t = ")[0]]))
        except ScenarioError:
            failed += 1
    seconds = time.perf_counter() - t0
    rejected = sum(reasons.values())
    attempts = n - failed + rejected
    return {"scenarios": n, "attempts": attempts, "rejected": rejected, "rejection_rate": rejected / attempts,
            "gave_up": failed, "scenarios_per_s": n / seconds, "reasons": dict(reasons.most_common())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenarios", type=int, default=200)
    args = parser.parse_args()
    cfg = SamplerConfig()
    testbeds = load_scenes()
    figures = {"testbeds": measure(lambda i: testbeds, args.scenarios, cfg)}
    for family in BUILTIN_FAMILIES:
        f = builtin_family(family)
        figures[family] = measure(lambda i, f=f, family=family: {family: sample_member(f, np.random.default_rng([9, i]))[0]},
                                  args.scenarios, cfg)
    for name, r in figures.items():
        print(f"{name:<12} rejection {100 * r['rejection_rate']:5.1f} % of {r['attempts']} attempts, gave up {r['gave_up']}, "
              f"{r['scenarios_per_s']:.1f} scenarios/s; {r['reasons']}")
    out = write_result("sampler", {"by_source": figures}, {"scenarios": args.scenarios, "sampler": to_dict(cfg)})
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
