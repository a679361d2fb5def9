"""The fusion model: shapes, gradients, overfitting, variants, empty frames, checkpoints."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from nlos.bev import BevConfig
from nlos.data import DataConfig, FrameDataset, collate
from nlos.datasets import open_dataset
from nlos.models import QKV_ASSIGNMENTS, FusionModel, ModelConfig, count_parameters, macs_per_frame
from nlos.train import TrainConfig, load_run, losses, train

DATA = DataConfig(bev=BevConfig(resolution=1.0), history=2)
SMALL = ModelConfig(channels=8, point_hidden=16, image_channels=8, depth_bins=8, heads=2, attention_layers=1)


@pytest.fixture(scope="module")
def batch(tiny_dataset):
    ds = FrameDataset(open_dataset(tiny_dataset), DATA)
    return collate([ds[3], ds[8]])


def test_shapes_and_dtypes_through_the_model(batch):
    torch.manual_seed(0)
    model = FusionModel(DATA.bev, SMALL)
    out = model(batch)
    h, w = DATA.bev.shape
    assert out.point_logits.shape == (len(batch.query), 6) and out.point_logits.dtype == torch.float32
    assert out.surface_logits.shape == (2, h, w)
    assert out.semantic_logits.shape == (2, 6, 4, 8)


def test_default_size_is_near_the_papers():
    model = FusionModel(BevConfig(), ModelConfig())
    assert 1.0e6 < count_parameters(model) < 1.35e6  # the paper: 1.17 M


def test_gradients_reach_every_parameter(batch):
    torch.manual_seed(0)
    model = FusionModel(DATA.bev, SMALL)
    terms = losses(model(batch), batch, TrainConfig(), None)
    terms["total"].backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not torch.any(p.grad != 0)]
    assert missing == []


def test_radar_only_variant_has_no_camera_and_still_trains(batch):
    cfg = dataclasses.replace(SMALL, use_camera=False, query="radar", key="radar", value="radar")
    model = FusionModel(DATA.bev, cfg)
    assert model.camera is None
    out = model(batch)
    assert out.semantic_logits is None
    losses(out, batch, TrainConfig(), None)["total"].backward()
    assert all(p.grad is not None for p in model.parameters())
    with pytest.raises(Exception, match="radar-only"):
        FusionModel(DATA.bev, dataclasses.replace(SMALL, use_camera=False))


@pytest.mark.parametrize("qkv", QKV_ASSIGNMENTS)
def test_every_qkv_assignment_runs(batch, qkv):
    q, k, v = qkv
    model = FusionModel(DATA.bev, dataclasses.replace(SMALL, query=q, key=k, value=v))
    assert model(batch).point_logits.shape[0] == len(batch.query)


def test_a_tiny_batch_overfits(batch):
    torch.manual_seed(0)
    model = FusionModel(DATA.bev, SMALL)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-2)
    cfg = TrainConfig()
    for _ in range(300):
        terms = losses(model(batch), batch, cfg, None)
        opt.zero_grad()
        terms["total"].backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        pred = model(batch).point_logits.argmax(1)
    known = batch.labels >= 0
    assert (pred[known] == batch.labels[known]).float().mean() > 0.97


def test_a_frame_without_radar_points_passes(batch, tiny_dataset):
    ds = FrameDataset(open_dataset(tiny_dataset), DATA)
    sample = ds[4]
    empty = dataclasses.replace(sample, points=sample.points[:0], n_query=0, labels=sample.labels[:0])
    b = collate([empty, ds[5]])
    model = FusionModel(DATA.bev, SMALL)
    out = model(b)
    assert out.point_logits.shape == (len(b.query), 6)
    losses(out, b, TrainConfig(), None)["total"].backward()
    alone = collate([empty])
    out = model(alone)
    assert out.point_logits.shape == (0, 6)
    assert torch.isfinite(losses(out, alone, TrainConfig(), None)["total"])


def test_macs_are_counted(batch):
    assert macs_per_frame(FusionModel(DATA.bev, SMALL), batch) > 1e5


def test_checkpoint_round_trips_with_weights_only(tiny_dataset, tmp_path):
    cfg = TrainConfig(data=DATA, model=SMALL, epochs=1, batch_size=4)
    summary = train(tiny_dataset, tmp_path / "run", cfg, log=lambda *a: None)
    assert (tmp_path / "run" / "metrics.jsonl").read_text().count("\n") == 1
    model, loaded_cfg, meta = load_run(tmp_path / "run")
    assert loaded_cfg == cfg and meta["epoch"] == summary["best_epoch"] == 1
    raw = torch.load(tmp_path / "run" / "best.pt", weights_only=True)
    for k, v in model.state_dict().items():
        assert torch.equal(v, raw["model"][k])
    # the loaded model predicts what the held-out metrics of the checkpoint say
    from nlos.train import HELD_OUT, evaluate_model

    held = FrameDataset(open_dataset(tiny_dataset, HELD_OUT), DATA)
    report = evaluate_model(model, held, 4)
    assert report["all"]["accuracy"] == pytest.approx(meta["metrics"]["all"]["accuracy"])
    assert np.isfinite(report["all"]["surface_iou"])


def test_inference_folds_batch_norm_and_keeps_samples_apart(batch, tiny_dataset):
    torch.manual_seed(0)
    model = FusionModel(DATA.bev, SMALL)
    with torch.no_grad():
        model(batch)  # training mode: batch-norm statistics away from their initial values
    model.eval()
    with torch.no_grad():
        fused = model(batch)  # convolutions with the norms folded in
    plain = model(batch)  # with gradients: every layer as it is
    for name in ("point_logits", "surface_logits", "semantic_logits"):
        torch.testing.assert_close(getattr(fused, name), getattr(plain, name).detach(), rtol=1e-5, atol=1e-6)
    # the first sample alone gets the outputs it gets in the batch
    alone = collate([FrameDataset(open_dataset(tiny_dataset), DATA)[3]])
    with torch.no_grad():
        single = model(alone)
    torch.testing.assert_close(single.point_logits, fused.point_logits[: len(alone.query)], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(single.surface_logits, fused.surface_logits[:1], rtol=1e-5, atol=1e-6)
