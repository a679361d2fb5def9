"""Runs and checkpoints are checked before use: damaged files, diverged weights, a baseline where
the fusion model is needed, a run written into a dataset."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nlos.checkpoint import RunDir, RunError, claim_run, load_checkpoint, save_checkpoint
from nlos.train import QUICK, load_fusion_run, load_run
from sim.schema import to_dict


def _run(tmp_path, cfg=QUICK, poison: bool = False):
    run = RunDir(tmp_path / "run")
    run.path.mkdir(parents=True)
    torch.manual_seed(0)
    state = cfg.build().state_dict()
    if poison:
        name = next(k for k, v in state.items() if v.is_floating_point())
        state[name] = state[name].clone()
        state[name].view(-1)[0] = float("nan")
    save_checkpoint(run.best, {"model": state, "config": to_dict(cfg), "epoch": 1, "metrics": {}})
    return run.path


def test_random_bytes_are_never_more_than_one_error(tmp_path):
    rng = np.random.default_rng(0)
    path = tmp_path / "best.pt"
    for i in range(300):
        data = rng.integers(0, 256, int(rng.integers(1, 4000)), dtype=np.uint8).tobytes()
        path.write_bytes((b"\x80\x02" if i % 3 == 0 else b"") + data)  # every third a pickle header
        with pytest.raises(RunError, match="cannot be read as a checkpoint"):
            load_checkpoint(path)


def test_a_run_with_weights_that_diverged_is_refused(tmp_path):
    assert load_run(_run(tmp_path / "ok"))[1] == QUICK
    with pytest.raises(RunError, match=r"best.pt: weight '.*' is not finite \(NaN or infinity\): the run diverged"):
        load_run(_run(tmp_path / "bad", poison=True))


def test_what_needs_the_fusion_model_refuses_a_baseline_run(tmp_path):
    import dataclasses

    run = _run(tmp_path, dataclasses.replace(QUICK, architecture="pointnet2"))
    with pytest.raises(RunError, match="a pointnet2 run; the sweep localizes with the fusion model's surface map"):
        load_fusion_run(run, "the sweep")


def test_a_run_is_never_written_into_a_dataset(tmp_path):
    (tmp_path / "manifest.json").write_text("{}")
    with pytest.raises(RunError, match="holds a dataset"):
        claim_run(tmp_path, force=True)


def test_recordings_without_a_single_label_are_refused_before_a_run_is_written(tmp_path, tiny_dataset):
    import dataclasses

    from nlos.datasets import open_dataset
    from nlos.train import train
    from sim.dataset import DatasetError

    unlabelled = [dataclasses.replace(s, labels=np.full_like(s.labels, -1)) for s in open_dataset(tiny_dataset)]
    with pytest.raises(DatasetError, match="no labelled point in the training split"):
        train(unlabelled, tmp_path / "run", QUICK, log=lambda msg: None)
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())
