"""Reflection-aware NLOS pedestrian localization: the method, its baselines and the CLI.

The chain: :func:`open_dataset` (simulated, Radar Ghost, RadarScenes or ROS bag recordings, one
:class:`Recording` each) -> ``nlos.train.train`` (the fusion model of :func:`build_model`, or a learned
baseline) -> per frame, the model's point classes and surface map (:func:`predict`) -> a
:class:`Localizer`, the physics-guided tracer (:class:`Proposed`: LOS clusters and mirrored NLOS
estimates, radar frame; :func:`locate` runs both stages) ->
:class:`LocalizationScore`; :func:`run_bench` runs the paper's whole evaluation.

Example::

    import nlos
    from nlos.data import FrameDataset

    model, cfg, _ = nlos.load_run("runs/quick")                  # a run written by `nlos train`
    seq = nlos.open_dataset("data", splits=("val",))[0]
    pts = seq.points[seq.frame(0)].astype(float)                 # frame 0: x, y, doppler, rcs (radar frame)
    sample = FrameDataset([seq], cfg.data, use_camera=cfg.uses_camera)[0]
    est = nlos.locate(model, sample, nlos.FrameInputs(pts[:, :2], pts[:, 2]), nlos.Proposed(cfg.data.bev)).estimates
    print(est.position, est.source)                              # (n, 2) m, radar frame; direct or mirrored

Names are imported on first use, so ``import nlos`` does not load torch. (A function named like its
module, ``train``, is not re-exported: ``import nlos.train`` would shadow it.)
"""

from __future__ import annotations

from sim.lazy import lazy_exports

__version__ = "0.1.0"

#: Public names and the module that defines each.
_EXPORTS = {
    "open_dataset": "nlos.datasets", "Recording": "nlos.datasets",
    "TrainConfig": "nlos.train", "QUICK": "nlos.train", "load_run": "nlos.train",
    "evaluate_model": "nlos.train",
    "build_model": "nlos.models", "FusionModel": "nlos.models", "ModelConfig": "nlos.models",
    "BevConfig": "nlos.bev", "DataConfig": "nlos.data", "FrameDataset": "nlos.data",
    "FrameInputs": "nlos.localizers", "Localizer": "nlos.localizers", "Proposed": "nlos.localizers",
    "locate": "nlos.localizers", "predict": "nlos.localizers",
    "trace": "nlos.tracer", "trace_with_walls": "nlos.tracer", "TracerConfig": "nlos.tracer", "Estimates": "nlos.tracer",
    "LocalizationScore": "nlos.metrics", "point_metrics": "nlos.metrics",
    "label_sequence": "nlos.autolabel",
    "run_bench": "nlos.bench", "BenchConfig": "nlos.bench",
}
__all__ = ["__version__", *_EXPORTS]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
