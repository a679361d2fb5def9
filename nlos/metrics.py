"""Scores of point classification and surface maps (paper Table 2, supp. Tables 4 and 6)."""

from __future__ import annotations

import numpy as np

__all__ = ["confusion", "point_metrics", "surface_metrics", "match", "LocalizationScore", "reflector_errors", "EarlyDetection"]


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
    from scipy.optimize import linear_sum_assignment

    if len(estimates) == 0 or len(truth) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0)
    d = np.linalg.norm(estimates[:, None] - truth[None], axis=2)
    # pairs beyond the gate may not be chosen: they cost more than any allowed assignment
    cost = np.where(d <= gate, d, gate * (len(estimates) + len(truth)) + 1.0)
    ei, gi = linear_sum_assignment(cost)
    ok = d[ei, gi] <= gate
    return ei[ok], gi[ok], d[ei[ok], gi[ok]]


class LocalizationScore:
    """Accumulates Eq. 3 errors, recall and false positives over frames.

    Each frame gives the estimates, the ground-truth pedestrians, whether each is NLOS and whether
    it is *evaluable* (the radar observed it in that frame). Estimates matched to a pedestrian the
    radar did not observe count neither way; unmatched estimates are false positives.
    """

    def __init__(self, gate: float):
        self.gate = gate
        self.errors = {"los": [], "nlos": []}
        self.truth = {"los": 0, "nlos": 0}
        self.false_positives = 0
        self.frames = 0

    def add(self, estimates: np.ndarray, truth: np.ndarray, nlos: np.ndarray, evaluable: np.ndarray) -> np.ndarray:
        """Score one frame; returns the matched ground-truth indices (evaluable or not)."""
        ei, gi, d = match(estimates, truth, self.gate)
        self.frames += 1
        for kind, flag in (("los", False), ("nlos", True)):
            mine = evaluable & (nlos == flag)
            self.truth[kind] += int(mine.sum())
            hit = mine[gi]
            self.errors[kind] += d[hit].tolist()
        self.false_positives += len(estimates) - len(ei)
        return gi

    def result(self) -> dict:
        def mean(v):
            return float(np.mean(v)) if v else float("nan")

        return {
            "los_error_m": mean(self.errors["los"]),
            "nlos_error_m": mean(self.errors["nlos"]),
            "los_recall": len(self.errors["los"]) / self.truth["los"] if self.truth["los"] else float("nan"),
            "nlos_recall": len(self.errors["nlos"]) / self.truth["nlos"] if self.truth["nlos"] else float("nan"),
            "false_positives_per_frame": self.false_positives / self.frames if self.frames else float("nan"),
            "los_pedestrian_frames": self.truth["los"],
            "nlos_pedestrian_frames": self.truth["nlos"],
            "frames": self.frames,
        }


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
        }
