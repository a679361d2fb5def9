"""Scores of point classification and surface maps (paper Table 2, supp. Tables 4 and 6), of
localization (Table 5, early detection) and of tracks (identity metrics, recall lift)."""

from __future__ import annotations

import numpy as np

from sim.labels import LABEL_NAMES

__all__ = ["supported", "confusion", "point_metrics", "surface_metrics", "match", "gated_assignment", "ratio_interval", "macro_f1_interval",
           "LocalizationScore", "reflector_errors", "EarlyDetection", "TrackScore", "recall_lift", "report_text",
           "wilson_interval", "mcnemar_exact"]

#: Bootstrap resamples of the confidence intervals, and their seed (intervals are reproducible).
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0



def supported(instance: np.ndarray, mask: np.ndarray, n: int, min_points: int) -> np.ndarray:
    """(n,) whether each of ``n`` instances (pedestrians) owns at least ``min_points`` of the
    points selected by ``mask``; ``instance`` (m,) each point's owner, -1 for none."""
    return np.bincount(instance[mask & (instance >= 0)], minlength=n)[:n] >= min_points

def confusion(pred: np.ndarray, true: np.ndarray, n_classes: int) -> np.ndarray:
    """(n, n) counts, rows true class, columns predicted; labels < 0 are ignored."""
    keep = true >= 0
    return np.bincount(true[keep] * n_classes + pred[keep], minlength=n_classes**2).reshape(n_classes, n_classes)


def point_metrics(cm: np.ndarray) -> dict:
    """Accuracy, macro-F1 and per-class precision / recall / F1 / support from a confusion matrix.

    Macro-F1 averages over the classes present in the ground truth; a class never predicted has
    precision 0.
    """
    tp = np.diag(cm).astype(float)
    support = cm.sum(axis=1)
    predicted = cm.sum(axis=0)
    precision = np.divide(tp, predicted, out=np.zeros_like(tp), where=predicted > 0)
    recall = np.divide(tp, support, out=np.zeros_like(tp), where=support > 0)
    f1 = np.divide(2 * precision * recall, precision + recall, out=np.zeros_like(tp), where=(precision + recall) > 0)
    present = support > 0
    total = cm.sum()
    return {
        "accuracy": float(tp.sum() / total) if total else float("nan"),
        "macro_f1": float(f1[present].mean()) if present.any() else float("nan"),
        "points": int(total),
        "per_class": {
            str(c): {"precision": float(precision[c]), "recall": float(recall[c]), "f1": float(f1[c]), "support": int(support[c])}
            for c in range(len(cm))
        },
    }


def surface_metrics(prob: np.ndarray, target: np.ndarray, threshold: float = 0.5) -> dict:
    """IoU and Dice of the maps thresholded at ``threshold``, and the mean absolute error.

    Args: ``prob`` and ``target`` (..., H, W) in [0, 1]; the scores pool every cell given.
    """
    p, t = prob >= threshold, target >= threshold
    inter = float(np.sum(p & t))
    union = float(np.sum(p | t))
    denom = float(p.sum() + t.sum())
    return {
        "surface_iou": inter / union if union else float("nan"),
        "surface_dice": 2 * inter / denom if denom else float("nan"),
        "surface_mae": float(np.mean(np.abs(prob - target))) if prob.size else float("nan"),
    }


def match(estimates: np.ndarray, truth: np.ndarray, gate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One-to-one Hungarian matching of estimates (e, 2) to ground truth (g, 2) within ``gate`` (m).

    Returns:
        matched estimate indices, matched ground-truth indices, their distances (m).
    """
    if len(estimates) == 0 or len(truth) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0)
    d = np.linalg.norm(estimates[:, None] - truth[None], axis=2)
    ei, gi = gated_assignment(d, gate)
    return ei, gi, d[ei, gi]


def gated_assignment(cost: np.ndarray, gate: float) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one assignment (Hungarian) of rows to columns of a non-negative ``cost`` (r, c):
    as many pairs with ``cost <= gate`` as possible, then the least summed cost; returns the rows
    and columns (k,) of the chosen pairs (none beyond the gate)."""
    from scipy.optimize import linear_sum_assignment

    if cost.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    # pairs beyond the gate may not be chosen: they cost more than any allowed assignment
    ri, ci = linear_sum_assignment(np.where(cost <= gate, cost, gate * sum(cost.shape) + 1.0))
    ok = cost[ri, ci] <= gate
    return ri[ok], ci[ok]


def ratio_interval(numerator: np.ndarray, denominator: np.ndarray, level: float = 0.95,
                   resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile bootstrap interval of ``sum(numerator) / sum(denominator)`` over clusters.

    Each entry is one cluster (a pedestrian, a scenario) with its summed numerator and
    denominator; clusters are resampled with replacement, so correlated frames of one cluster
    stay together. NaN (no interval) with fewer than two clusters.
    """
    numerator, denominator = np.asarray(numerator, dtype=float), np.asarray(denominator, dtype=float)
    k = len(numerator)
    if k < 2:
        return float("nan"), float("nan")
    pick = np.random.default_rng(seed).integers(0, k, size=(resamples, k))
    num, den = numerator[pick].sum(1), denominator[pick].sum(1)
    ratios = num[den > 0] / den[den > 0]
    if not len(ratios):
        return float("nan"), float("nan")
    lo, hi = np.quantile(ratios, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def wilson_interval(successes: int, trials: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a rate ``successes / trials`` (NaN for no trials): unlike the
    bootstrap it stays informative at 0 or all successes in a few trials."""
    from scipy.stats import binomtest

    if trials == 0:
        return float("nan"), float("nan")
    ci = binomtest(int(successes), int(trials)).proportion_ci(confidence_level=level, method="wilson")
    return float(ci.low), float(ci.high)


def poisson_interval(count: int, exposure: float, level: float = 0.95) -> tuple[float, float]:
    """Exact (Garwood) interval of a rate ``count / exposure`` of Poisson events (per unit of
    exposure: per km driven, say); NaN without exposure. Zero events still bound the rate above."""
    from scipy.stats import chi2

    if exposure <= 0:
        return float("nan"), float("nan")
    a = 1 - level
    lo = 0.0 if count == 0 else chi2.ppf(a / 2, 2 * count) / 2
    return float(lo / exposure), float(chi2.ppf(1 - a / 2, 2 * count + 2) / 2 / exposure)


def mcnemar_exact(only_first: int, only_second: int) -> float:
    """Two-sided exact McNemar p-value of paired binary outcomes from their discordant pairs: the
    pairs where only the first policy had the event and where only the second had it (1 with none)."""
    from scipy.stats import binomtest

    discordant = int(only_first) + int(only_second)
    return 1.0 if discordant == 0 else float(binomtest(int(only_first), discordant, 0.5).pvalue)


def macro_f1_interval(confusions: np.ndarray, level: float = 0.95, resamples: int = BOOTSTRAP_RESAMPLES,
                      seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile bootstrap interval of the macro-F1 of summed confusion matrices (k, C, C), one
    per cluster (a scenario), resampled with replacement; NaN with fewer than two clusters."""
    cms = np.asarray(confusions)
    k = len(cms)
    if k < 2:
        return float("nan"), float("nan")
    pick = np.random.default_rng(seed).integers(0, k, size=(resamples, k))
    scores = np.array([point_metrics(cms[row].sum(axis=0))["macro_f1"] for row in pick])
    scores = scores[np.isfinite(scores)]
    lo, hi = np.quantile(scores, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def _by_key(keys: list, values=None) -> tuple[list, np.ndarray, np.ndarray]:
    """Distinct keys (first-seen order), the sum of ``values`` per key (ones without) and the count."""
    index: dict = {}
    ids = np.array([index.setdefault(k, len(index)) for k in keys], dtype=np.int64)
    weights = np.ones(len(ids)) if values is None else np.asarray(values, dtype=float)
    n = len(index)
    return list(index), np.bincount(ids, weights, minlength=n), np.bincount(ids, minlength=n).astype(float)


class LocalizationScore:
    """Accumulates Eq. 3 errors, recall and false positives over frames.

    Each frame gives the estimates, the ground-truth pedestrians, whether each is NLOS and whether
    it is *evaluable* (the radar observed it in that frame). Estimates matched to a pedestrian the
    radar did not observe count neither way; unmatched estimates are false positives. With
    pedestrian ``ids`` and the frame's ``group`` (its scenario), :meth:`result` also counts the
    distinct pedestrians and gives 95 % bootstrap intervals: errors and recalls over pedestrians,
    false positives per frame over groups.
    """

    def __init__(self, gate: float):
        self.gate = gate
        self.errors = {"los": [], "nlos": []}
        self.truth = {"los": 0, "nlos": 0}
        self.false_positives = 0
        self.frames = 0
        self._scored: dict[str, list] = {"los": [], "nlos": []}
        self._hit: dict[str, list] = {"los": [], "nlos": []}
        self._group_frames: list = []
        self._group_fp: list[int] = []

    def add(self, estimates: np.ndarray, truth: np.ndarray, nlos: np.ndarray, evaluable: np.ndarray,
            ids: list | None = None, group=None) -> np.ndarray:
        """Score one frame; returns the matched ground-truth indices (evaluable or not).

        ``ids``: a hashable identity per ground-truth pedestrian (default: its index in this frame).
        """
        ei, gi, d = match(estimates, truth, self.gate)
        ids = list(range(len(truth))) if ids is None else list(ids)
        self.frames += 1
        for kind, flag in (("los", False), ("nlos", True)):
            mine = evaluable & (nlos == flag)
            self.truth[kind] += int(mine.sum())
            hit = mine[gi]
            self.errors[kind] += d[hit].tolist()
            self._scored[kind] += [ids[p] for p in np.flatnonzero(mine)]
            self._hit[kind] += [ids[p] for p in gi[hit]]
        self.false_positives += len(estimates) - len(ei)
        self._group_frames.append(group)
        self._group_fp.append(len(estimates) - len(ei))
        return gi

    def result(self) -> dict:
        def mean(v):
            return float(np.mean(v)) if v else float("nan")

        out = {
            "los_error_m": mean(self.errors["los"]),
            "nlos_error_m": mean(self.errors["nlos"]),
            "los_recall": len(self.errors["los"]) / self.truth["los"] if self.truth["los"] else float("nan"),
            "nlos_recall": len(self.errors["nlos"]) / self.truth["nlos"] if self.truth["nlos"] else float("nan"),
            "false_positives_per_frame": self.false_positives / self.frames if self.frames else float("nan"),
            "los_pedestrian_frames": self.truth["los"],
            "nlos_pedestrian_frames": self.truth["nlos"],
            "frames": self.frames,
        }
        ci = {}
        for kind in ("los", "nlos"):
            scored, _, frames = _by_key(self._scored[kind])
            hit, err_sum, hits = _by_key(self._hit[kind], self.errors[kind])
            out[f"{kind}_pedestrians"] = len(scored)
            ci[f"{kind}_error_m"] = ratio_interval(err_sum, hits)
            # every scored pedestrian, hit or not, is a cluster of the recall: its hits over its frames
            hits_of = dict(zip(hit, hits))
            ci[f"{kind}_recall"] = ratio_interval([hits_of.get(k, 0.0) for k in scored], frames)
        groups, fp, frames = _by_key(self._group_frames, self._group_fp)
        out["groups"] = len(groups)
        ci["false_positives_per_frame"] = ratio_interval(fp, frames)
        out["ci95"] = ci
        return out


def reflector_errors(points: np.ndarray, normals: np.ndarray, clusters: np.ndarray, walls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """RPE (Eq. 19, m) and RAE (Eq. 20, deg) of chosen reflectors against the true walls.

    Args:
        points, normals: (k, 2) chosen reflector points and unit normals (radar frame).
        clusters: (k, 2) the 3rd-bounce cluster centres whose rays found them.
        walls: (r, 4) true wall segments in the same frame.
    Returns:
        per reflector RPE and RAE; NaN where the ray to the cluster crosses no true wall.
    """
    from sim.geometry import first_crossing

    k = len(points)
    if k == 0 or len(walls) == 0:
        return np.full(k, np.nan), np.full(k, np.nan)
    first, p_gt = first_crossing(clusters, walls[:, :2], walls[:, 2:])
    ok = first >= 0
    first = np.maximum(first, 0)
    rpe = np.linalg.norm(points - p_gt, axis=1)
    d_true = walls[first, 2:] - walls[first, :2]
    d_pred = np.column_stack([-normals[:, 1], normals[:, 0]])
    cos = np.abs(np.sum(d_true * d_pred, axis=1)) / (np.linalg.norm(d_true, axis=1) * np.linalg.norm(d_pred, axis=1))
    rae = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
    return np.where(ok, rpe, np.nan), np.where(ok, rae, np.nan)


class EarlyDetection:
    """Early detection (paper Table 4): for each pedestrian that steps out of hiding, how long
    before its first direct observation it was first correctly localized while hidden.

    Frames are added in time order. A pedestrian *steps out* when, in the first frame the radar
    observes it, it is NLOS and not directly observed; *directly observed* is the caller's rule
    (enough 1st-bounce points for a cluster). Pedestrians seen first, hidden later, do not count.
    """

    def __init__(self) -> None:
        self.first_direct: dict = {}
        self.first_located: dict = {}
        self.emerging: dict = {}

    def add(self, key, time: float, observed: bool, nlos: bool, direct: bool, located: bool) -> None:
        """One pedestrian (any hashable ``key``) in one frame at ``time`` (s)."""
        if direct:
            self.first_direct.setdefault(key, time)
        if observed:
            self.emerging.setdefault(key, nlos and not direct)
            if located and nlos:
                self.first_located.setdefault(key, time)

    def result(self) -> dict:
        """``early_detection_s``: the mean over stepping-out pedestrians with both events (located
        only after being seen directly counts negative), and the counts."""
        both = [k for k, t in self.first_located.items() if self.emerging.get(k) and k in self.first_direct]
        gaps = [self.first_direct[k] - self.first_located[k] for k in both]
        return {
            "early_detection_s": float(np.mean(gaps)) if gaps else float("nan"),
            "pedestrians": len(both),
            "stepping_out": sum(self.emerging.values()),
            "ci95": {"early_detection_s": ratio_interval(gaps, np.ones(len(gaps)))},
        }


class TrackScore:
    """Identity metrics of tracks against ground truth, CLEAR-MOT style (Bernardin & Stiefelhagen
    2008, with py-motmetrics' rules), accumulated over frames in time order.

    Each frame gives the reported tracks (keys and positions) and every ground-truth pedestrian
    (keys, positions, whether *evaluable*: observed by the radar, as in :class:`LocalizationScore`).
    Matching is one-to-one within ``gate`` (m): a pedestrian keeps the track it was last matched to
    while that track is reported and within the gate (continuity: a closer newcomer does not take
    it over); the others are matched by the Hungarian method. Every pedestrian takes part in the
    matching (a track on a pedestrian the radar cannot see this frame is no false track), but
    misses are counted only where it is evaluable. Definitions, per pedestrian:

    - *ID switch*: a match to a track other than the one it was last matched to.
    - *fragmentation*: a match after one or more evaluable frames without a match that followed
      an earlier match (each interruption of its tracked stretch counts once, when it ends;
      unevaluable frames neither interrupt nor resume it).
    - *matches* / *misses*: evaluable pedestrian-frames with / without a match.

    Keys are hashable and unique across everything added (e.g. ``(sequence, id)``).
    """

    def __init__(self, gate: float):
        self.gate = gate
        self.id_switches = 0
        self.fragmentations = 0
        self.matches = 0
        self.misses = 0
        self._last: dict = {}
        self._interrupted: set = set()
        self._pedestrians: set = set()
        self._tracks: set = set()

    def add(self, track_keys: list, positions: np.ndarray, truth: np.ndarray, evaluable: np.ndarray, ped_keys: list) -> None:
        """One frame: tracks (t,) keys at ``positions`` (t, 2); pedestrians (g,) at ``truth`` (g, 2), same frame (m)."""
        positions, truth = np.asarray(positions, float).reshape(-1, 2), np.asarray(truth, float).reshape(-1, 2)
        row = {k: i for i, k in enumerate(track_keys)}
        d = np.linalg.norm(positions[:, None] - truth[None], axis=2)
        matched: dict[int, int] = {}
        for g, key in enumerate(ped_keys):
            t = row.get(self._last.get(key))
            if t is not None and d[t, g] <= self.gate:
                matched[g] = t
        free_t = np.setdiff1d(np.arange(len(positions)), list(matched.values()))
        free_g = np.setdiff1d(np.arange(len(truth)), list(matched))
        ti, gi, _ = match(positions[free_t], truth[free_g], self.gate)
        matched |= dict(zip(free_g[gi].tolist(), free_t[ti].tolist()))
        for g, key in enumerate(ped_keys):
            if evaluable[g]:
                self._pedestrians.add(key)
            if g in matched:
                track = track_keys[matched[g]]
                self._tracks.add(track)
                self.id_switches += key in self._last and self._last[key] != track
                self.fragmentations += key in self._interrupted
                self._interrupted.discard(key)
                self._last[key] = track
                self.matches += bool(evaluable[g])
            elif evaluable[g]:
                self.misses += 1
                if key in self._last:
                    self._interrupted.add(key)

    def result(self) -> dict:
        return {"id_switches": self.id_switches, "fragmentations": self.fragmentations, "matches": self.matches,
                "misses": self.misses, "pedestrians": len(self._pedestrians), "tracks_matched": len(self._tracks)}


def recall_lift(frame: dict, tracked: dict, kind: str = "nlos") -> dict:
    """How much tracking lifts recall over the raw per-frame estimates, and at what error.

    Args:
        frame, tracked: :meth:`LocalizationScore.result` of the raw estimates and of the tracks on
            the same frames (same gate, same evaluable pedestrians). kind: ``"nlos"`` or ``"los"``.
    Returns:
        recalls and errors (m) of both, the recall lift, the error change, false positives per frame
        of both, and ``error_unchanged``: whether the tracked error is at most the upper end of the
        frame-level error's 95 % interval (the frame-level error itself where it has none).
    """
    err_f, err_t = frame[f"{kind}_error_m"], tracked[f"{kind}_error_m"]
    return {
        f"{kind}_recall_frame": frame[f"{kind}_recall"],
        f"{kind}_recall_tracked": tracked[f"{kind}_recall"],
        f"{kind}_recall_lift": tracked[f"{kind}_recall"] - frame[f"{kind}_recall"],
        f"{kind}_error_frame_m": err_f,
        f"{kind}_error_tracked_m": err_t,
        f"{kind}_error_change_m": err_t - err_f,
        "error_unchanged": bool(err_t <= (hi if np.isfinite(hi := frame["ci95"][f"{kind}_error_m"][1]) else err_f)),
        "false_positives_per_frame_frame": frame["false_positives_per_frame"],
        "false_positives_per_frame_tracked": tracked["false_positives_per_frame"],
    }


def report_text(report: dict) -> str:
    """A point-classification report (:func:`nlos.train.evaluate_model`) as text: per ego
    condition the overall scores and each class's precision, recall, F1 and support."""
    lines = []
    for ego in ("static", "dynamic"):
        r = report.get(ego)
        if r is None:
            continue
        lines.append(f"ego-{ego}: {r['points']} points, accuracy {r['accuracy']:.3f}, macro-F1 {r['macro_f1']:.3f}, "
                     f"surface IoU {r.get('surface_iou', float('nan')):.3f}, Dice {r.get('surface_dice', float('nan')):.3f}, "
                     f"MAE {r.get('surface_mae', float('nan')):.3f}")
        lines.append(f"  {'class':<20}{'precision':>10}{'recall':>10}{'F1':>8}{'support':>9}")
        for c, name in enumerate(LABEL_NAMES):
            pc = r["per_class"][str(c)]
            lines.append(f"  {name:<20}{pc['precision']:>10.3f}{pc['recall']:>10.3f}{pc['f1']:>8.3f}{pc['support']:>9d}")
    return "\n".join(lines)
