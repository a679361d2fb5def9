"""``--init``: every tensor that fits is loaded exactly, the rest start as a fresh run's would;
another architecture is refused naming its layers; frozen parts stay as loaded through training."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib

import pytest
import torch

from nlos.checkpoint import RunDir, RunError, load_checkpoint
from nlos.finetune import InitConfig, initialise, param_groups, read_source
from nlos.train import QUICK, TrainConfig, load_train_config, train
from sim.generate import load_generation_config
from sim.schema import ConfigError, from_dict, merge

from conftest import ROOT

RADAR_ONLY = {"model": {"use_camera": False, "query": "radar", "key": "radar", "value": "radar"}}


def _config(toml: str, **over) -> TrainConfig:
    return from_dict(TrainConfig, merge(tomllib.loads(toml), over), source="test")


@pytest.fixture(scope="module")
def source_run(tmp_path_factory, tiny_dataset, tiny_train_toml):
    """A camera-radar fusion run of one epoch, seed 1."""
    run = tmp_path_factory.mktemp("source") / "run"
    train(tiny_dataset, run, _config(tiny_train_toml, seed=1), log=lambda msg: None)
    return run


def _fresh(cfg: TrainConfig) -> dict[str, torch.Tensor]:
    torch.manual_seed(cfg.seed)
    return cfg.build().state_dict()


def test_init_loads_every_tensor_that_fits_and_leaves_the_rest_fresh(source_run, tiny_train_toml):
    # radar-only, on a longer grid: the camera branch is left over, the attention's positions do not fit
    cfg = _config(tiny_train_toml, **RADAR_ONLY, data={"bev": {"x_max": 23.0}})
    source = read_source(source_run)
    scratch = _fresh(cfg)
    torch.manual_seed(cfg.seed)
    model = cfg.build()
    logs: list[str] = []
    match = initialise(model, source, cfg.architecture, log=logs.append)
    src = source.state
    fits = {n for n, t in model.state_dict().items() if n in src and src[n].shape == t.shape}
    assert set(match.loaded) == fits
    for name, tensor in model.state_dict().items():
        assert torch.equal(tensor, src[name] if name in fits else scratch[name]), name
    assert {n for n in model.state_dict() if n.startswith("radar.")} <= fits
    assert [m[0] for m in match.mismatched] == ["fusion.0.pos"]
    assert set(match.unused) == {n for n in src if n.startswith("camera.")} and match.unused
    # the loaded tensors are the source's, not what the seed would give
    assert any(not torch.equal(src[n], scratch[n]) for n in fits if src[n].is_floating_point())
    text = "\n".join(logs)
    assert "sha256 " + source.sha256[:12] in text and "fusion.0.pos: [1, 40, 16] in the source, [1, 48, 16] here" in text
    assert f"not used from the source: camera.* ({len(match.unused)} tensors)" in text


def test_another_architecture_is_refused_naming_its_layers(source_run, tiny_train_toml):
    source = read_source(source_run)
    wider = _config(tiny_train_toml, model={"channels": 12})
    with pytest.raises(RunError, match="another architecture") as info:
        initialise(wider.build(), source, wider.architecture)
    assert "differ in shape: radar.to_full.0.weight [4, 17, 3, 3] in the source, [6, 17, 3, 3] here" in str(info.value)
    with pytest.raises(RunError, match="a fusion checkpoint cannot initialise a pointnet2 model"):
        initialise(_config(tiny_train_toml, architecture="pointnet2").build(), source, "pointnet2")


def test_a_changed_source_is_refused_by_its_hash(source_run):
    with pytest.raises(RunError, match="its sha256 is .*, the configuration expects 000"):
        read_source(source_run, "0" * 64)


def test_init_options_are_validated():
    with pytest.raises(ConfigError, match="freeze.*give the run to start from"):
        InitConfig(freeze=("heads",))
    with pytest.raises(ConfigError, match="freeze\\[1\\]"):
        InitConfig(source="run", freeze=("heads", "wheels"))
    with pytest.raises(ConfigError, match="sha256"):
        InitConfig(source="run", sha256="abc")


def test_frozen_radar_encoder_is_unchanged_by_training_and_the_run_records_its_start(source_run, tiny_dataset, tmp_path,
                                                                                     tiny_train_toml):
    init = {"source": str(source_run), "freeze": ["radar_encoder"], "lr_scale": 0.5}
    cfg = _config(tiny_train_toml, **RADAR_ONLY, init=init)
    logs: list[str] = []
    train(tiny_dataset, tmp_path / "tuned", cfg, log=logs.append)
    src = read_source(source_run).state
    tuned = load_checkpoint(tmp_path / "tuned" / "best.pt")["model"]
    radar = [n for n in tuned if n.startswith("radar.")]
    assert radar and all(torch.equal(tuned[n], src[n]) for n in radar)  # BatchNorm statistics included
    others = [n for n in tuned if not n.startswith("radar.") and tuned[n].is_floating_point()]
    assert sum(not torch.equal(tuned[n], src[n]) for n in others) == len(others)
    recorded = json.loads((tmp_path / "tuned" / "config.json").read_text())["init"]
    assert recorded == {"source": str(source_run), "sha256": hashlib.sha256((source_run / "best.pt").read_bytes()).hexdigest(),
                        "freeze": ["radar_encoder"], "lr_scale": 0.5}
    assert "radar_encoder frozen" in "\n".join(logs)
    # every loaded trainable layer learns at half the rate: one group of loaded layers, none fresh
    groups = load_checkpoint(RunDir(tmp_path / "tuned").last, required=("optimizer",))["optimizer"]["param_groups"]
    assert [g["max_lr"] for g in groups] == [cfg.lr * 0.5]


def test_parameter_groups_split_fresh_and_loaded_layers(tiny_train_toml):
    model = _config(tiny_train_toml).build()
    loaded = [n for n, _ in model.named_parameters() if n.startswith("radar.")]
    fresh_group, loaded_group = param_groups(model, loaded, 1e-3, 0.1)
    assert loaded_group["lr"] == pytest.approx(1e-4) and fresh_group["lr"] == 1e-3
    assert len(loaded_group["params"]) == len(loaded)
    assert len(fresh_group["params"]) == sum(1 for _ in model.parameters()) - len(loaded)
    assert [g["lr"] for g in param_groups(model, [], 1e-3, 0.1)] == [1e-3]


def test_freezing_what_was_not_loaded_is_refused(source_run, tiny_dataset, tmp_path, tiny_train_toml):
    for over, fragment in (({"freeze": ["attention"], "data": {"bev": {"x_max": 23.0}}}, "fusion.0.pos were not loaded"),
                           ({"freeze": ["camera_encoder"]}, "this model has no camera encoder")):
        data = over.pop("data", {})
        cfg = _config(tiny_train_toml, **RADAR_ONLY, data=data, init={"source": str(source_run), **over})
        with pytest.raises(RunError, match=fragment):
            train(tiny_dataset, tmp_path / "r", cfg, log=lambda msg: None)
        assert not (tmp_path / "r").exists()


def test_a_radar_only_source_initialises_a_fusion_model_but_its_camera_branch(source_run, tiny_dataset, tmp_path,
                                                                              tiny_train_toml):
    radar_only = tmp_path / "radar_only"
    train(tiny_dataset, radar_only, _config(tiny_train_toml, **RADAR_ONLY), log=lambda msg: None)
    cfg = _config(tiny_train_toml)
    torch.manual_seed(cfg.seed)
    model = cfg.build()
    logs: list[str] = []
    match = initialise(model, read_source(radar_only / "best.pt"), cfg.architecture, log=logs.append)
    assert set(match.fresh) == {n for n in model.state_dict() if n.startswith("camera.")}
    assert any(line.startswith("initialised fresh: camera.* (") for line in logs)


def test_the_documented_pretraining_examples_fit_together():
    examples = ROOT / "docs" / "examples"
    gen = load_generation_config(examples / "radarscenes_like_generation.toml")
    cfg = load_train_config(examples / "radar_only_train.toml", quick=True)
    radar = gen.simulation.radar
    assert radar.mount == (3.7, 0.7, 0.5, 25.0) and radar.range_resolution == 0.15 and not gen.camera_enabled
    assert cfg.data.bev.covers(radar.max_range, radar.fov_deg) and not cfg.uses_camera
    cfg.build()  # the grid divides into the model's 1/4 resolution


def test_the_documented_paper_split_config_is_the_quick_model_with_its_own_schedule():
    cfg = load_train_config(ROOT / "docs" / "examples" / "paper_split_quick_train.toml", quick=True)
    assert (cfg.epochs, cfg.train_frame_stride, cfg.eval_frame_stride) == (6, 2, 4)
    assert dataclasses.replace(cfg, epochs=QUICK.epochs, train_frame_stride=1, eval_frame_stride=1) == QUICK
