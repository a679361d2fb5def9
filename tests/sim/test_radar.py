"""The radar's configuration: the AWR2944 defaults and the windows' main lobes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.radar import RadarConfig, window_power


def test_awr2944_defaults():
    cfg = RadarConfig()
    assert cfg.max_range == pytest.approx(17.92)
    lam = 299_792_458.0 / 77e9
    assert cfg.doppler_resolution == pytest.approx(lam / (2 * 384 * 60e-6))
    assert cfg.max_doppler == pytest.approx(lam / (4 * 60e-6))
    # 12 virtual elements at half a wavelength: about 9.6 degrees at boresight
    assert cfg.azimuth_resolution_deg == pytest.approx(math.degrees(math.asin(2 / 12)))


@pytest.mark.parametrize("window", ["hann", "blackman"])
def test_window_response_matches_a_numerical_fft(window):
    n, pad = 256, 64
    # the periodic windows an FFT of n samples uses
    w = np.hanning(n + 1)[:-1] if window == "hann" else np.blackman(n + 1)[:-1]
    spectrum = np.abs(np.fft.fft(w, n * pad)) ** 2
    spectrum /= spectrum[0]
    delta = np.array([0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 2.5])
    expected = spectrum[np.rint(delta * pad).astype(int)]
    got = window_power(delta, window)
    main = delta < (2 if window == "hann" else 3)
    np.testing.assert_allclose(got[main], expected[main], rtol=0.02, atol=1e-5)
