"""The point classifiers: the reflection-aware fusion model (:mod:`.fusion`) and the learned
baselines of paper Table 2 (:mod:`.pointnet2`, :mod:`.point_transformer`), the point ops they
share (:mod:`.points`), what they return (:class:`Outputs`) and :func:`build_model`, which
builds one by name from its own configuration.

Every model's ``forward(batch)`` takes a batch of :func:`nlos.data.collate` and returns
:class:`Outputs`.
"""

from __future__ import annotations

from .build import ARCHITECTURES, CONFIGS, build_model, count_parameters, macs_per_frame
from .fusion import CAMERA_STRIDE, QKV_ASSIGNMENTS, FusionModel, ModelConfig
from .outputs import Outputs
from .point_transformer import PointTransformer, PointTransformerConfig
from .pointnet2 import PointNet2, PointNet2Config

__all__ = ["ARCHITECTURES", "CAMERA_STRIDE", "CONFIGS", "build_model", "count_parameters", "macs_per_frame", "Outputs", "FusionModel",
           "ModelConfig", "QKV_ASSIGNMENTS", "PointNet2", "PointNet2Config", "PointTransformer", "PointTransformerConfig"]
