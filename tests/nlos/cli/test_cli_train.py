"""`nlos train`, `nlos evaluate` and `nlos ablate` on a tiny dataset and configuration."""

from __future__ import annotations

import dataclasses
import json

import pytest

from nlos.cli import main
from sim.schema import ConfigError



@pytest.fixture()
def tiny_config(tmp_path, tiny_train_toml):
    path = tmp_path / "tiny.toml"
    path.write_text(tiny_train_toml)
    return path


def test_train_then_evaluate(tiny_dataset, tiny_config, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--data", str(tiny_dataset), "--out", str(run), "--config", str(tiny_config)]) == 0
    assert "best epoch 1 of 1" in capsys.readouterr().out
    assert (run / "best.pt").exists() and (run / "metrics.jsonl").exists()
    assert json.loads((run / "config.json").read_text())["model"]["channels"] == 8
    assert main(["evaluate", "--run", str(run), "--data", str(tiny_dataset), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    for ego in ("static", "dynamic"):
        r = report[ego]
        assert {"accuracy", "macro_f1", "per_class", "surface_iou", "surface_dice", "surface_mae"} <= set(r)
        assert set(r["per_class"]) == {str(c) for c in range(6)}
    assert main(["evaluate", "--run", str(run), "--data", str(tiny_dataset)]) == 0
    assert "3rd bounce" in capsys.readouterr().out


def test_ablate_table4_runs_every_variant(tiny_dataset, tiny_config, tmp_path, capsys):
    out = tmp_path / "ablations"
    assert main(["ablate", "--data", str(tiny_dataset), "--out", str(out), "--which", "table4", "--config", str(tiny_config)]) == 0
    rows = json.loads((out / "ablations.json").read_text())
    assert set(rows) == {"proposed", "no_camera", "no_aux_loss"}
    assert json.loads((out / "no_camera" / "config.json").read_text())["model"]["use_camera"] is False


def test_evaluate_without_a_run_is_a_clear_error(tiny_dataset, tmp_path, capsys):
    assert main(["evaluate", "--run", str(tmp_path / "nothing"), "--data", str(tiny_dataset)]) == 2
    assert "nothing: no such directory" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["evaluate", "--run", str(tmp_path / "empty"), "--data", str(tiny_dataset)]) == 2
    assert "best.pt: no checkpoint" in capsys.readouterr().err


def test_bad_training_config_names_the_field(tiny_dataset, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[model]\nquery = 'lidar'\n")
    assert main(["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "r"), "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "model.query" in err


def test_sweep_over_two_values_writes_a_row_each(tiny_dataset, tiny_config, tmp_path, capsys):
    import csv

    run = tmp_path / "run"
    assert main(["train", "--data", str(tiny_dataset), "--out", str(run), "--config", str(tiny_config)]) == 0
    cfg = tmp_path / "sweep.toml"
    cfg.write_text("[generation]\ncamera_enabled = true\n[generation.sampler]\nduration = 1.0\n"
                   "[generation.camera]\nwidth = 64\nheight = 32\n")
    out = tmp_path / "sweep"
    assert main(["sweep", "ego_speed", "--values", "0", "20", "--run", str(run), "--config", str(cfg), "--out", str(out),
                 "--scenarios", "2"]) == 0
    rows = list(csv.DictReader(open(out / "sweep_ego_speed.csv")))
    assert [float(r["value"]) for r in rows] == [0.0, 20.0]
    assert {"proposed.dynamic.nlos_recall", "proposed.dynamic.nlos_recall ci95 low", "scheiner.static.los_error_m",
            "proposed.all.macro_f1", "proposed.early_detection_s", "window.nlos_pedestrian_frames",
            "window.lead_median_s", "window.never_observed"} <= set(rows[0])
    summary = json.loads((out / "sweep_ego_speed_run.json").read_text())
    assert summary["values"] == [0.0, 20.0] and len(summary["rows"]) == 2 and summary["git_commit"]
    for name in summary["figures"]:
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    # the same seeded scenarios at both values: the scene geometries match, the ego speeds differ
    from sim.dataset import read_scenario

    for i in range(2):
        metas = [read_scenario(out / "data" / f"ego_speed={v}" / f"scenario_0000{i}.npz").meta for v in (0.0, 20.0)]
        assert metas[0]["scene"]["name"] == metas[1]["scene"]["name"]
        assert metas[0]["scenario"]["ego"]["speed_knots"] != metas[1]["scenario"]["ego"]["speed_knots"]
    assert "Sweep of ego_speed" in capsys.readouterr().out


def test_a_sweep_grows_a_value_towards_its_nlos_frames(tiny_dataset, tiny_config, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--data", str(tiny_dataset), "--out", str(run), "--config", str(tiny_config)]) == 0
    cfg = tmp_path / "sweep.toml"
    cfg.write_text("[generation]\ncamera_enabled = true\n[generation.camera]\nwidth = 64\nheight = 32\n")
    out = tmp_path / "sweep"
    # more NLOS frames than two short scenarios can hold: the value grows to max_scenarios and says so
    assert main(["sweep", "ego_speed", "--values", "10", "--run", str(run), "--config", str(cfg), "--out", str(out),
                 "--family", "cross", "t_junction", "--conflict", "cpna", "--scenarios", "1", "--min-nlos-frames", "100000",
                 "--max-scenarios", "2"]) == 0
    text = capsys.readouterr()
    assert "growing to 2 scenarios" in text.err + text.out and "max_scenarios reached" in text.err + text.out
    summary = json.loads((out / "sweep_ego_speed_run.json").read_text())
    assert summary["rows"][0]["scenarios"] == 2 and summary["family"] == "cross, t_junction"
    assert len(list((out / "data" / "ego_speed=10.0").glob("scenario_*.npz"))) == 2
    # the frames the localization scored, counted from the data alone (what --grow-on scored grows by)
    from nlos.bench.localize import scored_nlos_frames
    from nlos.datasets import open_dataset

    row = summary["rows"][0]
    assert scored_nlos_frames(open_dataset(out / "data" / "ego_speed=10.0"), 3) == \
        row["proposed.static.nlos_pedestrian_frames"] + row["proposed.dynamic.nlos_pedestrian_frames"]
    # a re-run starts from the scenarios there and scores what the first run scored
    assert main(["sweep", "ego_speed", "--values", "10", "--run", str(run), "--config", str(cfg), "--out", str(out),
                 "--family", "cross", "t_junction", "--conflict", "cpna", "--scenarios", "1", "--min-nlos-frames", "100000",
                 "--max-scenarios", "2", "--grow-on", "scored"]) == 0
    assert json.loads((out / "sweep_ego_speed_run.json").read_text())["rows"] == summary["rows"]


def test_the_growth_step_aims_past_the_target_and_is_bounded():
    from nlos.sweep import GROWTH, SweepConfig, _grown

    cfg = SweepConfig(scenarios=10, min_nlos_frames=200, max_scenarios=400)
    assert _grown(10, 100, cfg) == 22  # 10 frames a scenario: 200 / 10 with a tenth to spare
    assert _grown(10, 0, cfg) == int(GROWTH * 10)  # nothing seen yet: the largest step
    assert _grown(10, 199, cfg) == 12
    assert _grown(300, 1, cfg) == 400
    with pytest.raises(ConfigError, match="max_scenarios"):
        SweepConfig(scenarios=10, min_nlos_frames=5, max_scenarios=4)


def test_the_stress_test_hands_its_growth_to_the_sweep_unchanged():
    from nlos.bench.config import Growth, StressConfig
    from nlos.sweep import SweepConfig

    st = StressConfig(scenarios=3, min_nlos_frames=50, max_scenarios=9, grow_on="scored")
    sweep = SweepConfig(**dataclasses.asdict(st.growth()))
    assert st.growth() == Growth(3, 50, 9, "scored")
    assert (sweep.scenarios, sweep.min_nlos_frames, sweep.max_scenarios, sweep.grow_on) == (3, 50, 9, "scored")
    # one rule for both: fewer allowed than the first round holds is refused, naming the field
    with pytest.raises(ConfigError, match="StressConfig.*max_scenarios"):
        StressConfig(scenarios=10, min_nlos_frames=5, max_scenarios=4)
    assert StressConfig(scenarios=0).scenarios == 0  # no stress test; a sweep needs one scenario
    with pytest.raises(ConfigError, match="scenarios"):
        SweepConfig(scenarios=0)


def test_a_speed_sweep_of_conflict_scenarios_sets_the_conflict_speed():
    from nlos.sweep import variant
    from sim.conflict import ConflictConfig
    from sim.families import builtin_family
    from sim.generate import GenerationConfig
    from sim.sampler import SamplerConfig

    base = GenerationConfig(sampler=SamplerConfig(conflict=ConflictConfig(kind="cpfa", ego_speed_kmh=30.0)))
    _, gen = variant("ego_speed", 50.0, builtin_family("cross"), base)
    assert gen.sampler.conflict.ego_speed_kmh == 50.0 and gen.sampler.conflict.kind == "cpfa"
    assert gen.sampler.ego_speed_mean_kmh == base.sampler.ego_speed_mean_kmh  # the paper sampler's speeds are not used
    with pytest.raises(ConfigError, match="does not apply to conflict scenarios"):
        variant("pedestrians", 2, builtin_family("cross"), base)


def test_the_turning_case_without_a_speed_takes_its_own_default():
    from sim.generate import GenerationConfig, with_conflict

    assert with_conflict(GenerationConfig(), "cpta", None).sampler.conflict.ego_speed_kmh == 15.0
    assert with_conflict(GenerationConfig(), "cpna", None).sampler.conflict.ego_speed_kmh == 30.0


def test_an_unknown_sweep_parameter_is_one_line(tiny_dataset, tmp_path, capsys):
    (tmp_path / "run").mkdir()
    assert main(["sweep", "moon_phase", "--values", "1", "--run", str(tmp_path / "run")]) == 2
    assert "unknown sweep parameter 'moon_phase'; expected one of ego_speed" in capsys.readouterr().err


def test_the_sweep_help_lists_every_parameter(capsys):
    from nlos.sweep import PARAMETERS

    assert main(["sweep", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert all(name in text for name in PARAMETERS)


@pytest.mark.parametrize(("values", "fragment"), [
    (["abc"], "--values: expected a number for the road_width sweep, got 'abc'"),
    (["nan"], "--values: expected finite numbers for the road_width sweep"),
    (["100"], "--values 100.0: out of range for the road_width sweep"),
])
def test_a_sweep_value_the_parameter_cannot_take_is_one_line_naming_values(tiny_dataset, tiny_config, tmp_path, capsys,
                                                                          values, fragment):
    run = tmp_path / "run"
    assert main(["train", "--data", str(tiny_dataset), "--out", str(run), "--config", str(tiny_config)]) == 0
    capsys.readouterr()
    assert main(["sweep", "road_width", "--values", *values, "--run", str(run), "--out", str(tmp_path / "sw")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and fragment in err
    assert not (tmp_path / "sw" / "data").exists()
