"""Training and evaluation of the fusion model (losses of Eq. 10, 14 and the semantic auxiliary).

``train`` writes ``RUN/config.json``, ``RUN/metrics.jsonl`` (one line per epoch: losses and
validation metrics), ``RUN/best.pt`` (the state dict with the best validation macro-F1, its
configuration and metrics; load it with :func:`load_run`, which uses ``weights_only=True``) and
``RUN/last.pt`` (the state after the last finished epoch, which ``resume`` continues from). A
directory that already holds a run is refused unless forced or resumed (:mod:`nlos.checkpoint`).
A run may start from another run's weights (``TrainConfig.init``, :mod:`nlos.finetune`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader

from sim.dataset import DatasetError
from sim.labels import N_CLASSES
from sim.progress import Progress, silent
from sim.schema import ConfigError, Schema, from_dict, load_over, spec, to_dict

from .bev import BevConfig
from .checkpoint import RunDir, RunError, check_finite, claim_run, load_checkpoint, save_checkpoint
from .data import Batch, DataConfig, FrameDataset, collate
from .datasets import Recording, open_dataset
from .finetune import InitConfig, freeze, initialise, param_groups, read_source, train_mode
from .metrics import confusion, point_metrics, surface_metrics
from .models import (ARCHITECTURES, ModelConfig, Outputs, PointNet2Config, PointTransformerConfig, build_model, count_parameters,
                     macs_per_frame)

__all__ = ["TrainConfig", "QUICK", "load_train_config", "train", "load_run", "predict", "evaluate_model",
           "TRAIN_SPLITS", "HELD_OUT", "summary_text", "saved_config", "load_fusion_run"]

#: Splits of the paper's protocol: the model trains on ``train`` and is scored on the rest
#: (``test`` is the Radar Ghost Dataset's name for its evaluation split).
TRAIN_SPLITS = ("train",)
HELD_OUT = ("val", "eval", "test")


@dataclass(frozen=True)
class TrainConfig(Schema):
    """Optimisation and loss settings, with the data and model configurations.

    ``architecture``: the fusion model (sized by ``model``), or a baseline point classifier
    (Kraus et al.'s PointNet++ sized by ``pointnet2``, Wu et al.'s point transformer by
    ``point_transformer``); ``aux_loss``: the semantic
    auxiliary loss (supp. Table 4 "w/o Aux loss" turns it off); ``class_weighting``: cross-entropy
    weights ``(median freq / freq)^0.5`` for the rare classes; ``train_frame_stride``: train on
    every n-th frame only (quick ablations); ``init``: the weights the run starts from, the parts
    kept frozen and the loaded layers' learning rate (:class:`nlos.finetune.InitConfig`).
    """

    data: DataConfig = spec(factory=DataConfig)
    model: ModelConfig = spec(factory=ModelConfig)
    pointnet2: PointNet2Config = spec(factory=PointNet2Config)
    point_transformer: PointTransformerConfig = spec(factory=PointTransformerConfig)
    architecture: str = spec("fusion", choices=ARCHITECTURES)
    epochs: int = spec(20, min=1, max=10000)
    batch_size: int = spec(8, min=1, max=1024)
    lr: float = spec(2e-3, gt=0.0, max=1.0)
    weight_decay: float = spec(1e-4, min=0.0, max=1.0)
    surface_weight: float = spec(1.0, min=0.0)
    semantic_weight: float = spec(0.5, min=0.0)
    aux_loss: bool = True
    class_weighting: bool = True
    seed: int = 0
    train_frame_stride: int = spec(1, min=1, max=1000)
    eval_frame_stride: int = spec(1, min=1, max=1000)
    init: InitConfig = spec(factory=InitConfig)

    @property
    def network(self) -> ModelConfig | PointNet2Config | PointTransformerConfig:
        """The configuration of the network ``architecture`` names."""
        return self.model if self.architecture == "fusion" else getattr(self, self.architecture)

    def build(self) -> torch.nn.Module:
        """A fresh network of ``architecture`` on the data's grid."""
        return build_model(self.architecture, self.network, self.data.bev)

    @property
    def uses_camera(self) -> bool:
        """Whether the network reads camera images (the fusion model with its camera branch)."""
        return self.architecture == "fusion" and self.model.use_camera


#: The ``--quick`` configuration: a coarser grid and a small model that train in minutes on 2 cores.
QUICK = TrainConfig(
    data=DataConfig(bev=BevConfig(resolution=0.5), image_scale=0.5),
    model=ModelConfig(channels=24, image_channels=32, depth_bins=24, attention_layers=1),
    epochs=8,
    batch_size=8,
    lr=3e-3,
)


def load_train_config(path: str | Path | None, quick: bool = False) -> TrainConfig:
    """Defaults (or :data:`QUICK`), overridden by a TOML file's fields."""
    return load_over(TrainConfig, QUICK if quick else TrainConfig(), path)


def _class_weights(sequences: list[Recording]) -> torch.Tensor:
    labels = np.concatenate([s.labels for s in sequences])
    freq = np.bincount(labels[labels >= 0], minlength=N_CLASSES).astype(float)
    freq = np.maximum(freq, 1.0) / max(freq.sum(), 1.0)
    w = np.sqrt(np.median(freq) / freq)
    return torch.tensor(w / w.mean(), dtype=torch.float32)


def losses(out: Outputs, batch: Batch, cfg: TrainConfig, weights: torch.Tensor | None) -> dict[str, torch.Tensor]:
    """L_pt (Eq. 10), L_surf (Eq. 14) and L_sem; ``total`` their weighted sum."""
    labels = batch.labels
    known = labels >= 0
    if known.any():
        pt = F.cross_entropy(out.point_logits[known], labels[known], weight=weights)
    else:
        pt = out.point_logits.sum() * 0.0
    total = pt
    terms = {"point": pt}
    if out.surface_logits is not None:
        surf = F.binary_cross_entropy_with_logits(out.surface_logits, batch.surface)
        total = total + cfg.surface_weight * surf
        terms["surface"] = surf
    # real recordings have no semantic maps: the auxiliary loss needs them
    if out.semantic_logits is not None and cfg.aux_loss and batch.semantic is not None:
        sem_logits = F.interpolate(out.semantic_logits, size=batch.semantic.shape[-2:], mode="bilinear", align_corners=False)
        sem = F.cross_entropy(sem_logits, batch.semantic)
        total = total + cfg.semantic_weight * sem
        terms["semantic"] = sem
    terms["total"] = total
    return terms


@torch.no_grad()
def predict(model: torch.nn.Module, dataset: FrameDataset, batch_size: int, frames: Iterable[int] | None = None):
    """Yield ``(batch, outputs)`` over the dataset in order (model in eval mode)."""
    model.eval()
    index = list(range(len(dataset))) if frames is None else list(frames)
    for start in range(0, len(index), batch_size):
        batch = collate([dataset[i] for i in index[start : start + batch_size]])
        yield batch, model(batch)


def evaluate_model(model: torch.nn.Module, dataset: FrameDataset, batch_size: int, stride: int = 1) -> dict:
    """Point and surface metrics overall and per ego condition (``static``, ``dynamic``)."""
    cms = {k: np.zeros((N_CLASSES, N_CLASSES), dtype=np.int64) for k in ("all", "static", "dynamic")}
    surf = {k: ([], []) for k in cms}
    for batch, out in predict(model, dataset, batch_size, range(0, len(dataset), stride)):
        pred = out.point_logits.argmax(1).numpy()
        labels = batch.labels.numpy()
        qb = batch.batch[batch.query].numpy()
        prob = torch.sigmoid(out.surface_logits).numpy() if out.surface_logits is not None else None
        gt = batch.surface.numpy()
        for b, ego in enumerate(batch.ego):
            m = qb == b
            for key in ("all", ego):
                if key in cms:
                    cms[key] += confusion(pred[m], labels[m], N_CLASSES)
                    if prob is not None:
                        surf[key][0].append(prob[b])
                        surf[key][1].append(gt[b])
    report = {}
    for key, cm in cms.items():
        if cm.sum() == 0 and not surf[key][0]:
            continue
        r = point_metrics(cm)
        if surf[key][0]:
            r.update(surface_metrics(np.stack(surf[key][0]), np.stack(surf[key][1])))
        report[key] = r
    return report


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, float) and math.isnan(x):
        return None
    return x


def _data_identity(sequences: list[Recording]) -> str:
    """What a resumed run must train on again: every sequence's name, split and size."""
    blob = json.dumps([[s.name, s.split, s.n_frames, len(s.points)] for s in sequences])
    return hashlib.sha256(blob.encode()).hexdigest()


def _rng_state(loader: torch.Generator) -> dict:
    """The random states a resumed run continues from: torch's, numpy's and the loader's shuffling."""
    _, keys, pos, has_gauss, gauss = np.random.get_state()
    return {"torch": torch.get_rng_state(), "loader": loader.get_state(),
            "numpy": {"keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos), "has_gauss": int(has_gauss),
                      "gauss": float(gauss)}}


def _set_rng_state(state: dict, loader: torch.Generator) -> None:
    torch.set_rng_state(state["torch"])
    loader.set_state(state["loader"])
    n = state["numpy"]
    np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"]))


def _differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Dotted fields whose values differ between two configuration dictionaries, ``a -> b``."""
    out = []
    for k in sorted(set(a) | set(b)):
        x, y = a.get(k), b.get(k)
        if isinstance(x, dict) and isinstance(y, dict):
            out += _differences(x, y, f"{prefix}{k}.")
        elif x != y:
            out.append(f"{prefix}{k} {x!r} -> {y!r}")
    return out


#: What ``last.pt`` holds besides the model and its configuration.
_RESUME_FIELDS = ("epoch", "optimizer", "scheduler", "rng", "best", "loaded", "data", "seconds")


#: ``[data]`` fields that runs of earlier versions saved, with the only value this version
#: reads them as: the lift rays' stride is the camera encoder's (a camera run had to have 8),
#: and ages come from the recordings' timestamps (the same as a 0.1 s step at 10 Hz).
_RETIRED = {"camera_stride": 8, "frame_period": 0.1}


def saved_config(saved: dict, source: str) -> TrainConfig:
    """The configuration a run saved (its ``config.json`` or a checkpoint's ``config``), read
    with the retired fields that hold their only value dropped; :class:`RunError` where it does
    not fit this version."""
    data = saved.get("data") if isinstance(saved, dict) else None
    if isinstance(data, dict):
        changed = [f"data.{k} = {data[k]!r} (only {v!r} is read now)" for k, v in _RETIRED.items() if k in data and data[k] != v]
        if changed:
            raise RunError(f"{source}: a retired field with another value: {', '.join(changed)}; train the run again")
        saved = {**saved, "data": {k: v for k, v in data.items() if k not in _RETIRED}}
    try:
        return from_dict(TrainConfig, saved, source=source)
    except ConfigError as exc:
        raise RunError(str(exc)) from None


def _resumed(out: Path, cfg: TrainConfig | None) -> tuple[TrainConfig, dict]:
    """The configuration and state of the run in ``out`` that ``--resume`` continues.

    Raises:
        RunError: nothing to resume, a finished run, or ``cfg`` not the run's (``init`` aside).
    """
    run = RunDir(out)
    path = run.last
    if not path.is_file():
        why = ("it holds no run of nlos train" if not run.config.exists()
               else "its run was written before runs could be resumed" if run.best.exists()
               else "it was interrupted before its first epoch ended")
        raise RunError(f"{path}: nothing to resume ({why}); train with --out {out} (--force replaces what is there)")
    state = load_checkpoint(path, required=("model", "config", *_RESUME_FIELDS))
    saved = saved_config(state["config"], f"{path} (its config)")
    if cfg is not None:
        diff = _differences(to_dict(saved), to_dict(dataclasses.replace(cfg, init=saved.init)))
        if diff:
            raise RunError(f"{out}: was started with another configuration ({'; '.join(diff[:3])}); --resume continues it "
                           f"with its own (leave out --config and --quick), --out {out} --force replaces it")
    if state["epoch"] >= saved.epochs:
        raise RunError(f"{out}: the run finished ({state['epoch']} of {saved.epochs} epochs, best epoch "
                       f"{state['best']['epoch']}): nothing to resume")
    return saved, state


def _start(model: torch.nn.Module, cfg: TrainConfig, state: dict | None, log) -> tuple[TrainConfig, tuple[str, ...]]:
    """Put the starting weights into ``model``: the resumed state's, the ``init`` source's where
    they fit, or none (the fresh ones). Returns the configuration (with the source's sha256 filled
    in) and the names of the tensors loaded from the source."""
    if state is not None:
        try:
            model.load_state_dict(state["model"])
        except (RuntimeError, TypeError, AttributeError) as exc:  # torch lists every key: keep its first line
            raise RunError(f"the run's last.pt: its weights do not fit the model of its configuration: "
                           f"{str(exc).splitlines()[0]}") from None
        return cfg, tuple(state["loaded"])
    if not cfg.init.source:
        return cfg, ()
    source = read_source(cfg.init.source, cfg.init.sha256)
    loaded = initialise(model, source, cfg.architecture, log).loaded
    return dataclasses.replace(cfg, init=dataclasses.replace(cfg.init, sha256=source.sha256)), loaded


@dataclass
class _Loop:
    """What the epochs step: the optimizer, its one-cycle schedule and the shuffling loader with
    its generator (whose state a resumed run restores)."""

    opt: torch.optim.Optimizer
    sched: torch.optim.lr_scheduler.LRScheduler
    gen: torch.Generator
    loader: DataLoader

    def restore(self, state: dict) -> None:
        self.opt.load_state_dict(state["optimizer"])
        self.sched.load_state_dict(state["scheduler"])
        _set_rng_state(state["rng"], self.gen)


def _loop(model: torch.nn.Module, cfg: TrainConfig, loaded: tuple[str, ...], train_set: FrameDataset) -> _Loop:
    opt = torch.optim.AdamW(param_groups(model, loaded, cfg.lr, cfg.init.lr_scale), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps = cfg.epochs * math.ceil(len(train_set) / cfg.batch_size)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=[g["lr"] for g in opt.param_groups], total_steps=steps, pct_start=0.15)
    gen = torch.Generator().manual_seed(cfg.seed)
    loader = DataLoader(train_set, batch_size=cfg.batch_size, shuffle=True, collate_fn=collate, generator=gen, drop_last=False)
    return _Loop(opt, sched, gen, loader)


def _train_epoch(model: torch.nn.Module, loop: _Loop, batches: Iterable[Batch], cfg: TrainConfig,
                 weights: torch.Tensor | None) -> dict[str, float]:
    """One pass over the training batches; the mean of each loss term."""
    train_mode(model, cfg.init.freeze)
    sums: dict[str, float] = {}
    n = 0
    for batch in batches:
        terms = losses(model(batch), batch, cfg, weights)
        loop.opt.zero_grad()
        terms["total"].backward()
        loop.opt.step()
        loop.sched.step()
        for k, v in terms.items():
            sums[k] = sums.get(k, 0.0) + float(v.detach())
        n += 1
    return {k: v / max(n, 1) for k, v in sums.items()}


def _splits(data: str | Path | list[Recording], state: dict | None, out: Path) -> tuple[list[Recording], list[Recording], str]:
    """The training and the held-out sequences of the data, and its identity (which a resumed
    run's ``state`` must have)."""
    sequences = open_dataset(data) if not isinstance(data, list) else data
    train_seqs = [s for s in sequences if s.split in TRAIN_SPLITS]
    held_seqs = [s for s in sequences if s.split in HELD_OUT]
    if not train_seqs:
        raise DatasetError(f"{data}: no sequences in the training split {TRAIN_SPLITS}")
    if not any((s.labels >= 0).any() for s in train_seqs):
        raise DatasetError(f"{data}: no labelled point in the training split (every label is unknown): label the "
                           "recordings first (nlos.autolabel), or score a trained run on them (nlos evaluate, nlos stats)")
    data_id = _data_identity(train_seqs + held_seqs)
    if state is not None and state["data"] != data_id:
        raise RunError(f"{out}: was trained on other data (scenario names, splits or sizes differ); resume it on its own --data")
    return train_seqs, held_seqs, data_id


def _new_run(run: RunDir, cfg: TrainConfig) -> None:
    run.path.mkdir(parents=True, exist_ok=True)
    # a replaced run's checkpoints must not outlive it (--resume would continue the old state)
    for old in (run.best, run.last):
        old.unlink(missing_ok=True)
    run.config.write_text(json.dumps(to_dict(cfg), indent=1) + "\n")


def _resume(run: RunDir, loop: _Loop, state: dict, cfg: TrainConfig, log) -> tuple[int, float, dict]:
    """Restore the loop of an interrupted run; its finished epochs, seconds and best so far."""
    loop.restore(state)
    first, seconds, best = state["epoch"], state["seconds"], state["best"]
    # an epoch logged after the last resumable state is trained again
    lines = run.metrics.read_text().splitlines(keepends=True)[:first]
    run.metrics.write_text("".join(lines))
    log(f"resuming {run.path} after epoch {first} of {cfg.epochs} (best so far: epoch {best['epoch']}, "
        f"macro-F1 {best['score']:.3f})")
    return first, seconds, best


def train(
    data: str | Path | list[Recording],
    out: str | Path,
    cfg: TrainConfig | None,
    progress: Progress = silent,
    log=print,
    force: bool = False,
    resume: bool = False,
) -> dict:
    """Train on the ``train`` split and keep the best model by held-out macro-F1.

    Without held-out sequences (splits :data:`HELD_OUT`) the scores, and the choice of the best
    epoch, are on the training frames; the log, the metrics and the summary say so
    (``scored_on``). After every epoch ``last.pt`` keeps what a resumed run needs (model,
    optimizer, scheduler, epoch, best so far, random states); a resumed run ends with the same
    weights and metrics as one never stopped.

    Args:
        data: a dataset spec (see :func:`nlos.datasets.open_dataset`) or sequences.
        out: the run directory; one that already holds a run is refused unless ``force`` or ``resume``.
        cfg: the configuration; with ``resume``, None takes the run's own and any other must be it
            (``init`` aside: a resumed run keeps its start).
        progress: wraps the per-epoch batch iterator (e.g. ``tqdm``), given ``total=`` and ``desc=``.
        resume: continue the run in ``out`` after its last finished epoch, on the same data.
    Returns:
        summary: params, MACs per frame, seconds, best epoch and its held-out metrics.
    """
    out = Path(out)
    run = RunDir(out)
    if resume:
        cfg, state = _resumed(out, cfg)
    else:
        claim_run(out, force)
        state = None
    torch.manual_seed(cfg.seed)
    model = cfg.build()
    cfg, loaded = _start(model, cfg, state, log)
    n_params = count_parameters(model)
    freeze(model, cfg.init.freeze, loaded)
    train_seqs, held_seqs, data_id = _splits(data, state, out)
    scored_on = "held-out frames" if held_seqs else "training frames"
    train_set = FrameDataset(train_seqs, cfg.data, use_camera=cfg.uses_camera, frame_stride=cfg.train_frame_stride)
    held_set = FrameDataset(held_seqs or train_seqs, cfg.data, use_camera=cfg.uses_camera)
    macs = macs_per_frame(model, collate([train_set[i] for i in range(min(2, len(train_set)))]))
    frozen = f" ({count_parameters(model):,} trainable: {', '.join(cfg.init.freeze)} frozen)" if cfg.init.freeze else ""
    log(f"model: {n_params:,} parameters{frozen}, {macs / 1e9:.2f} GMACs per frame; "
        f"{len(train_set)} training frames, {len(held_set)} {scored_on} scored after each epoch")
    if not held_seqs:
        log(f"no held-out split ({', '.join(HELD_OUT)}) in the data: every score below is on the training frames")
    if state is None:
        _new_run(run, cfg)
    weights = _class_weights(train_seqs) if cfg.class_weighting else None
    loop = _loop(model, cfg, loaded, train_set)
    first, seconds, best = 0, 0.0, {"score": -1.0, "epoch": -1, "metrics": None}
    if state is not None:
        first, seconds, best = _resume(run, loop, state, cfg, log)
    t0 = time.perf_counter() - seconds
    with open(run.metrics, "w" if state is None else "a") as log_file:
        for epoch in range(first, cfg.epochs):
            loss = _train_epoch(model, loop, progress(loop.loader, total=len(loop.loader), desc=f"epoch {epoch + 1}/{cfg.epochs}"),
                                cfg, weights)
            metrics = evaluate_model(model, held_set, cfg.batch_size, cfg.eval_frame_stride)
            score = metrics["all"]["macro_f1"]
            record = {"epoch": epoch + 1, "seconds": time.perf_counter() - t0, "loss": loss, "held_out": metrics,
                      "scored_on": scored_on}
            log_file.write(json.dumps(_jsonable(record)) + "\n")
            log_file.flush()
            log(f"epoch {epoch + 1}: loss {loss['total']:.3f}, {scored_on.removesuffix(' frames')} accuracy "
                f"{metrics['all']['accuracy']:.3f}, macro-F1 {score:.3f}, surface IoU {metrics['all'].get('surface_iou', float('nan')):.3f}")
            if score > best["score"]:
                best = {"score": score, "epoch": epoch + 1, "metrics": metrics}
                save_checkpoint(run.best, {"model": model.state_dict(), "config": to_dict(cfg), "epoch": epoch + 1,
                                           "metrics": _jsonable(metrics), "scored_on": scored_on})
            save_checkpoint(run.last, {"model": model.state_dict(), "config": to_dict(cfg), "epoch": epoch + 1,
                                       "optimizer": loop.opt.state_dict(), "scheduler": loop.sched.state_dict(),
                                       "rng": _rng_state(loop.gen), "best": best, "loaded": list(loaded), "data": data_id,
                                       "seconds": time.perf_counter() - t0})
    return {"params": n_params, "macs_per_frame": int(macs), "train_seconds": time.perf_counter() - t0,
            "best_epoch": best["epoch"], "held_out": best["metrics"], "scored_on": scored_on}


def summary_text(run: str | Path, summary: dict, epochs: int) -> str:
    """One line on a finished run: its best epoch and held-out scores, size and time."""
    held = summary["held_out"]["all"]
    return (f"{run}: best epoch {summary['best_epoch']} of {epochs}, {summary['scored_on']}: accuracy {held['accuracy']:.3f}, "
            f"macro-F1 {held['macro_f1']:.3f}, surface IoU {held.get('surface_iou', float('nan')):.3f}; "
            f"{summary['params']:,} parameters, {summary['macs_per_frame'] / 1e9:.2f} GMACs per frame, "
            f"{summary['train_seconds']:.0f} s")


def load_run(run: str | Path) -> tuple[torch.nn.Module, TrainConfig, dict]:
    """The best model of a run directory, its configuration and checkpoint metadata.

    Raises:
        RunError: no checkpoint, one that cannot be read safely, or one whose configuration or
            weights do not fit this version's model.
    """
    path = RunDir(run).best
    ckpt = load_checkpoint(path)
    cfg = saved_config(ckpt["config"], f"{path} (its config)")
    if isinstance(ckpt["model"], dict):
        check_finite(ckpt["model"], path)
    model = cfg.build()
    try:
        model.load_state_dict(ckpt["model"])
    except (RuntimeError, TypeError, AttributeError) as exc:
        raise RunError(f"{path}: its weights do not fit the model of its configuration: {str(exc).splitlines()[0]}") from None
    return model.eval(), cfg, {k: v for k, v in ckpt.items() if k != "model"}


def load_fusion_run(run: str | Path, user: str) -> tuple[torch.nn.Module, TrainConfig, dict]:
    """:func:`load_run` of a fusion-model run: what localizes with its surface map (the sweep, the
    closed loop) refuses a baseline's run before any work (``user`` says who)."""
    model, cfg, meta = load_run(run)
    if cfg.architecture != "fusion":
        raise RunError(f"{run}: a {cfg.architecture} run; {user} localizes with the fusion model's surface map: give a "
                       "run of the fusion model (nlos train, or OUT/runs/proposed of nlos bench)")
    return model, cfg, meta
