"""What one benchmark run does: :class:`BenchConfig`, the quick and full presets, TOML loading."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from sim.conflict import ConflictConfig
from sim.families import FAMILIES
from sim.generate import GenerationConfig
from sim.schema import FieldError, Schema, load_over, spec

from ..baselines.park import ParkConfig
from ..baselines.scheiner import ScheinerConfig
from ..tracer import TracerConfig
from ..train import QUICK, TrainConfig

__all__ = ["BenchConfig", "Growth", "StressConfig", "QUICK_BENCH", "FULL_BENCH", "load_bench_config"]


@dataclass(frozen=True)
class Growth(Schema):
    """How many scenarios each value of a sweep gets: ``scenarios``, grown past it until they
    hold ``min_nlos_frames`` NLOS pedestrian-frames (0: no growth) or reach ``max_scenarios``.
    ``grow_on`` says which frames count: ``"observed"`` those a hidden pedestrian is NLOS-observed
    in (one detection through a wall, :func:`sim.stats.window_report`), ``"scored"`` those the
    localization scores (hidden, with ``min_points`` points or more,
    :func:`nlos.bench.localize.scored_nlos_frames`)."""

    scenarios: int = spec(8, min=1, max=100_000, doc="scenarios per value")
    min_nlos_frames: int = spec(0, min=0, max=10_000_000,
                                doc="grow each value's scenarios until they hold this many NLOS pedestrian-frames")
    max_scenarios: int = spec(400, min=1, max=100_000, doc="with min_nlos_frames: at most this many scenarios per value")
    grow_on: str = spec("observed", choices=("observed", "scored"),
                        doc="what min_nlos_frames counts: frames a hidden pedestrian is NLOS-observed in (one detection) "
                            "or those the localization scores (min_points points or more)")

    def _check(self) -> None:
        if self.min_nlos_frames and self.max_scenarios < self.scenarios:
            raise FieldError("max_scenarios", f"expected at least scenarios ({self.scenarios}), got {self.max_scenarios}")

    def growth(self) -> Growth:
        """These four fields alone (what a subclass hands to a sweep)."""
        return Growth(**{f.name: getattr(self, f.name) for f in dataclasses.fields(Growth)})


@dataclass(frozen=True)
class StressConfig(Growth):
    """The bench's stress test: ``nlos sweep ego_speed`` (:mod:`nlos.sweep`) with the trained
    fusion model on ``conflict`` scenarios (its kind, window and background; its own valid
    ``ego_speed_kmh`` gives way to each of ``speeds_kmh``) drawn from every family of
    ``families``; :class:`Growth` per speed (``scenarios = 0``: no stress test)."""

    scenarios: int = spec(2, min=0, max=100_000)
    conflict: ConflictConfig = spec(factory=ConflictConfig)
    speeds_kmh: tuple[float, ...] = spec((0.0, 20.0), min=0.0, max=60.0, min_length=1)
    families: tuple[str, ...] = FAMILIES

    def _check(self) -> None:
        super()._check()
        for v in self.speeds_kmh:
            try:
                dataclasses.replace(self.conflict, ego_speed_kmh=v)
            except FieldError as exc:
                raise FieldError("speeds_kmh", exc.message) from None
        unknown = [f for f in self.families if f not in FAMILIES]
        if unknown or not self.families:
            raise FieldError("families", f"expected some of {', '.join(FAMILIES)}, got {list(self.families)}")


@dataclass(frozen=True)
class BenchConfig(Schema):
    """One benchmark run.

    ``scenarios``: how many to generate (None: the paper's 124); ``held_out_layouts``: the layouts
    planned for the held-out scenarios, each once and then in supp. Table 2 proportions within
    each held-out group (:class:`sim.plan.Plan`; empty: drawn like the training ones); the learned baselines and the ablations train with their own epochs and frame strides,
    the ablations with ``ablation_model`` (default: the main configuration) as the paper's
    simplified setup; ``gate``: matching distance (m) of the localization; ``min_points``: a
    pedestrian is scored in a frame when the radar returned at least this many points from it
    (fewer cannot form a cluster for any method), and counts as directly observed (early
    detection) from the first frame with this many 1st-bounce points; ``figure_frames``: Fig. 4
    pictures per ego condition; ``ood_scenarios``: held-out scenarios of each of ``ood_families``
    (alternately ego-static and ego-dynamic) the model trained on B1/B2 is scored on, out of
    its training distribution (0: none); ``closed_loop_scenarios``: seeded scenarios per ego speed
    of ``closed_loop_speeds_kmh`` that every AEB policy of :mod:`nlos.closedloop` drives with the
    trained fusion model in the loop (0: none); ``stress``: the ego-speed stress test on conflict
    scenarios (:class:`StressConfig`).
    """

    scenarios: int | None = spec(16, min=1, max=100_000)
    seed: int = spec(0, min=0)
    workers: int = spec(2, min=1, max=256)
    held_out_layouts: tuple[str, ...] = ("B1", "B2")
    generation: GenerationConfig = spec(factory=GenerationConfig)
    train: TrainConfig = spec(factory=lambda: QUICK)
    baseline_epochs: int = spec(3, min=1, max=10_000)
    baseline_frame_stride: int = spec(2, min=1, max=1000)
    ablation_epochs: int = spec(2, min=1, max=10_000)
    ablation_frame_stride: int = spec(4, min=1, max=1000)
    ablation_model: TrainConfig | None = None
    tracer: TracerConfig = spec(factory=TracerConfig)
    scheiner: ScheinerConfig = spec(factory=ScheinerConfig)
    park: ParkConfig = spec(factory=ParkConfig)
    gate: float = spec(2.0, gt=0.0, max=100.0)
    min_points: int = spec(3, min=1, max=1000)
    figure_frames: int = spec(2, min=0, max=100)
    ood_families: tuple[str, ...] = FAMILIES
    ood_scenarios: int = spec(2, min=0, max=10_000)
    closed_loop_speeds_kmh: tuple[float, ...] = spec((20.0, 40.0), min=1.0, max=130.0, min_length=1)
    closed_loop_scenarios: int = spec(1, min=0, max=10_000)
    stress: StressConfig = spec(factory=StressConfig)

    def _check(self) -> None:
        radar = self.generation.simulation.radar
        for name, cfg in (("train", self.train), ("ablation_model", self.ablation_model)):
            if cfg is not None and not cfg.data.bev.covers(radar.max_range, radar.fov_deg):
                bev = cfg.data.bev
                raise FieldError(f"{name}.data.bev", f"the grid x [{bev.x_min}, {bev.x_max}] m, y [{bev.y_min}, {bev.y_max}] m must "
                                 f"cover the radar's field of view ({radar.max_range:.2f} m, +/-{radar.fov_deg} deg)")
        unknown = [f for f in self.ood_families if f not in FAMILIES]
        if unknown:
            raise FieldError("ood_families", f"unknown family {unknown[0]!r}; expected among {', '.join(FAMILIES)}")
        if len(set(self.held_out_layouts)) != len(self.held_out_layouts) or not set(self.held_out_layouts) <= {"B1", "B2"}:
            raise FieldError("held_out_layouts", f"expected distinct layouts among 'B1', 'B2', got {list(self.held_out_layouts)}")


QUICK_BENCH = BenchConfig()
FULL_BENCH = BenchConfig(
    scenarios=None,
    train=dataclasses.replace(TrainConfig(), epochs=4, train_frame_stride=4, eval_frame_stride=2),
    baseline_epochs=3,
    baseline_frame_stride=4,
    ablation_epochs=2,
    ablation_frame_stride=8,
    ablation_model=QUICK,
    ood_scenarios=8,
    closed_loop_speeds_kmh=(10.0, 20.0, 30.0, 40.0, 50.0),
    closed_loop_scenarios=3,
    # the paper's radar sees no window above about 30 km/h (benchmarks/results/nlos_window.json)
    stress=StressConfig(conflict=ConflictConfig(nlos_lead_s=(0.1, 60.0)), speeds_kmh=(0.0, 10.0, 20.0, 30.0), scenarios=16,
                        min_nlos_frames=200, max_scenarios=160),
)


def load_bench_config(path: str | Path | None, full: bool = False) -> BenchConfig:
    """:data:`QUICK_BENCH` (or :data:`FULL_BENCH`), overridden by a TOML file's fields."""
    return load_over(BenchConfig, FULL_BENCH if full else QUICK_BENCH, path)
