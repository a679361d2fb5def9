"""What the commands' arguments are: checked types (ranges, finiteness, file kinds), the
arguments several commands share, and flags derived from a configuration field's :func:`spec`
(its type, range, choices, unit and doc), so that a flag never restates what the schema holds."""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import types
import typing
from pathlib import Path
from typing import Any

from sim.geometry import WORLD_EXTENT
from sim.schema import ConfigError

from ..checkpoint import RunDir

__all__ = ["Parser", "Interrupted", "integer", "number", "point", "picture", "existing_file", "directory",
           "run_or_checkpoint", "ray_address", "radar", "new_or_directory", "config_flag", "config_values",
           "data_arguments", "radar_argument", "threads_argument", "seed_argument", "PICTURES"]

#: Picture formats ``nlos view`` writes.
PICTURES = (".png", ".pdf", ".svg")


class Parser(argparse.ArgumentParser):
    """argparse, with a usage error as one line (and status 2, as argparse's)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class Interrupted(Exception):
    """Ctrl-C, with what to do next."""


def integer(lo: int, hi: int | None = None):
    """An integer in ``[lo, hi]`` (``hi`` None: no upper bound)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < lo or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got {value}" if hi is not None
                                             else f"expected an integer >= {lo}, got {value}")
        return value
    return parse


def number(lo: float, hi: float, unit: str, lo_open: bool = False, hi_open: bool = False):
    """A finite number in the interval from ``lo`` to ``hi`` (open at an end where said)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number{f' ({unit})' if unit else ''}, got {text!r}") from None
        if not math.isfinite(value) or value > hi or value < lo or (lo_open and value == lo) or (hi_open and value == hi):
            raise argparse.ArgumentTypeError(f"expected a finite number in {'(' if lo_open else '['}{lo}, {hi}"
                                             f"{')' if hi_open else ']'}{f' {unit}' if unit else ''}, got {text}")
        return value
    return parse


def point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from None
    if not (abs(x) <= WORLD_EXTENT and abs(y) <= WORLD_EXTENT):
        raise argparse.ArgumentTypeError(f"expected finite X,Y in metres within {WORLD_EXTENT:g} m of the origin, got {text!r}")
    return x, y


def picture(text: str) -> Path:
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a directory; expected a picture file ({', '.join(PICTURES)})")
    if path.suffix.lower() not in PICTURES:
        raise argparse.ArgumentTypeError(f"expected a picture file ending in {', '.join(PICTURES)}, got {text!r}")
    return path


def existing_file(text: str) -> Path:
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text}: not a file")
    return path


def directory(text: str) -> Path:
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: no such directory")
    return path


def new_or_directory(text: str) -> Path:
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: exists and is not a directory")
    return path


def run_or_checkpoint(text: str) -> str:
    """A run directory of ``nlos train`` (with its best checkpoint) or a checkpoint file."""
    path = Path(text)
    if path.is_dir():
        if not RunDir(path).best.is_file():
            raise argparse.ArgumentTypeError(f"{text}: no {RunDir(path).best.name} in it: not a run of nlos train")
        return str(path)
    return str(existing_file(text))


#: What ``--ray ADDRESS`` takes: a cluster's ``HOST:PORT`` (the head's GCS, or ``ray://`` for Ray
#: Client), ``auto`` (the cluster this machine belongs to) or ``local`` (a new local instance).
_RAY_ADDRESS = re.compile(r"auto|local|(ray://)?[A-Za-z0-9.\-]+:(?P<port>\d{1,5})")


def ray_address(text: str) -> str:
    match = _RAY_ADDRESS.fullmatch(text)
    if not match or not 0 < int(match["port"] or 1) < 65536:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, ray://HOST:PORT, auto or local, got {text!r}")
    return text


def radar(text: str):
    """A radar preset by name or a TOML file with a ``[radar]`` table (:func:`sim.radar.load_radar`)."""
    from sim.radar import load_radar

    try:
        return load_radar(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _item_type(tp: Any) -> tuple[Any, bool]:
    """The type of one value of a field (``X``, ``X | None``, ``tuple[X, ...]``) and whether the
    field holds several."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        (tp,) = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) is tuple:
        return typing.get_args(tp)[0], True
    return tp, False


def _shown(value: Any) -> str:
    return " ".join(map(str, value)) if isinstance(value, tuple) else str(value)


def config_flag(p: argparse.ArgumentParser, cls: type, name: str, flag: str | None = None, *, help: str | None = None,
                **argparse_options: Any) -> None:
    """Add the flag that sets field ``name`` of the configuration class ``cls`` (``--name`` with
    dashes unless ``flag``): its value type, range (``min``/``max``/``gt``/``lt``), choices
    (``choices``, ``items``), unit and help text (``doc``) come from the field's :func:`spec`, its
    default from the class. Not given, it leaves the configuration's value (``config_values``)."""
    f = {x.name: x for x in dataclasses.fields(cls)}[name]
    meta = f.metadata
    item, several = _item_type(typing.get_type_hints(cls)[name])
    unit = meta.get("unit", "")
    options: dict[str, Any] = {}
    if "choices" in meta or "items" in meta:
        options["choices"] = meta.get("choices", meta.get("items"))
    elif item is int:
        hi = meta["max"] if "max" in meta else (meta["lt"] - 1 if "lt" in meta else None)
        options["type"] = integer(meta["min"] if "min" in meta else meta.get("gt", -2**63) + 1, hi)
    elif item is float:
        options["type"] = number(meta.get("min", meta.get("gt", -math.inf)), meta.get("max", meta.get("lt", math.inf)), unit,
                                 lo_open="gt" in meta, hi_open="lt" in meta)
    if several:
        options["nargs"] = "+"
    default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    text = help if help is not None else meta.get("doc", "")
    shown = f"{_shown(default)} {unit}".strip()
    options["help"] = f"{text} (default {shown})" if text else f"default {shown}"
    flag = flag or "--" + name.replace("_", "-")
    if "choices" not in options:
        options["metavar"] = flag.lstrip("-").upper().replace("-", "_")
    options.update(argparse_options)
    p.add_argument(flag, dest=f"{cls.__name__}.{name}", default=None, **options)


def config_values(args: argparse.Namespace, cls: type) -> dict[str, Any]:
    """The fields of ``cls`` that the command line set through :func:`config_flag`, by name
    (several values as a tuple), ready for ``dataclasses.replace``."""
    prefix = f"{cls.__name__}."
    return {k[len(prefix):]: tuple(v) if isinstance(v, list) else v
            for k, v in vars(args).items() if k.startswith(prefix) and v is not None}


def data_arguments(p: argparse.ArgumentParser, positional: bool = False) -> None:
    """The dataset spec and its reader configuration (``nlos.cli.data.open_data`` reads them)."""
    text = "dataset directory or spec (synthetic:, ghost:, radarscenes:, rosbag:)"
    if positional:
        p.add_argument("data", help=text)
    else:
        p.add_argument("--data", required=True, help=text)
    p.add_argument("--source-config", type=existing_file,
                   help="reader configuration (TOML: GhostConfig, RadarScenesConfig or RosbagConfig fields)")


def radar_argument(p: argparse.ArgumentParser) -> None:
    from sim.radar import RADAR_PRESETS

    p.add_argument("--radar", type=radar, metavar="NAME|FILE",
                   help=f"the simulated radar: a preset ({', '.join(RADAR_PRESETS)}; docs/radar.md) or a TOML file with a "
                        "[radar] table (default: the configuration's, the paper's)")


def threads_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--threads", type=integer(1, 256), default=1,
                   help="torch threads (default 1: fastest when other work shares the cores; try the number of cores on a "
                        "quiet machine)")


def seed_argument(p: argparse.ArgumentParser, text: str) -> None:
    p.add_argument("--seed", type=integer(0, 2**63 - 1), default=0, help=text)
