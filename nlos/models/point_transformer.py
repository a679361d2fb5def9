"""Point-transformer point classifier (the Wu et al. baseline of paper Table 2).

``accumulated points -> input embedding -> point-transformer blocks (vector self-attention over
the k nearest points in xy, Zhao et al. 2021) -> per-point head``. Every accumulated point is
context and is updated by every block; the batch's ``query`` rows are classified.

The attention of point i over its neighbours j (Zhao et al., Eq. 3-4)::

    delta_ij = theta(p_i - p_j)                                   # relative position encoding
    w_ij     = softmax_j(gamma(phi(x_i) - psi(x_j) + delta_ij))   # subtraction relation, per channel
    y_i      = sum_j w_ij * (alpha(x_j) + delta_ij)

with one weight per group of ``share`` channels (the channel sharing of the authors' code), so
``gamma`` maps C to C / share. Rows stay packed ``(N, C)``; neighbours are packed row indices
found one sample at a time (:func:`nlos.models.points.knn`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch import nn

from sim.labels import N_CLASSES
from sim.schema import FieldError, Schema, spec

from .outputs import Outputs
from .points import INPUTS, knn, mlp, point_features

if TYPE_CHECKING:
    from ..data import Batch

__all__ = ["PointTransformerConfig", "PointTransformer", "neighbour_rows"]


@dataclass(frozen=True)
class PointTransformerConfig(Schema):
    """``channels``: width C of the point features; ``blocks``: point-transformer blocks;
    ``neighbours``: k of the attention neighbourhood (the point itself included); ``share``:
    channels per attention weight; ``position_hidden``: hidden width of the position encoding
    ``theta``; ``head``: hidden width of the classifier, ``dropout`` before its last layer."""

    channels: int = spec(32, min=4, max=1024)
    blocks: int = spec(3, min=1, max=32)
    neighbours: int = spec(16, min=1, max=256)
    share: int = spec(4, min=1, max=1024)
    position_hidden: int = spec(16, min=1, max=1024)
    head: int = spec(64, min=1, max=1024)
    dropout: float = spec(0.0, min=0.0, lt=1.0)

    def _check(self) -> None:
        if self.channels % self.share:
            raise FieldError("share", f"channels ({self.channels}) must be divisible by share ({self.share})")


def neighbour_rows(xy: torch.Tensor, sample: torch.Tensor, size: int, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The k nearest points in xy of every packed point within its own sample.

    One sample at a time, so the distance work is the sum of ``n_b^2``, not ``B * N_max^2``.

    Args:
        xy: (N, 2) m; sample: (N,) long, each row's sample; size: B; k: neighbours.
    Returns:
        rows (N, k') packed row indices, nearest first (the point itself first unless another
        lies on it); valid (N, k') bool, False where the sample has fewer than k' points (those
        entries repeat the nearest row). ``k' = min(k, n_max)``.
    """
    counts = torch.bincount(sample, minlength=size)
    k = min(k, int(counts.max()) if len(sample) else 0)
    rows = torch.zeros(len(sample), k, dtype=torch.long, device=xy.device)
    valid = torch.zeros(len(sample), k, dtype=torch.bool, device=xy.device)
    for b in range(size):
        members = (sample == b).nonzero()[:, 0]  # n_b
        if len(members) == 0:
            continue
        p = xy[members][None]  # 1 x n_b x 2
        _, idx = knn(p, p, torch.ones(p.shape[:2], dtype=torch.bool, device=xy.device), k)  # 1 x n_b x k_b
        kb = idx.shape[2]
        rows[members, :kb] = members[idx[0]]
        rows[members, kb:] = members[idx[0, :, :1]]
        valid[members, :kb] = True
    return rows, valid


class PointTransformerLayer(nn.Module):
    """Vector self-attention with subtraction relation over given neighbourhoods.

    ``gamma`` is ``Linear -> ReLU -> Linear``. Its first layer W1 is linear, so it is applied
    before the subtraction: ``W1 (phi(x_i) - psi(x_j) + delta_ij) = q_i - k_j + W1 delta_ij``
    with ``q = W1 phi(x)`` and ``k = W1 psi(x)`` learned directly (C -> C / share) and
    ``W1 delta_ij = (W1 Theta2) h_ij + W1 b2`` for ``delta_ij = Theta2 h_ij + b2``. Likewise the
    position term of the output, ``sum_j w_ij * delta_ij``, is ``Theta2`` applied to
    ``sum_j w_ij h_ij``. Nothing of width C is formed per pair but the gathered values.
    """

    def __init__(self, channels: int, share: int, position_hidden: int):
        super().__init__()
        self.share = share
        g = channels // share
        self.q = nn.Linear(channels, g)  # W1 phi
        self.k = nn.Linear(channels, g, bias=False)  # W1 psi
        self.v = nn.Linear(channels, channels)  # alpha
        self.theta1 = nn.Linear(2, position_hidden)
        self.theta2 = nn.Linear(position_hidden, channels)
        self.w1 = nn.Linear(channels, g, bias=False)  # gamma's first layer, on delta
        self.gamma2 = nn.Linear(g, g, bias=False)  # a bias would be the same for every j: softmax drops it

    def forward(self, x: torch.Tensor, xy: torch.Tensor, nbr: torch.Tensor, valid: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """Attention of the points ``rows`` (n,) over their neighbours ``nbr`` (n, k), ``valid``
        (n, k), among all points ``x`` (N, C) at ``xy`` (N, 2) m -> (n, C)."""
        n, k = nbr.shape
        c, s = x.shape[1], self.share
        g = c // s
        flat = nbr.reshape(-1)  # index_select: a much cheaper backward than x[nbr] on CPU
        rel = xy[rows, None] - xy.index_select(0, flat).view(n, k, 2)  # n x k x 2, p_i - p_j
        h = torch.relu(self.theta1(rel))  # n x k x H
        w1_delta = F.linear(h, self.w1.weight @ self.theta2.weight, self.w1.weight @ self.theta2.bias)  # n x k x g
        key = self.k(x).index_select(0, flat).view(n, k, g)
        logits = self.gamma2(torch.relu(self.q(x[rows])[:, None] - key + w1_delta))  # n x k x g
        w = logits.masked_fill(~valid[..., None], -1e4).softmax(1)  # n x k x g, sums to 1 over k
        # channel c = i * g + j of a value is scaled by weight j: n x k x share x g
        values = self.v(x).index_select(0, flat).view(n, k, s, g)
        out = (w[:, :, None, :] * values).sum(1)  # n x share x g
        wh = torch.bmm(w.transpose(1, 2), h)  # n x g x H: sum_j w_ij h_ij
        theta2 = self.theta2.weight.view(s, g, -1)  # share x g x H
        out = out + torch.einsum("ngm,sgm->nsg", wh, theta2) + self.theta2.bias.view(s, g)
        return out.reshape(n, c)


class PointTransformerBlock(nn.Module):
    """``x + Linear(LN(PT(ReLU(LN(Linear(x))))))`` then ReLU: Zhao et al.'s residual block with
    LayerNorm in place of BatchNorm (rows are normalised on their own)."""

    def __init__(self, channels: int, share: int, position_hidden: int):
        super().__init__()
        self.proj_in = nn.Sequential(nn.Linear(channels, channels, bias=False), nn.LayerNorm(channels), nn.ReLU(inplace=True))
        self.attn = PointTransformerLayer(channels, share, position_hidden)
        self.norm = nn.LayerNorm(channels)
        self.proj_out = nn.Sequential(nn.ReLU(inplace=True), nn.Linear(channels, channels, bias=False), nn.LayerNorm(channels))

    def forward(self, x: torch.Tensor, xy: torch.Tensor, nbr: torch.Tensor, valid: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """New features (n, C) of the points ``rows`` (n,); every point of ``x`` (N, C) is context."""
        y = self.norm(self.attn(self.proj_in(x), xy, nbr[rows], valid[rows], rows))
        return torch.relu(x[rows] + self.proj_out(y))


class PointTransformer(nn.Module):
    """Point-transformer segmentation network without down-sampling; ``forward(batch)`` takes a
    batch from :func:`nlos.data.collate` and returns ``point_logits`` (M, 6) for its query rows."""

    def __init__(self, cfg: PointTransformerConfig = PointTransformerConfig()):
        super().__init__()
        self.cfg = cfg
        c = cfg.channels
        self.embed = mlp((INPUTS, c, c))
        self.blocks = nn.ModuleList(PointTransformerBlock(c, cfg.share, cfg.position_hidden) for _ in range(cfg.blocks))
        self.head = nn.Sequential(*mlp((c, cfg.head)), nn.Dropout(cfg.dropout), nn.Linear(cfg.head, N_CLASSES))

    def forward(self, batch: Batch) -> Outputs:
        points, sample, query = batch.points, batch.batch, batch.query
        x = self.embed(point_features(points))  # N x C
        if len(points):
            xy = points[:, :2]
            nbr, valid = neighbour_rows(xy, sample, batch.size, self.cfg.neighbours)  # N x k
            every = torch.arange(len(points), device=points.device)
            for block in self.blocks[:-1]:
                x = block(x, xy, nbr, valid, every)
            # the last block's output is needed only where it is classified
            return Outputs(self.head(self.blocks[-1](x, xy, nbr, valid, query)))  # M x 6
        return Outputs(self.head(x[query]))  # M x 6
