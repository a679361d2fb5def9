"""The NLOS window from the physics: when a hidden pedestrian is first seen through reflections,
and how long before it steps into the radar's line of sight.

Per frame and pedestrian the simulator knows whether the radar sees part of the body
(:attr:`sim.simulator.PedestrianTruth.los`) and whether a detection after CFAR comes from this
pedestrian by at least one wall bounce (*NLOS-observed*, from the detections' provenance). Per
pedestrian that gives ``t_emerge`` (the first frame in line of sight) and ``t_first_nlos`` (the
first NLOS-observed frame while still hidden); the physical NLOS lead is their difference (or,
for a pedestrian the radar never sees directly before the run ends, the time from its first NLOS
observation to the end). Line of sight counts only inside the radar's azimuth field of view: a
pedestrian beside a turning car is out of sight though nothing stands between them.
Times in seconds from the scenario's start; NaN where the event never happens in the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from .geometry import cross2, mirror

if TYPE_CHECKING:
    from .scene import Reflectors
    from .simulator import Simulator

__all__ = ["nlos_observed", "observation_times", "leads", "lead_summary", "Window", "sight", "measure_window",
           "reflected_paths", "frame_limits", "window_limit", "window_check", "PRECHECK_MARGIN_DB", "BODY_REACH", "LIMITS"]

#: How far (dB) above its mean a fluctuating return may rise: the link-budget pre-check keeps a
#: scenario whose best reflected path falls short of the detection threshold by less than this
#: (a Swerling I draw exceeds 10x its mean with probability e^-10).
PRECHECK_MARGIN_DB = 10.0
#: How far (m) a body's scatter points reach from its hip centre, with room to spare: the
#: pre-check tests the centre and widens every test by this much.
BODY_REACH = 0.6
#: What can rule a frame's NLOS observation out, in the order :func:`frame_limits` tests them.
LIMITS = ("range", "field of view", "SNR")


def nlos_observed(offsets: np.ndarray, instance: np.ndarray, order: np.ndarray, n_pedestrians: int) -> np.ndarray:
    """(F, P) whether frame ``k`` holds a detection of pedestrian ``i`` with at least one
    reflection: ``instance == i`` and ``order >= 2`` (the body, then a wall) among the points of
    the ragged frames ``offsets`` (F + 1,)."""
    n_frames = len(offsets) - 1
    frame = np.repeat(np.arange(n_frames), np.diff(offsets))
    hit = (np.asarray(instance) >= 0) & (np.asarray(order) >= 2)
    out = np.zeros((n_frames, n_pedestrians), dtype=bool)
    out[frame[hit], np.asarray(instance)[hit]] = True
    return out


def observation_times(time: np.ndarray, los: np.ndarray, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(t_first_nlos, t_emerge)`` (P,) each: the first NLOS-observed frame before the first
    line-of-sight frame, and that first line-of-sight frame (s; NaN: never in the run), from the
    frame times (F,) and the (F, P) flags."""
    time = np.asarray(time, dtype=np.float64)
    los, observed = np.asarray(los, dtype=bool), np.asarray(observed, dtype=bool)
    n_frames = len(time)
    emerge = np.where(los.any(axis=0), np.argmax(los, axis=0), n_frames)
    hidden_seen = observed & (np.arange(n_frames)[:, None] < emerge[None, :])
    first = np.where(hidden_seen.any(axis=0), np.argmax(hidden_seen, axis=0), n_frames)
    padded = np.append(time, np.nan)
    return padded[first], padded[emerge]


def leads(t_first_nlos: np.ndarray, t_emerge: np.ndarray, t_end: np.ndarray | float) -> np.ndarray:
    """(P,) the physical NLOS lead (s): from the first NLOS observation to the emergence, or to
    ``t_end`` (the end of the run: a conflict run ends just before the would-be contact) for a
    pedestrian the radar never sees directly; NaN for one never NLOS-observed while hidden."""
    first, emerge = np.asarray(t_first_nlos, float), np.asarray(t_emerge, float)
    return np.where(np.isfinite(emerge), emerge, t_end) - first


def lead_summary(lead: np.ndarray) -> dict:
    """``count`` pedestrians, ``never_observed`` (the share with no NLOS observation while hidden)
    and the ``median``, ``p10`` and ``p90`` lead (s) of the others (NaN where none)."""
    lead = np.asarray(lead, dtype=np.float64)
    seen = lead[np.isfinite(lead)]
    n = len(lead)
    out = {"count": n, "observed": int(len(seen)), "never_observed": float(1 - len(seen) / n) if n else float("nan")}
    for name, q in (("median", 50), ("p10", 10), ("p90", 90)):
        out[name] = float(np.percentile(seen, q)) if len(seen) else float("nan")
    return out


@dataclass(frozen=True)
class Window:
    """One pedestrian's NLOS window in one simulated scenario (s; NaN: never), its NLOS-observed
    hidden frames, and how many frames the scenario has and how many were traced in full."""

    t_first_nlos: float
    t_emerge: float
    lead: float
    nlos_frames: int
    frames: int
    traced: int


def sight(sim: Simulator, pedestrian: int, until_emerged: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(F,) each: whether the radar sees ``pedestrian`` directly (:meth:`Simulator.line_of_sight`)
    and whether it stands within the radar's range (+1 m) in each frame of the scenario.
    ``until_emerged``: stop at the first frame in line of sight (all a window depends on); the
    frames after it are not computed and read as in sight and in range."""
    times = sim.frame_times()
    track = sim.pedestrians[pedestrian].trajectory
    los = np.zeros(len(times), dtype=bool)
    near = np.zeros(len(times), dtype=bool)
    for k, t in enumerate(times):
        position, yaw, _ = sim.ego.radar_state(t)
        sc, occluder = sim.scatterers(t, position)
        los[k] = sim.line_of_sight(position, yaw, sc, occluder)[pedestrian]
        near[k] = np.linalg.norm(track.state(np.array(t))[0] - position[:2]) < sim.config.radar.max_range + 1.0
        if until_emerged and los[k]:
            los[k:] = near[k:] = True
            break
    return los, near


def measure_window(sim: Simulator, pedestrian: int, frame_rng: Callable[[int], np.random.Generator],
                   known: tuple[np.ndarray, np.ndarray] | None = None, candidates: np.ndarray | None = None) -> Window:
    """The window of ``pedestrian`` in ``sim``'s scenario: its line of sight in every frame, then
    the full radar chain (frame ``k`` drawn from ``frame_rng(k)``, as a dataset draws it) in the
    frames before it emerges where it is within the radar's range; further away, or after it
    emerged, nothing can change its window. ``known``: :func:`sight` of it, if already computed;
    ``candidates`` (F,): the only frames that may show it (:func:`frame_limits` ``== 0``), the
    others are not traced."""
    times = sim.frame_times()
    los, near = known if known is not None else sight(sim, pedestrian)
    emerge = int(np.argmax(los)) if los.any() else len(times)
    seen = np.zeros(len(times), dtype=bool)
    traced = np.flatnonzero(near[:emerge] & (True if candidates is None else np.asarray(candidates, bool)[:emerge]))
    for k in traced:
        d = sim.frame(times[k], frame_rng(int(k))).detections
        seen[k] = nlos_observed(np.array([0, len(d)]), d.instance, d.order, len(sim.pedestrians))[0, pedestrian]
    first, emerged = observation_times(times, los[:, None], seen[:, None])
    end = float(times[-1] + 1.0 / sim.config.radar.frame_rate_hz) if len(times) else 0.0
    return Window(float(first[0]), float(emerged[0]), float(leads(first, emerged, end)[0]), int(seen.sum()), len(times),
                  len(traced))


def reflected_paths(radar_xy: np.ndarray, target_xy: np.ndarray, reflectors: Reflectors, gain: np.ndarray,
                    slack: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every one-way path from the radar to the target by one or two specular reflections on the
    (one-sided) reflectors, by the image method and without occlusion (an upper bound on what
    the tracer finds), for T radar/target pairs (T, 2): length (T, n) m, the unit direction
    (T, n, 2) from the radar to its first reflection point, and the product of the reflections'
    power coefficients (T, n); paths that do not exist have length inf. ``slack`` (m) lengthens
    every reflector at both ends: a body's other points reflect where its centre's path misses
    the wall's end."""
    p0, p1, nrm = reflectors.p0, reflectors.p1, reflectors.normal
    r = np.asarray(radar_xy, float)[:, None, :]
    q = np.asarray(target_xy, float)[:, None, :]

    def front(x, k):  # (T, K) whether points x (T, 1 or K, 2) face reflectors k
        return np.sum((x - p0[k]) * nrm[k], axis=-1) > 1e-9

    extra = slack / np.maximum(np.linalg.norm(p1 - p0, axis=1), 1e-12)

    def hit(a, b, k):  # where segment a -> b (T, K, 2) crosses reflector k: the point, and whether inside both
        d, e = b - a, p1[k] - p0[k]
        den = cross2(d, e)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = cross2(p0[k] - a, e) / den
            u = cross2(p0[k] - a, d) / den
        ok = (np.abs(den) > 1e-12) & (s > 1e-9) & (s < 1 - 1e-9) & (u >= -extra[k]) & (u <= 1 + extra[k])
        return a + np.nan_to_num(s)[..., None] * d, ok

    n = len(p0)
    one = np.arange(n)
    img1 = mirror(r, p0, nrm)  # T x n x 2
    pt1, ok1 = hit(img1, np.broadcast_to(q, img1.shape), one)
    ok1 &= front(r, one) & front(q, one)
    len1 = np.where(ok1, np.linalg.norm(q - img1, axis=-1), np.inf)
    # two reflections, on a then b: the radar's image across a, then that image across b
    a, b = (m.ravel() for m in np.meshgrid(one, one, indexing="ij"))
    keep = a != b
    a, b = a[keep], b[keep]
    img2 = mirror(img1[:, a], p0[b], nrm[b])
    pt2b, okb = hit(img2, np.broadcast_to(q, img2.shape), b)
    pt2a, oka = hit(img1[:, a], pt2b, a)
    ok2 = okb & oka & front(r, a) & front(pt2b, a) & front(pt2a, b) & front(q, b)
    len2 = np.where(ok2, np.linalg.norm(q - img2, axis=-1), np.inf)
    first = np.concatenate([pt1, pt2a], axis=1) - r
    unit = first / np.maximum(np.linalg.norm(first, axis=-1, keepdims=True), 1e-12)
    g = np.concatenate([np.broadcast_to(gain, len1.shape), np.broadcast_to(gain[a] * gain[b], len2.shape)], axis=1)
    return np.concatenate([len1, len2], axis=1), unit, g


def frame_limits(sim: Simulator, pedestrian: int, times: np.ndarray, margin_db: float = PRECHECK_MARGIN_DB) -> np.ndarray:
    """(F,) for each of ``times`` (s), what rules out that ``pedestrian`` is NLOS-observed in that
    frame, by geometry and link budget: 0 where it may be, else ``1 +`` the index in
    :data:`LIMITS` of the first test it fails. Optimistic in every respect, so that it never rules
    out a frame the simulation would see it in: the return leg arrives by one or two reflections
    (:func:`reflected_paths`, no occlusion) inside the field of view, the outbound leg is the
    straight line (the shortest and strongest there can be, full antenna gain), the whole body's
    RCS, and ``margin_db`` for the fluctuation; the body is its hip centre give or take
    :data:`BODY_REACH` (reflectors that long more at each end, ranges that much shorter, arrival
    angles by as much as that offset turns them)."""
    times = np.asarray(times, dtype=np.float64)
    codes = np.ones(len(times), dtype=np.int64)
    if not len(times):
        return codes
    radar_cfg = sim.config.radar
    states = [sim.ego.radar_state(t) for t in times]
    radar_xy = np.array([s[0][:2] for s in states]).reshape(-1, 2)
    yaw = np.array([s[1] for s in states])
    target = sim.pedestrians[pedestrian].trajectory.state(times)[0].reshape(-1, 2)
    reflectors = sim.scene.reflectors
    gain = sim.scene.material_params[reflectors.material_id, 0]
    length, unit, g = reflected_paths(radar_xy, target, reflectors, gain, slack=BODY_REACH)
    direct = np.linalg.norm(target - radar_xy, axis=1)[:, None]
    in_range = (length + direct) / 2 - BODY_REACH <= radar_cfg.max_range
    az = np.arctan2(unit[..., 1], unit[..., 0]) - yaw[:, None]
    # a point BODY_REACH off the centre moves the first reflection by about as much along the wall
    turn = np.arcsin(np.clip(BODY_REACH / np.maximum(length, 1e-9), 0.0, 1.0)) * 2
    inside = in_range & (np.abs(np.angle(np.exp(1j * az))) <= math.radians(radar_cfg.fov_deg) + turn)
    quality = np.where(inside, g / (np.maximum(length, 1e-9) ** 2 * direct**2), 0.0).max(axis=1, initial=0.0)
    rcs = 10 ** (sim.pedestrians[pedestrian].spec.rcs_dbsm / 10)
    with np.errstate(divide="ignore"):
        snr_db = 10 * np.log10(radar_cfg.snr_constant * rcs * quality)
    strong = snr_db + margin_db >= radar_cfg.detection_snr_db
    codes[in_range.any(axis=1)] = 2
    codes[inside.any(axis=1)] = 3
    codes[inside.any(axis=1) & strong] = 0
    return codes


def _limit(codes: np.ndarray) -> str | None:
    """The limit that rules out every frame of ``codes`` (:func:`frame_limits`): the furthest test
    any frame passed decides which one stopped them all; None where a frame passes every test."""
    return None if (codes == 0).any() else LIMITS[int(codes.max()) - 1]


def window_limit(sim: Simulator, pedestrian: int, margin_db: float = PRECHECK_MARGIN_DB,
                 known: tuple[np.ndarray, np.ndarray] | None = None, codes: np.ndarray | None = None) -> str | None:
    """A cheap check of whether ``pedestrian`` can be NLOS-observed at all in ``sim``'s scenario:
    None where it may be, else the limit that rules it out in every frame before it emerges
    (:meth:`Simulator.line_of_sight`): ``"never hidden"`` or one of :data:`LIMITS`, by
    :func:`frame_limits`. ``known``: :func:`sight` of it, ``codes``: :func:`frame_limits` of every
    frame, if already computed."""
    times = sim.frame_times()
    los, _ = known if known is not None else sight(sim, pedestrian)
    emerge = int(np.argmax(los)) if los.any() else len(times)
    if emerge == 0:
        return "never hidden"
    codes = frame_limits(sim, pedestrian, times[:emerge], margin_db) if codes is None else codes[:emerge]
    return _limit(codes)


def window_check(config, seed: int, index: int) -> Callable:
    """What the sampler checks a conflict scenario's window with (``nlos_lead_s``): a function of
    the scenario that gives the limit of :func:`window_limit` where the pre-check rules the window
    out, else the :class:`Window` its conflict pedestrian has in the dataset scenario ``index`` of
    ``seed`` (the same simulator and frame seeds as :func:`sim.generate.simulate_scenario`, so the
    written file holds exactly this window). ``config``: the :class:`sim.simulator.SimulationConfig`."""
    from .simulator import Simulator

    def check(scenario) -> str | Window:
        sim = Simulator(scenario, config, seed=seed * 100_003 + index)
        i = scenario.conflict.pedestrian
        codes = frame_limits(sim, i, sim.frame_times())
        if _limit(codes) is not None:  # no frame of the whole run could show it: no need for its line of sight
            return _limit(codes)
        seen = sight(sim, i, until_emerged=True)
        limit = window_limit(sim, i, known=seen, codes=codes)
        if limit is not None:
            return limit
        return measure_window(sim, i, lambda k: np.random.default_rng([seed, index, 1, k]), known=seen, candidates=codes == 0)

    return check
