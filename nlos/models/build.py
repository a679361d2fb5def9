"""Building a point classifier by name from its own configuration, and its size."""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import torch
from torch import nn

from sim.schema import Schema

from ..bev import BevConfig
from .fusion import FusionModel, ModelConfig
from .point_transformer import PointTransformer, PointTransformerConfig
from .pointnet2 import PointNet2, PointNet2Config

if TYPE_CHECKING:
    from ..data import Batch

__all__ = ["ARCHITECTURES", "CONFIGS", "build_model", "count_parameters", "macs_per_frame"]

#: Each architecture's configuration class (the TOML table of :class:`nlos.train.TrainConfig`
#: that holds it: ``model`` for the fusion model, else the architecture's own name).
CONFIGS: dict[str, type[Schema]] = {
    "fusion": ModelConfig,
    "pointnet2": PointNet2Config,
    "point_transformer": PointTransformerConfig,
}
#: Point classifiers: the fusion model and the learned baselines of paper Table 2.
ARCHITECTURES = tuple(CONFIGS)

_BUILDERS: dict[str, Callable[[Schema, BevConfig], nn.Module]] = {
    "fusion": lambda cfg, bev: FusionModel(bev, cfg),
    "pointnet2": lambda cfg, bev: PointNet2(cfg),
    "point_transformer": lambda cfg, bev: PointTransformer(cfg),
}


def build_model(architecture: str, cfg: Schema, bev: BevConfig) -> nn.Module:
    """The ``architecture`` network with its configuration ``cfg`` (an instance of
    ``CONFIGS[architecture]``) on the grid ``bev`` (what the fusion model rasterizes onto)."""
    if architecture not in CONFIGS:
        raise ValueError(f"unknown architecture {architecture!r}; expected one of {', '.join(ARCHITECTURES)}")
    if not isinstance(cfg, CONFIGS[architecture]):
        raise TypeError(f"a {architecture} model takes a {CONFIGS[architecture].__name__}, got {type(cfg).__name__}")
    return _BUILDERS[architecture](cfg, bev)


def count_parameters(model: nn.Module) -> int:
    """Trainable parameters of ``model``."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def macs_per_frame(model: nn.Module, batch: Batch) -> int:
    """Multiply-accumulates of one forward pass per frame of ``batch`` (PyTorch's FLOP counter / 2)."""
    from torch.utils.flop_counter import FlopCounterMode

    was = model.training
    model.eval()
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        model(batch)
    model.train(was)
    return counter.get_total_flops() // 2 // batch.size
