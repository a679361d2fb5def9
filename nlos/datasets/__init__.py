"""Radar sequences from any source behind one interface.

``open_dataset(spec)`` returns a list of :class:`Recording`: in-memory arrays of one recording
(a simulated scenario, a real drive). ``spec`` is ``KIND:PATH`` with KIND one of :data:`KINDS`
(``synthetic``: a directory made by ``nlos generate``; ``ghost``: Radar Ghost Dataset h5 files;
``radarscenes``: RadarScenes sequences; ``rosbag``: ROS1 ``.bag`` files or ROS2 bag folders), or a
plain path (synthetic).

Recordings that come without a split name (ROS bags) are split deterministically so that training
and held-out scoring work on them too: by a hash of the name, about one in five is ``val``, the
others ``train``.
"""

from __future__ import annotations

import importlib
import zlib
from pathlib import Path
from typing import Any, Callable

from sim.dataset import DatasetError

from .base import Recording

__all__ = ["Recording", "open_dataset", "parse_spec", "load_source_config", "KINDS"]

#: Each kind's reader module and the names of its reader function and configuration class
#: (None: the reader takes no configuration); modules are imported only when their kind is read.
_READERS: dict[str, tuple[str, str, str | None]] = {
    "synthetic": ("synthetic", "read_synthetic", None),
    "ghost": ("ghost", "read_ghost", "GhostConfig"),
    "radarscenes": ("radarscenes", "read_radarscenes", "RadarScenesConfig"),
    "rosbag": ("rosbag", "read_rosbag", "RosbagConfig"),
}
KINDS = tuple(_READERS)


def parse_spec(spec: str | Path) -> tuple[str, Path]:
    """``(kind, path)`` of a dataset spec; an existing path or one without a known kind is synthetic."""
    text = str(spec)
    kind, sep, rest = text.partition(":")
    if not sep or Path(text).exists():
        return "synthetic", Path(text)
    if kind not in KINDS:
        raise DatasetError(f"{text}: unknown dataset kind {kind!r}; expected one of {', '.join(k + ':PATH' for k in KINDS)} "
                         "or a plain path")
    return kind, Path(rest)


def _reader(kind: str) -> tuple[Callable, type | None]:
    """The reader function and configuration class of a kind."""
    module_name, function, config = _READERS[kind]
    module = importlib.import_module(f"{__name__}.{module_name}")
    return getattr(module, function), getattr(module, config) if config else None


def load_source_config(spec: str | Path, path: str | Path | None) -> Any:
    """The reader configuration of a spec's kind from a TOML file (its fields at the top level),
    or None (the reader's defaults) without a file."""
    if path is None:
        return None
    from sim.schema import ConfigError, from_dict, load_toml

    kind, _ = parse_spec(spec)
    _, cls = _reader(kind)
    if cls is None:
        raise DatasetError(f"{path}: the {kind} reader takes no configuration")
    try:
        return from_dict(cls, load_toml(path), source=str(path))
    except ConfigError:
        raise  # it names the file already
    except (TypeError, ValueError) as err:
        raise DatasetError(f"{path}: {err}") from err


def open_dataset(spec: str | Path, splits: tuple[str, ...] | None = None, config: Any = None) -> list[Recording]:
    """Open a dataset by spec; ``splits`` keeps only sequences of those split names.

    ``config``: the reader's configuration (``GhostConfig``, ``RadarScenesConfig``,
    ``RosbagConfig``); None takes its defaults. Raises :class:`sim.dataset.DatasetError` when no
    sequence is left.
    """
    kind, path = parse_spec(spec)
    read, _ = _reader(kind)
    # the synthetic reader filters by split before loading, which spares the camera arrays of other splits
    sequences = read(path, splits) if kind == "synthetic" else read(path, config)
    for s in sequences:
        if s.split is None:
            # a hash of the name: a recording keeps its split when others are added or removed
            s.split = "val" if zlib.crc32(s.name.encode()) % 5 == 4 else "train"
    if splits is not None:
        sequences = [s for s in sequences if s.split in splits]
    if not sequences:
        raise DatasetError(f"{spec}: no sequences{' in splits ' + ', '.join(splits) if splits else ''}")
    return sequences
