"""The FMCW radar sensor: its configuration, the presets and radar files (the signal chain that
turns traced returns into detections is :mod:`sim.detection`).

Defaults follow the paper's TI AWR2944 setup (77 GHz, 10 Hz, 7 cm range resolution, 256 range
bins = 17.92 m, +/-60 deg azimuth field of view, a 12-element virtual array). Measured range is
half the path length, azimuth the direction of arrival of the last leg, Doppler
``-1/2 d(path length)/dt``. Power follows the radar equation with unfolded leg lengths; returns
that fall into the same range/Doppler/azimuth resolution cell merge into one point carrying the
label and provenance of the strongest contributor. Radar frame: origin at the radar, x along the
boresight, y left, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .schema import FieldError, Schema, spec

__all__ = ["ClutterConfig", "RadarConfig", "SPEED_OF_LIGHT", "RADAR_PRESETS", "radar_preset", "load_radar", "window_power"]

SPEED_OF_LIGHT = 299_792_458.0

#: What a radar mount ``[x, y, z, yaw_deg]`` may be: on a car-sized ego, above the ground.
MOUNT_LIMITS = (("x (m)", -10.0, 10.0), ("y (m)", -5.0, 5.0), ("z (m)", 0.05, 5.0), ("yaw (deg)", -180.0, 180.0))

#: Cosine-sum windows ``w(n) = sum_k (-1)^k a_k cos(2 pi k n / N)``: coefficients a_k.
WINDOWS = {"rect": (1.0,), "hann": (0.5, 0.5), "blackman": (0.42, 0.5, 0.08)}


def window_power(delta: np.ndarray, window: str) -> np.ndarray:
    """Power response of an FFT bin to a tone ``delta`` bins away, for a cosine-sum window.

    Normalised to 1 at ``delta = 0``; zero outside the main lobe (``|delta| < len(coeffs)``),
    where the sidelobes lie far below any detection threshold that matters here.
    """
    a = WINDOWS[window]
    d = np.asarray(delta, dtype=np.float64)
    amp = a[0] * np.sinc(d)
    for k in range(1, len(a)):
        amp = amp + a[k] / 2 * (np.sinc(d - k) + np.sinc(d + k))
    return np.where(np.abs(d) < len(a), (amp / a[0]) ** 2, 0.0)


@dataclass(frozen=True)
class ClutterConfig(Schema):
    """Clutter sources besides the traced geometry.

    ``false_alarms`` is the mean number of noise detections per frame (Poisson);
    ``ground_density`` the number of static ground scatterers (gravel, drains, joints) per m^2 of
    scene with mean RCS ``ground_rcs_dbsm``; ``curb_rcs_dbsm`` the RCS of a 1 m length of curb,
    sampled every ``curb_spacing`` metres. Fluctuation: RCS draws are chi-square with
    ``2 * dof`` degrees of freedom (dof 1: Swerling I/II, 2: Swerling III/IV; a very large dof
    approaches a steady target, Swerling 0).
    """

    false_alarms: float = spec(1.0, min=0.0, max=1000.0)
    ground_density: float = spec(0.5, min=0.0, max=10.0)
    ground_rcs_dbsm: float = spec(-27.0, min=-60.0, max=10.0)
    curb_rcs_dbsm: float = spec(-38.0, min=-80.0, max=10.0)
    curb_spacing: float = spec(0.25, gt=0.0, max=10.0)
    pedestrian_dof: int = spec(1, min=1, max=10**6)
    surface_dof: int = spec(2, min=1, max=10**6)


@dataclass(frozen=True)
class RadarConfig(Schema):
    """Sensor and signal-processing parameters (SI units, angles in degrees at this boundary).

    ``mount``: ``[x, y, z, yaw_deg]`` of the radar in the ego frame (x forward, y left, z up; m
    and degrees, yaw counter-clockwise from straight ahead), placing the sensor on every simulated
    ego whatever its scenario says; None keeps the scenario's ego mount (by default 3.6 m ahead of
    the rear axle, 0.6 m up, looking forward).
    """

    carrier_hz: float = spec(77e9, min=1e9, max=300e9)
    frame_rate_hz: float = spec(10.0, gt=0.0, max=1000.0)
    range_resolution: float = spec(0.07, gt=0.0, max=10.0)
    range_bins: int = spec(256, min=8, max=65536)
    fov_deg: float = spec(60.0, gt=0.0, max=90.0)
    virtual_elements: int = spec(12, min=2, max=1024)
    chirps: int = spec(384, min=2, max=65536)
    chirp_period_s: float = spec(60e-6, gt=0.0, max=1e-2)
    elevation_beamwidth_deg: float = spec(30.0, gt=0.0, max=180.0)
    antenna_exponent: float = spec(2.0, min=0.0, max=20.0)
    snr_ref_db: float = spec(36.5, min=-50.0, max=150.0)
    snr_ref_range: float = spec(10.0, gt=0.0)
    detection_snr_db: float = spec(13.0, min=-20.0, max=100.0)
    max_angle_peaks: int = spec(1, min=1, max=64)
    angle_dynamic_range_db: float = spec(25.0, min=0.0, max=200.0)
    range_window: str = spec("blackman", choices=tuple(WINDOWS))
    doppler_window: str = spec("hann", choices=tuple(WINDOWS))
    range_spread: bool = True
    doppler_spread: bool = False
    # the smallest-of CFAR (TI's CFAR-CASO) at 2 dB: walls extended in range mask their own inner
    # cells where the returns share one Doppler bin (a parked radar), which sets the ego-static
    # clutter ratio against the ego-dynamic one as in the real data (README, calibration); 0: off
    cfar_ratio_db: float = spec(2.0, min=0.0, max=60.0)
    cfar_guard: int = spec(2, min=0, max=64)
    cfar_train: int = spec(8, min=1, max=256)
    cfar_mode: str = spec("so", choices=("ca", "so", "go"))
    range_noise: float = spec(0.5, min=0.0, max=10.0)
    angle_noise: float = spec(0.5, min=0.0, max=10.0)
    doppler_noise: float = spec(0.5, min=0.0, max=10.0)
    clutter: ClutterConfig = spec(factory=ClutterConfig)
    mount: tuple[float, float, float, float] | None = None

    def _check(self) -> None:
        if self.mount is None:
            return
        for i, (name, lo, hi) in enumerate(MOUNT_LIMITS):
            if not lo <= self.mount[i] <= hi:
                raise FieldError(f"mount[{i}]", f"expected {name} in [{lo}, {hi}], got {self.mount[i]!r}")

    @property
    def wavelength(self) -> float:
        return SPEED_OF_LIGHT / self.carrier_hz

    @property
    def max_range(self) -> float:
        """Unambiguous instrumented range (m): ``range_bins * range_resolution``."""
        return self.range_bins * self.range_resolution

    @property
    def doppler_resolution(self) -> float:
        """m/s: ``lambda / (2 N T_c)``."""
        return self.wavelength / (2 * self.chirps * self.chirp_period_s)

    @property
    def max_doppler(self) -> float:
        """Unambiguous Doppler (m/s): returns fold into ``[-v_max, v_max)``, ``lambda / (4 T_c)``."""
        return self.wavelength / (4 * self.chirp_period_s)

    @property
    def angle_cell(self) -> float:
        """Azimuth resolution in sin(azimuth): ``2 / N`` for a half-wavelength virtual array."""
        return 2.0 / self.virtual_elements

    @property
    def azimuth_resolution_deg(self) -> float:
        """Azimuth resolution at boresight, degrees."""
        return math.degrees(math.asin(min(1.0, self.angle_cell)))

    @classmethod
    def preset(cls, name: str) -> RadarConfig:
        """The preset ``name`` of :data:`RADAR_PRESETS` (what ``preset = "NAME"`` in a TOML radar
        table starts from)."""
        return radar_preset(name)

    @property
    def snr_constant(self) -> float:
        """K in ``SNR = K sigma G_t G_r Gamma / (L_out^2 L_in^2)`` (linear, m^2 units folded in)."""
        return 10 ** (self.snr_ref_db / 10) * self.snr_ref_range**4

    def antenna_gain(self, azimuth: np.ndarray) -> np.ndarray:
        """One-way power gain relative to boresight, ``cos(az)^q`` in front, zero behind."""
        c = np.cos(azimuth)
        return np.where(c > 0, np.abs(c) ** self.antenna_exponent, 0.0)


#: The radar presets by name: the fields each sets over :class:`RadarConfig`'s defaults (the
#: paper's mode). ``mrr``: a medium-range chirp of the same chip (600 MHz sweep, 256 samples at
#: 6.4 Msps, 512 chirps of 60 us, +/-45 deg with a narrower beam); its SNR at the reference range
#: is the paper's plus the radar equation's gains: +1.25 dB of integration time (512 x 40 us
#: against 384 x 40 us of ADC samples) and +2.5 dB of two-way antenna gain (a cos^4 azimuth
#: pattern instead of cos^2 holds 4/3 the directivity each way). docs/radar.md derives each.
RADAR_PRESETS: dict[str, dict] = {
    "paper": {},
    "mrr": {"range_resolution": 0.25, "range_bins": 256, "chirps": 512, "chirp_period_s": 60e-6, "fov_deg": 45.0,
            "antenna_exponent": 4.0, "snr_ref_db": 36.5 + 1.25 + 2.5},
}


def radar_preset(name: str) -> RadarConfig:
    """The radar preset ``name`` (one of :data:`RADAR_PRESETS`)."""
    from .schema import ConfigError

    if name not in RADAR_PRESETS:
        raise ConfigError(f"unknown radar preset {name!r}; presets: {', '.join(RADAR_PRESETS)} (or a TOML file with a [radar] table)")
    return RadarConfig(**RADAR_PRESETS[name])


def load_radar(name_or_path: str) -> RadarConfig:
    """A preset by name, or a TOML file (``.toml``) whose ``[radar]`` table sets fields over the
    paper's defaults (or over the preset its ``preset = "NAME"`` names)."""
    from .schema import ConfigError, from_dict, load_toml, overlay, to_dict

    if not str(name_or_path).endswith(".toml"):
        return radar_preset(str(name_or_path))
    table = load_toml(name_or_path)
    if not isinstance(table.get("radar"), dict):
        raise ConfigError(f"{name_or_path}: field 'radar': expected a [radar] table of RadarConfig fields")
    unknown = [k for k in table if k != "radar"]
    if unknown:
        raise ConfigError(f"{name_or_path}: unknown field '{unknown[0]}'; a radar file holds one [radar] table")
    fields = overlay(RadarConfig, to_dict(RadarConfig()), table["radar"], str(name_or_path), "radar")
    return from_dict(RadarConfig, fields, source=str(name_or_path), prefix="radar")
