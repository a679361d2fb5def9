"""``--resume``: a run stopped part-way through epoch 2 of 2 and resumed ends with the same weights,
metrics and best.pt bytes as the run never stopped; what cannot be resumed is refused by name."""

from __future__ import annotations

import json
import shutil
import tomllib

import numpy as np
import pytest
import torch

from nlos.checkpoint import RunDir, RunError, load_checkpoint
from nlos.cli import main
from nlos.datasets import open_dataset
from nlos.train import TrainConfig, train
from sim.schema import from_dict, merge


def _quiet(msg: str) -> None:
    pass


@pytest.fixture(scope="module")
def cfg(tiny_train_toml) -> TrainConfig:
    return from_dict(TrainConfig, merge(tomllib.loads(tiny_train_toml), {"epochs": 2}), source="test")


def _stop_in_epoch_2(it, total, desc):
    """A progress wrapper that stops training after the first batch of epoch 2 (as Ctrl-C would)."""
    if not desc.startswith("epoch 2"):
        return it

    def batches():
        for i, batch in enumerate(it):
            if i == 1:
                raise KeyboardInterrupt
            yield batch
    return batches()


@pytest.fixture(scope="module")
def runs(tmp_path_factory, tiny_dataset, cfg):
    """An uninterrupted run of 2 epochs and the same run stopped in epoch 2."""
    root = tmp_path_factory.mktemp("resume")
    train(tiny_dataset, root / "whole", cfg, log=_quiet)
    with pytest.raises(KeyboardInterrupt):
        train(tiny_dataset, root / "cut", cfg, progress=_stop_in_epoch_2, log=_quiet)
    return root


def _epochs(run) -> list[dict]:
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in r.items() if k != "seconds"} for r in records]


def _same_state(a, b) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], dict):
            _same_state(a[k], b[k])
        elif isinstance(a[k], torch.Tensor):
            assert torch.equal(a[k], b[k]), k
        else:
            assert a[k] == b[k], k


def test_a_resumed_run_ends_as_the_uninterrupted_one(runs, tiny_dataset, tmp_path):
    cut = tmp_path / "cut"
    shutil.copytree(runs / "cut", cut)
    assert load_checkpoint(RunDir(cut).last, required=("epoch",))["epoch"] == 1 and len(_epochs(cut)) == 1
    # another process would start from other random states
    torch.manual_seed(12345)
    np.random.seed(7)
    logs: list[str] = []
    summary = train(tiny_dataset, cut, None, log=logs.append, resume=True)
    assert "resuming" in logs[1] and "after epoch 1 of 2" in logs[1]
    whole = runs / "whole"
    assert _epochs(cut) == _epochs(whole) and len(_epochs(cut)) == 2
    assert (cut / "best.pt").read_bytes() == (whole / "best.pt").read_bytes()
    last, ref = (load_checkpoint(RunDir(r).last, required=("optimizer",)) for r in (cut, whole))
    _same_state(last["model"], ref["model"])
    _same_state(last["optimizer"]["state"], ref["optimizer"]["state"])
    assert last["scheduler"] == ref["scheduler"] and last["epoch"] == 2
    assert summary["best_epoch"] == ref["best"]["epoch"]


def test_resuming_through_the_command_line(runs, tiny_dataset, tmp_path, capsys):
    cut = tmp_path / "cut"
    shutil.copytree(runs / "cut", cut)
    assert main(["train", "--data", str(tiny_dataset), "--resume", str(cut)]) == 0
    assert "best epoch" in capsys.readouterr().out and len(_epochs(cut)) == 2
    assert main(["train", "--data", str(tiny_dataset), "--resume", str(cut)]) == 2
    assert "the run finished (2 of 2 epochs" in capsys.readouterr().err


def test_ctrl_c_says_how_to_resume(tiny_dataset, tmp_path, cfg, capsys, monkeypatch):
    import tqdm

    monkeypatch.setattr(tqdm, "tqdm", lambda it, total, desc, leave: _stop_in_epoch_2(it, total, desc))
    toml = tmp_path / "two.toml"
    toml.write_text("epochs = 2\nbatch_size = 4\n[data]\nhistory = 2\n[data.bev]\nresolution = 1.0\n[model]\nchannels = 8\n"
                    "point_hidden = 16\nimage_channels = 8\ndepth_bins = 8\nheads = 2\nattention_layers = 1\n")
    assert main(["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "r"), "--config", str(toml)]) == 130
    err = capsys.readouterr().err
    assert f"{RunDir(tmp_path / 'r').last} holds the last finished epoch" in err and f"--resume {tmp_path / 'r'}" in err


def test_what_cannot_be_resumed_is_refused(runs, tiny_dataset, cfg):
    import dataclasses

    with pytest.raises(RunError, match="the run finished \\(2 of 2 epochs, best epoch"):
        train(tiny_dataset, runs / "whole", None, resume=True)
    with pytest.raises(RunError, match="another configuration \\(epochs 2 -> 3\\)"):
        train(tiny_dataset, runs / "cut", dataclasses.replace(cfg, epochs=3), resume=True)
    fewer = open_dataset(tiny_dataset)[1:]
    with pytest.raises(RunError, match="other data"):
        train(fewer, runs / "cut", None, resume=True)
    with pytest.raises(RunError, match="last.pt: nothing to resume \\(it holds no run"):
        train(tiny_dataset, runs, None, resume=True)
    assert len(_epochs(runs / "cut")) == 1


def test_a_replaced_run_leaves_no_older_state_to_resume(runs, tiny_dataset, tmp_path, cfg):
    run = tmp_path / "run"
    shutil.copytree(runs / "whole", run)

    def stop_at_once(it, total, desc):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(tiny_dataset, run, cfg, progress=stop_at_once, log=_quiet, force=True)
    assert not RunDir(run).last.exists() and not RunDir(run).best.exists()
    with pytest.raises(RunError, match="nothing to resume \\(it was interrupted before its first epoch ended\\)"):
        train(tiny_dataset, run, None, resume=True)


def test_a_resumable_state_whose_weights_do_not_fit_is_one_short_error(runs, tiny_dataset, tmp_path):
    cut = tmp_path / "cut"
    shutil.copytree(runs / "cut", cut)
    state = load_checkpoint(RunDir(cut).last)
    state["model"] = {f"layer{i}.weight": torch.zeros(3) for i in range(500)}  # torch would list all 500 names
    torch.save(state, RunDir(cut).last)
    with pytest.raises(RunError, match="last.pt: its weights do not fit the model of its configuration") as info:
        train(tiny_dataset, cut, None, resume=True, log=_quiet)
    assert len(str(info.value)) < 400
