"""Reader of the Radar Ghost Dataset (Kraus et al., IROS 2021) h5 files into :class:`Recording` s.

Format as documented in https://github.com/flkraus/ghosts (``README.md``, ``label_convention.md``);
``docs/ghost.md`` says what was verified there and what is assumed. One h5 file is one sequence;
it holds two compound datasets, ``radar`` (one row per detection of either front radar) and
``lidar`` (one row per lidar point). Points come out in the dataset's car frame (x forward, y left,
m), which is documented as common to both radars, so ``Recording.radar_mount`` is the origin (at
``radar_height_m``).
:func:`split_by_scenario` splits sequences so that no scenario spans two splits.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from sim.dataset import DatasetError
from sim.poses import Mount
from sim.schema import FieldError, Schema, spec

from .base import Recording

__all__ = ["GhostConfig", "PRESETS", "decode_label", "read_ghost", "split_by_scenario"]

# documented mounting positions in the car frame: x, y, z (m), yaw (rad); the lidar is not rotated
RADAR_MOUNTS = {"left": (3.739, 0.658, 0.0305, 0.523599), "right": (3.739, -0.658, 0.0305, -0.523599)}
LIDAR_MOUNT = (3.739, -0.194, 0.2806)
SENSORS = ("left", "right")  # extra["sensor"] holds the index into this tuple

# What a label code can mean once decoded; GhostConfig has one id field per name.
CATEGORIES = ("background", "ignore", "noise", "sketchy", "other_class", "first", "second", "third",
              "third_other", "order_1_or_2", "order_2_or_3", "undecided", "undocumented")
_CAT = {name: i for i, name in enumerate(CATEGORIES)}
_ORDERS = (0, 1, 2, 3, 4, 6)  # documented values of the O digit (a 3-bit set of possible orders)
_CODE_RULE = ("0 (background), -1 (ignore), -2 (noise) or a 4-digit code CMTO with an optional minus "
              "sign: C class 1-5, M is_main 0-1, T type 0-3, O order in {0, 1, 2, 3, 4, 6}")
_TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
_SPLITS = ("train", "val", "test")
_MAIN_OBJECTS = ("ped", "cycl")  # the class part of the file names: the main object of each sequence
# ``mirror`` values that name no surface (the column is "only valid for certain multi bounce reflection")
_NO_MIRROR = ("", "none", "nan", "null")

_INT, _NUM, _STR, _BOOL = "iu", "iuf", "SUO", "biu"  # numpy dtype kinds a column may have
_KIND_TEXT = {_INT: "an integer column", _NUM: "a numeric column", _STR: "a string column",
              _BOOL: "a boolean column"}


@dataclass(frozen=True)
class GhostConfig(Schema):
    """How the reader maps and checks the dataset.

    Label fields are our class ids (``-1`` ignore, ``0`` none, ``1``-``3`` bounces; see
    ``docs/ghost.md`` for the table) for each decoded category of a ``label_id``:

    Attributes:
        background, ignore, noise: the special codes 0, -1 and -2.
        sketchy: negative 4-digit codes ("sketchy/unsure"); None decodes them like the positive code.
        other_class: objects whose class digit C is not in ``target_classes``.
        first: order 1 (real object). second: order 2, either type. third: type 2, order 3
            (radar -> wall -> object -> wall -> radar). third_other: order 3 of type 1, "1 or 2" or
            undecided. order_1_or_2, order_2_or_3: the ambiguous orders O = 3 and O = 6.
            undecided: order O = 0 (higher-order or random multipath, other objects' multipath).
            undocumented: codes outside the documented convention (e.g. 1152), unless
            ``strict_labels``; counted, and warned about once per file.
        strict_labels: raise on an undocumented code instead.
        target_classes: class digits treated as our targets (1 pedestrian, 2 cyclist, 3 car,
            4 large vehicle, 5 motorcycle).
        time_unit: unit of the ``frame_timestamp``/``timestamp`` columns, ``"s"``, ``"ms"``, ``"us"``,
            ``"ns"``, or ``"auto"``: the unit that puts the median frame step between 1 ms and 1 s.
        lidar_max_dt_s: a lidar point further in time than this from every radar frame is left out
            (counted); None: half the median radar frame step.
        mount_tolerance_m: if set, the car-frame ``x_cc, y_cc`` must agree with ``r_sc, phi_sc``
            put through the documented sensor mounts to within this (m).
        doppler_sign: factor on ``vr_sc`` to give our convention (approaching positive); the
            dataset does not document its sign, so 1 keeps it as stored.
        radar_height_m: height of the car-frame origin above the ground (m), which the dataset
            does not document (the radars sit at z = 0.0305 m in that frame).
        scenario_split: ``(val, test)`` fractions of the scenarios (or groups of
            ``scenario_groups``) for :func:`split_by_scenario`, applied by ``read_ghost`` in place
            of the folder splits; None keeps the dataset's own split.
        scenario_groups: scenarios that must share a split (e.g. ones where only the car position
            differs), each a tuple of ``scenario-xx`` names.
        split_seed: seed of that split.
    """

    background: int = spec(0, min=-1, max=5)
    ignore: int = spec(-1, min=-1, max=5)
    noise: int = spec(-1, min=-1, max=5)
    sketchy: int | None = spec(-1, min=-1, max=5)
    other_class: int = spec(-1, min=-1, max=5)
    first: int = spec(1, min=-1, max=5)
    second: int = spec(2, min=-1, max=5)
    third: int = spec(3, min=-1, max=5)
    third_other: int = spec(-1, min=-1, max=5)
    order_1_or_2: int = spec(-1, min=-1, max=5)
    order_2_or_3: int = spec(-1, min=-1, max=5)
    undecided: int = spec(-1, min=-1, max=5)
    undocumented: int = spec(-1, min=-1, max=5)
    strict_labels: bool = False
    target_classes: tuple[int, ...] = spec((1,), min_length=1, min=1, max=5)
    time_unit: str = spec("auto", choices=("auto", *_TIME_UNITS))
    lidar_max_dt_s: float | None = spec(None, gt=0.0)
    mount_tolerance_m: float | None = spec(None, min=0.0)
    doppler_sign: float = spec(1.0, choices=(1.0, -1.0))
    radar_height_m: float = spec(0.0, min=0.0, max=10.0)
    scenario_split: tuple[float, float] | None = spec(None, min=0.0)
    scenario_groups: tuple[tuple[str, ...], ...] = ()
    split_seed: int = 0

    def _check(self) -> None:
        for name in CATEGORIES:
            value = getattr(self, name)
            if not (isinstance(value, int) or (name == "sketchy" and value is None)):
                raise FieldError(name, f"expected a class id -1..5{' or None' if name == 'sketchy' else ''}, got {value!r}")
        if self.scenario_split is not None and not sum(self.scenario_split) < 1:
            raise FieldError("scenario_split", f"expected (val, test) fractions with val + test < 1, got {list(self.scenario_split)}")
        grouped = [name for group in self.scenario_groups for name in group]
        if len(grouped) != len(set(grouped)):
            raise FieldError("scenario_groups", f"expected each scenario in one group at most, got {self.scenario_groups!r}")

    def id_table(self) -> np.ndarray:
        """(len(CATEGORIES),) int64: our id for each category (``sketchy`` None is never looked up)."""
        return np.array([-1 if getattr(self, c) is None else getattr(self, c) for c in CATEGORIES], dtype=np.int64)


def _categorize(codes: np.ndarray, decode_sketchy: bool, target_classes: tuple[int, ...],
                where: str = "label_id", strict: bool = False) -> np.ndarray:
    """(N,) int8 index into CATEGORIES of each label code; undocumented codes are category
    ``undocumented`` (with a warning), or a DatasetError if ``strict``."""
    codes = np.asarray(codes)
    if codes.dtype.kind not in _INT:
        raise DatasetError(f"{where}: dtype {codes.dtype}; expected integer label codes")
    codes = codes.astype(np.int64)
    a = np.abs(codes)
    c, m, t, o = a // 1000 % 10, a // 100 % 10, a // 10 % 10, a % 10
    special = (codes == 0) | (codes == -1) | (codes == -2)
    four = (a >= 1000) & (a <= 9999)
    valid = special | (four & (c >= 1) & (c <= 5) & (m <= 1) & (t <= 3) & np.isin(o, _ORDERS))
    if not valid.all():
        text = (f"{where}: {int((~valid).sum())} rows have undocumented label codes "
                f"{np.unique(codes[~valid])[:8].tolist()}")
        if strict:
            raise DatasetError(f"{text}; expected {_CODE_RULE}")
        warnings.warn(f"{text}: counted as ignored['undocumented'] (GhostConfig.strict_labels raises)",
                      UserWarning, stacklevel=3)
    cat = np.full(codes.shape, _CAT["undecided"], dtype=np.int8)
    cat[o == 1] = _CAT["first"]
    cat[o == 2] = _CAT["second"]
    cat[(o == 4) & (t == 2)] = _CAT["third"]
    cat[(o == 4) & (t != 2)] = _CAT["third_other"]
    cat[o == 3] = _CAT["order_1_or_2"]
    cat[o == 6] = _CAT["order_2_or_3"]
    # the convention's own rule: an undecided type or order makes the whole code undecided
    cat[(t == 0) | (o == 0)] = _CAT["undecided"]
    # precedence: the tags below override what the digits say
    cat[~np.isin(c, target_classes)] = _CAT["other_class"]
    if not decode_sketchy:
        cat[codes < -2] = _CAT["sketchy"]
    cat[codes == 0] = _CAT["background"]
    cat[codes == -1] = _CAT["ignore"]
    cat[codes == -2] = _CAT["noise"]
    cat[~valid] = _CAT["undocumented"]
    return cat


def decode_label(codes: np.ndarray, config: GhostConfig | None = None) -> np.ndarray:
    """Our class ids (int64, same shape) of the dataset's ``label_id`` codes.

    Raises:
        DatasetError: non-integer codes, or with ``strict_labels`` a code outside the documented
            convention.
    """
    config = config or GhostConfig()
    cat = _categorize(codes, config.sketchy is None, config.target_classes, strict=config.strict_labels)
    return config.id_table()[cat]


def _column(arr: np.ndarray, name: str, kinds: str, where: str, finite: bool = True) -> np.ndarray:
    """Column ``name`` of a struct array, checked for presence, dtype kind and (numbers) finiteness."""
    if name not in arr.dtype.names:
        raise DatasetError(f"{where} has no column {name!r}; expected {_KIND_TEXT[kinds]} {name!r} "
                           f"(columns present: {list(arr.dtype.names)})")
    col = arr[name]
    if col.dtype.kind not in kinds or col.ndim != 1:
        raise DatasetError(f"{where} column {name!r} has dtype {col.dtype} and shape {col.shape}; "
                           f"expected {_KIND_TEXT[kinds]} of one value per row")
    if finite and col.dtype.kind == "f" and not np.isfinite(col).all():
        raise DatasetError(f"{where} column {name!r} has {int((~np.isfinite(col)).sum())} non-finite "
                           f"values; expected finite numbers")
    return col


def _strings(col: np.ndarray) -> tuple[list[str], np.ndarray]:
    """The distinct values of a string column (fixed or variable-length) and each row's index into them."""
    values, inverse = np.unique(col, return_inverse=True)
    return [v.decode() if isinstance(v, bytes) else str(v) for v in values.tolist()], inverse.reshape(-1)


def _sensor_index(col: np.ndarray, where: str) -> np.ndarray:
    """(N,) int8 index into SENSORS of the ``sensor`` column."""
    names, inverse = _strings(col)
    unknown = [n for n in names if n not in SENSORS]
    if unknown:
        raise DatasetError(f"{where} column 'sensor' has values {unknown}; expected one of {list(SENSORS)}")
    return np.array([SENSORS.index(n) for n in names], dtype=np.int8)[inverse]


def _mirror_index(col: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    """Names of the reflecting surfaces in the ``mirror`` column and each row's index into them
    (int16, -1 where the row names none)."""
    names, inverse = _strings(col)
    named = np.array([n.strip().lower() not in _NO_MIRROR for n in names], dtype=bool)
    lookup = np.where(named, np.cumsum(named) - 1, -1).astype(np.int16)
    return tuple(n.strip() for n, keep in zip(names, named) if keep), lookup[inverse]


def _mirror_descriptions(path: Path) -> dict[str, str] | None:
    """The sequence's ``<name>_mirrors.json`` of the dataset's ``mirrors.zip`` (surface name ->
    description), beside the file or in a ``mirrors`` folder beside it or up to two folders up."""
    name = f"{path.stem}_mirrors.json"
    for folder in list(path.parents)[:3]:
        for file in (folder / name, folder / "mirrors" / name):
            if not file.is_file():
                continue
            try:
                data = json.loads(file.read_text())
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
                raise DatasetError(f"{file}: not readable JSON ({err}); expected surface names and descriptions") from err
            if not isinstance(data, dict) or not all(isinstance(v, str) for v in data.values()):
                raise DatasetError(f"{file}: expected an object of surface name -> description strings")
            return data
    return None


def _time_scale(frame_times: np.ndarray, unit: str, where: str) -> tuple[float, str]:
    """Seconds per stored time unit: ``unit`` itself, or inferred from the median frame step."""
    if unit != "auto":
        return _TIME_UNITS[unit], unit
    steps = np.diff(frame_times)
    steps = steps[steps > 0]
    if not len(steps):
        raise DatasetError(f"{where} column 'frame_timestamp': fewer than two distinct frame times to infer "
                           f"its unit from; expected GhostConfig.time_unit set to one of {list(_TIME_UNITS)}")
    step = float(np.median(steps))
    for name, scale in _TIME_UNITS.items():
        # the candidate ranges are a factor 1000 apart, so at most one unit fits
        if 1e-3 <= step * scale < 1.0:
            return scale, name
    raise DatasetError(f"{where} column 'frame_timestamp': median frame step {step:g} fits no unit; expected "
                       f"a radar cycle of 1 ms to 1 s, or GhostConfig.time_unit set explicitly")


def _load(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The ``radar`` and ``lidar`` struct arrays of one file, read into memory."""
    try:
        with h5py.File(path, "r") as f:
            out = []
            for name in ("radar", "lidar"):
                if name not in f:
                    raise DatasetError(f"{path}: no dataset {name!r}; expected datasets 'radar' and 'lidar' "
                                       f"(members present: {sorted(f.keys())})")
                ds = f[name]
                if not isinstance(ds, h5py.Dataset) or ds.dtype.names is None or ds.ndim != 1:
                    raise DatasetError(f"{path}: {name!r} is {ds!r}; expected a 1-d compound (struct) dataset")
                out.append(ds[()])
    except OSError as e:
        # h5py raises OSError for files that are not HDF5, truncated or unreadable
        raise DatasetError(f"{path}: cannot read as HDF5 ({e}); expected a Radar Ghost Dataset h5 file") from e
    return out[0], out[1]


def _lidar_car_frame(lidar: np.ndarray, where: str) -> tuple[np.ndarray, str]:
    """(M, 3) lidar points in the car frame (m) and the dataset version their columns imply."""
    names = lidar.dtype.names
    if all(f"{a}_cc" in names for a in "xyz"):
        cols, version, shift = ("x_cc", "y_cc", "z_cc"), "1.1", np.zeros(3)
    elif all(f"{a}_sc" in names for a in "xyz"):
        # v1.0 stores the lidar frame, documented as the car frame shifted to the mount (no rotation)
        cols, version, shift = ("x_sc", "y_sc", "z_sc"), "1.0", np.array(LIDAR_MOUNT)
    else:
        raise DatasetError(f"{where} has neither columns 'x_cc', 'y_cc', 'z_cc' (v1.1) nor 'x_sc', 'y_sc', "
                           f"'z_sc' (v1.0); columns present: {list(names)}")
    xyz = np.column_stack([_column(lidar, c, _NUM, where, finite=False) for c in cols]).astype(np.float64)
    return xyz + shift, version


def _align_lidar(frame_times: np.ndarray, lidar_times: np.ndarray, max_dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Nearest radar frame (M,) of each lidar time (s) and whether it lies within ``max_dt`` of it."""
    hi = np.clip(np.searchsorted(frame_times, lidar_times), 0, len(frame_times) - 1)
    lo = np.maximum(hi - 1, 0)
    # ties go to the earlier frame
    k = np.where(np.abs(lidar_times - frame_times[lo]) <= np.abs(frame_times[hi] - lidar_times), lo, hi)
    return k, np.abs(frame_times[k] - lidar_times) <= max_dt


def _name_parts(path: Path) -> tuple[str | None, str | None, tuple[str, ...] | None]:
    """Split (from the parent folder, else ``..._split.h5``), scenario (``scenario-xx_...``) and
    main objects (the ``ped``/``cycl`` part before the split: one, or one per overlaid sequence)."""
    tokens = path.stem.split("_")
    # the folder first: the dataset's README lists files named *_train.h5 inside virtual/val/
    split = path.parent.name if path.parent.name in _SPLITS else (tokens[-1] if tokens[-1] in _SPLITS else None)
    layout = tokens[0] if tokens[0].startswith("scenario-") else None
    main = tuple(tokens[-2].split("-")) if len(tokens) > 2 else ()
    return split, layout, main if main and set(main) <= set(_MAIN_OBJECTS) else None


def _read_file(path: Path, config: GhostConfig) -> Recording:
    radar, lidar = _load(path)
    where = f"{path}: dataset 'radar'"
    if not len(radar):
        raise DatasetError(f"{where} has no rows; expected at least one radar detection")
    frame = _column(radar, "frame", _INT, where)
    order = np.argsort(frame, kind="stable")  # frame order, file order within a frame
    frame = frame[order]
    stamp = _column(radar, "frame_timestamp", _NUM, where)[order].astype(np.float64)
    sensor = _sensor_index(_column(radar, "sensor", _STR, where)[order], where)
    x, y, vr, amp = (_column(radar, c, _NUM, where)[order].astype(np.float64)
                     for c in ("x_cc", "y_cc", "vr_sc", "amp"))
    codes = _column(radar, "label_id", _INT, where)[order].astype(np.int64)
    cat = _categorize(codes, config.sketchy is None, config.target_classes, f"{where} column 'label_id'",
                      config.strict_labels)
    labels = config.id_table()[cat]

    frame_ids, starts = np.unique(frame, return_index=True)
    offsets = np.append(starts, len(frame)).astype(np.int64)
    raw_times = np.minimum.reduceat(stamp, starts)
    if np.any(np.diff(raw_times) < 0):
        raise DatasetError(f"{where} column 'frame_timestamp' decreases while 'frame' increases; "
                           f"expected frame times in frame order")
    scale, unit = _time_scale(raw_times, config.time_unit, where)
    time = raw_times * scale

    residual = _mount_residual(radar, order, sensor, x, y, config, where)
    lidar_points, lidar_offsets, version, max_dt, skipped = _lidar_scans(lidar, time, scale, config, f"{path}: dataset 'lidar'")
    ignored = dict(zip(CATEGORIES, np.bincount(cat[labels == -1], minlength=len(CATEGORIES)).tolist())) | skipped
    extra = {
        "ignored": ignored,
        "version": version,
        "kind": "virtual" if "original_uuid" in radar.dtype.names else "original",
        "frame": frame_ids.astype(np.int64),
        "sensor": sensor,
        "label_code": codes,
        "time_unit": unit,
        "lidar_max_dt_s": max_dt,
        "mount_residual_m": residual,
        "sensor_mounts": np.array([[RADAR_MOUNTS[s][0], RADAR_MOUNTS[s][1], RADAR_MOUNTS[s][3]] for s in SENSORS]),
        "lidar_mount": np.array(LIDAR_MOUNT),
    }
    if "instance_id" in radar.dtype.names:
        extra["instance_id"] = _column(radar, "instance_id", _INT, where)[order].astype(np.int64)
    if "group" in radar.dtype.names:
        extra["group"] = _column(radar, "group", _BOOL, where)[order].astype(bool)
    if "mirror" in radar.dtype.names:
        extra["mirror_names"], extra["mirror"] = _mirror_index(_column(radar, "mirror", _STR, where)[order])
        descriptions = _mirror_descriptions(path)
        if descriptions is not None:
            extra["mirror_descriptions"] = descriptions

    split, layout, main = _name_parts(path)
    extra["main_objects"] = main
    return Recording(
        name=path.name, ego=None, split=split, layout=layout, time=time, offsets=offsets,
        points=np.column_stack([x, y, config.doppler_sign * vr, amp]), labels=labels,
        odometry=None, pose=None, radar_mount=Mount(z=config.radar_height_m),
        lidar_offsets=lidar_offsets, lidar_points=lidar_points, extra=extra,
    )


def _mount_residual(radar: np.ndarray, order: np.ndarray, sensor: np.ndarray, x: np.ndarray, y: np.ndarray,
                    config: GhostConfig, where: str) -> float | None:
    """How far (m) the car-frame points lie from their sensor-frame range and azimuth taken
    through the documented mounts (None: the file has no sensor-frame columns); more than
    ``config.mount_tolerance_m`` is an error."""
    if "r_sc" not in radar.dtype.names or "phi_sc" not in radar.dtype.names:
        return None
    mounts = np.array([RADAR_MOUNTS[s] for s in SENSORS])[sensor]  # N x [x, y, z, yaw]
    r = _column(radar, "r_sc", _NUM, where)[order]
    azimuth = mounts[:, 3] + _column(radar, "phi_sc", _NUM, where)[order]
    residual = float(np.max(np.hypot(mounts[:, 0] + r * np.cos(azimuth) - x, mounts[:, 1] + r * np.sin(azimuth) - y)))
    if config.mount_tolerance_m is not None and residual > config.mount_tolerance_m:
        raise DatasetError(f"{where} columns 'x_cc', 'y_cc' differ from 'r_sc', 'phi_sc' through the "
                           f"documented sensor mounts by up to {residual:.3f} m; expected at most "
                           f"{config.mount_tolerance_m} m")
    return residual


def _lidar_scans(lidar: np.ndarray, time: np.ndarray, scale: float, config: GhostConfig,
                 where: str) -> tuple[np.ndarray, np.ndarray, str, float, dict[str, int]]:
    """The lidar points (car frame) of each radar frame time and their offsets, the file's
    version, the largest time offset matched (s) and the points left out by reason."""
    xyz, version = _lidar_car_frame(lidar, where)
    stamp = _column(lidar, "timestamp", _NUM, where, finite=False).astype(np.float64) * scale
    finite = np.isfinite(xyz).all(axis=1) & np.isfinite(stamp)
    if config.lidar_max_dt_s is not None:
        max_dt = config.lidar_max_dt_s
    else:
        max_dt = 0.5 * float(np.median(np.diff(time))) if len(time) > 1 else np.inf
    k, near = _align_lidar(time, stamp[finite], max_dt)
    rows = np.flatnonzero(finite)[near]
    counts = np.bincount(k[near], minlength=len(time))
    points = xyz[rows][np.argsort(k[near], kind="stable")]
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return points, offsets, version, max_dt, {"lidar_nonfinite": int((~finite).sum()), "lidar_unmatched": int((~near).sum())}


def read_ghost(path: str | Path, config: GhostConfig | None = None) -> list[Recording]:
    """One :class:`Recording` per Radar Ghost Dataset h5 file.

    Args:
        path: one ``.h5`` file, or a directory searched recursively for them (sorted by path).
        config: label mapping and checks; defaults to ``GhostConfig()``.

    Returns:
        Sequences with points ``[x_cc, y_cc, doppler_sign * vr_sc, amp]`` in the car frame (m, m/s,
        amplitude as stored), time in s, lidar points (car frame, m) grouped by nearest radar frame.

    Raises:
        DatasetError: a missing path, an unreadable file, a missing dataset or column, a column of
            the wrong type, a non-finite radar value or (``strict_labels``) an undocumented label
            code; the message names the file and the field.
    """
    config = config or GhostConfig()
    path = Path(path)
    if path.is_dir():
        files = sorted(path.rglob("*.h5"))
        if not files:
            raise DatasetError(f"{path}: no .h5 files; expected Radar Ghost Dataset sequences (*.h5)")
    elif path.is_file():
        files = [path]
    else:
        raise DatasetError(f"{path}: no such file or directory; expected a .h5 file or a directory of them")
    sequences = [_read_file(f, config) for f in files]
    if config.scenario_split is not None:
        split_by_scenario(sequences, *config.scenario_split, seed=config.split_seed, together=config.scenario_groups)
    return sequences


# Named configurations. Cyclists are the main object of 55 of the 111 original sequences, with
# multipath labels as detailed as the pedestrians': "vru" keeps both as targets.
PRESETS = {"pedestrian": GhostConfig(), "vru": GhostConfig(target_classes=(1, 2))}


def split_by_scenario(sequences: list[Recording], val: float = 0.15, test: float = 0.2, seed: int = 0,
                      together: tuple[tuple[str, ...], ...] = ()) -> dict[str, str]:
    """Set ``split`` of every sequence so that each scenario (``layout``), and each group of
    scenarios in ``together``, lies in one split, as the dataset's README asks of other splits.

    The groups (a scenario alone, or a ``together`` tuple) are shuffled with ``seed``; the first
    ``round(test * n)`` of the n groups go to ``"test"``, the next ``round(val * n)`` to ``"val"``,
    the rest to ``"train"``.

    Returns:
        The split of each scenario.
    """
    if not (val >= 0 and test >= 0 and val + test < 1):
        raise ValueError(f"val, test = {val}, {test}: expected fractions >= 0 with val + test < 1")
    unnamed = [s.name for s in sequences if s.layout is None]
    if unnamed:
        raise DatasetError(f"{unnamed[0]}: no scenario in the file name (scenario-xx_...); expected every "
                           "sequence to name its scenario to split by scenario")
    group_of = {name: "+".join(group) for group in together for name in group}
    groups = sorted({group_of.get(s.layout, s.layout) for s in sequences})
    n_test, n_val = round(test * len(groups)), round(val * len(groups))
    rank = np.empty(len(groups), dtype=np.int64)
    rank[np.random.default_rng(seed).permutation(len(groups))] = np.arange(len(groups))
    split_of = {g: "test" if r < n_test else "val" if r < n_test + n_val else "train" for g, r in zip(groups, rank)}
    for seq in sequences:
        seq.split = split_of[group_of.get(seq.layout, seq.layout)]
    return {s.layout: s.split for s in sequences}
