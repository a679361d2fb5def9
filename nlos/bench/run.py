"""``run_bench``: the stages of the benchmark in order, with an overall progress line.

generate the data (when missing) -> train the fusion model, the learned baselines and the
ablations (or reuse finished runs) -> localize every held-out frame -> figures, tables, summary.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from sim.dataset import MANIFEST, read_manifest
from sim.generate import check_dataset, generate
from sim.provenance import git_commit
from sim.families import builtin_family
from sim.plan import PlannedScenario, split_plan
from sim.progress import Progress, prefixed, silent
from sim.scenario import EGO_KINDS
from sim.meshing import load_scenes
from sim.stats import realism_report

from ..closedloop import ClosedLoopConfig, run_closed_loop
from ..datasets import Recording, open_dataset
from ..ablations import ablation_configs
from ..train import HELD_OUT, TrainConfig
from .config import BenchConfig
from .figures import draw_frame
from .localize import Localization, localize
from .report import summary, write_tables
from .runs import Fitted, Runs, data_fingerprint

__all__ = ["run_bench", "training_runs", "estimate_minutes", "CREATED_BY"]

#: The manifest's ``created_by`` of datasets the bench generates (it writes into no other).
CREATED_BY = "nlos bench"

#: Rough costs on a quiet 2-core CPU, from the stage times of a full run: seconds per generated
#: frame (two workers), per training run, per frame and epoch (training frames and the held-out
#: frames scored after each epoch) by architecture and model size (the quick configuration's or
#: the paper-sized default), and per localized frame. Other work on the cores multiplies them.
_GENERATE_S = 0.036
_RUN_S = 10.0
_TRAIN_S = {("fusion", "quick"): 0.025, ("fusion", "default"): 0.2, ("pointnet2", "quick"): 0.035,
            ("pointnet2", "default"): 0.035, ("point_transformer", "quick"): 0.035, ("point_transformer", "default"): 0.035}
_LOCALIZE_S = 0.1
#: Frames of one conflict scenario of the stress test (a run of 4-8 s at 10 Hz; the window
#: requirement's rejected tries come on top).
_STRESS_FRAMES = 60
_EPISODE_S = 15.0  # one closed-loop episode of one policy, the model in the loop for two of the four


def training_runs(cfg: BenchConfig) -> dict[str, TrainConfig]:
    """Every run the benchmark trains, by name: the fusion model, the learned baselines of paper
    Table 2 and the ablations of supp. Tables 4 and 6."""
    runs = {"proposed": cfg.train}
    for arch in ("pointnet2", "point_transformer"):
        runs[arch] = dataclasses.replace(cfg.train, architecture=arch, epochs=cfg.baseline_epochs,
                                         train_frame_stride=cfg.baseline_frame_stride, eval_frame_stride=2)
    base = dataclasses.replace(cfg.ablation_model or cfg.train, epochs=cfg.ablation_epochs,
                               train_frame_stride=cfg.ablation_frame_stride, eval_frame_stride=4)
    runs |= {f"ablation_{name}": acfg for name, acfg in ablation_configs(base, ("table4", "table6")).items()}
    return runs


def estimate_minutes(cfg: BenchConfig, frames: int, held_out_frames: int, to_generate: int, extra_frames: int = 0) -> float:
    """A rough duration of the whole run (minutes) from the work it holds (see the costs above);
    ``extra_frames``: the frames generated and scored beyond the dataset (out of distribution, stress test)."""
    from ..train import QUICK

    seconds = (to_generate + extra_frames) * _GENERATE_S + (held_out_frames + extra_frames) * _LOCALIZE_S
    train_frames = frames - held_out_frames
    def sizes(t: TrainConfig) -> tuple:
        return t.model.channels, t.model.image_channels, t.model.attention_layers, t.data.bev.resolution

    for tcfg in training_runs(cfg).values():
        size = "quick" if sizes(tcfg) == sizes(QUICK) else "default"
        per_epoch = train_frames / tcfg.train_frame_stride + held_out_frames / tcfg.eval_frame_stride
        seconds += _RUN_S + tcfg.epochs * per_epoch * _TRAIN_S[(tcfg.architecture, size)]
    return seconds / 60


def _announce(cfg: BenchConfig, plan: list[PlannedScenario], existing: int, data: Path, out: Path, reuse: bool) -> str:
    """What the run will do and roughly how long it takes."""
    runs = training_runs(cfg)
    frames_per = round(cfg.generation.sampler.duration * cfg.generation.simulation.radar.frame_rate_hz)
    held = sum(p.split in HELD_OUT for p in plan)
    extra_frames = (frames_per * cfg.ood_scenarios * len(cfg.ood_families)
                    + _STRESS_FRAMES * cfg.stress.scenarios * len(cfg.stress.speeds_kmh))
    minutes = estimate_minutes(cfg, frames_per * len(plan), frames_per * held, frames_per * max(0, len(plan) - existing),
                               extra_frames)
    ood = f" -> {cfg.ood_scenarios} scenarios of each of {len(cfg.ood_families)} junction families" if cfg.ood_scenarios else ""
    loop = (f" -> closed loop: {cfg.closed_loop_scenarios} scenarios at each of {len(cfg.closed_loop_speeds_kmh)} speeds"
            if cfg.closed_loop_scenarios else "")
    stress = (f" -> stress test: {cfg.stress.conflict.kind} conflicts at {len(cfg.stress.speeds_kmh)} ego speeds"
              if cfg.stress.scenarios else "")
    return (f"nlos bench: {len(plan)} scenarios ({held} held out) -> {len(runs)} trainings (the fusion model, 2 learned "
            f"baselines, {len(runs) - 3} ablations) -> localization with the tracer and 3 other localizers{ood}{loop}{stress} -> "
            f"tables; roughly {minutes:.0f} min on a quiet 2-core machine{' (less with --reuse)' if reuse else ''}. "
            f"Data: {data}; runs: {out / 'runs'}; results: {out}")


@dataclass
class _Bench:
    """One run of the bench: what it was given and what its stages have made so far (each stage
    is a method; ``stages`` holds their seconds)."""

    out: Path
    cfg: BenchConfig
    data: Path
    scenes: dict
    plan: list[PlannedScenario]
    foreign: bool  # the data was made elsewhere: read it, never write into it
    reuse: bool
    wrap: Progress
    log: Callable
    stages: dict[str, float] = field(default_factory=dict)
    sequences: list[Recording] = field(default_factory=list)
    held: list[Recording] = field(default_factory=list)
    runs: Runs | None = None
    fitted: dict[str, Fitted] = field(default_factory=dict)
    loc: Localization | None = None
    ood: dict[str, Localization] = field(default_factory=dict)
    closed_loop: dict | None = None
    stress: dict | None = None

    def timed(self, name: str, fn: Callable[[], None]) -> Callable[[], None]:
        def step() -> None:
            t0 = time.perf_counter()
            fn()
            self.stages[name] = time.perf_counter() - t0
        return step

    def make_data(self) -> None:
        cfg = self.cfg
        if self.foreign:
            self.log(f"data: {self.data} (read only: made elsewhere with this plan, seed and configuration)")
        else:
            gen = generate(self.data, self.scenes, self.plan, cfg.generation, cfg.seed, workers=cfg.workers,
                           header={"created_by": CREATED_BY}, progress=self.wrap)
            self.log(f"data: {self.data} ({gen.scenarios} scenarios, {gen.generated} generated, {gen.frames} frames)")
        self.sequences = open_dataset(self.data)
        self.held = [s for s in self.sequences if s.split in HELD_OUT]
        self.runs = Runs(self.out / "runs", self.sequences, data_fingerprint(self.data), self.reuse, self.wrap, self.log)

    def fit(self, name: str, tcfg: TrainConfig) -> Callable[[], None]:
        def step() -> None:
            self.fitted[name] = self.runs.fit(name, tcfg)
            self.stages[f"train_{name}_s"] = self.fitted[name].seconds
        return step

    def localize(self) -> None:
        proposed = self.fitted["proposed"]
        self.loc = localize(proposed.model, proposed.config, self.held, self.cfg, self.wrap)

    def out_of_distribution(self) -> None:
        # every family's held-out scenarios, in data directories the bench owns
        cfg, proposed = self.cfg, self.fitted["proposed"]
        plan = [PlannedScenario(i, EGO_KINDS[i % 2], "eval") for i in range(cfg.ood_scenarios)]
        for name in cfg.ood_families:
            where = self.out / "data_ood" / name
            generate(where, {name: builtin_family(name)}, plan, cfg.generation, cfg.seed, workers=cfg.workers,
                     header={"created_by": CREATED_BY},
                     progress=prefixed(self.wrap, f"{name} "))
            self.ood[name] = localize(proposed.model, proposed.config, open_dataset(where), cfg, prefixed(self.wrap, f"{name} "))

    def run_closed_loop(self) -> None:
        # the bench's own simulation, camera, sampler, tracer and scoring, so that the loop sees what
        # the tables score; every hidden pedestrian crosses (a conflict with the ego)
        cfg = self.cfg
        env = dataclasses.replace(ClosedLoopConfig().env, simulation=cfg.generation.simulation, camera=cfg.generation.camera,
                                  sampler=dataclasses.replace(cfg.generation.sampler, crossing_share=1.0))
        loop = ClosedLoopConfig(speeds_kmh=cfg.closed_loop_speeds_kmh, scenarios=cfg.closed_loop_scenarios, seed=cfg.seed,
                                gate=cfg.gate, min_points=cfg.min_points, tracer=cfg.tracer, env=env)
        self.closed_loop = run_closed_loop(self.out / "runs" / "proposed", self.out, loop, progress=self.wrap)

    def run_stress(self) -> None:
        from ..sweep import SweepConfig, run_sweep

        cfg, st = self.cfg, self.cfg.stress
        generation = dataclasses.replace(cfg.generation, sampler=dataclasses.replace(cfg.generation.sampler, conflict=st.conflict))
        sweep = SweepConfig(**dataclasses.asdict(st.growth()), seed=cfg.seed, workers=cfg.workers, generation=generation,
                            bench=cfg)
        self.stress = run_sweep("ego_speed", list(st.speeds_kmh), self.out / "runs" / "proposed", self.out / "stress", sweep,
                                family=st.families,
                                progress=prefixed(self.wrap, "stress "), log=self.log)

    def steps(self) -> list[tuple[str, Callable[[], None]]]:
        """The stages this configuration holds, in order."""
        cfg = self.cfg
        steps = [("generate", self.timed("generate_s", self.make_data)),
                 *((name, self.fit(name, tcfg)) for name, tcfg in training_runs(cfg).items()),
                 ("localize", self.timed("localize_s", self.localize))]
        if cfg.ood_scenarios and cfg.ood_families:
            steps.append(("ood", self.timed("ood_s", self.out_of_distribution)))
        if cfg.closed_loop_scenarios:
            steps.append(("closed_loop", self.timed("closed_loop_s", self.run_closed_loop)))
        if cfg.stress.scenarios:
            steps.append(("stress", self.timed("stress_s", self.run_stress)))
        return steps

    def figures(self) -> list[str]:
        """The Fig. 4-style pictures of the first held-out frames of each ego condition."""
        names = []
        held, bev = self.held, self.fitted["proposed"].config.data.bev
        for ego in EGO_KINDS:
            for f in [f for f in self.loc.frames if held[f.seq].ego == ego][: self.cfg.figure_frames]:
                path = self.out / f"fig4_{ego}_{held[f.seq].name.removesuffix('.npz')}_frame{f.k:03d}.png"
                draw_frame(path, f, bev, f"ego-{ego}, {held[f.seq].layout}, {held[f.seq].name} frame {f.k}")
                names.append(path.name)
        return names


def run_bench(out: str | Path, cfg: BenchConfig, data: str | Path | None = None, progress: Progress = silent, log=print,
              reuse: bool = False) -> dict:
    """The whole evaluation; returns the summary (also written to ``out/summary.json``).

    ``data``: a dataset directory (default ``out/data``). The bench generates into a directory it
    created (or a new one) and resumes there; any other dataset it only reads, and only if it is
    exactly the one this configuration needs (:func:`sim.generate.check_dataset`).
    ``progress``: wraps iterables (:class:`sim.progress.Progress`, e.g. ``tqdm``); the outermost
    one goes over the stages. ``reuse``: runs under ``out/runs`` that finished with the same
    configuration on the same data (manifest) are loaded instead of trained again (an
    interrupted bench resumes; changed scoring re-runs in minutes).
    """
    out = Path(out)
    t_start = time.perf_counter()
    git_commit()  # the code this run starts on is what its summary records
    data = Path(data) if data is not None else out / "data"
    scenes = load_scenes()
    plan = split_plan(cfg.scenarios, cfg.held_out_layouts)
    manifest = read_manifest(data, require_complete=False) if (data / MANIFEST).exists() else None
    foreign = manifest is not None and manifest.get("created_by") != CREATED_BY
    if foreign:
        check_dataset(data, scenes, plan, cfg.generation, cfg.seed)
    out.mkdir(parents=True, exist_ok=True)
    log(_announce(cfg, plan, len(manifest["scenarios"]) if manifest is not None else 0, data, out, reuse))
    bench = _Bench(out, cfg, data, scenes, plan, foreign, reuse, progress, log)
    steps = bench.steps()
    for _, step in progress(steps, total=len(steps), desc="bench (stages)"):
        step()

    figures = bench.figures()
    points = {name: bench.fitted[name].held_out for name in ("proposed", "pointnet2", "point_transformer")}
    ablations = {name.removeprefix("ablation_"): f.held_out for name, f in bench.fitted.items() if name.startswith("ablation_")}
    quality = realism_report(bench.sequences)
    write_tables(out, cfg, points, bench.loc, ablations, quality, bench.ood, bench.closed_loop, bench.stress)
    bench.stages["total_s"] = time.perf_counter() - t_start
    proposed = bench.fitted["proposed"]
    result = summary(cfg, data, points, {"params": proposed.params, "macs_per_frame": proposed.macs_per_frame},
                     bench.loc, ablations, quality, figures, bench.stages, bench.ood, bench.closed_loop, bench.stress)
    (out / "summary.json").write_text(json.dumps(result, indent=1) + "\n")
    return result
