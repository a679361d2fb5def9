"""The Euro NCAP 2026 colour bands against the protocol's table, edge by edge."""

from __future__ import annotations

import math

import pytest

from nlos.ncap import BANDS, WEIGHTS, band, score, weight

# (test speed, impact speed, colour), read off the 2026 table: green no impact; 10/20 km/h red
# for any impact; 30 brown below 10; 40 orange below 10, brown 10-20; 50+ yellow below 10, orange
# 10-20, brown 20-30; an edge belongs to the band above
TABLE = [
    (10, 0, "green"), (10, 0.5, "red"), (20, 15, "red"),
    (30, 0, "green"), (30, 9.9, "brown"), (30, 10, "red"), (30, 25, "red"),
    (40, 0.1, "orange"), (40, 9.99, "orange"), (40, 10, "brown"), (40, 19.9, "brown"), (40, 20, "red"),
    (50, 5, "yellow"), (50, 10, "orange"), (50, 19.99, "orange"), (50, 20, "brown"), (50, 29.9, "brown"),
    (50, 30, "red"), (60, 9, "yellow"), (60, 31, "red"),
    (25, 3, "red"), (35, 5, "brown"), (45, 15, "brown"),  # between rows: the row at or below
]


@pytest.mark.parametrize(("test_speed", "impact", "colour"), TABLE)
def test_the_band_of_an_impact_is_the_tables(test_speed, impact, colour):
    assert band(test_speed, impact) == colour


def test_the_weights_run_from_green_to_red():
    assert [WEIGHTS[b] for b in BANDS] == [1.0, 0.75, 0.5, 0.25, 0.0]
    assert weight(50, 15) == 0.5 and weight(30, 0) == 1.0


def test_a_set_of_tests_scores_the_mean_weight():
    # at 40 km/h: avoided (1), 5 km/h (orange, 0.5), 15 km/h (brown, 0.25), 25 km/h (red, 0)
    assert score(40, [0.0, 5.0, 15.0, 25.0]) == pytest.approx(1.75 / 4)
    assert math.isnan(score(40, []))


@pytest.mark.parametrize("bad", [(-1.0, 0.0), (30.0, -0.1), (math.nan, 0.0), (30.0, math.inf)])
def test_an_impossible_speed_is_refused(bad):
    with pytest.raises(ValueError, match="expected a finite test speed"):
        band(*bad)
