"""A smoke run of the whole benchmark on a tiny configuration: every output exists and parses."""

from __future__ import annotations

import csv
import dataclasses
import json

import pytest
import torch

from nlos.bench import BenchConfig, run_bench
from nlos.bench.config import StressConfig
from nlos.bev import BevConfig
from nlos.data import DataConfig
from nlos.models import ModelConfig
from nlos.train import TrainConfig
from sim.camera import CameraConfig
from sim.conflict import ConflictConfig
from sim.generate import GenerationConfig
from sim.sampler import SamplerConfig

TABLES = ("table2_points", "table3_reflectors", "table4_system", "table5_localization", "supp_table3_pcd",
          "supp_table4_ablation", "supp_table6_qkv", "supp_table7_fixed_geometry", "table5_ood",
          "closed_loop")


@pytest.mark.slow
def test_bench_writes_every_table_summary_and_figure(tiny_dataset, tmp_path):
    tiny_train = TrainConfig(
        data=DataConfig(bev=BevConfig(resolution=1.0), history=2),
        model=ModelConfig(channels=8, point_hidden=16, image_channels=8, depth_bins=8, heads=2, attention_layers=1),
        epochs=1,
        batch_size=4,
    )
    # the fixture's generation settings, so the dataset is reused rather than regenerated
    generation = dataclasses.replace(GenerationConfig(), sampler=SamplerConfig(duration=1.0), camera=CameraConfig(width=64, height=32))
    cfg = BenchConfig(scenarios=4, held_out_layouts=(), seed=3, workers=1, generation=generation, train=tiny_train, baseline_epochs=1,
                      ood_families=("cross", "y_junction"), ood_scenarios=2, closed_loop_speeds_kmh=(20.0,), closed_loop_scenarios=1,
                      baseline_frame_stride=4, ablation_epochs=1, ablation_frame_stride=8, figure_frames=1,
                      stress=StressConfig(conflict=ConflictConfig(kind="cpna"), speeds_kmh=(10.0,), families=("cross",), scenarios=1))
    summary = run_bench(tmp_path / "out", cfg, data=tiny_dataset, log=lambda *a: None)
    out = tmp_path / "out"
    for name in TABLES:
        assert (out / f"{name}.md").read_text().startswith("### ")
        rows = list(csv.reader(open(out / f"{name}.csv")))
        table = json.loads((out / f"{name}.json").read_text())
        assert rows[0] == table["columns"] and len(rows) - 1 == len(table["rows"]) > 0
    s = json.loads((out / "summary.json").read_text())
    for ego in ("static", "dynamic"):
        assert set(s["localization"][ego]) >= {"los_error_m", "nlos_error_m", "nlos_recall", "false_positives_per_frame"}
        assert set(s["points"][ego]) >= {"accuracy", "macro_f1"}
        assert set(s["reflectors"][ego]) == {"B1", "B2"}
        for name in ("scheiner", "park"):
            assert set(s["baselines"][name][ego]) >= {"los_error_m", "nlos_error_m", "nlos_recall", "false_positives_per_frame"}
    assert set(s["runtime_ms"]) >= {"learning", "tracing", "total"} and s["runtime_ms"]["total"] > 0
    assert "early_detection_s" in s and "command" in s and s["config"]["seed"] == 3
    assert set(s["out_of_distribution"]) == {"cross", "y_junction"} and s["git_commit"] and "numpy" in s["versions"]
    assert "interrupted" not in s and (out / "data_ood" / "cross" / "manifest.json").exists()
    for policy in ("no_aeb", "los_only", "nlos_aware", "oracle", "physical_limit"):
        assert set(s["closed_loop"][policy]["collision_rate"]) == {"20"}
    assert "### Closed loop" in (out / "tables.md").read_text()
    # the stress test: the ego-speed sweep of cpna conflicts, with the physical window beside the method's figures
    assert "Sweep of ego_speed" in (out / "tables.md").read_text() and "cpna conflicts" in (out / "stress" / "sweep_ego_speed.md").read_text()
    assert s["stress"]["values"] == [10.0] and s["stress"]["rows"][0]["scenarios"] == 1
    assert {"window.lead_median_s", "proposed.dynamic.nlos_recall"} <= set(s["stress"]["rows"][0])
    assert "stress_s" in s["stages_s"]
    assert set(s["ablations"]) == {"proposed", "no_camera", "no_aux_loss", "qkv_ccr", "qkv_crc", "qkv_crr", "qkv_rcc",
                                   "qkv_rcr", "qkv_rrc", "qkv_rrr"}
    for fig in s["figures"]:
        assert (out / fig).read_bytes()[:4] == b"\x89PNG"
    assert summary["runtime_ms"]["total"] == pytest.approx(s["runtime_ms"]["total"])
    # a second run keeps the finished runs: the same point figures, no training
    messages = []
    again = run_bench(tmp_path / "out", cfg, data=tiny_dataset, log=messages.append, reuse=True)
    assert sum("reusing the finished run" in m for m in messages) == 3 + len(s["ablations"])  # model, 2 baselines
    assert not any("epoch 1:" in m for m in messages)
    assert again["points"] == summary["points"] and again["model"] == summary["model"]


def test_a_run_is_reused_only_when_finished_on_the_same_config_and_data(tmp_path):
    from nlos.bench.runs import finished as _finished
    from sim.schema import to_dict

    cfg = TrainConfig(epochs=2)
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps(to_dict(cfg)))
    (run / "metrics.jsonl").write_text('{"epoch": 1}\n{"epoch": 2}\n')
    torch.save({"config": to_dict(cfg)}, run / "best.pt")
    (run / "data.txt").write_text("abc")
    assert _finished(run, cfg, "abc")
    assert not _finished(run, cfg, "abd")
    assert not _finished(run, dataclasses.replace(cfg, lr=1e-4), "abc")
    assert not _finished(run, dataclasses.replace(cfg, epochs=3), "abc")
    # a retraining with another configuration that died before its first checkpoint
    torch.save({"config": to_dict(dataclasses.replace(cfg, lr=1e-4))}, run / "best.pt")
    assert not _finished(run, cfg, "abc")
    torch.save({"config": to_dict(cfg)}, run / "best.pt")
    (run / "data.txt").unlink()
    assert not _finished(run, cfg, "abc")


def test_bench_config_rules_run_in_code_and_in_files(tmp_path):
    from nlos.bench import load_bench_config
    from sim.radar import RadarConfig
    from sim.schema import ConfigError, FieldError
    from sim.simulator import SimulationConfig

    with pytest.raises(FieldError, match="cover the radar"):
        # 512 bins of 7 cm reach 35.8 m: beyond the default grid
        BenchConfig(generation=dataclasses.replace(GenerationConfig(), simulation=SimulationConfig(radar=RadarConfig(range_bins=512))))
    path = tmp_path / "bench.toml"
    path.write_text("scenarios = 8\ngate = 1.5\n[train]\nepochs = 2\n")
    cfg = load_bench_config(path)
    assert (cfg.scenarios, cfg.gate, cfg.train.epochs, cfg.train.model) == (8, 1.5, 2, BenchConfig().train.model)
    assert load_bench_config(path, full=True).train.model == TrainConfig().model
    path.write_text("gate = -1\n")
    with pytest.raises(ConfigError, match=f"{path}: field 'gate'"):
        load_bench_config(path)
    # the stress test's speeds are checked against its conflict kind before any work
    path.write_text('[stress]\nspeeds_kmh = [15.0, 40.0]\n[stress.conflict]\nkind = "cpta"\nego_speed_kmh = 15.0\n')
    with pytest.raises(ConfigError, match=r"field 'stress.speeds_kmh'.*\[10, 20\] km/h for 'cpta', got 40"):
        load_bench_config(path)
    path.write_text('[stress]\nfamilies = ["moon"]\n')
    with pytest.raises(ConfigError, match="field 'stress.families'"):
        load_bench_config(path)
    path.write_text('[stress]\nspeeds_kmh = [0.0, 60.0]\n[stress.conflict]\nkind = "cpfa"\nnlos_lead_s = [0.5, 9.0]\n')
    stress = load_bench_config(path).stress
    assert stress.speeds_kmh == (0.0, 60.0) and stress.conflict.nlos_lead_s == (0.5, 9.0)


def test_interval_cells_are_one_markdown_cell_and_three_csv_columns(tmp_path):
    from nlos.tables import Interval, write_table

    md = write_table(tmp_path, "t", "T", ["name", "error"], [["a", Interval(0.5, 0.25, 0.75)], ["b", 1.0]], "note")
    assert "| a | 0.500 [0.250, 0.750] |" in md and "| b | 1.000 |" in md
    rows = list(csv.reader(open(tmp_path / "t.csv")))
    assert rows == [["name", "error", "error ci95 low", "error ci95 high"], ["a", "0.5", "0.25", "0.75"], ["b", "1.0", "", ""]]
    table = json.loads((tmp_path / "t.json").read_text())
    assert table["rows"] == [["a", 0.5, 0.25, 0.75], ["b", 1.0, None, None]]
