"""The NLOS window from the physics: when a hidden pedestrian is first seen through reflections,
and how long before it steps into the radar's line of sight.

Per frame and pedestrian the simulator knows whether the radar sees part of the body
(:attr:`sim.simulator.PedestrianTruth.los`) and whether a detection after CFAR comes from this
pedestrian by at least one wall bounce (*NLOS-observed*, from the detections' provenance). Per
pedestrian that gives ``t_emerge`` (the first frame in line of sight) and ``t_first_nlos`` (the
first NLOS-observed frame while still hidden); the physical NLOS lead is their difference (or,
for a pedestrian the radar never sees directly before the run ends, the time from its first NLOS
observation to the end). Line of sight counts only inside the radar's azimuth field of view: a
pedestrian beside a turning car is out of sight though nothing stands between them.
Times in seconds from the scenario's start; NaN where the event never happens in the run.
"""

from __future__ import annotations

import numpy as np

__all__ = ["nlos_observed", "observation_times", "leads", "lead_summary"]


def nlos_observed(offsets: np.ndarray, instance: np.ndarray, order: np.ndarray, n_pedestrians: int) -> np.ndarray:
    """(F, P) whether frame ``k`` holds a detection of pedestrian ``i`` with at least one
    reflection: ``instance == i`` and ``order >= 2`` (the body, then a wall) among the points of
    the ragged frames ``offsets`` (F + 1,)."""
    n_frames = len(offsets) - 1
    frame = np.repeat(np.arange(n_frames), np.diff(offsets))
    hit = (np.asarray(instance) >= 0) & (np.asarray(order) >= 2)
    out = np.zeros((n_frames, n_pedestrians), dtype=bool)
    out[frame[hit], np.asarray(instance)[hit]] = True
    return out


def observation_times(time: np.ndarray, los: np.ndarray, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(t_first_nlos, t_emerge)`` (P,) each: the first NLOS-observed frame before the first
    line-of-sight frame, and that first line-of-sight frame (s; NaN: never in the run), from the
    frame times (F,) and the (F, P) flags."""
    time = np.asarray(time, dtype=np.float64)
    los, observed = np.asarray(los, dtype=bool), np.asarray(observed, dtype=bool)
    n_frames = len(time)
    emerge = np.where(los.any(axis=0), np.argmax(los, axis=0), n_frames)
    hidden_seen = observed & (np.arange(n_frames)[:, None] < emerge[None, :])
    first = np.where(hidden_seen.any(axis=0), np.argmax(hidden_seen, axis=0), n_frames)
    padded = np.append(time, np.nan)
    return padded[first], padded[emerge]


def leads(t_first_nlos: np.ndarray, t_emerge: np.ndarray, t_end: np.ndarray | float) -> np.ndarray:
    """(P,) the physical NLOS lead (s): from the first NLOS observation to the emergence, or to
    ``t_end`` (the end of the run: a conflict run ends just before the would-be contact) for a
    pedestrian the radar never sees directly; NaN for one never NLOS-observed while hidden."""
    first, emerge = np.asarray(t_first_nlos, float), np.asarray(t_emerge, float)
    return np.where(np.isfinite(emerge), emerge, t_end) - first


def lead_summary(lead: np.ndarray) -> dict:
    """``count`` pedestrians, ``never_observed`` (the share with no NLOS observation while hidden)
    and the ``median``, ``p10`` and ``p90`` lead (s) of the others (NaN where none)."""
    lead = np.asarray(lead, dtype=np.float64)
    seen = lead[np.isfinite(lead)]
    n = len(lead)
    out = {"count": n, "observed": int(len(seen)), "never_observed": float(1 - len(seen) / n) if n else float("nan")}
    for name, q in (("median", 50), ("p10", 10), ("p90", 90)):
        out[name] = float(np.percentile(seen, q)) if len(seen) else float("nan")
    return out
