"""The radar's signal chain: from traced returns to a detected, labelled 2D point cloud.

Measured range is half the path length, azimuth the direction of arrival of the last leg,
Doppler ``-1/2 d(path length)/dt``. Power follows the radar equation with unfolded leg lengths;
returns that fall into the same range/Doppler/azimuth resolution cell merge into one point
carrying the label and provenance of the strongest contributor. The stages: what reaches the
receiver (:func:`_incident`), the resolution cells it lights (:func:`_resolve`), which of them
are detected (threshold, CFAR, angle peaks: :func:`_detected`), false alarms and measurement
noise (:func:`_measure`). Radar frame: origin at the radar, x along the boresight, y left, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .labels import Label
from .radar import WINDOWS, RadarConfig, window_power
from .paths import Kind, Returns

__all__ = ["Detections", "detect", "KIND_NOISE"]

#: Provenance kind of a false alarm (no scatterer at all).
KIND_NOISE = 4


@dataclass(frozen=True)
class Detections:
    """Detected points of one frame with labels and provenance (N rows each).

    Attributes:
        points: (N, 5) float32 ``[x, y, doppler, rcs_dbsm, snr_db]`` in the radar frame
            (m, m, m/s, dBsm, dB).
        label: (N,) int8 class id. order: (N,) int8 interactions (0 for false alarms).
        kind: (N,) int8 scatterer kind (:class:`sim.paths.Kind`, or ``KIND_NOISE``).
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


def _cfar(rd: np.ndarray, power: np.ndarray, nd: int, config: RadarConfig) -> np.ndarray:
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


@dataclass(frozen=True)
class _Incident:
    """What reaches the receiver, per return inside the field of view and range: its row in the
    returns, range (m), arrival azimuth (rad, radar frame), SNR (linear) and folded Doppler (m/s)."""

    row: np.ndarray
    range: np.ndarray
    azimuth: np.ndarray
    snr: np.ndarray
    doppler: np.ndarray


@dataclass(frozen=True)
class _Cells:
    """The lit range-Doppler-angle resolution cells of a frame, in key order: each cell's key,
    summed power (linear SNR), power-weighted range (m), azimuth sine and Doppler (m/s), how many
    returns it merged and its strongest contributor (an index into the :class:`_Incident`)."""

    key: np.ndarray
    power: np.ndarray
    range: np.ndarray
    sine: np.ndarray
    doppler: np.ndarray
    merged: np.ndarray
    strongest: np.ndarray


def _incident(returns: Returns, radar_yaw: float, config: RadarConfig, rng: np.random.Generator) -> _Incident:
    """The radar equation with target fluctuation (one gamma draw per return, Swerling-like) and
    the antenna pattern on both legs."""
    c, s = math.cos(radar_yaw), math.sin(radar_yaw)

    def azimuth(u: np.ndarray) -> np.ndarray:
        return np.arctan2(-s * u[:, 0] + c * u[:, 1], c * u[:, 0] + s * u[:, 1])

    az_rx = azimuth(returns.arrive)
    az_tx = azimuth(returns.depart)
    range_m = returns.length / 2
    dof = np.where(returns.kind == Kind.PEDESTRIAN, config.clutter.pedestrian_dof, config.clutter.surface_dof)
    fluctuation = rng.gamma(dof, 1.0 / dof)
    snr = (
        config.snr_constant
        * returns.rcs
        * returns.gain
        * fluctuation
        * config.antenna_gain(az_tx)
        * config.antenna_gain(az_rx)
        / (returns.out_length**2 * returns.in_length**2)
    )
    doppler = _fold(-returns.range_rate, config.max_doppler)
    ok = (range_m < config.max_range) & (np.abs(az_rx) <= math.radians(config.fov_deg)) & (snr > 0)
    row = np.nonzero(ok)[0]
    return _Incident(row, range_m[row], az_rx[row], snr[row], doppler[row])


def _resolve(inc: _Incident, config: RadarConfig) -> _Cells:
    """Bin the returns into resolution cells and merge each cell's contributors.

    Each return lights its own range and Doppler bins and, through the windows' main lobes, the
    neighbouring ones (CFAR without peak grouping); Doppler bins are centred on multiples of the
    resolution, zero included, and wrap around.
    """
    dr, dv, ds = config.range_resolution, config.doppler_resolution, config.angle_cell
    threshold = 10 ** (config.detection_snr_db / 10)
    nd = int(round(2 * config.max_doppler / dv))
    # a neighbour too weak to be detected on its own adds nothing worth tracking: returns weaker
    # than that (weights are at most 1, give or take rounding) only light their nearest bins
    strong = inc.snr * (1 + 1e-9) >= 0.1 * threshold
    range_window = config.range_window if config.range_spread else None
    doppler_window = config.doppler_window if config.doppler_spread else None
    rbins, rw, r_near = _spread(inc.range / dr - 0.5, range_window, strong)
    dbins, dw, d_near = _spread((inc.doppler + config.max_doppler) / dv, doppler_window, strong)
    # returns x range bins x Doppler bins
    p_full = inc.snr[:, None, None] * rw[:, :, None] * dw[:, None, :]
    lit, ci, cj = np.nonzero((r_near[:, :, None] & d_near[:, None, :]) | (p_full >= 0.1 * threshold))
    rb = rbins[lit, ci]
    db = np.mod(dbins[lit, cj], nd)
    p = p_full[lit, ci, cj]
    sine = np.sin(inc.azimuth[lit])
    na = _angle_cells(config)
    ab = np.clip(np.floor((sine + 1.0) / ds).astype(np.int64), 0, na - 1)
    key = (rb * nd + db) * na + ab
    # a neighbour bin reports the edge of its own bin nearest to the target
    r_in_bin = np.clip(inc.range[lit], rb * dr, (rb + 1) * dr)
    v_centre = db * dv - config.max_doppler
    v_in_bin = v_centre + np.clip(_fold(inc.doppler[lit] - v_centre, config.max_doppler), -dv / 2, dv / 2)
    # cells in key order; the strongest contributor of each comes first in its cell
    order = np.lexsort((-p, key))
    from .kernels import merge_cells  # numba loads with the first radar frame, not with the package

    cell_key, power, means, merged, strongest = merge_cells(key, p, np.vstack([r_in_bin, sine, v_in_bin]), order)
    return _Cells(key=cell_key, power=power, range=means[0], sine=means[1], doppler=means[2], merged=merged, strongest=lit[strongest])


def _angle_cells(config: RadarConfig) -> int:
    return int(math.ceil(2.0 / config.angle_cell))


def _detected(cells: _Cells, config: RadarConfig) -> np.ndarray:
    """Indices of the cells the radar reports: above the detection threshold, passing CFAR, and
    among the few angle peaks per range-Doppler cell that angle processing resolves."""
    nd = int(round(2 * config.max_doppler / config.doppler_resolution))
    power = cells.power
    det = power >= 10 ** (config.detection_snr_db / 10)
    rd = cells.key // _angle_cells(config)
    if config.cfar_ratio_db > 0:
        det &= _cfar(rd, power, nd, config)
    # none buried in the sidelobes of the strongest: keep the strongest within the dynamic range
    rank_order = np.lexsort((-power, rd))
    rd_sorted = rd[rank_order]
    group_start = np.searchsorted(rd_sorted, rd_sorted, side="left")
    rank = np.empty(len(power), dtype=np.int64)
    rank[rank_order] = np.arange(len(power)) - group_start
    strongest = np.empty(len(power))
    strongest[rank_order] = power[rank_order][group_start]
    visible = power >= strongest * 10 ** (-config.angle_dynamic_range_db / 10)
    return np.nonzero(det & visible & (rank < config.max_angle_peaks))[0]


def _false_alarms(config: RadarConfig, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Poisson-many noise peaks uniform over range, azimuth sine and Doppler, just above the
    threshold: their range (m), sine, Doppler (m/s) and power (linear SNR)."""
    n = rng.poisson(config.clutter.false_alarms)
    sin_fov = math.sin(math.radians(config.fov_deg))
    return (
        rng.uniform(0.0, config.max_range, n),
        rng.uniform(-sin_fov, sin_fov, n),
        rng.uniform(-config.max_doppler, config.max_doppler, n),
        10 ** (config.detection_snr_db / 10) * (1.0 + rng.exponential(1.0, n)),
    )


def _measure(
    range_m: np.ndarray, sine: np.ndarray, doppler: np.ndarray, power: np.ndarray, config: RadarConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """Measured points ``[x, y, doppler, rcs_dbsm, snr_db]`` (float32, radar frame) of peaks at
    the given range, azimuth sine, Doppler and power."""
    dr, dv, ds = config.range_resolution, config.doppler_resolution, config.angle_cell
    n = len(range_m)
    # measurement noise shrinks with SNR (Cramer-Rao-like 1/sqrt(2 SNR) scaling)
    scale = 1.0 / np.sqrt(2.0 * power)
    r_meas = range_m + config.range_noise * dr * scale * rng.standard_normal(n)
    s_meas = np.clip(sine + config.angle_noise * ds * scale * rng.standard_normal(n), -1.0, 1.0)
    v_meas = _fold(doppler + config.doppler_noise * dv * scale * rng.standard_normal(n), config.max_doppler)
    az_meas = np.arcsin(s_meas)
    # the radar reports RCS as if the return came straight from where it appears
    gain2 = config.antenna_gain(az_meas) ** 2
    rcs = power * np.maximum(r_meas, dr) ** 4 / (config.snr_constant * np.maximum(gain2, 1e-6))
    columns = [r_meas * np.cos(az_meas), r_meas * np.sin(az_meas), v_meas, 10 * np.log10(rcs), 10 * np.log10(power)]
    return np.column_stack(columns).astype(np.float32)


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
    inc = _incident(returns, radar_yaw, config, rng)
    cells = _resolve(inc, config)
    keep = _detected(cells, config)
    fa_r, fa_s, fa_v, fa_p = _false_alarms(config, rng)
    points = _measure(
        np.concatenate([cells.range[keep], fa_r]),
        np.concatenate([cells.sine[keep], fa_s]),
        np.concatenate([cells.doppler[keep], fa_v]),
        np.concatenate([cells.power[keep], fa_p]),
        config,
        rng,
    )
    strongest = cells.strongest[keep]
    d = inc.row[strongest]
    n_fa = len(fa_r)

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
        n_merged=with_alarms(cells.merged[keep], np.int16, 0),
        true_range=np.concatenate([inc.range[strongest], fa_r]).astype(np.float32),
        true_azimuth=np.concatenate([inc.azimuth[strongest], np.arcsin(fa_s)]).astype(np.float32),
        true_doppler=np.concatenate([inc.doppler[strongest], fa_v]).astype(np.float32),
    )
