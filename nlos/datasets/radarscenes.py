"""Reader of the RadarScenes data set (Schumann et al. 2021) into :class:`Recording` s.

A sequence folder ``sequence_N/`` holds ``radar_data.h5`` (compound datasets ``radar_data``, one
row per detection, and ``odometry``, one row per ego state), ``scenes.json`` (one *scene* per scan
of one of the four unsynchronised radars: its timestamp as the key, ``sensor_id``,
``radar_indices`` ``[start, end)`` into ``radar_data`` and the nearest camera ``image_name``) and
``camera/*.jpg``. Scans are grouped into frames by a time window; points stay in the car frame
(x forward, y left, origin at the rear-axle centre). Per-point predictions go back out as the
official uuid-keyed prediction file (:func:`write_predictions`, :func:`read_predictions`).
``docs/real_data.md`` has the details.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from sim.dataset import DatasetError
from sim.poses import Mount, compensate
from sim.schema import Schema, spec

from .base import Recording
from .ragged import group_by_window, ranges

__all__ = ["RADARSCENES_LABELS", "DEFAULT_LABEL_MAP", "PREDICTION_SCHEMAS", "RadarScenesConfig", "read_predictions",
           "read_radarscenes", "write_predictions"]

# RadarScenes ``label_id`` 0-11, in id order (data set documentation, "radar_data.h5")
RADARSCENES_LABELS = (
    "car", "large_vehicle", "truck", "bus", "train", "bicycle", "motorized_two_wheeler",
    "pedestrian", "pedestrian_group", "animal", "other", "static",
)
# a RadarScenes pedestrian is seen directly (our 1st bounce); everything else is our "none"
# class: RadarScenes marks neither multipath nor walls
DEFAULT_LABEL_MAP: tuple[int | None, ...] = (0, 0, 0, 0, 0, 0, 0, 1, 1, 0, 0, 0)

_NUMERIC = "iuf"
_RADAR_COLUMNS = ("timestamp", "sensor_id", "rcs", "vr", "vr_compensated", "x_cc", "y_cc", "label_id")
# documented columns kept in ``extra`` where present: per-sensor polar position and the ids the
# official prediction files and viewer key detections by
_POLAR_COLUMNS = ("range_sc", "azimuth_sc")
_ID_COLUMNS = ("uuid", "track_id")
# radar_scenes.evaluation.PredictionFileSchemas: per point a class, or a class and an instance
PREDICTION_SCHEMAS = {"semantic": 1, "instance": 2}
# both spellings appear upstream (the data set's structure page names each once)
_MOUNT_FILES = ("sensors.json", "sensor.json")
_ODOMETRY_COLUMNS = ("timestamp", "x_seq", "y_seq", "yaw_seq", "vx")
_SENSOR_IDS = (1, 2, 3, 4)
_DROP = -99  # label_map entry None: the point is left out


@dataclass(frozen=True)
class RadarScenesConfig(Schema):
    """How RadarScenes scans become frames.

    Attributes:
        window_s: a frame takes the scans whose timestamps lie less than ``window_s`` (s) after
            its first scan; 0.06 s is the sensors' average cycle time, so a frame holds about one
            scan of each radar. 0 makes every scan its own frame.
        doppler: ``"raw"`` (``vr``, includes ego motion like the simulator's Doppler) or
            ``"compensated"`` (``vr_compensated``). Either is negated into our sign convention
            (approaching positive); RadarScenes gives range rate (receding positive).
        label_map: our class id (0-5, -1 unknown) for each RadarScenes ``label_id`` 0-11, or None
            to leave that class's points out.
        sensors: radar ids (1-4) whose scans are kept.
        align_scans: re-express every scan's points in the car frame at the frame time with the
            interpolated odometry (the scans of one frame are up to ``window_s`` apart); False
            keeps ``x_cc, y_cc`` as recorded.
        load_images: decode each frame's camera image (that of its first scan) into ``images``.
        image_step: keep every n-th image row and column (memory: all frames are held).
        moving_speed: the ego is ``"dynamic"`` if ``|vx|`` exceeds this anywhere (m/s).
    """

    window_s: float = spec(0.06, min=0.0)
    doppler: str = spec("raw", choices=("raw", "compensated"))
    label_map: tuple[int | None, ...] = spec(DEFAULT_LABEL_MAP, length=len(RADARSCENES_LABELS), min=-1, max=5)
    sensors: tuple[int, ...] = spec(_SENSOR_IDS, min_length=1, min=min(_SENSOR_IDS), max=max(_SENSOR_IDS))
    align_scans: bool = False
    load_images: bool = False
    image_step: int = spec(1, min=1)
    moving_speed: float = spec(0.5, min=0.0)


def read_radarscenes(path: str | Path, config: RadarScenesConfig | None = None) -> list[Recording]:
    """Sequences of one RadarScenes sequence folder or of every ``sequence_*`` folder in ``path``.

    Returns:
        One :class:`Recording` per folder (numeric order): points ``[x, y, doppler, rcs]`` in the
        car frame (m, m/s approaching positive, dBsm), ``odometry`` ``[x_seq, y_seq, yaw_seq]``
        interpolated at the frame times (NaN outside the odometry table), time in s on the
        recording's own clock.
    """
    config = config or RadarScenesConfig()
    path = Path(path)
    if (path / "scenes.json").exists() or (path / "radar_data.h5").exists():
        folders = [path]
    else:
        folders = sorted((p for p in path.glob("sequence_*") if p.is_dir()),
                         key=lambda p: [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)])
    if not folders:
        raise DatasetError(f"{path}: no RadarScenes sequence (a folder with scenes.json and radar_data.h5, "
                           "or sequence_* folders of them)")
    return [_read_sequence(f, config) for f in folders]


def _read_sequence(folder: Path, config: RadarScenesConfig) -> Recording:
    h5 = folder / "radar_data.h5"
    meta = _read_scenes(folder / "scenes.json")
    radar, odo, optional = _read_h5(h5)
    keys, scan_t, scan_sensor, bounds = _scans(meta, radar, folder)
    length = bounds[:, 1] - bounds[:, 0]

    keep_scan = np.isin(scan_sensor, config.sensors)
    ignored = {"unindexed": int(len(radar) - length.sum()), "sensor": int(length[~keep_scan].sum()),
               "label": 0, "nonfinite": 0}
    scans = np.flatnonzero(keep_scan)
    if len(scans) == 0:
        raise DatasetError(f"{folder / 'scenes.json'}: no scenes of sensors {config.sensors}")
    frame_first = group_by_window(scan_t[scans], round(config.window_s * 1e6))
    n_frames = len(frame_first)
    scan_frame = np.repeat(np.arange(n_frames), np.diff(np.append(frame_first, len(scans))))
    frame_t = scan_t[scans][frame_first]
    rows = ranges(bounds[scans, 0], length[scans])
    point_frame = np.repeat(scan_frame, length[scans])

    source_label = radar["label_id"][rows].astype(np.int64)
    unknown = (source_label < 0) | (source_label >= len(RADARSCENES_LABELS)) | (radar["label_id"][rows] != source_label)
    if unknown.any():
        i = int(np.argmax(unknown))
        raise DatasetError(f"{h5}: radar_data.label_id of row {rows[i]} is {radar['label_id'][rows[i]]}; "
                           f"expected an integer 0-{len(RADARSCENES_LABELS) - 1}")
    lut = np.array([_DROP if v is None else v for v in config.label_map], dtype=np.int64)
    labels = lut[source_label]

    odo = odo[np.argsort(odo["timestamp"], kind="stable")]
    odometry = _pose_at(odo, frame_t)
    xy = np.column_stack([radar["x_cc"][rows], radar["y_cc"][rows]]).astype(np.float64)
    if config.align_scans:
        xy = compensate(xy, _pose_at(odo, np.repeat(scan_t[scans], length[scans])), odometry[point_frame])
    vr = radar["vr" if config.doppler == "raw" else "vr_compensated"][rows]
    points = np.column_stack([xy, -vr.astype(np.float64), radar["rcs"][rows]]).astype(np.float32)
    odometry[:, 2] = np.angle(np.exp(1j * odometry[:, 2]))

    dropped = labels == _DROP
    nonfinite = ~np.isfinite(points).all(axis=1) & ~dropped
    ignored["label"], ignored["nonfinite"] = int(dropped.sum()), int(nonfinite.sum())
    keep = ~(dropped | nonfinite)
    span = (odo["timestamp"] >= scan_t[0]) & (odo["timestamp"] <= scan_t[-1])
    seq = Recording(
        name=str(meta["sequence_name"]),
        ego="dynamic" if np.abs(odo["vx"][span]).max(initial=0.0) > config.moving_speed else "static",
        # the data set's own split; "validation" is our held-out "val"
        split={"validation": "val"}.get(str(meta["category"]), str(meta["category"])),
        layout=None,
        time=frame_t * 1e-6,
        offsets=np.searchsorted(point_frame[keep], np.arange(n_frames + 1)).astype(np.int64),
        points=points[keep],
        labels=labels[keep],
        odometry=odometry,
        pose=None,
        # the points are in the car frame already, so the "radar" is the car frame itself
        radar_mount=Mount(),
        extra={"ignored": ignored,
               "sensor_id": np.repeat(scan_sensor[scans], length[scans])[keep].astype(np.int8),
               "source_label": source_label[keep],
               "scans_per_frame": np.bincount(scan_frame, minlength=n_frames),
               **{name: column[rows][keep] for name, column in optional.items()}},
    )
    mounts = _read_mounts(folder)
    if mounts is not None:
        seq.extra["sensor_mounts"] = mounts
        seq.extra["sensor"] = seq.extra["sensor_id"].astype(np.int64) - 1
    if config.load_images:
        first_keys = [keys[scans[i]] for i in frame_first]
        names = [meta["scenes"][k].get("image_name") for k in first_keys]
        seq.images = _read_images(folder, names, first_keys, config.image_step)
    return seq


def _scans(meta: dict, radar: np.ndarray, folder: Path) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """Scenes in time order: keys, timestamps (us), sensor ids and ``[start, end)`` rows (S, 2),
    checked against the rows of ``radar_data`` they claim."""
    keys = sorted(meta["scenes"], key=int)
    scan_t = np.array([int(k) for k in keys], dtype=np.int64)
    scan_sensor = np.array([meta["scenes"][k]["sensor_id"] for k in keys], dtype=np.int64)
    bounds = np.array([meta["scenes"][k]["radar_indices"] for k in keys], dtype=np.int64).reshape(-1, 2)
    n_rows = len(radar)
    bad = (bounds[:, 0] < 0) | (bounds[:, 1] < bounds[:, 0]) | (bounds[:, 1] > n_rows)
    if bad.any():
        raise DatasetError(f"{folder / 'scenes.json'}: scenes[{keys[int(np.argmax(bad))]}].radar_indices "
                           f"{bounds[bad][0].tolist()} must satisfy 0 <= start <= end <= {n_rows} (rows of radar_data)")
    length = bounds[:, 1] - bounds[:, 0]
    rows = ranges(bounds[:, 0], length)
    coverage = np.bincount(rows, minlength=n_rows)
    if coverage.max(initial=0) > 1:
        raise DatasetError(f"{folder / 'scenes.json'}: radar_indices of different scenes overlap "
                           f"(row {int(np.argmax(coverage > 1))} of radar_data); expected disjoint ranges")
    row_scan = np.repeat(np.arange(len(keys)), length)
    for column, expected in (("timestamp", scan_t), ("sensor_id", scan_sensor)):
        wrong = radar[column][rows] != expected[row_scan]
        if wrong.any():
            i = int(np.argmax(wrong))
            raise DatasetError(f"{folder / 'radar_data.h5'}: radar_data.{column} of row {rows[i]} is "
                               f"{radar[column][rows[i]]}, but scenes.json puts that row in scene "
                               f"{keys[row_scan[i]]} ({column} {expected[row_scan[i]]})")
    return keys, scan_t, scan_sensor, bounds


def _pose_at(odo: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Odometry ``[x_seq, y_seq, yaw_seq]`` (sequence frame, m, rad; yaw unwrapped) linearly
    interpolated at times ``t`` (us) from the table sorted by time; NaN outside it."""
    ot = odo["timestamp"].astype(np.float64)
    cols = (odo["x_seq"], odo["y_seq"], np.unwrap(odo["yaw_seq"].astype(np.float64)))
    return np.column_stack([np.interp(np.asarray(t, dtype=np.float64), ot, c.astype(np.float64),
                                      left=np.nan, right=np.nan) for c in cols])


def _read_scenes(file: Path) -> dict:
    if not file.exists():
        raise DatasetError(f"{file}: missing (every RadarScenes sequence folder has a scenes.json)")
    try:
        meta = json.loads(file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DatasetError(f"{file}: not readable JSON ({err})") from err
    if not isinstance(meta, dict):
        raise DatasetError(f"{file}: expected a JSON object at the top level")
    for key in ("sequence_name", "category", "scenes"):
        if key not in meta:
            raise DatasetError(f"{file}: missing key {key!r}")
    if not isinstance(meta["scenes"], dict) or not meta["scenes"]:
        raise DatasetError(f"{file}: 'scenes' must be a non-empty object keyed by radar timestamp (us)")
    for k, scene in meta["scenes"].items():
        if not k.isdigit():
            raise DatasetError(f"{file}: scenes key {k!r} must be an integer timestamp (us)")
        for key in ("sensor_id", "radar_indices"):
            if not isinstance(scene, dict) or key not in scene:
                raise DatasetError(f"{file}: scenes[{k}] is missing key {key!r}")
        r = scene["radar_indices"]
        if not (isinstance(r, list) and len(r) == 2 and all(isinstance(v, int) for v in r)):
            raise DatasetError(f"{file}: scenes[{k}].radar_indices must be [start, end] integers, got {r!r}")
        if scene["sensor_id"] not in _SENSOR_IDS:
            raise DatasetError(f"{file}: scenes[{k}].sensor_id {scene['sensor_id']!r} must be one of {_SENSOR_IDS}")
    return meta


def _read_h5(file: Path) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """The needed columns of ``radar_data`` and ``odometry`` as structured arrays, and the
    optional ``radar_data`` columns present (polar position as float64, ids as bytes)."""
    if not file.exists():
        raise DatasetError(f"{file}: missing (every RadarScenes sequence folder has a radar_data.h5)")
    try:
        with h5py.File(file, "r") as f:
            radar = _read_table(file, f, "radar_data", _RADAR_COLUMNS)
            optional = {col: _read_column(file, f["radar_data"], col) for col in _POLAR_COLUMNS + _ID_COLUMNS
                        if col in f["radar_data"].dtype.names}
            return radar, _read_table(file, f, "odometry", _ODOMETRY_COLUMNS), optional
    except OSError as err:
        raise DatasetError(f"{file}: not a readable HDF5 file (truncated or corrupt?): {err}") from err


def _read_table(file: Path, f: h5py.File, name: str, columns: tuple[str, ...]) -> np.ndarray:
    ds = f.get(name)
    if not isinstance(ds, h5py.Dataset) or ds.dtype.names is None or ds.ndim != 1:
        raise DatasetError(f"{file}: {name!r} must be a 1-D compound dataset with columns {', '.join(columns)}")
    for col in columns:
        if col not in ds.dtype.names:
            raise DatasetError(f"{file}: {name} has no column {col!r} (columns: {', '.join(ds.dtype.names)})")
        if ds.dtype[col].kind not in _NUMERIC or ds.dtype[col].shape:
            raise DatasetError(f"{file}: {name}.{col} has type {ds.dtype[col]}; expected a numeric scalar")
    table = ds.fields(list(columns))[()]
    if name == "odometry" and len(table) == 0:
        raise DatasetError(f"{file}: odometry has no rows")
    return table


def _read_column(file: Path, ds: h5py.Dataset, col: str) -> np.ndarray:
    """One optional ``radar_data`` column: a number as float64, an id (fixed or variable-length
    string) as bytes."""
    kind = ds.dtype[col].kind
    if col in _POLAR_COLUMNS and kind in _NUMERIC and not ds.dtype[col].shape:
        return ds.fields([col])[()][col].astype(np.float64)
    if col in _ID_COLUMNS and (kind == "S" or h5py.check_string_dtype(ds.dtype[col]) is not None):
        values = ds.fields([col])[()][col]
        return np.array([v.encode() if isinstance(v, str) else v for v in values], dtype=np.bytes_) \
            if values.dtype == object else values.astype(np.bytes_)
    expected = "a numeric scalar" if col in _POLAR_COLUMNS else "a string"
    raise DatasetError(f"{file}: radar_data.{col} has type {ds.dtype[col]}; expected {expected}")


def _read_mounts(folder: Path) -> np.ndarray | None:
    """Radar mounts (4, 3) ``[x, y, yaw]`` (car frame, m, rad) of ``sensors.json`` (or
    ``sensor.json``) inside or beside the sequence folder, row ``id - 1``; None without one."""
    file = next((d / n for d in (folder, folder.parent) for n in _MOUNT_FILES if (d / n).exists()), None)
    if file is None:
        return None
    try:
        data = json.loads(file.read_text())
        return np.array([[float(data[f"radar_{i}"][k]) for k in ("x", "y", "yaw")] for i in _SENSOR_IDS])
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        raise DatasetError(f"{file}: expected radar_1..radar_4 each with numbers x, y (m) and yaw (rad): "
                           f"{err!r}") from err


def _read_images(folder: Path, names: list[str | None], keys: list[str], step: int) -> np.ndarray:
    """(F, H, W, 3) uint8 RGB: the image named by each frame's first scene, decoded once each."""
    from PIL import Image, UnidentifiedImageError

    decoded: dict[str, np.ndarray] = {}
    for name, key in zip(names, keys):
        if name is None:
            raise DatasetError(f"{folder / 'scenes.json'}: scenes[{key}] is missing key 'image_name' "
                               "(needed by load_images)")
        if name in decoded:
            continue
        file = folder / "camera" / name
        try:
            with Image.open(file) as im:
                img = np.asarray(im.convert("RGB"), dtype=np.uint8)[::step, ::step]
        except (OSError, UnidentifiedImageError) as err:
            raise DatasetError(f"{file}: camera image missing or unreadable: {err}") from err
        first = next(iter(decoded.values()), img)
        if img.shape != first.shape:
            raise DatasetError(f"{file}: image of shape {img.shape}; expected {first.shape} "
                               "like the sequence's other images")
        decoded[name] = img
    return np.stack([decoded[n] for n in names])


def write_predictions(file: str | Path, seq: Recording, classes: np.ndarray, instances: np.ndarray | None = None,
                      label_map: tuple[int | None, ...] = DEFAULT_LABEL_MAP) -> dict:
    """Write per-point predictions of a RadarScenes sequence as the official prediction file
    (``radar_scenes.evaluation.per_point_predictions_to_json``), which its viewer reads.

    Args:
        file: the JSON file to write.
        seq: a sequence read by :func:`read_radarscenes` (its ``extra["uuid"]`` keys the points).
        classes: (N,) our class id of each point (0-5; -1 writes no prediction for the point).
        instances: optional (N,) instance id of each point: the instance schema, ``[class, id]``.
        label_map: how the sequence was read (``RadarScenesConfig.label_map``): it becomes the
            file's ``label_mapping`` from RadarScenes ``label_id`` to our ids, so the viewer can
            mark each prediction right or wrong.

    Returns:
        The file's contents.
    """
    from sim.labels import LABEL_NAMES

    if "uuid" not in seq.extra:
        raise DatasetError(f"{seq.name}: no per-point uuid (radar_data had no 'uuid' column); "
                           "expected a sequence read from RadarScenes with uuids")
    classes = np.asarray(classes)
    for name, values in (("classes", classes), ("instances", instances)):
        if values is not None and np.shape(values) != (len(seq.points),):
            raise ValueError(f"{name}: shape {np.shape(values)}; expected ({len(seq.points)},), one per point")
    has = classes >= 0
    uuids = [u.decode() for u in seq.extra["uuid"][has].tolist()]
    values = classes[has].tolist() if instances is None else np.column_stack([classes, instances])[has].tolist()
    contents = {
        "schema": PREDICTION_SCHEMAS["semantic" if instances is None else "instance"],
        "label_mapping": {str(i): v for i, v in enumerate(label_map)},
        "new_label_names": {str(i): name for i, name in enumerate(LABEL_NAMES)},
        "predictions": dict(zip(uuids, values)),
    }
    Path(file).write_text(json.dumps(contents, indent=2))
    return contents


def read_predictions(file: str | Path, seq: Recording) -> tuple[np.ndarray, np.ndarray | None]:
    """Predictions of a RadarScenes prediction file for the points of ``seq``, matched by uuid.

    Returns:
        (N,) int64 predicted class of each point (-1 where the file has none) and, for the
        instance schema, (N,) int64 predicted instance (-1 where none), else None.
    """
    file = Path(file)
    if "uuid" not in seq.extra:
        raise DatasetError(f"{seq.name}: no per-point uuid to match {file} by")
    try:
        data = json.loads(file.read_text())
        schema, predictions = data["schema"], data["predictions"]
        width = {PREDICTION_SCHEMAS["semantic"]: 1, PREDICTION_SCHEMAS["instance"]: 2}[schema]
        keys = np.array([k.encode() for k in predictions], dtype=np.bytes_)
        table = np.array(list(predictions.values()), dtype=np.int64).reshape(len(keys), width)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        raise DatasetError(f"{file}: expected a RadarScenes prediction file (JSON: 'schema' 1 or 2, 'predictions' "
                           f"keyed by uuid, each a class or [class, instance]): {err!r}") from err
    order = np.argsort(keys)
    keys, table = keys[order], table[order]
    uuid = seq.extra["uuid"]
    at = np.clip(np.searchsorted(keys, uuid), 0, max(len(keys) - 1, 0))
    found = (keys[at] == uuid) if len(keys) else np.zeros(len(uuid), dtype=bool)
    out = np.where(found[:, None], table[at] if len(keys) else -1, -1)
    return out[:, 0], (out[:, 1] if width == 2 else None)
