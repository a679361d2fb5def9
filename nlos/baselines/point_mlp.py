"""Trivial point classifiers: the majority class, and an MLP on each point's own features."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from sim.labels import N_CLASSES
from ..datasets import Recording

__all__ = ["majority_class", "PointMLP", "train_point_mlp", "current_points"]


def current_points(sequences: list[Recording]) -> tuple[np.ndarray, np.ndarray]:
    """All points (N, 4) ``[x, y, doppler, rcs]`` and labels (N,) of some sequences."""
    return (np.concatenate([s.points for s in sequences]).astype(np.float32),
            np.concatenate([s.labels for s in sequences]))


def majority_class(labels: np.ndarray) -> int:
    """The most frequent known label."""
    return int(np.bincount(labels[labels >= 0], minlength=N_CLASSES).argmax())


class PointMLP(nn.Module):
    """Per-point classifier on ``(x, y, doppler, rcs)``: no context, no camera."""

    def __init__(self, hidden: int = 64):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(4, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, N_CLASSES))
        self.register_buffer("scale", torch.tensor([20.0, 20.0, 5.0, 20.0]))
        self.register_buffer("shift", torch.tensor([0.0, 0.0, 0.0, -20.0]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net((x - self.shift) / self.scale)


def train_point_mlp(points: np.ndarray, labels: np.ndarray, epochs: int = 5, seed: int = 0, batch: int = 4096) -> PointMLP:
    """Fit the MLP with AdamW and cross-entropy (seeded)."""
    torch.manual_seed(seed)
    keep = labels >= 0
    x, y = torch.from_numpy(points[keep]), torch.from_numpy(labels[keep]).long()
    model = PointMLP()
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=1e-4)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        for idx in torch.randperm(len(x), generator=gen).split(batch):
            loss = nn.functional.cross_entropy(model(x[idx]), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
    return model.eval()
