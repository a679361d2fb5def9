"""`nlos train`, `nlos evaluate` and `nlos ablate` on a tiny dataset and configuration."""

from __future__ import annotations

import json

import pytest

from nlos.cli import main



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
