"""The dataset format: one self-describing ``.npz`` file per scenario plus ``manifest.json``.

Readable with numpy alone (``np.load(path)``; see ``docs/dataset.md`` for every array). Files
are written atomically (a temporary file renamed into place) with fixed zip timestamps and a
fixed member order, so the same content gives the same bytes. Readers check the schema name and
version and the internal consistency of the ragged arrays; anything wrong raises
:class:`DatasetError` naming the file and the field.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from .labels import N_CLASSES

__all__ = [
    "SCHEMA",
    "VERSION",
    "MANIFEST",
    "DatasetError",
    "write_scenario",
    "read_scenario",
    "ScenarioFile",
    "write_manifest",
    "read_manifest",
    "file_sha256",
]

SCHEMA = "nlos-radar-scenario"
#: The version this writer writes; readers take every version of :data:`READABLE`.
VERSION = 2
READABLE = (1, 2)
MANIFEST = "manifest.json"
MANIFEST_SCHEMA = "nlos-radar-dataset"

# (dtype kind, ndim) of every array a version-1 scenario file holds; "frames" arrays have one
# row per frame, "radar_" arrays one row per radar point
REQUIRED: dict[str, tuple[str, int]] = {
    "time": ("f", 1),
    "ego_pose": ("f", 2),
    "odometry": ("f", 2),
    "radar_pose": ("f", 2),
    "radar_velocity": ("f", 2),
    "radar_offsets": ("i", 1),
    "radar_points": ("f", 2),
    "radar_label": ("i", 1),
    "radar_order": ("i", 1),
    "radar_kind": ("i", 1),
    "radar_chain_object": ("i", 2),
    "radar_chain_reflector": ("i", 2),
    "radar_chain_point": ("f", 3),
    "radar_scatterer": ("f", 2),
    "radar_instance": ("i", 1),
    "radar_n_merged": ("i", 1),
    "ped_position": ("f", 3),
    "ped_velocity": ("f", 3),
    "ped_heading": ("f", 2),
    "ped_nlos": ("b", 2),
    "reflectors": ("f", 2),
    "reflector_normal": ("f", 2),
    "reflector_object": ("i", 1),
}
#: What version 2 adds: per frame and pedestrian, line of sight and NLOS-observed; per pedestrian
#: the NLOS window's times (s, NaN: never; ``ped_t_conflict`` only for a conflict pedestrian)
V2_FRAME = {"ped_los": ("b", 2), "ped_nlos_observed": ("b", 2)}
V2_PEDESTRIAN = {"ped_t_first_nlos": ("f", 1), "ped_t_emerge": ("f", 1), "ped_t_conflict": ("f", 1)}
FRAME_ARRAYS = ("ego_pose", "odometry", "radar_pose", "radar_velocity", "ped_position", "ped_velocity", "ped_heading", "ped_nlos")
POINT_ARRAYS = tuple(k for k in REQUIRED if k.startswith("radar_") and k not in ("radar_offsets", "radar_pose", "radar_velocity"))
CAMERA_ARRAYS = {
    "camera_rgb": ("u", 4),
    "camera_semantic": ("u", 3),
    "camera_depth": ("u", 3),
    "camera_intrinsics": ("f", 2),
    "camera_extrinsics": ("f", 3),
}


class DatasetError(ValueError):
    """A dataset file is missing, truncated, corrupt or of an unknown schema."""


# what numpy and zipfile raise for damaged archives (zlib.error for damaged deflate streams)
_READ_ERRORS = (zipfile.BadZipFile, zlib.error, ValueError, OSError, EOFError)
#: The name of scenario ``i``'s file in its dataset directory (no directories: a manifest
#: cannot point outside its dataset).
SCENARIO_FILE = re.compile(r"scenario_(\d{5,})\.npz")
#: The most one member of a scenario file may inflate to (a 300-frame 1080p camera stays below),
#: and the largest manifest read: what is larger is refused before it is unpacked or read.
MAX_MEMBER_BYTES = 4 << 30
MAX_MANIFEST_BYTES = 256 << 20


def _regular_file(path: Path, what: str, limit: int) -> None:
    """Refuse anything but a regular file of at most ``limit`` bytes (a FIFO would block the
    reader, a link to a device could be read without end)."""
    if not path.exists():
        raise DatasetError(f"{path}: file not found")
    if not path.is_file():
        raise DatasetError(f"{path}: not a regular file; expected {what}")
    if path.stat().st_size > limit:
        raise DatasetError(f"{path}: {path.stat().st_size} bytes, more than the {limit} a {what} may have")


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_scenario(path: str | Path, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> None:
    """Write one scenario file atomically and deterministically.

    Args:
        meta: JSON-serialisable description (stored as the ``meta`` member, a 0-d string array);
            ``schema`` and ``version`` are added.
        arrays: name -> array; names must be valid identifiers.
    """
    path = Path(path)
    members = {"meta": np.array(json.dumps({"schema": SCHEMA, "version": VERSION, **meta}, sort_keys=True))}
    members.update(arrays)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=6) as zf:
        for name in sorted(members):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            arr = np.asarray(members[name])
            # (ascontiguousarray would turn the 0-d meta string into a 1-d array)
            arr = arr if arr.flags.c_contiguous else arr.copy(order="C")
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, arr, allow_pickle=False)
    _atomic_write(path, buf.getvalue())


@dataclass
class ScenarioFile:
    """An opened scenario file: ``meta`` and lazily decompressed arrays (``file[name]``)."""

    path: Path
    meta: dict
    _npz: Any

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._npz.files:
            raise DatasetError(f"{self.path}: field '{name}' is not in this file")
        try:
            return self._npz[name]
        except _READ_ERRORS as exc:
            raise DatasetError(f"{self.path}: field '{name}' is corrupt: {exc}") from None

    def __contains__(self, name: str) -> bool:
        return name in self._npz.files

    @property
    def fields(self) -> list[str]:
        return [f for f in self._npz.files if f != "meta"]

    @property
    def n_frames(self) -> int:
        return int(self.meta["frames"])

    def frame_points(self, k: int, name: str = "radar_points") -> np.ndarray:
        """Rows of a per-point array for frame ``k``."""
        off = self["radar_offsets"]
        return self[name][off[k] : off[k + 1]]

    def close(self) -> None:
        self._npz.close()

    def __enter__(self) -> "ScenarioFile":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_scenario(path: str | Path, check: bool = True) -> ScenarioFile:
    """Open and validate a scenario file.

    Args:
        check: also load the small arrays and verify shapes and offsets (the camera and the
            per-point arrays are only checked for presence, dtype kind and length).
    """
    path = Path(path)
    _regular_file(path, "scenario file (.npz)", 1 << 62)
    if not zipfile.is_zipfile(path):
        raise DatasetError(f"{path}: not a scenario file: no .npz (zip) archive (truncated, corrupt, or another kind of "
                           "file; nlos generate writes them)")
    try:
        with zipfile.ZipFile(path) as archive:
            big = [m for m in archive.infolist() if m.file_size > MAX_MEMBER_BYTES]
    except _READ_ERRORS as exc:
        raise DatasetError(f"{path}: not a readable scenario file (truncated or corrupt): {exc}") from None
    if big:
        raise DatasetError(f"{path}: member {big[0].filename} would inflate to {big[0].file_size} bytes, more than "
                           f"{MAX_MEMBER_BYTES}; refused before unpacking")
    try:
        npz = np.load(path, allow_pickle=False)
    except _READ_ERRORS as exc:
        raise DatasetError(f"{path}: not a readable scenario file (truncated or corrupt): {exc}") from None
    try:
        f = ScenarioFile(path, _read_meta(path, npz), npz)
        if check:
            _validate(f)
    except BaseException:
        # every refusal closes the file: a caller that gets an error holds no handle to it
        npz.close()
        raise
    return f


def _read_meta(path: Path, npz) -> dict:
    try:
        meta = json.loads(str(npz["meta"][()]))
    except (*_READ_ERRORS, KeyError) as exc:
        raise DatasetError(f"{path}: not a readable scenario file (truncated or corrupt): {exc}") from None
    if not isinstance(meta, dict):
        raise DatasetError(f"{path}: field 'meta': expected a JSON object, got {type(meta).__name__}")
    if meta.get("schema") != SCHEMA:
        raise DatasetError(f"{path}: field 'meta.schema': expected {SCHEMA!r}, got {meta.get('schema')!r}")
    if meta.get("version") not in READABLE:
        raise DatasetError(
            f"{path}: field 'meta.version': this reader knows schema versions {', '.join(map(str, READABLE))}, "
            f"got {meta.get('version')!r}"
        )
    return meta


def _validate(f: ScenarioFile) -> None:
    where = str(f.path)
    required = dict(REQUIRED)
    if f.meta["version"] >= 2:
        required.update(V2_FRAME)
        required.update(V2_PEDESTRIAN)
    if f.meta.get("camera"):
        required.update(CAMERA_ARRAYS)
    for name, (kind, ndim) in required.items():
        if name not in f:
            raise DatasetError(f"{where}: field '{name}' is missing")
    n_frames = int(f.meta.get("frames", -1))
    time = f["time"]
    if time.shape != (n_frames,):
        raise DatasetError(f"{where}: field 'time': expected {n_frames} frames (meta.frames), got shape {time.shape}")
    for name, (kind, ndim) in required.items():
        a = f[name]
        if a.dtype.kind != kind or a.ndim != ndim:
            raise DatasetError(
                f"{where}: field '{name}': expected dtype kind {kind!r} with {ndim} dims, got {a.dtype} {a.shape}"
            )
    for name in FRAME_ARRAYS + (tuple(V2_FRAME) if f.meta["version"] >= 2 else ()):
        a = f[name]
        if a.shape[0] != n_frames:
            raise DatasetError(f"{where}: field '{name}': expected {n_frames} rows, got {a.shape[0]}")
    if f.meta["version"] >= 2:
        n_ped = f["ped_position"].shape[1]
        for name in V2_FRAME:
            if f[name].shape != (n_frames, n_ped):
                raise DatasetError(f"{where}: field '{name}': expected shape {(n_frames, n_ped)}, got {f[name].shape}")
        for name in V2_PEDESTRIAN:
            if f[name].shape != (n_ped,):
                raise DatasetError(f"{where}: field '{name}': expected {n_ped} values (one per pedestrian), got shape {f[name].shape}")
    off = f["radar_offsets"]
    n_points = len(f["radar_label"])
    if len(off) != n_frames + 1 or off[0] != 0 or off[-1] != n_points or np.any(np.diff(off) < 0):
        raise DatasetError(
            f"{where}: field 'radar_offsets': expected {n_frames + 1} non-decreasing offsets from 0 to {n_points}"
        )
    for name in POINT_ARRAYS:
        if len(f[name]) != n_points:
            raise DatasetError(f"{where}: field '{name}': expected {n_points} rows (one per point), got {len(f[name])}")
    labels = f["radar_label"]
    if n_points and not (labels.min() >= 0 and labels.max() < N_CLASSES):
        raise DatasetError(f"{where}: field 'radar_label': expected class ids 0-{N_CLASSES - 1}, got "
                           f"{int(labels.min())}..{int(labels.max())}")
    if not np.isfinite(f["radar_points"]).all():
        raise DatasetError(f"{where}: field 'radar_points': expected finite values, got NaN or infinity")


#: What every manifest entry holds.
_ENTRY_FIELDS = (("file", str), ("index", int), ("split", str), ("frames", int), ("points", int))


def _check_entries(path: Path, entries: list) -> None:
    """Each entry an object naming its own scenario file in the dataset, with its index, split
    and counts; no index twice."""
    seen: set[int] = set()
    for i, e in enumerate(entries):
        where = f"{path}: field 'scenarios[{i}]"
        if not isinstance(e, dict):
            raise DatasetError(f"{where}': expected an object, got {type(e).__name__}")
        for key, kind in _ENTRY_FIELDS:
            value = e.get(key)
            if not isinstance(value, kind) or isinstance(value, bool) or (kind is int and value < 0):
                raise DatasetError(f"{where}.{key}': expected {'an integer >= 0' if kind is int else 'a string'}, got {value!r}")
        match = SCENARIO_FILE.fullmatch(e["file"])
        if match is None or int(match.group(1)) != e["index"]:
            raise DatasetError(f"{where}.file': expected scenario_{e['index']:05d}.npz (the entry's own file in the "
                               f"dataset directory), got {e['file']!r}")
        if e["index"] in seen:
            raise DatasetError(f"{where}.index': scenario {e['index']} is listed twice")
        seen.add(e["index"])


def write_manifest(out_dir: str | Path, header: Mapping[str, Any], entries: Iterable[Mapping[str, Any]]) -> Path:
    """Write ``manifest.json`` (atomically) listing the scenario files in index order."""
    out = Path(out_dir) / MANIFEST
    body = {"schema": MANIFEST_SCHEMA, "version": VERSION, **header, "scenarios": sorted(entries, key=lambda e: e["index"])}
    _atomic_write(out, (json.dumps(body, indent=1, sort_keys=True) + "\n").encode())
    return out


def read_manifest(out_dir: str | Path, require_complete: bool = True) -> dict:
    """Read and check ``manifest.json`` of a dataset directory; one whose generation has not
    finished is an error unless ``require_complete`` is False."""
    path = Path(out_dir) / MANIFEST
    if not path.exists():
        raise DatasetError(f"{path}: file not found (is {out_dir} a dataset directory?)")
    _regular_file(path, "manifest (JSON)", MAX_MANIFEST_BYTES)
    try:
        body = json.loads(path.read_bytes().decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(body, dict):
        raise DatasetError(f"{path}: expected a JSON object, got {type(body).__name__}")
    if body.get("schema") != MANIFEST_SCHEMA:
        raise DatasetError(f"{path}: field 'schema': expected {MANIFEST_SCHEMA!r}, got {body.get('schema')!r}")
    if body.get("version") not in READABLE:
        raise DatasetError(f"{path}: field 'version': this reader knows versions {', '.join(map(str, READABLE))}, "
                           f"got {body.get('version')!r}")
    if not isinstance(body.get("scenarios"), list):
        raise DatasetError(f"{path}: field 'scenarios': expected a list")
    _check_entries(path, body["scenarios"])
    if require_complete and body.get("complete") is False:
        raise DatasetError(f"{path}: the generation is incomplete ({len(body['scenarios'])} of {body.get('total', '?')} "
                           "scenarios); run the same nlos generate again to finish it")
    return body
