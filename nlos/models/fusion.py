"""The reflection-aware camera-radar fusion model (paper Sec. 4.2-4.4).

``radar points -> BEV encoder``; ``image -> LSS encoder (depth distribution, lift, splat to the
same BEV grid)`` with an auxiliary semantic head; ``cross-attention`` with any Q/K/V modality
assignment (Eq. 6-7, supp. Table 6) at 1/4 BEV resolution; a decoder back to full resolution;
``point head`` sampling the fused BEV bilinearly at each point (Eq. 8-9) and ``surface head``
(Eq. 11). BEV tensors are ``[B, C, H, W]`` on the grid of :class:`nlos.bev.BevConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch import nn

from sim.labels import N_CLASSES, N_SEMANTIC
from sim.schema import FieldError, Schema, spec

from ..bev import BevConfig
from .outputs import Outputs
from .points import CELL_INPUTS, cell_inputs, padded_layout

if TYPE_CHECKING:
    from ..data import Batch

__all__ = ["ModelConfig", "FusionModel", "QKV_ASSIGNMENTS", "CAMERA_STRIDE"]

#: Image pixels per camera feature cell: the camera backbone's three stride-2 convolutions. The
#: lift rays of a sample are cast through cells of this size (:class:`nlos.data.FrameDataset`).
CAMERA_STRIDE = 8

#: supp. Table 6: (query, key, value) modality assignments.
QKV_ASSIGNMENTS = (
    ("camera", "camera", "radar"),
    ("camera", "radar", "camera"),
    ("camera", "radar", "radar"),
    ("radar", "camera", "camera"),
    ("radar", "camera", "radar"),
    ("radar", "radar", "camera"),
    ("radar", "radar", "radar"),
)
_MODALITIES = ("radar", "camera")


@dataclass(frozen=True)
class ModelConfig(Schema):
    """Sizes and switches. ``use_camera=False`` is the radar-only variant (supp. Table 4)."""

    channels: int = spec(32, min=4, max=1024)
    point_hidden: int = spec(64, min=4, max=1024)
    image_channels: int = spec(128, min=4, max=1024)
    depth_bins: int = spec(32, min=2, max=256)
    depth_min: float = spec(1.0, gt=0.0)
    depth_max: float = spec(30.0, gt=0.0)
    heads: int = spec(4, min=1, max=64)
    attention_layers: int = spec(3, min=1, max=16)
    query: str = spec("radar", choices=_MODALITIES)
    key: str = spec("camera", choices=_MODALITIES)
    value: str = spec("camera", choices=_MODALITIES)
    use_camera: bool = True

    def _check(self) -> None:
        if self.depth_max <= self.depth_min:
            raise FieldError("depth_max", f"expected depth_max > depth_min ({self.depth_min}), got {self.depth_max}")
        if (2 * self.channels) % self.heads:
            raise FieldError("heads", f"2 * channels ({2 * self.channels}) must be divisible by heads ({self.heads})")
        if not self.use_camera and "camera" in (self.query, self.key, self.value):
            raise FieldError("use_camera", "a radar-only model needs query = key = value = 'radar'")


def _folded(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> tuple[torch.Tensor, torch.Tensor]:
    """Weight and bias of ``conv`` with the eval-mode ``bn`` folded in; kept until any of their
    tensors changes (in-place updates bump a tensor's version: loading, optimiser steps)."""
    tensors = (conv.weight, bn.weight, bn.bias, bn.running_mean, bn.running_var)
    key = tuple((t.data_ptr(), t._version) for t in tensors)
    cached = getattr(bn, "_folded", None)
    if cached is None or cached[0] != key:
        with torch.no_grad():
            scale = bn.weight * torch.rsqrt(bn.running_var + bn.eps)
            weight = (conv.weight * scale[:, None, None, None]).contiguous(memory_format=torch.channels_last)
            cached = (key, weight, bn.bias - bn.running_mean * scale)
        bn._folded = cached
    return cached[1], cached[2]


def _conv_bn(x: torch.Tensor, conv: nn.Conv2d, bn: nn.BatchNorm2d, relu: bool) -> torch.Tensor:
    """``conv``, then ``bn`` (then ReLU); in eval mode one convolution with the norm folded in
    (equal within float rounding), when no gradient is wanted."""
    if bn.training or torch.is_grad_enabled():
        x = bn(conv(x))
    else:
        weight, bias = _folded(conv, bn)
        x = F.conv2d(x, weight, bias, conv.stride, conv.padding)
    return F.relu_(x) if relu else x


class _ConvBlock(nn.Sequential):
    """3x3 convolution, batch norm, ReLU (the state-dict layout of ``nn.Sequential``)."""

    def __init__(self, cin: int, cout: int, stride: int = 1):
        super().__init__(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _conv_bn(x, self[0], self[1], relu=True)


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return _ConvBlock(cin, cout, stride)


class _Residual(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(c, c, 3, 1, 1, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True),
            nn.Conv2d(c, c, 3, 1, 1, bias=False), nn.BatchNorm2d(c),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b = self.body
        return F.relu(x + _conv_bn(_conv_bn(x, b[0], b[1], relu=True), b[3], b[4], relu=False))


class RadarEncoder(nn.Module):
    """Accumulated points -> BEV features at 1, 1/2 and 1/4 resolution (C/2, 2C, 2C channels).

    The full-resolution grid is mostly empty, so it gets one thin convolution; the work is done
    at 1/2 and 1/4.
    """

    def __init__(self, bev: BevConfig, hidden: int, channels: int):
        super().__init__()
        self.bev = bev
        self.point_mlp = nn.Sequential(nn.Linear(CELL_INPUTS, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, hidden), nn.ReLU(inplace=True))
        self.to_full = _conv(hidden + 1, channels // 2)
        self.to_half = nn.Sequential(_conv(channels // 2, 2 * channels, 2), _Residual(2 * channels))
        self.to_quarter = nn.Sequential(_conv(2 * channels, 2 * channels, 2), _Residual(2 * channels))

    def forward(self, points: torch.Tensor, batch: torch.Tensor, size: int) -> tuple[torch.Tensor, ...]:
        h, w = self.bev.shape
        r = self.bev.resolution
        i = torch.floor((points[:, 0] - self.bev.x_min) / r).long()
        j = torch.floor((points[:, 1] - self.bev.y_min) / r).long()
        inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
        feats = self.point_mlp(cell_inputs(points[inside], self.bev))
        cell = (batch[inside] * h + i[inside]) * w + j[inside]
        c = feats.shape[1]
        # B H W x C: the maximum of the features of the points in each cell (zero where empty)
        grid = feats.new_zeros(size * h * w, c).scatter_reduce(0, cell[:, None].expand(-1, c), feats, "amax", include_self=True)
        count = feats.new_zeros(size * h * w).index_add(0, cell, torch.ones_like(cell, dtype=feats.dtype))
        # B x C+1 x H x W, channels-last (the layout of the cell rows, and what oneDNN runs fastest)
        grid = torch.cat([grid, torch.log1p(count)[:, None]], 1).view(size, h, w, c + 1).permute(0, 3, 1, 2)
        full = self.to_full(grid.contiguous(memory_format=torch.channels_last))
        half = self.to_half(full)
        return full, half, self.to_quarter(half)


class CameraEncoder(nn.Module):
    """Lift-splat-shoot: image -> per-cell depth distribution x context -> BEV at 1/2 and 1/4.

    Also returns the auxiliary semantic logits at 1/:data:`CAMERA_STRIDE` image resolution.
    """

    def __init__(self, bev: BevConfig, cfg: ModelConfig):
        super().__init__()
        self.bev = bev
        c_img, c_bev = cfg.image_channels, 2 * cfg.channels
        self.backbone = nn.Sequential(
            _conv(3, 16, 2), _Residual(16), _conv(16, 32, 2), _Residual(32), _conv(32, c_img, 2), _Residual(c_img)
        )
        self.depth = nn.Conv2d(c_img, cfg.depth_bins, 1)
        self.context = nn.Conv2d(c_img, c_bev, 1)
        self.semantic = nn.Sequential(_conv(c_img, 32), nn.Conv2d(32, N_SEMANTIC, 1))
        self.register_buffer("depths", torch.linspace(cfg.depth_min, cfg.depth_max, cfg.depth_bins), persistent=False)
        self.bev_half = nn.Sequential(_conv(c_bev, c_bev), _Residual(c_bev))
        self.bev_quarter = _conv(c_bev, c_bev, 2)

    def forward(self, image: torch.Tensor, rays: torch.Tensor, origin: torch.Tensor) -> tuple[torch.Tensor, ...]:
        b = image.shape[0]
        feat = self.backbone(image.contiguous(memory_format=torch.channels_last))  # B x C_img x h x w
        _, _, h, w = feat.shape
        depth = self.depth(feat).softmax(1)  # B x D x h x w
        ctx = self.context(feat)  # B x C x h x w
        # B x h x w x D x 3: frustum points along each cell's ray, radar frame
        rays = rays[:, :h, :w]
        pts = origin[:, None, None, None, :] + rays[:, :, :, None, :] * self.depths[None, None, None, :, None]
        hh, ww = (n // 2 for n in self.bev.shape)
        r2 = 2 * self.bev.resolution
        i = torch.floor((pts[..., 0] - self.bev.x_min) / r2).long()
        j = torch.floor((pts[..., 1] - self.bev.y_min) / r2).long()
        inside = ((i >= 0) & (i < hh) & (j >= 0) & (j < ww)).flatten()
        bidx = torch.arange(b, device=image.device)[:, None, None, None].expand_as(i)
        frustum = inside.nonzero()[:, 0]  # the frustum points on the grid, B x h x w x D order
        cell = ((bidx * hh + i) * ww + j).flatten()[frustum]
        # context weighted by the depth probability (the outer product of LSS), only where it lands
        c = ctx.shape[1]
        weight = depth.permute(0, 2, 3, 1).reshape(-1)[frustum]
        lifted = ctx.permute(0, 2, 3, 1).reshape(-1, c).index_select(0, frustum // depth.shape[1]).mul_(weight[:, None])
        grid = lifted.new_zeros(b * hh * ww, c).index_add_(0, cell, lifted)
        half = self.bev_half(grid.view(b, hh, ww, c).permute(0, 3, 1, 2).contiguous(memory_format=torch.channels_last))
        return half, self.bev_quarter(half), self.semantic(feat)


class CrossAttention(nn.Module):
    """Eq. 6-7 on BEV tokens: ``softmax(Q K^T / sqrt(d)) V`` with learned positions, then FFN."""

    def __init__(self, dim: int, heads: int, tokens: int):
        super().__init__()
        self.pos = nn.Parameter(torch.zeros(1, tokens, dim))
        nn.init.trunc_normal_(self.pos, std=0.02)
        self.attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.norm1 = nn.LayerNorm(dim)
        self.ffn = nn.Sequential(nn.Linear(dim, 2 * dim), nn.GELU(), nn.Linear(2 * dim, dim))
        self.norm2 = nn.LayerNorm(dim)

    def forward(self, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        out, _ = self.attn(q + self.pos, k + self.pos, v, need_weights=False)
        x = self.norm1(q + out)
        return self.norm2(x + self.ffn(x))


class FusionModel(nn.Module):
    """The whole model; ``forward(batch)`` takes a batch from :func:`nlos.data.collate`."""

    def __init__(self, bev: BevConfig, cfg: ModelConfig):
        super().__init__()
        self.bev, self.cfg = bev, cfg
        c = cfg.channels
        h, w = bev.shape
        if h % 4 or w % 4:
            raise ValueError(f"the BEV grid {h} x {w} must be divisible by 4")
        self.radar = RadarEncoder(bev, cfg.point_hidden, c)
        self.camera = CameraEncoder(bev, cfg) if cfg.use_camera else None
        self.fusion = nn.ModuleList(CrossAttention(2 * c, cfg.heads, (h // 4) * (w // 4)) for _ in range(cfg.attention_layers))
        self.up_half = nn.Sequential(_conv(4 * c, 2 * c), _Residual(2 * c))
        self.up_full = _conv(2 * c + c // 2, c // 2)
        self.surface_head = nn.Sequential(_conv(c // 2, c // 2), nn.Conv2d(c // 2, 1, 1))
        self.point_head = nn.Sequential(
            nn.Linear(c // 2 + 2 * c + CELL_INPUTS, 64), nn.ReLU(inplace=True), nn.Linear(64, 64), nn.ReLU(inplace=True), nn.Linear(64, N_CLASSES)
        )

    def forward(self, batch: Batch) -> Outputs:
        size = batch.size
        full, half, quarter = self.radar(batch.points, batch.batch, size)
        semantic = None
        feats = {"radar": quarter}
        if self.camera is not None:
            _, cam_quarter, semantic = self.camera(batch.image, batch.rays, batch.camera_origin)
            feats["camera"] = cam_quarter
        # B x (H/4 W/4) x 2C tokens
        tokens = {m: f.flatten(2).transpose(1, 2) for m, f in feats.items()}
        x = tokens[self.cfg.query]
        for layer in self.fusion:
            x = layer(x, tokens[self.cfg.key], tokens[self.cfg.value])
        fused = x.transpose(1, 2).reshape_as(quarter)
        up = F.interpolate(fused, size=half.shape[-2:], mode="bilinear", align_corners=False)
        mid = self.up_half(torch.cat([up, half], 1))
        up = F.interpolate(mid, size=full.shape[-2:], mode="bilinear", align_corners=False)
        bev = self.up_full(torch.cat([up, full], 1))
        surface = self.surface_head(bev)[:, 0]
        q = batch.query
        pts = batch.points[q]
        # grid_sample wants (u, v) = (y, x) normalised to [-1, 1]; each sample's points in its own
        # row of one grid: B x 1 x M_max x 2 (the unused tail of a row samples nothing used)
        u, v = self.bev.normalised(pts[:, :2])
        qb = batch.batch[q]
        rank, _, slots = padded_layout(qb, size)
        g = pts.new_zeros(size, 1, max(slots.shape[1], 1), 2)
        g[qb, 0, rank] = torch.stack([u, v], -1)
        # the point head sees the fused map at full and at 1/2 resolution (Eq. 8): M x C each
        fine = F.grid_sample(bev, g, mode="bilinear", align_corners=False)[qb, :, 0, rank]
        coarse = F.grid_sample(mid, g, mode="bilinear", align_corners=False)[qb, :, 0, rank]
        logits = self.point_head(torch.cat([fine, coarse, cell_inputs(pts, self.bev)], 1))
        return Outputs(logits, surface, semantic)
