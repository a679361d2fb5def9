"""Euro NCAP 2026 scoring of a car-to-pedestrian crossing test: the colour band of its relative
impact speed at its test speed, the band's weight, and a set of tests' weighted score.

Rows by test speed (km/h): 10 and 20, green for no impact and red for any; 30, brown below an
impact of 10 km/h; 40, orange below 10 and brown from 10 to 20; 50 and up, yellow below 10,
orange 10-20, brown 20-30. Green is the single point of no impact; a band's upper edge belongs to
the band above (an impact of exactly 10 km/h at 50 km/h is orange), as the 2026 rating
calculator reads the table. A test speed between two rows takes the row of the highest listed
speed at or below it (25 km/h is scored as 20). The 2 km/h tolerance of the protocol judges a
manufacturer's predicted colour, not the measured one, so it plays no part here.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["BANDS", "WEIGHTS", "band", "weight", "score"]

#: The colour bands, best first.
BANDS = ("green", "yellow", "orange", "brown", "red")
#: The score of a test in each band.
WEIGHTS = {"green": 1.0, "yellow": 0.75, "orange": 0.5, "brown": 0.25, "red": 0.0}
#: (lowest test speed of the row, [(band, exclusive upper edge of its impact speeds)]), km/h
_ROWS = (
    (50.0, (("yellow", 10.0), ("orange", 20.0), ("brown", 30.0), ("red", math.inf))),
    (40.0, (("orange", 10.0), ("brown", 20.0), ("red", math.inf))),
    (30.0, (("brown", 10.0), ("red", math.inf))),
    (0.0, (("red", math.inf),)),
)


def band(test_speed_kmh: float, impact_speed_kmh: float) -> str:
    """The colour of a test at ``test_speed_kmh`` whose relative impact speed was
    ``impact_speed_kmh`` (0: no impact)."""
    finite = math.isfinite(test_speed_kmh) and math.isfinite(impact_speed_kmh)
    if not finite or test_speed_kmh < 0 or impact_speed_kmh < 0:
        raise ValueError(f"expected a finite test speed and impact speed, both >= 0 (km/h), got {test_speed_kmh}, "
                         f"{impact_speed_kmh}")
    if impact_speed_kmh == 0:
        return "green"
    edges = next(row for lowest, row in _ROWS if test_speed_kmh >= lowest)
    return next(name for name, upper in edges if impact_speed_kmh < upper)


def weight(test_speed_kmh: float, impact_speed_kmh: float) -> float:
    """The score of one test (1 for green down to 0 for red)."""
    return WEIGHTS[band(test_speed_kmh, impact_speed_kmh)]


def score(test_speed_kmh: float, impact_speeds_kmh: np.ndarray) -> float:
    """The mean score of tests at one speed (NaN for none)."""
    weights = [weight(test_speed_kmh, float(v)) for v in np.asarray(impact_speeds_kmh, dtype=float).ravel()]
    return float(np.mean(weights)) if weights else float("nan")
