"""What every point classifier returns (a leaf: the models and the training import it)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["Outputs"]


@dataclass
class Outputs:
    """``point_logits`` (M, 6) for the batch's query points; ``surface_logits`` (B, H, W), or
    None for point classifiers without a surface head; ``semantic_logits`` (B, 6, h, w) at 1/8
    image resolution, or None without a camera."""

    point_logits: torch.Tensor
    surface_logits: torch.Tensor | None = None
    semantic_logits: torch.Tensor | None = None
