"""The compiled kernels of the radar frame against plain-Python bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest

from sim.kernels import chain_rows, merge_cells, pair_paths


@pytest.mark.parametrize("seed", range(5))
def test_pairs_are_every_ordered_pair_to_the_same_target_within_the_limits(seed):
    rng = np.random.default_rng(seed)
    n_targets = 6
    target = np.sort(rng.integers(0, n_targets, 40))
    n_refl = rng.integers(0, 3, len(target))
    length = rng.uniform(1.0, 20.0, len(target))
    out, back, order, total = pair_paths(target, n_refl, length, n_targets, 3, 25.0)
    expected = [(i, b) for i in range(len(target)) for b in range(len(target))
                if target[i] == target[b] and n_refl[i] + n_refl[b] + 1 <= 3 and length[i] + length[b] <= 25.0]
    assert list(zip(out.tolist(), back.tolist())) == expected
    assert np.array_equal(order, n_refl[out] + n_refl[back] + 1)
    assert np.array_equal(total, length[out] + length[back])


def test_chain_rows_by_hand():
    # 3 paths of width 2 (rows 0-5 of the table), then 5 targets (rows 6-10), then padding (11);
    # paths 0 and 1 (2 and 1 reflections) reach target 4, path 2 (direct) target 0
    n_refl = np.array([2, 1, 0])
    rows = chain_rows(np.array([0, 1, 2]), np.array([1, 0, 2]), np.array([4, 4, 0]), n_refl, 2, 4, 3, 5)
    assert rows.tolist() == [
        [0, 1, 10, 2],  # out 0 reflects twice, the target, back path 1 in reverse
        [2, 10, 1, 0],  # out 1 reflects once, the target, back path 0's two reflections reversed
        [6, 11, 11, 11],  # direct both ways: the target alone
    ]


@pytest.mark.parametrize("seed", range(5))
def test_merged_cells_sum_power_weigh_means_and_name_the_strongest(seed):
    rng = np.random.default_rng(seed)
    key = rng.integers(0, 12, 60)
    power = rng.choice([0.5, 1.0, 2.0, 3.0], 60)  # ties: the first in index order is the strongest
    values = rng.normal(size=(3, 60))
    order = np.lexsort((-power, key))
    cell_key, total, means, merged, strongest = merge_cells(key, power, values, order)
    assert cell_key.tolist() == sorted(set(key.tolist()))
    for c, k in enumerate(cell_key):
        mine = [i for i in range(60) if key[i] == k]
        assert merged[c] == len(mine)
        assert total[c] == pytest.approx(sum(power[i] for i in mine), rel=1e-12)
        for v in range(3):
            assert means[v, c] == pytest.approx(sum(power[i] * values[v, i] for i in mine) / total[c], rel=1e-9, abs=1e-12)
        best = max(power[i] for i in mine)
        assert strongest[c] == min(i for i in mine if power[i] == best)


def test_no_contributions_no_cells():
    cell_key, total, means, merged, strongest = merge_cells(np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros((3, 0)), np.zeros(0, dtype=np.int64))
    assert len(cell_key) == len(total) == len(merged) == len(strongest) == 0 and means.shape == (3, 0)
