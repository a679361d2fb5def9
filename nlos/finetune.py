"""Starting a run from another run's weights (``nlos train --init``): which layers load, which
parts stay frozen, and the learning rate of the loaded layers.

Matching rule. A tensor of the new model (parameter or buffer) is loaded when the source has one
of the same name and shape; every other tensor keeps the fresh initialisation the run's seed gives
it, and the log lists both those and the source's tensors left unused (the camera branch of a
fusion source when the new model is radar-only, a positional embedding when the BEV grid differs,
a head when the classes differ). The source is refused as *another architecture* when its
``architecture`` differs, or when fewer than half of the tensors the two models share by name
(scalars such as BatchNorm's step counts left out) agree in shape: a different ``channels`` changes
the radar encoder, the attention and the decoder (about 60 % of a camera model's tensors, all but
a few of a radar-only one's), whereas a different grid, depth range or head changes a few. A frozen part
must have been loaded whole: freezing fresh weights would keep them random.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from sim.schema import FieldError, Schema, spec

from .checkpoint import RunDir, RunError, check_finite, load_checkpoint

if TYPE_CHECKING:  # torch is loaded on first use: the command line reads PARTS without it
    import torch
    from torch import nn

__all__ = ["PARTS", "InitConfig", "Source", "Match", "read_source", "initialise", "freeze", "train_mode", "param_groups"]

#: Parts of the fusion model (:class:`nlos.models.FusionModel`) by the name prefixes of their
#: tensors: ``--freeze`` takes these names.
PARTS: dict[str, tuple[str, ...]] = {
    "radar_encoder": ("radar.",),
    "camera_encoder": ("camera.",),
    "attention": ("fusion.",),
    "heads": ("up_half.", "up_full.", "surface_head.", "point_head."),
}


@dataclass(frozen=True)
class InitConfig(Schema):
    """Where a run's weights start (the ``[init]`` table of a training configuration).

    ``source``: a run directory (its ``best.pt``) or a checkpoint file written by ``nlos train``;
    empty: fresh weights. ``sha256``: of the source checkpoint's bytes; ``train`` fills it in (the
    run's configuration records what it started from), and when given the file must have it.
    ``freeze``: parts of :data:`PARTS` kept as loaded (no gradient, BatchNorm statistics fixed);
    ``lr_scale``: the loaded layers learn at ``lr_scale`` times the learning rate, fresh ones at it.
    """

    source: str = ""
    sha256: str = ""
    freeze: tuple[str, ...] = spec((), items=tuple(PARTS))
    lr_scale: float = spec(1.0, gt=0.0, max=100.0)

    def _check(self) -> None:
        if len(set(self.freeze)) != len(self.freeze):
            raise FieldError("freeze", f"a part is named twice: {list(self.freeze)}")
        if self.sha256 and (len(self.sha256) != 64 or any(c not in "0123456789abcdef" for c in self.sha256)):
            raise FieldError("sha256", f"expected 64 lower-case hexadecimal digits, got {self.sha256!r}")
        if not self.source:
            for name, set_ in (("freeze", bool(self.freeze)), ("lr_scale", self.lr_scale != 1.0), ("sha256", bool(self.sha256))):
                if set_:
                    raise FieldError(name, "applies to loaded layers: give the run to start from (source, or --init)")


@dataclass(frozen=True)
class Source:
    """A source checkpoint as read: its file, the sha256 of its bytes, its architecture and weights."""

    path: Path
    sha256: str
    architecture: str
    state: dict[str, torch.Tensor]


@dataclass(frozen=True)
class Match:
    """How a source's tensors map onto a model: names ``loaded``; ``fresh`` (not in the source);
    ``mismatched`` ``(name, source shape, model shape)``; ``unused`` source names."""

    loaded: tuple[str, ...]
    fresh: tuple[str, ...]
    mismatched: tuple[tuple[str, tuple[int, ...], tuple[int, ...]], ...]
    unused: tuple[str, ...]


def read_source(source: str | Path, sha256: str = "") -> Source:
    """The checkpoint of a run directory (its ``best.pt``) or a checkpoint file, read ``weights_only``.

    Raises:
        RunError: no checkpoint, one that cannot be read safely, or not the expected ``sha256``.
    """
    import torch

    path = Path(source)
    if path.is_dir():
        path = RunDir(path).best
    ckpt = load_checkpoint(path)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    if sha256 and digest != sha256:
        raise RunError(f"{path}: its sha256 is {digest}, the configuration expects {sha256} (the source changed)")
    state, config = ckpt["model"], ckpt["config"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise RunError(f"{path}: field 'model' is not a state dict of tensors")
    check_finite(state, path)
    architecture = config.get("architecture", "fusion") if isinstance(config, dict) else "fusion"
    return Source(path, digest, str(architecture), state)


def _match(model: nn.Module, state: dict[str, torch.Tensor]) -> Match:
    own = model.state_dict()
    loaded, fresh, mismatched = [], [], []
    for name, tensor in own.items():
        if name not in state:
            fresh.append(name)
        elif state[name].shape != tensor.shape:
            mismatched.append((name, tuple(state[name].shape), tuple(tensor.shape)))
        else:
            loaded.append(name)
    return Match(tuple(loaded), tuple(fresh), tuple(mismatched), tuple(n for n in state if n not in own))


def _names(names: list[str], universe: list[str], limit: int = 6) -> str:
    """``names`` for a log line: a top-level module all of whose tensors are named as ``module.*``."""
    groups: dict[str, list[str]] = {}
    for n in names:
        groups.setdefault(n.split(".")[0], []).append(n)
    parts = []
    for top, members in groups.items():
        if len(members) > 1 and len(members) == sum(u.split(".")[0] == top for u in universe):
            parts.append(f"{top}.* ({len(members)} tensors)")
        else:
            parts.extend(members)
    more = f" and {len(parts) - limit} more" if len(parts) > limit else ""
    return ", ".join(parts[:limit]) + more


def _shape(s: tuple[int, ...]) -> str:
    return "[" + ", ".join(map(str, s)) + "]"


def initialise(model: nn.Module, source: Source, architecture: str, log=print) -> Match:
    """Copy every tensor of ``source`` that fits ``model`` by name and shape (the rest stay as they
    are: freshly initialised) and log what was loaded and what was not.

    Raises:
        RunError: the source is another architecture (see the module's matching rule), naming the
            layers that do not fit.
    """
    import torch

    if source.architecture != architecture:
        raise RunError(f"{source.path}: a {source.architecture} checkpoint cannot initialise a {architecture} model "
                       f"(its layers {_names(list(source.state), list(source.state), 3)} are not this model's)")
    match = _match(model, source.state)
    own = model.state_dict()
    # scalars (BatchNorm's step counts) fit any model: they say nothing about the architecture
    agree = sum(own[n].dim() > 0 for n in match.loaded)
    shared = agree + sum(len(t) > 0 for _, _, t in match.mismatched)
    if 2 * agree < shared or not agree:
        detail = ", ".join(f"{n} {_shape(s)} in the source, {_shape(t)} here" for n, s, t in match.mismatched[:4])
        more = f" and {len(match.mismatched) - 4} more" if len(match.mismatched) > 4 else ""
        why = (f"{shared - agree} of the {shared} layers it shares with this model differ in shape: {detail}{more}"
               if shared else f"no layer of this model is in it (it has {_names(list(source.state), list(source.state), 3)})")
        raise RunError(f"{source.path}: another architecture, cannot initialise this model: {why}")
    with torch.no_grad():
        for name in match.loaded:
            own[name].copy_(source.state[name])
    universe = list(own)
    log(f"init from {source.path} (sha256 {source.sha256[:12]}): loaded {len(match.loaded)} of {len(universe)} tensors")
    fresh = list(match.fresh) + [m[0] for m in match.mismatched]
    if fresh:
        log(f"initialised fresh: {_names(fresh, universe)}")
    for name, s, t in match.mismatched:
        log(f"  {name}: {_shape(s)} in the source, {_shape(t)} here")
    if match.unused:
        log(f"not used from the source: {_names(list(match.unused), list(source.state))}")
    return match


def _part_names(model: nn.Module, parts: tuple[str, ...]) -> dict[str, list[str]]:
    prefixes = {p: PARTS[p] for p in parts}
    return {p: [n for n in model.state_dict() if n.startswith(pre)] for p, pre in prefixes.items()}


def freeze(model: nn.Module, parts: tuple[str, ...], loaded: tuple[str, ...] | list[str]) -> None:
    """Stop the gradient of every parameter of ``parts`` (their BatchNorm statistics are fixed by
    :func:`train_mode`).

    Raises:
        RunError: a part the model does not have, or one not loaded whole.
    """
    done = set(loaded)
    for part, names in _part_names(model, parts).items():
        if not names:
            raise RunError(f"--freeze {part}: this model has no {part.replace('_', ' ')}")
        fresh = [n for n in names if n not in done]
        if fresh:
            raise RunError(f"--freeze {part}: {_names(fresh, names, 3)} were not loaded from the source; "
                           "freezing them would keep random weights")
    prefixes = tuple(pre for p in parts for pre in PARTS[p])
    for name, param in model.named_parameters():
        if name.startswith(prefixes):
            param.requires_grad_(False)


def train_mode(model: nn.Module, parts: tuple[str, ...]) -> None:
    """Training mode, with the frozen parts in evaluation mode (BatchNorm keeps their statistics)."""
    model.train()
    for part in parts:
        for prefix in PARTS[part]:
            model.get_submodule(prefix.rstrip(".")).eval()


def param_groups(model: nn.Module, loaded: tuple[str, ...] | list[str], lr: float, lr_scale: float) -> list[dict]:
    """Optimizer groups of the trainable parameters: fresh ones at ``lr``, loaded ones at
    ``lr * lr_scale`` (one group when nothing was loaded)."""
    done = set(loaded)
    fresh, reused = [], []
    for name, param in model.named_parameters():
        if param.requires_grad:
            (reused if name in done else fresh).append(param)
    return [{"params": ps, "lr": g_lr} for ps, g_lr in ((fresh, lr), (reused, lr * lr_scale)) if ps]
