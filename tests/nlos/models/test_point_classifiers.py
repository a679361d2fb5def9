"""The learned point-classifier baselines (PointNet++, point transformer): shapes, gradients,
overfitting, empty samples, independence of samples, and the point ops they share."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from nlos.data import Batch
from nlos.models.point_transformer import PointTransformer, PointTransformerConfig, neighbour_rows
from nlos.models.pointnet2 import PointNet2, PointNet2Config, farthest_point_sample
from nlos.models.points import knn, padded_layout
from sim.labels import N_CLASSES
from nlos.train import TrainConfig, losses
from sim.schema import ConfigError

MODELS = {"pointnet2": lambda: PointNet2(PointNet2Config()), "point_transformer": lambda: PointTransformer(PointTransformerConfig())}


def _points(n: int, n_query: int, gen: torch.Generator) -> torch.Tensor:
    """(n, 5) radar-like points: the first ``n_query`` of age 0, the rest of ages 0.1-0.3 s."""
    p = torch.empty(n, 5)
    p[:, 0] = torch.rand(n, generator=gen) * 25 + 1  # x, m
    p[:, 1] = torch.rand(n, generator=gen) * 20 - 10  # y, m
    p[:, 2] = torch.randn(n, generator=gen) * 1.5  # doppler, m/s
    p[:, 3] = torch.randn(n, generator=gen) * 5 - 15  # rcs, dBsm
    p[:, 4] = torch.cat([torch.zeros(n_query), torch.randint(1, 4, (n - n_query,), generator=gen).float() * 0.1])
    return p


def _rule(points: torch.Tensor) -> torch.Tensor:
    """Labels learnable from position and Doppler: approaching / receding, else by region."""
    x, y, v = points[:, 0], points[:, 1], points[:, 2]
    region = 2 + (x > 13).long() + 2 * (y > 0).long()
    return torch.where(v > 1.0, 0, torch.where(v < -1.0, 1, region))


def make_batch(counts: list[int], n_query: list[int], seed: int = 0) -> Batch:
    """A batch in the layout of :func:`nlos.data.collate`, built by hand."""
    gen = torch.Generator().manual_seed(seed)
    points, sample, query, labels = [], [], [], []
    start = 0
    for b, (n, m) in enumerate(zip(counts, n_query)):
        p = _points(n, m, gen)
        points.append(p)
        sample.append(torch.full((n,), b, dtype=torch.long))
        query.append(torch.arange(start, start + m))
        labels.append(_rule(p[:m]))
        start += n
    return Batch(points=torch.cat(points), batch=torch.cat(sample), query=torch.cat(query), labels=torch.cat(labels),
                 surface=torch.zeros(len(counts), 1, 1), size=len(counts), ego=["static"] * len(counts),
                 frame=[(0, b) for b in range(len(counts))])


@pytest.mark.parametrize("name", MODELS)
def test_shapes_and_dtype(name):
    torch.manual_seed(0)
    model = MODELS[name]()
    # sample 1 has context points but none in the current frame
    batch = make_batch([300, 120, 50], [80, 0, 20])
    out = model(batch)
    assert out.point_logits.shape == (100, N_CLASSES) and out.point_logits.dtype == torch.float32
    assert out.surface_logits is None and out.semantic_logits is None
    assert torch.isfinite(out.point_logits).all()


@pytest.mark.parametrize("name", MODELS)
def test_size_is_small(name):
    assert 5_000 < sum(p.numel() for p in MODELS[name]().parameters()) < 300_000


@pytest.mark.parametrize("name", MODELS)
def test_gradients_reach_every_parameter(name):
    torch.manual_seed(0)
    model = MODELS[name]()
    batch = make_batch([300, 120], [80, 40])
    losses(model(batch), batch, TrainConfig(), None)["total"].backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not torch.any(p.grad != 0)]
    assert missing == []


@pytest.mark.parametrize("name", MODELS)
def test_same_seed_same_model_same_output(name):
    batch = make_batch([200, 90], [60, 30])
    outs = []
    for _ in range(2):
        torch.manual_seed(3)
        outs.append(MODELS[name]()(batch).point_logits)
    assert torch.equal(outs[0], outs[1])


@pytest.mark.parametrize("name", MODELS)
def test_samples_do_not_see_each_other(name):
    torch.manual_seed(0)
    model = MODELS[name]().eval()
    batch = make_batch([150, 200], [50, 60])
    other = make_batch([150, 260], [50, 70], seed=1)  # a different second sample
    mixed = dataclasses.replace(other, points=torch.cat([batch.points[:150], other.points[150:]]),
                                labels=torch.cat([batch.labels[:50], other.labels[50:]]))
    with torch.no_grad():
        a = model(batch).point_logits[:50]
        b = model(mixed).point_logits[:50]
        first = make_batch([150], [50])
        alone = model(dataclasses.replace(first, points=first.points[:150])).point_logits
    torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(a, alone, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", MODELS)
def test_a_tiny_batch_overfits(name):
    torch.manual_seed(0)
    model = MODELS[name]()
    batch = make_batch([120, 80], [90, 60])
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(150):
        loss = losses(model(batch), batch, TrainConfig(), None)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        pred = model(batch).point_logits.argmax(1)
    assert (pred == batch.labels).float().mean() > 0.95


@pytest.mark.parametrize("name", MODELS)
def test_samples_without_points_pass(name):
    torch.manual_seed(0)
    model = MODELS[name]()
    cfg = TrainConfig()
    mixed = make_batch([0, 150, 1], [0, 40, 1])  # an empty sample, and one with a single point
    out = model(mixed)
    assert out.point_logits.shape == (41, N_CLASSES) and torch.isfinite(out.point_logits).all()
    losses(out, mixed, cfg, None)["total"].backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
    alone = make_batch([0], [0])
    out = model(alone)
    assert out.point_logits.shape == (0, N_CLASSES)
    total = losses(out, alone, cfg, None)["total"]
    assert torch.isfinite(total)
    total.backward()


def test_padded_layout_round_trips():
    sample = torch.tensor([1, 0, 1, 1, 0, 3])
    pos, rows, mask = padded_layout(sample, 4)
    assert rows.shape == (4, 3) and mask.sum().item() == 6 and not mask[2].any()
    assert torch.equal(rows[sample, pos], torch.arange(6))
    assert torch.equal(pos, torch.tensor([0, 0, 1, 2, 1, 0]))


def test_knn_matches_brute_force_and_ignores_padding():
    gen = torch.Generator().manual_seed(0)
    ref = torch.rand(2, 40, 2, generator=gen) * 10
    query = torch.rand(2, 7, 2, generator=gen) * 10
    mask = torch.ones(2, 40, dtype=torch.bool)
    mask[1, 5:] = False
    dist, idx = knn(query, ref, mask, 8)
    for b in range(2):
        d = ((query[b, :, None] - ref[b, None]) ** 2).sum(-1).sqrt()  # 7 x 40
        d[:, ~mask[b]] = float("inf")
        want = d.sort(1).values[:, :8]
        got = torch.where(dist[b] < 1e5, dist[b], torch.full_like(dist[b], float("inf")))
        torch.testing.assert_close(got, want)
    assert (idx[1, :, :5] < 5).all()


def test_farthest_point_sampling_starts_at_slot_zero_and_spreads():
    xy = torch.tensor([[[0.0, 0.0], [0.1, 0.0], [10.0, 0.0], [5.0, 0.0], [9.0, 0.5], [0.0, 9.0], [0.0, 0.0]]])
    mask = torch.tensor([[True] * 6 + [False]])
    idx, cmask = farthest_point_sample(xy, mask, 0.5)
    assert idx.tolist() == [[0, 2, 5]] and cmask.all()
    # a padded slot is never chosen, even when it is the farthest
    far = xy.clone()
    far[0, 6] = torch.tensor([100.0, 100.0])
    assert 6 not in farthest_point_sample(far, mask, 1.0)[0][0].tolist()


def test_neighbour_rows_stay_in_their_sample():
    batch = make_batch([30, 3, 25], [5, 1, 5])
    nbr, valid = neighbour_rows(batch.points[:, :2], batch.batch, 3, 16)
    assert nbr.shape == (58, 16)
    same = batch.batch[nbr] == batch.batch[:, None]
    assert same[valid].all()
    assert valid.sum(1).tolist() == [16] * 30 + [3] * 3 + [16] * 25
    assert torch.equal(nbr[:, 0], torch.arange(58))  # nearest is the point itself


def test_each_architecture_is_sized_from_its_own_table(tmp_path):
    from nlos.models import build_model
    from nlos.train import load_train_config

    path = tmp_path / "train.toml"
    path.write_text('architecture = "pointnet2"\n[pointnet2]\nhead = 24\n[point_transformer]\nchannels = 16\nshare = 2\n')
    cfg = load_train_config(path)
    model = cfg.build()
    assert isinstance(model, PointNet2) and model.head[-1].in_features == 24
    other = TrainConfig(architecture="point_transformer", point_transformer=cfg.point_transformer).build()
    assert isinstance(other, PointTransformer) and other.cfg.channels == 16
    # a table of the wrong architecture is refused by name
    with pytest.raises(TypeError, match="PointNet2Config"):
        build_model("pointnet2", cfg.point_transformer, cfg.data.bev)
    path.write_text("[pointnet2]\nhead = 0\n")
    with pytest.raises(ConfigError, match="pointnet2.head"):
        load_train_config(path)
