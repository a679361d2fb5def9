"""Generation plans: which scenario of a dataset is which (ego condition, split, layout).

A plan is a lazy sequence of :class:`PlannedScenario`; a :class:`GrowingPlan`'s entry ``i``
depends on ``i`` alone, so a dataset grows in place. :class:`Plan` lays out the paper's split
(:func:`split_plan`), :class:`EgoCycle` a sweep's or a stress test's scenarios.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .scenario import EGO_KINDS

__all__ = ["PAPER_CONFIGURATIONS", "PAPER_SPLIT", "PlannedScenario", "GrowingPlan", "EgoCycle", "Plan", "split_plan"]


#: supp. Table 2: (layout, LOS approach, LOS leave, NLOS left, NLOS right, scenarios).
PAPER_CONFIGURATIONS: tuple[tuple[str, int, int, int, int, int], ...] = (
    ("B1", 0, 0, 0, 1, 10),
    ("B1", 0, 0, 1, 0, 11),
    ("B1", 0, 0, 0, 2, 11),
    ("B1", 0, 0, 1, 1, 8),
    ("B1", 0, 0, 2, 0, 12),
    ("B1", 0, 1, 0, 1, 4),
    ("B1", 0, 1, 1, 0, 3),
    ("B1", 1, 0, 0, 1, 3),
    ("B1", 1, 0, 1, 0, 4),
    ("B1", 0, 0, 1, 2, 6),
    ("B1", 0, 0, 2, 1, 8),
    ("B1", 0, 1, 0, 2, 4),
    ("B1", 0, 1, 2, 0, 4),
    ("B1", 1, 0, 0, 2, 4),
    ("B1", 1, 0, 2, 0, 3),
    ("B2", 0, 0, 0, 1, 11),
    ("B2", 0, 0, 2, 0, 10),
    ("B2", 0, 1, 0, 1, 2),
    ("B2", 1, 0, 0, 1, 2),
)


#: The paper's split (Sec. 5): (ego condition, split name, scenarios).
PAPER_SPLIT: tuple[tuple[str, str, int], ...] = (
    ("static", "train", 44),
    ("static", "val", 13),
    ("dynamic", "train", 57),
    ("dynamic", "eval", 10),
)


@dataclass(frozen=True)
class PlannedScenario:
    """One entry of a generation plan: ``ego`` one of :data:`EGO_KINDS`; ``layout`` the scene to
    use (None: drawn with the configurations of supp. Table 2)."""

    index: int
    ego: str
    split: str
    layout: str | None = None


def _interleave(quotas: np.ndarray, first_each: bool = True) -> np.ndarray:
    """A sequence of group indices holding each group ``quotas[g]`` times, ordered so that every
    prefix is within about one of the proportional share (largest deficit first); with
    ``first_each`` it opens with every group once, in order."""
    head = np.arange(len(quotas)) if first_each else np.zeros(0, dtype=np.int64)
    rest = quotas - (1 if first_each else 0)
    order, picked, n = list(head), np.zeros(len(quotas)), rest.sum()
    for k in range(int(n)):
        g = int(np.argmax(rest * (k + 1) / n - picked))
        picked[g] += 1
        order.append(g)
    return np.array(order, dtype=np.int64)


class GrowingPlan(Sequence):
    """A generation plan whose entry ``i`` depends on ``i`` alone, never on the total, so that a
    longer plan extends a shorter one: a dataset grows by adding scenarios. ``identity()`` is what
    decides each entry (the total aside)."""

    total: int

    def __len__(self) -> int:
        return self.total

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(self.total))]
        if not -self.total <= i < self.total:
            raise IndexError(f"plan index {i} out of range for {self.total} scenarios")
        return self._entry(i % self.total)

    def _entry(self, i: int) -> PlannedScenario:
        raise NotImplementedError

    def identity(self) -> dict:
        raise NotImplementedError

    def __eq__(self, other) -> bool:
        if isinstance(other, GrowingPlan):
            return self.total == other.total and self.identity() == other.identity()
        return list(self) == list(other) if isinstance(other, Sequence) else NotImplemented


class EgoCycle(GrowingPlan):
    """``total`` scenarios of one ``split`` whose ego conditions cycle through ``egos`` (scenario
    ``i``: ``egos[i % len(egos)]``), layouts drawn: a sweep's or a stress test's plan."""

    def __init__(self, total: int, egos: tuple[str, ...], split: str = "eval"):
        if total < 1:
            raise ValueError(f"a plan needs at least one scenario, got {total}")
        if not egos or not set(egos) <= set(EGO_KINDS):
            raise ValueError(f"egos: expected some of {EGO_KINDS}, got {egos!r}")
        self.total, self.egos, self.split = int(total), tuple(egos), split

    def _entry(self, i: int) -> PlannedScenario:
        return PlannedScenario(i, self.egos[i % len(self.egos)], self.split)

    def identity(self) -> dict:
        return {"kind": "ego-cycle", "egos": list(self.egos), "split": self.split}

    def __repr__(self) -> str:
        return f"EgoCycle(total={self.total}, egos={self.egos}, split={self.split!r})"


class Plan(GrowingPlan):
    """The paper's split (Sec. 5) as a lazy sequence of :class:`PlannedScenario`.

    A :class:`GrowingPlan`: a dataset grows by adding scenarios. The 124 groups of :data:`PAPER_SPLIT` repeat in an
    interleaved order (one of each group first, then the largest deficit), so any prefix holds
    every group in about the paper's proportions and every 124 exactly. ``held_out_layouts``
    plans the layout of each held-out scenario (``val``, ``eval``): each layout once, then in the
    proportions of supp. Table 2, counted within its group; training scenarios draw theirs.
    Entries are computed on demand: a plan of a billion scenarios costs nothing until iterated.
    """

    _GROUPS = _interleave(np.array([n for _, _, n in PAPER_SPLIT]))

    def __init__(self, total: int | None = None, held_out_layouts: tuple[str, ...] = ()):
        if total is not None and total < 1:
            raise ValueError(f"a plan needs at least one scenario, got {total}")
        self.total = len(self._GROUPS) if total is None else int(total)
        self.held_out_layouts = tuple(held_out_layouts)
        weights = np.array([sum(r[5] for r in PAPER_CONFIGURATIONS if r[0] == lay) for lay in self.held_out_layouts])
        self._layouts = _interleave(np.where(weights > 0, weights, 1)) if self.held_out_layouts else None
        # position of each pattern entry among the entries of its group: the j-th held-out of a group
        self._rank = np.zeros(len(self._GROUPS), dtype=np.int64)
        seen = np.zeros(len(PAPER_SPLIT), dtype=np.int64)
        for k, g in enumerate(self._GROUPS):
            self._rank[k] = seen[g]
            seen[g] += 1
        self._per_block = seen

    def _entry(self, i: int) -> PlannedScenario:
        block, k = divmod(i, len(self._GROUPS))
        g = int(self._GROUPS[k])
        ego, split, _ = PAPER_SPLIT[g]
        layout = None
        if self._layouts is not None and split != "train":
            j = block * int(self._per_block[g]) + int(self._rank[k])
            layout = self.held_out_layouts[int(self._layouts[j % len(self._layouts)])]
        return PlannedScenario(i, ego, split, layout)

    def identity(self) -> dict:
        """What decides each entry (the total aside): plans with equal identities agree on every
        index they share."""
        return {"kind": "paper-interleaved", "held_out_layouts": list(self.held_out_layouts)}

    def __repr__(self) -> str:
        return f"Plan(total={self.total}, held_out_layouts={self.held_out_layouts})"


def split_plan(total: int | None = None, held_out_layouts: tuple[str, ...] = ()) -> Plan:
    """The paper's split: 124 scenarios, or ``total`` in the same proportions (see :class:`Plan`)."""
    return Plan(total, held_out_layouts)
