"""The ablation variants of supp. Tables 4 and 6: the fusion model without its camera or its
auxiliary loss, and the Q/K/V modality assignments of its attention; their scores as a table."""

from __future__ import annotations

import dataclasses
from typing import Iterable

from .models import QKV_ASSIGNMENTS
from .train import TrainConfig

__all__ = ["ablation_configs", "ablation_text"]


def ablation_configs(base: TrainConfig, which: Iterable[str]) -> dict[str, TrainConfig]:
    """Named variants: ``table4`` (proposed, w/o camera, w/o aux loss), ``table6`` (Q/K/V)."""
    variants: dict[str, TrainConfig] = {}
    for group in which:
        if group == "table4":
            variants["proposed"] = base
            variants["no_camera"] = dataclasses.replace(
                base, model=dataclasses.replace(base.model, use_camera=False, query="radar", key="radar", value="radar")
            )
            variants["no_aux_loss"] = dataclasses.replace(base, aux_loss=False)
        elif group == "table6":
            for q, k, v in QKV_ASSIGNMENTS:
                variants[f"qkv_{q[0]}{k[0]}{v[0]}"] = dataclasses.replace(base, model=dataclasses.replace(base.model, query=q, key=k, value=v))
        else:
            raise ValueError(f"unknown ablation group {group!r}; expected 'table4' or 'table6'")
    return variants


def ablation_text(rows: dict[str, dict]) -> str:
    """The variants' held-out scores (``rows``: variant -> the summary's ``held_out``) as a table."""
    lines = [f"{'variant':<14}{'ego':<9}{'acc':>7}{'macro-F1':>10}{'IoU':>7}{'Dice':>7}{'MAE':>7}"]
    for name, held in rows.items():
        for ego in ("static", "dynamic"):
            r = held.get(ego)
            if r:
                lines.append(f"{name:<14}{ego:<9}{r['accuracy']:>7.3f}{r['macro_f1']:>10.3f}"
                             f"{r.get('surface_iou', float('nan')):>7.3f}{r.get('surface_dice', float('nan')):>7.3f}"
                             f"{r.get('surface_mae', float('nan')):>7.3f}")
    return "\n".join(lines)
