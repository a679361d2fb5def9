"""PointNet++ point classifier (the Kraus et al. baseline of paper Table 2).

``accumulated points -> set abstraction 1 (farthest-point-sampled centroids, ball query, shared
MLP, max pool) -> set abstraction 2 -> feature propagation (inverse-distance interpolation of the
3 nearest centroids, skip connection, MLP) back to level 1 and to every point -> per-point head``.
Neighbourhoods are in the xy plane of the current radar frame; all accumulated points are
context, the batch's ``query`` rows are classified. Geometry (farthest point sampling, ball
query, nearest centroids) runs on samples laid out padded, ``[B, N_max, ...]`` with a validity
mask, batched over samples; the MLPs see only real rows. Farthest point sampling is sequential
by nature: one batched step per centroid, from slot 0 (the sample's first current-frame point),
so the model is deterministic. The point ops it shares with the point transformer are in
:mod:`nlos.models.points`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torch import nn

from sim.labels import N_CLASSES
from sim.schema import FieldError, Schema, spec

from .outputs import Outputs
from .points import FAR, INPUTS, knn, mlp, padded_layout, point_features

if TYPE_CHECKING:
    from ..data import Batch

__all__ = ["PointNet2Config", "PointNet2", "farthest_point_sample"]


@torch.no_grad()
def farthest_point_sample(xy: torch.Tensor, mask: torch.Tensor, ratio: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Farthest point sampling of ``ceil(ratio * n_b)`` centroids per sample, from slot 0.

    Args:
        xy: (B, N, 2) m; mask: (B, N) bool, valid points; ratio: fraction of points kept.
    Returns:
        idx (B, S) long slots of the centroids (0 beyond a sample's count); cmask (B, S) bool.
    """
    b, n, _ = xy.shape
    counts = mask.sum(1)
    keep = torch.clamp(torch.ceil(counts.double() * ratio).long(), max=counts)
    keep = torch.where(counts > 0, keep.clamp_min(1), keep)
    s = int(keep.max()) if b else 0
    idx = torch.zeros(b, s, dtype=torch.long, device=xy.device)
    cmask = torch.arange(s, device=xy.device)[None] < keep[:, None]
    # squared distance to the nearest chosen centroid; -1 keeps padded slots from ever winning
    nearest = torch.where(mask, torch.full_like(xy[..., 0], FAR), torch.full_like(xy[..., 0], -1.0))
    arange = torch.arange(b, device=xy.device)
    last = idx[:, 0]
    for j in range(1, s):
        d = (xy - xy[arange, last][:, None]).square().sum(-1)  # B x N
        nearest = torch.minimum(nearest, d)
        last = nearest.argmax(1)
        idx[:, j] = last
    return idx, cmask


def _take(x: torch.Tensor, b: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Rows ``x[b, idx]`` of a padded ``x`` (B, S, C) for ``b`` (R,) and ``idx`` (R, ...) ->
    (R, ..., C); ``index_select`` on the flattened rows (a cheaper backward than ``x[b, idx]``)."""
    s, c = x.shape[1:]
    flat = (b.view(-1, *[1] * (idx.dim() - 1)) * s + idx).reshape(-1)
    return x.reshape(-1, c).index_select(0, flat).view(*idx.shape, c)


def _scatter(values: torch.Tensor, b: torch.Tensor, i: torch.Tensor, shape: tuple[int, int]) -> torch.Tensor:
    """Rows ``values`` (R, C) placed at ``[b, i]`` of a zero ``(B, S, C)`` tensor."""
    out = values.new_zeros(*shape, values.shape[1])
    out[b, i] = values
    return out


@dataclass(frozen=True)
class PointNet2Config(Schema):
    """Sizes of the two set-abstraction levels (index 0, 1) and of the decoder.

    ``ratios``: fraction of a level's input points kept as farthest-point-sampled centroids;
    ``radii`` (m): ball-query radius in xy; ``neighbours``: at most this many points per ball
    (the nearest ones); ``sa1``, ``sa2``: MLP widths after the input; ``fp2``: decoder MLP back
    to the level-1 centroids; ``fp1``: back to every point; ``head``: hidden width of the
    classifier; ``dropout`` before its last layer.
    """

    ratios: tuple[float, float] = spec((0.25, 0.25), gt=0.0, max=1.0)
    radii: tuple[float, float] = spec((1.0, 2.5), gt=0.0)
    neighbours: tuple[int, int] = spec((16, 32), min=1, max=256)
    sa1: tuple[int, ...] = spec((32, 32, 64), min=1, max=1024, min_length=1)
    sa2: tuple[int, ...] = spec((64, 64, 128), min=1, max=1024, min_length=1)
    fp2: tuple[int, ...] = spec((128, 64), min=1, max=1024, min_length=1)
    fp1: tuple[int, ...] = spec((64, 64), min=1, max=1024, min_length=1)
    head: int = spec(64, min=1, max=1024)
    dropout: float = spec(0.0, min=0.0, lt=1.0)

    def _check(self) -> None:
        if self.radii[1] < self.radii[0]:
            raise FieldError("radii", f"the level-2 radius must not be smaller than the level-1 one, got {self.radii}")


class SetAbstraction(nn.Module):
    """Centroids by farthest point sampling; each pools an MLP of its ball's points.

    The MLP sees each neighbour's offset from the centroid (divided by the radius) and its
    features; the ball is the ``neighbours`` nearest points within ``radius``, padded with the
    nearest one (the centroid itself).
    """

    def __init__(self, cin: int, widths: tuple[int, ...], ratio: float, radius: float, neighbours: int):
        super().__init__()
        self.ratio, self.radius, self.neighbours = ratio, radius, neighbours
        self.mlp = mlp((cin + 2, *widths))

    def forward(self, xy: torch.Tensor, feats: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """``xy`` (B, N, 2), ``feats`` (B, N, C), ``mask`` (B, N) -> centroid xy (B, S, 2),
        features (B, S, C', zero where padded), mask (B, S)."""
        idx, cmask = farthest_point_sample(xy, mask, self.ratio)
        cxy = torch.gather(xy, 1, idx[..., None].expand(-1, -1, 2))  # B x S x 2
        dist, nbr = knn(cxy, xy, mask, self.neighbours)  # B x S x k
        nbr = torch.where(dist <= self.radius, nbr, nbr[..., :1])
        b, c = cmask.nonzero(as_tuple=True)  # the R real centroids: the MLP sees only real rows
        nbr = nbr[b, c]  # R x k
        rel = (_take(xy, b, nbr) - cxy[b, c][:, None]) / self.radius  # R x k x 2
        grouped = torch.cat([rel, _take(feats, b, nbr)], -1)  # R x k x (2 + C)
        pooled = self.mlp(grouped).amax(1)  # R x C'
        return cxy, _scatter(pooled, b, c, cmask.shape), cmask


class FeaturePropagation(nn.Module):
    """Features of sparse points interpolated onto dense ones (inverse distance, 3 nearest),
    concatenated with the dense points' own features and passed through an MLP."""

    def __init__(self, c_sparse: int, c_dense: int, widths: tuple[int, ...], neighbours: int = 3):
        super().__init__()
        self.neighbours = neighbours
        self.mlp = mlp((c_sparse + c_dense, *widths))

    def forward(self, xy: torch.Tensor, feats: torch.Tensor, mask: torch.Tensor, sxy: torch.Tensor, sfeats: torch.Tensor,
                smask: torch.Tensor) -> torch.Tensor:
        """Dense ``xy`` (B, N, 2), ``feats`` (B, N, C), ``mask`` (B, N); sparse ``sxy`` (B, S, 2),
        ``sfeats`` (B, S, C_s), ``smask`` (B, S) -> (B, N, C'), zero where padded."""
        dist, nbr = knn(xy, sxy, smask, self.neighbours)  # B x N x 3
        b, i = mask.nonzero(as_tuple=True)  # the R real dense points
        dist, nbr = dist[b, i], nbr[b, i]  # R x 3
        w = torch.where(dist < FAR, 1.0 / (dist + 1e-3), torch.zeros_like(dist))
        w = w / w.sum(-1, keepdim=True).clamp_min(1e-12)
        interp = (_take(sfeats, b, nbr) * w[..., None]).sum(1)  # R x C_s
        out = self.mlp(torch.cat([interp, feats[b, i]], -1))  # R x C'
        return _scatter(out, b, i, mask.shape)


class PointNet2(nn.Module):
    """PointNet++ (single-scale grouping) segmentation network; ``forward(batch)`` takes a batch
    from :func:`nlos.data.collate` and returns ``point_logits`` (M, 6) for its query rows."""

    def __init__(self, cfg: PointNet2Config = PointNet2Config()):
        super().__init__()
        self.cfg = cfg
        c0 = INPUTS
        self.sa1 = SetAbstraction(c0, cfg.sa1, cfg.ratios[0], cfg.radii[0], cfg.neighbours[0])
        self.sa2 = SetAbstraction(cfg.sa1[-1], cfg.sa2, cfg.ratios[1], cfg.radii[1], cfg.neighbours[1])
        self.fp2 = FeaturePropagation(cfg.sa2[-1], cfg.sa1[-1], cfg.fp2)
        self.fp1 = FeaturePropagation(cfg.fp2[-1], c0, cfg.fp1)
        self.head = nn.Sequential(
            *mlp((cfg.fp1[-1], cfg.head)), nn.Dropout(cfg.dropout), nn.Linear(cfg.head, N_CLASSES)
        )

    def forward(self, batch: Batch) -> Outputs:
        points, sample, query = batch.points, batch.batch, batch.query
        feats = point_features(points)  # N x 5
        if len(points) == 0:
            return Outputs(self.head(feats.new_zeros(0, self.cfg.fp1[-1])))
        pos, rows, mask = padded_layout(sample, batch.size)
        m = mask[..., None]
        xy = points[rows, :2] * m  # B x N_max x 2, zero where padded
        f0 = feats[rows] * m  # B x N_max x 5
        xy1, f1, mask1 = self.sa1(xy, f0, mask)
        xy2, f2, mask2 = self.sa2(xy1, f1, mask1)
        f1 = self.fp2(xy1, f1, mask1, xy2, f2, mask2)
        f = self.fp1(xy, f0, mask, xy1, f1, mask1)  # B x N_max x C, every point
        return Outputs(self.head(f[sample[query], pos[query]]))  # M x 6
