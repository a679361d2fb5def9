"""Run directories and their checkpoints: who may write a run, how a checkpoint is saved and read.

A run directory (``nlos train --out RUN``) holds ``config.json``, ``metrics.jsonl``, ``best.pt``
(the best epoch's model) and ``last.pt`` (everything needed to continue after the last finished
epoch: ``nlos train --resume RUN``). Checkpoints are written atomically (a temporary file renamed into place) and read
with ``torch.load(..., weights_only=True)`` only: a file that cannot be read that way is refused
with :class:`RunError`, never loaded unsafely.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["RunError", "RunDir", "claim_run", "save_checkpoint", "load_checkpoint", "check_finite"]


@dataclass(frozen=True)
class RunDir:
    """The files of one run directory (``path``): ``config`` (config.json, the training
    configuration), ``metrics`` (metrics.jsonl, one line per epoch), ``best`` (best.pt, the best
    epoch's model) and ``last`` (last.pt, the resumable state after the last finished epoch)."""

    path: Path

    def __init__(self, path: str | Path):
        object.__setattr__(self, "path", Path(path))

    @property
    def config(self) -> Path:
        return self.path / "config.json"

    @property
    def metrics(self) -> Path:
        return self.path / "metrics.jsonl"

    @property
    def best(self) -> Path:
        return self.path / "best.pt"

    @property
    def last(self) -> Path:
        return self.path / "last.pt"

    @property
    def files(self) -> tuple[Path, ...]:
        """Everything a training run writes here."""
        return self.config, self.metrics, self.best, self.last


class RunError(ValueError):
    """A run directory or checkpoint that cannot be used; the message names the file and why."""


def claim_run(out: str | Path, force: bool = False) -> None:
    """Refuse to train into ``out`` when it already holds a run, unless ``force`` (replace it),
    and always when it holds a dataset (a run never goes in beside a manifest)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunError(f"{out}: not a directory")
    if (out / "manifest.json").exists():
        raise RunError(f"{out}: holds a dataset (manifest.json); a run goes in a directory of its own (--out)")
    present = [f.name for f in RunDir(out).files if f.exists()]
    if present and not force:
        raise RunError(f"{out}: already holds a run ({', '.join(present)}); use --resume {out} to continue it, "
                       "--force to replace it, or write to another --out")


def check_finite(state: dict[str, Any], path: Path) -> None:
    """Refuse weights that are NaN or infinite anywhere (a diverged run), naming the first."""
    import torch

    for name, tensor in state.items():
        if isinstance(tensor, torch.Tensor) and tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise RunError(f"{path}: weight {name!r} is not finite (NaN or infinity): the run diverged; train it again")


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> None:
    """``torch.save`` through a temporary file, so an interruption never leaves half a checkpoint."""
    import torch

    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        torch.save(payload, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def load_checkpoint(path: str | Path, required: tuple[str, ...] = ("model", "config")) -> dict[str, Any]:
    """A checkpoint written by :func:`save_checkpoint` (tensors, numbers, strings, containers only),
    with the ``required`` keys; anything else raises :class:`RunError` naming the file."""
    import pickle
    import struct
    import warnings
    import zipfile

    import torch

    path = Path(path)
    if not path.is_file():
        raise RunError(f"{path}: no checkpoint (train first: nlos train --out {path.parent})")
    try:
        with warnings.catch_warnings():
            # the safe unpickler's notes on foreign pickles: the error below says what is wrong
            warnings.simplefilter("ignore")
            ckpt = torch.load(path, weights_only=True)
    except (pickle.UnpicklingError, EOFError, RuntimeError, zipfile.BadZipFile, ValueError, OSError,
            # what a legacy (non-zip) pickle of random bytes trips over inside the unpickler
            IndexError, KeyError, TypeError, AttributeError, UnicodeDecodeError, struct.error) as exc:
        # torch's message suggests loading with weights_only=False, which is never safe for a file of unknown origin
        kind = "is damaged or holds objects other than tensors and plain values" if isinstance(exc, pickle.UnpicklingError) \
            else "is empty, truncated or not a torch checkpoint"
        raise RunError(f"{path}: cannot be read as a checkpoint: it {kind} ({type(exc).__name__})") from None
    if not isinstance(ckpt, dict):
        raise RunError(f"{path}: expected a checkpoint dictionary, got {type(ckpt).__name__}")
    missing = [k for k in required if k not in ckpt]
    if missing:
        raise RunError(f"{path}: field {missing[0]!r} is missing: not a checkpoint of nlos train")
    return ckpt
