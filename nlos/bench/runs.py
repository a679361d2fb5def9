"""Trained runs of the benchmark under ``OUT/runs/NAME``, kept for reuse when they finished with the
same configuration on the same data."""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch

from sim.progress import Progress, prefixed
from sim.schema import to_dict

from ..checkpoint import RunDir, RunError, load_checkpoint
from ..data import FrameDataset, collate
from ..datasets import Recording
from ..models import count_parameters, macs_per_frame
from ..train import TRAIN_SPLITS, TrainConfig, load_run, train

__all__ = ["Fitted", "Runs", "data_fingerprint", "finished"]


def data_fingerprint(data: Path) -> str:
    """The data's identity: the manifest lists every scenario with its seed and configuration hash."""
    return hashlib.sha256((data / "manifest.json").read_bytes()).hexdigest()


def _nan_for_none(x):
    """Checkpoint metrics with the NaNs that JSON stored as null back, as a fresh run has them."""
    if isinstance(x, dict):
        return {k: _nan_for_none(v) for k, v in x.items()}
    return float("nan") if x is None else x


def finished(run: Path, cfg: TrainConfig, data: str) -> bool:
    """Whether ``run`` holds a completed training of exactly this configuration on this data
    (``data``: the fingerprint the bench wrote beside the run)."""
    try:
        same = json.loads(RunDir(run).config.read_text()) == json.loads(json.dumps(to_dict(cfg)))
        same = same and (run / "data.txt").read_text() == data
        epochs = sum(1 for line in RunDir(run).metrics.read_text().splitlines() if line.strip())
    except (OSError, ValueError):
        return False
    if not (same and epochs == cfg.epochs and RunDir(run).best.exists()):
        return False
    # the checkpoint itself must come from this configuration (a retraining may have died early)
    try:
        saved = load_checkpoint(RunDir(run).best, required=("config",))["config"]
    except RunError:
        return False
    return json.loads(json.dumps(saved)) == json.loads(json.dumps(to_dict(cfg)))


@dataclass
class Fitted:
    """A trained run: the model (eval mode), its configuration, its held-out point metrics per ego
    condition, parameters, MACs per frame and the seconds it took (training or loading)."""

    model: torch.nn.Module
    config: TrainConfig
    held_out: dict
    params: int
    macs_per_frame: int
    seconds: float


class Runs:
    """Trains (or, with ``reuse``, reloads) the named runs of one benchmark on its sequences."""

    def __init__(self, root: Path, sequences: list[Recording], fingerprint: str, reuse: bool, progress: Progress,
                 log: Callable[[str], None]):
        self.root, self.sequences, self.fingerprint = root, sequences, fingerprint
        self.reuse, self.progress, self.log = reuse, progress, log

    def fit(self, name: str, cfg: TrainConfig) -> Fitted:
        t = time.perf_counter()
        run = self.root / name
        if self.reuse and finished(run, cfg, self.fingerprint):
            model, loaded, meta = load_run(run)
            train_set = FrameDataset([s for s in self.sequences if s.split in TRAIN_SPLITS], loaded.data,
                                     use_camera=loaded.uses_camera)
            held_out, params = _nan_for_none(meta["metrics"]), count_parameters(model)
            macs = macs_per_frame(model, collate([train_set[i] for i in range(min(2, len(train_set)))]))
            self.log(f"[{name}] reusing the finished run {run} (best epoch {meta['epoch']})")
        else:
            # the bench owns its runs: one not reused is trained again in place
            summary = train(self.sequences, run, cfg,
                            progress=prefixed(self.progress, f"{name} "),
                            log=lambda msg: self.log(f"[{name}] {msg}"), force=True)
            (run / "data.txt").write_text(self.fingerprint)
            model, loaded, _ = load_run(run)
            held_out, params, macs = summary["held_out"], summary["params"], summary["macs_per_frame"]
        return Fitted(model, loaded, held_out, params, macs, time.perf_counter() - t)
