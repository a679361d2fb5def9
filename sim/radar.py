"""FMCW radar sensor model: from traced returns to a detected, labelled 2D point cloud.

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

from .labels import Label
from .raytrace import Kind, Returns
from .schema import FieldError, Schema, spec

__all__ = ["ClutterConfig", "RadarConfig", "Detections", "detect", "SPEED_OF_LIGHT", "KIND_NOISE", "RADAR_PRESETS",
           "radar_preset", "load_radar"]

SPEED_OF_LIGHT = 299_792_458.0
#: Provenance kind of a false alarm (no scatterer at all).
KIND_NOISE = 4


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


@dataclass(frozen=True)
class Detections:
    """Detected points of one frame with labels and provenance (N rows each).

    Attributes:
        points: (N, 5) float32 ``[x, y, doppler, rcs_dbsm, snr_db]`` in the radar frame
            (m, m, m/s, dBsm, dB).
        label: (N,) int8 class id. order: (N,) int8 interactions (0 for false alarms).
        kind: (N,) int8 scatterer kind (:class:`sim.raytrace.Kind`, or ``KIND_NOISE``).
        chain_object, chain_reflector: (N, C) int32 interaction ids from TX to RX, -1 padded.
        chain_point: (N, C, 3) float32 interaction points, world frame (nan padded).
        scatterer_position: (N, 3) float32 true scatterer position, world (nan for none).
        instance: (N,) int16 pedestrian instance id, -1 for none.
        n_merged: (N,) int16 returns merged into the point.
        true_range, true_azimuth, true_doppler: (N,) float32 of the strongest contributor before
            measurement noise (m, rad radar frame, m/s).
    """

    points: np.ndarray
    label: np.ndarray
    order: np.ndarray
    kind: np.ndarray
    chain_object: np.ndarray
    chain_reflector: np.ndarray
    chain_point: np.ndarray
    scatterer_position: np.ndarray
    instance: np.ndarray
    n_merged: np.ndarray
    true_range: np.ndarray
    true_azimuth: np.ndarray
    true_doppler: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


def _spread(x: np.ndarray, window: str | None, strong: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bins a return at fractional bin position ``x`` (bin b centred at b) lights: (n, k) bins,
    their power weights and which of them are the nearest (the largest weight).

    A window lights its whole main lobe; ``None`` only the nearest bin. Only ``strong`` returns
    need every bin: of the others only the two bins around ``x``, which hold the largest weight
    (the main lobe falls monotonically), are evaluated; the rest get weight 0.
    """
    if window is None:
        return np.rint(x).astype(np.int64)[:, None], np.ones((len(x), 1)), np.ones((len(x), 1), dtype=bool)
    half = len(WINDOWS[window])
    bins = np.floor(x).astype(np.int64)[:, None] + np.arange(1 - half, half + 1)[None]
    weight = np.zeros(bins.shape)
    weight[:, half - 1 : half + 1] = window_power(bins[:, half - 1 : half + 1] - x[:, None], window)
    rows = np.flatnonzero(strong)
    weight[rows] = window_power(bins[rows] - x[rows, None], window)
    return bins, weight, weight == weight.max(axis=1, keepdims=True)


def _cfar(rd: np.ndarray, power: np.ndarray, nd: int, config: "RadarConfig") -> np.ndarray:
    """CFAR along range: a cell (one per angle cell, ``rd`` its range-Doppler key) passes when its
    range-Doppler cell's power exceeds ``cfar_ratio`` times the noise floor (1) plus the mean power
    of the training cells around it in range, guard cells excluded: both sides averaged (``ca``),
    or the smaller (``so``) or larger (``go``) of the two sides' means, as TI's CFAR-CASO/CAGO."""
    if len(rd) == 0:
        return np.zeros(0, dtype=bool)
    # rd is sorted (cells are in key order): its distinct keys and each cell's place among them
    first = np.flatnonzero(np.diff(rd, prepend=rd[:1] - 1))
    keys = rd[first]
    inv = np.repeat(np.arange(len(keys)), np.diff(first, append=len(rd)))
    rd_power = np.bincount(inv, weights=power)
    reach = (config.cfar_guard + config.cfar_train) * nd
    # range-Doppler power on a dense grid with a margin of the training window on both sides, so
    # that each training cell is one lookup (0 where no return lit it)
    lo = keys[0] - reach
    grid = np.zeros(int(keys[-1] - lo) + reach + 1)
    grid[keys - lo] = rd_power
    offsets = np.arange(config.cfar_guard + 1, config.cfar_guard + config.cfar_train + 1)

    def side(sign: int) -> np.ndarray:
        total = np.zeros(len(keys))
        for o in sign * offsets:
            total += grid[keys - lo + o * nd]  # the same Doppler bin, o range bins away
        return total / config.cfar_train

    lead, lag = side(-1), side(1)
    train = {"ca": (lead + lag) / 2, "so": np.minimum(lead, lag), "go": np.maximum(lead, lag)}[config.cfar_mode]
    return (rd_power >= 10 ** (config.cfar_ratio_db / 10) * (1.0 + train))[inv]


def _fold(v: np.ndarray, vmax: float) -> np.ndarray:
    return np.mod(v + vmax, 2 * vmax) - vmax


def detect(
    returns: Returns,
    radar_position: np.ndarray,
    radar_yaw: float,
    config: RadarConfig,
    rng: np.random.Generator,
) -> Detections:
    """Turn the frame's returns into detections with noise and false alarms.

    Args:
        returns: traced returns (world frame).
        radar_position: (3,) world. radar_yaw: boresight direction in the world (rad).
        config: the sensor. rng: every random draw of the frame comes from it.
    """
    c, s = math.cos(radar_yaw), math.sin(radar_yaw)

    def azimuth(u: np.ndarray) -> np.ndarray:
        return np.arctan2(-s * u[:, 0] + c * u[:, 1], c * u[:, 0] + s * u[:, 1])

    az_rx = azimuth(returns.arrive)
    az_tx = azimuth(returns.depart)
    rng_m = returns.length / 2
    dof = np.where(returns.kind == Kind.PEDESTRIAN, config.clutter.pedestrian_dof, config.clutter.surface_dof)
    fluct = rng.gamma(dof, 1.0 / dof)
    snr = (
        config.snr_constant
        * returns.rcs
        * returns.gain
        * fluct
        * config.antenna_gain(az_tx)
        * config.antenna_gain(az_rx)
        / (returns.out_length**2 * returns.in_length**2)
    )
    doppler = _fold(-returns.range_rate, config.max_doppler)
    fov = math.radians(config.fov_deg)
    ok = (rng_m < config.max_range) & (np.abs(az_rx) <= fov) & (snr > 0)
    idx = np.nonzero(ok)[0]

    dr, dv, ds = config.range_resolution, config.doppler_resolution, config.angle_cell
    threshold = 10 ** (config.detection_snr_db / 10)
    nd = int(round(2 * config.max_doppler / dv))
    # each return lights its own range and Doppler bins and, through the windows' main lobes, the
    # neighbouring ones (CFAR without peak grouping); Doppler bins are centred on multiples of
    # the resolution, zero included, and wrap around
    # a neighbour too weak to be detected on its own adds nothing worth tracking: returns weaker
    # than that (weights are at most 1, give or take rounding) only light their nearest bins
    strong = snr[idx] * (1 + 1e-9) >= 0.1 * threshold
    rbins, rw, r_near = _spread(rng_m[idx] / dr - 0.5, config.range_window if config.range_spread else None, strong)
    dbins, dw, d_near = _spread((doppler[idx] + config.max_doppler) / dv, config.doppler_window if config.doppler_spread else None, strong)
    # returns x range bins x Doppler bins
    p_full = snr[idx][:, None, None] * rw[:, :, None] * dw[:, None, :]
    row, ci, cj = np.nonzero((r_near[:, :, None] & d_near[:, None, :]) | (p_full >= 0.1 * threshold))
    src = idx[row]
    rb = rbins[row, ci]
    db = np.mod(dbins[row, cj], nd)
    p = p_full[row, ci, cj]
    na = int(math.ceil(2.0 / ds))
    ab = np.clip(np.floor((np.sin(az_rx[src]) + 1.0) / ds).astype(np.int64), 0, na - 1)
    key = (rb * nd + db) * na + ab
    # cells in key order; the strongest contributor of each comes first in its cell
    order = np.lexsort((-p, key))
    starts = np.flatnonzero(np.diff(key[order], prepend=-1))
    cells = key[order[starts]]
    n_cells = len(cells)
    inverse = np.empty(len(key), dtype=np.int64)
    inverse[order] = np.repeat(np.arange(n_cells), np.diff(starts, append=len(key)))
    power = np.bincount(inverse, weights=p, minlength=n_cells)
    dom = src[order[starts]]
    # a neighbour bin reports the edge of its own bin nearest to the target
    r_in_bin = np.clip(rng_m[src], rb * dr, (rb + 1) * dr)
    v_centre = db * dv - config.max_doppler
    v_in_bin = v_centre + np.clip(_fold(doppler[src] - v_centre, config.max_doppler), -dv / 2, dv / 2)
    mean_r = np.bincount(inverse, weights=p * r_in_bin, minlength=n_cells) / power
    mean_s = np.bincount(inverse, weights=p * np.sin(az_rx[src]), minlength=n_cells) / power
    mean_v = np.bincount(inverse, weights=p * v_in_bin, minlength=n_cells) / power
    merged = np.bincount(inverse, minlength=n_cells)

    det = power >= threshold
    rd = cells // na
    if config.cfar_ratio_db > 0:
        det &= _cfar(rd, power, nd, config)
    # angle processing resolves at most a few peaks per range-Doppler cell, and none buried in
    # the sidelobes of the strongest: keep the strongest within the dynamic range
    rank_order = np.lexsort((-power, rd))
    rd_sorted = rd[rank_order]
    group_start = np.searchsorted(rd_sorted, rd_sorted, side="left")
    rank = np.empty(n_cells, dtype=np.int64)
    rank[rank_order] = np.arange(n_cells) - group_start
    strongest = np.empty(n_cells)
    strongest[rank_order] = power[rank_order][group_start]
    visible = power >= strongest * 10 ** (-config.angle_dynamic_range_db / 10)
    keep = np.nonzero(det & visible & (rank < config.max_angle_peaks))[0]

    n_fa = rng.poisson(config.clutter.false_alarms)
    fa_r = rng.uniform(0.0, config.max_range, n_fa)
    fa_s = rng.uniform(-math.sin(fov), math.sin(fov), n_fa)
    fa_v = rng.uniform(-config.max_doppler, config.max_doppler, n_fa)
    fa_p = threshold * (1.0 + rng.exponential(1.0, n_fa))

    r_all = np.concatenate([mean_r[keep], fa_r])
    s_all = np.concatenate([mean_s[keep], fa_s])
    v_all = np.concatenate([mean_v[keep], fa_v])
    p_all = np.concatenate([power[keep], fa_p])
    n = len(r_all)
    # measurement noise shrinks with SNR (Cramer-Rao-like 1/sqrt(2 SNR) scaling)
    scale = 1.0 / np.sqrt(2.0 * p_all)
    r_meas = r_all + config.range_noise * dr * scale * rng.standard_normal(n)
    s_meas = np.clip(s_all + config.angle_noise * ds * scale * rng.standard_normal(n), -1.0, 1.0)
    v_meas = _fold(v_all + config.doppler_noise * dv * scale * rng.standard_normal(n), config.max_doppler)
    az_meas = np.arcsin(s_meas)
    x = r_meas * np.cos(az_meas)
    y = r_meas * np.sin(az_meas)
    # the radar reports RCS as if the return came straight from where it appears
    gain2 = config.antenna_gain(az_meas) ** 2
    rcs = p_all * np.maximum(r_meas, dr) ** 4 / (config.snr_constant * np.maximum(gain2, 1e-6))
    points = np.column_stack([x, y, v_meas, 10 * np.log10(rcs), 10 * np.log10(p_all)]).astype(np.float32)

    d = dom[keep]

    def with_alarms(values: np.ndarray, dtype, fill) -> np.ndarray:
        tail = np.full((n_fa,) + values.shape[1:], fill, dtype=dtype)
        return np.concatenate([values.astype(dtype), tail])

    return Detections(
        points=points,
        label=with_alarms(returns.label[d], np.int8, Label.NONE),
        order=with_alarms(returns.order[d], np.int8, 0),
        kind=with_alarms(returns.kind[d], np.int8, KIND_NOISE),
        chain_object=with_alarms(returns.chain_object[d], np.int32, -1),
        chain_reflector=with_alarms(returns.chain_reflector[d], np.int32, -1),
        chain_point=with_alarms(returns.chain_point[d], np.float32, np.nan),
        scatterer_position=with_alarms(returns.scatterer_position[d], np.float32, np.nan),
        instance=with_alarms(returns.instance[d], np.int16, -1),
        n_merged=with_alarms(merged[keep], np.int16, 0),
        true_range=np.concatenate([rng_m[d], fa_r]).astype(np.float32),
        true_azimuth=np.concatenate([az_rx[d], np.arcsin(fa_s)]).astype(np.float32),
        true_doppler=np.concatenate([doppler[d], fa_v]).astype(np.float32),
    )
