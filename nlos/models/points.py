"""Point operations the point classifiers share: the normalised point inputs, the packed-to-padded
layout of a batch's points, k nearest neighbours and the per-point MLP.

Points are packed rows ``(N, ...)`` with the sample of each row in a ``batch`` vector (what
:func:`nlos.data.collate` builds); padded layouts are ``[B, N_max, ...]`` with a validity mask.
"""

from __future__ import annotations

import torch
from torch import nn

from ..bev import BevConfig
from ..features import POINT_FEATURES

__all__ = ["FAR", "INPUTS", "CELL_INPUTS", "point_features", "cell_inputs", "padded_layout", "knn", "mlp"]

#: Stand-in distance (m) for padded reference points: finite, so no inf or NaN reaches autograd;
#: real coordinates must stay well within it.
FAR = 1.0e6
#: Upper bound on the elements of one query-by-reference distance block in :func:`knn`.
_KNN_BLOCK = 1 << 22


#: The normalised inputs of :func:`point_features`, one per :data:`nlos.features.POINT_FEATURES`.
INPUTS = len(POINT_FEATURES)
#: :func:`cell_inputs`: those and the point's offset within its grid cell (x, y).
CELL_INPUTS = INPUTS + 2


def point_features(points: torch.Tensor) -> torch.Tensor:
    """Normalised per-point inputs (N, :data:`INPUTS`) from ``points`` (N, 5) ``[x, y, doppler,
    rcs, age]``: x, y / 20 m, Doppler / 5 m/s, (RCS + 20 dBsm) / 20, age / 0.5 s."""
    x, y, v, rcs, age = points.unbind(-1)
    return torch.stack([x / 20, y / 20, v / 5, (rcs + 20) / 20, age / 0.5], -1)


def cell_inputs(points: torch.Tensor, bev: BevConfig) -> torch.Tensor:
    """:func:`point_features` and each point's offset within its cell of ``bev`` (in cells,
    -0.5 to 0.5): (N, :data:`CELL_INPUTS`), what a grid-based model sees of a point."""
    r = bev.resolution
    fx = torch.remainder(points[:, 0] - bev.x_min, r) / r - 0.5
    fy = torch.remainder(points[:, 1] - bev.y_min, r) / r - 0.5
    return torch.cat([point_features(points), fx[:, None], fy[:, None]], -1)


def padded_layout(batch: torch.Tensor, size: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Where each packed row goes in a ``[B, N_max]`` layout.

    Args:
        batch: (N,) long, the sample of each packed row.
        size: B.
    Returns:
        pos (N,) the row's slot in its sample; rows (B, N_max) the packed row of each slot (0
        where padded); mask (B, N_max) bool, True for real slots.
    """
    n = len(batch)
    counts = torch.bincount(batch, minlength=size)
    n_max = int(counts.max()) if n else 0
    order = torch.argsort(batch, stable=True)
    starts = torch.cumsum(counts, 0) - counts
    pos = torch.empty_like(batch)
    pos[order] = torch.arange(n, device=batch.device) - starts[batch[order]]
    rows = torch.zeros(size, n_max, dtype=torch.long, device=batch.device)
    rows[batch, pos] = torch.arange(n, device=batch.device)
    mask = torch.arange(n_max, device=batch.device)[None] < counts[:, None]
    return pos, rows, mask


@torch.no_grad()
def knn(query: torch.Tensor, ref: torch.Tensor, ref_mask: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The k nearest valid reference points of every query point, per sample, nearest first.

    Args:
        query: (B, T, 2) m; ref: (B, S, 2) m; ref_mask: (B, S) bool, valid references.
        k: neighbours wanted; at most S are returned.
    Returns:
        dist (B, T, k') Euclidean distances in m (:data:`FAR` where the sample has fewer than
        k' valid references); idx (B, T, k') long indices into S. ``k' = min(k, S)``.
    """
    b, t, _ = query.shape
    s = ref.shape[1]
    k = min(k, s)
    # invalid references moved to (FAR, FAR): at least FAR from any real point, no masking pass
    ref = torch.where(ref_mask[..., None], ref, torch.full_like(ref, FAR))
    step = max(1, _KNN_BLOCK // max(1, b * s))
    dists, idxs = [], []
    for start in range(0, t, step):  # blocks of query rows bound the (B, T, S) distance memory
        d = torch.cdist(query[:, start : start + step], ref, compute_mode="donot_use_mm_for_euclid_dist")
        v, i = d.topk(k, dim=-1, largest=False, sorted=True)  # B x T_block x k
        dists.append(v.clamp(max=FAR))
        idxs.append(i)
    if not dists:
        return query.new_zeros(b, 0, k), torch.zeros(b, 0, k, dtype=torch.long, device=query.device)
    return torch.cat(dists, 1), torch.cat(idxs, 1)


def mlp(widths: tuple[int, ...], final_activation: bool = True) -> nn.Sequential:
    """Shared per-point MLP ``Linear -> LayerNorm -> ReLU`` over ``widths`` (input first).

    LayerNorm normalises each row on its own, so padded rows cannot leak into real ones and
    training and evaluation behave alike; the last layer is plain when ``final_activation`` is
    False.
    """
    layers: list[nn.Module] = []
    for i, (cin, cout) in enumerate(zip(widths[:-1], widths[1:])):
        last = i == len(widths) - 2
        layers.append(nn.Linear(cin, cout, bias=last and not final_activation))
        if not last or final_activation:
            layers += [nn.LayerNorm(cout), nn.ReLU(inplace=True)]
    return nn.Sequential(*layers)
