"""Every bad input of the command line ends in one line on stderr and status 2 (Ctrl-C: 130, a
closed pipe: quietly), with no file of the target directory changed."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
import torch

from nlos.cli import main
from nlos.train import TrainConfig
from sim.schema import from_dict, merge, to_dict

from conftest import SCENES

TINY_GENERATION = "[sampler]\nduration = 0.3\n\n[camera]\nwidth = 32\nheight = 16\n"


def _hashes(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(root.rglob("*"))}


@pytest.fixture(scope="module")
def world(tmp_path_factory, tiny_dataset, tiny_train_toml):
    """A directory with a dataset, a trained run, config files and odd files to point commands at."""
    root = tmp_path_factory.mktemp("world")
    shutil.copytree(tiny_dataset, root / "data")
    (root / "tiny_train.toml").write_text(tiny_train_toml)
    (root / "tiny_gen.toml").write_text(TINY_GENERATION)
    assert main(["train", "--data", str(root / "data"), "--out", str(root / "run"), "--config", str(root / "tiny_train.toml")]) == 0
    # a dataset of training scenarios only (the first of the plan is ego-static training)
    assert main(["generate", "--out", str(root / "trainonly"), "--scenarios", "1", "--config", str(root / "tiny_gen.toml")]) == 0
    (root / "binary.toml").write_bytes(b"\xff\xfe\x00\x01 not text")
    (root / "adir.toml").mkdir()
    (root / "bad_gen.toml").write_text("[sampler]\nduration = -1\n")
    (root / "bad_train.toml").write_text("[model]\nquery = 'lidar'\n")
    (root / "bad_bench.toml").write_text("gate = 0\n")
    (root / "bad_radar.toml").write_text("[radar]\nfov_deg = 120\n")
    (root / "bad_conflict.toml").write_text("[sampler.conflict]\nkind = 'corner'\nimpact_fraction = [0.2, 1.5]\n")
    (root / "bad_window.toml").write_text("[sampler.conflict]\nkind = 'corner'\nnlos_lead_s = [5.0, 2.0]\n")
    (root / "a_file").write_text("not a directory")
    for name, payload in {"garbage": b"\x80\x04garbage that is no pickle", "empty": b""}.items():
        (root / f"run_{name}").mkdir()
        (root / f"run_{name}" / "best.pt").write_bytes(payload)
    (root / "run_noconfig").mkdir()
    torch.save({"model": {}}, root / "run_noconfig" / "best.pt")
    (root / "run_badconfig").mkdir()
    torch.save({"model": {}, "config": {"epochs": "many"}}, root / "run_badconfig" / "best.pt")
    torch.save({"model": {"sa1.mlp.0.weight": torch.zeros(4, 3)}, "config": {"architecture": "pointnet2"}}, root / "pointnet2.pt")
    wide = from_dict(TrainConfig, merge(tomllib.loads(tiny_train_toml), {"model": {"channels": 12}}), source="wide")
    torch.save({"model": wide.build().state_dict(), "config": to_dict(wide)}, root / "wide.pt")
    (root / "run_unsafe").mkdir()
    torch.save({"model": {}, "config": {}, "extra": Path("/etc")}, root / "run_unsafe" / "best.pt")
    (root / "foreign").mkdir()
    (root / "foreign" / "manifest.json").write_text(json.dumps({"schema": "somebody-else"}))
    (root / "stray").mkdir()
    (root / "stray" / "scenario_00000.npz").write_bytes(b"someone's file")
    incomplete = root / "incomplete"
    shutil.copytree(root / "data", incomplete)
    body = json.loads((incomplete / "manifest.json").read_text())
    (incomplete / "manifest.json").write_text(json.dumps({**body, "complete": False}))
    return root


GEN = ["generate", "--config", "{root}/tiny_gen.toml"]
TRAIN = ["train", "--data", "{root}/data", "--config", "{root}/tiny_train.toml"]
RESUME = ["train", "--data", "{root}/data", "--resume", "{root}/run"]
# (argv, status, a fragment of the one-line message); {root} is the world directory
CASES = [
    (GEN + ["--out", "{root}/new", "--scenarios", "0"], 2, "--scenarios: expected an integer >= 1, got 0"),
    (GEN + ["--out", "{root}/new", "--scenarios", "-1"], 2, "--scenarios: expected an integer >= 1"),
    (GEN + ["--out", "{root}/new", "--scenarios", "two"], 2, "expected an integer, got 'two'"),
    (GEN + ["--out", "{root}/new", "--seed", "-1"], 2, "--seed: expected an integer in [0,"),
    (GEN + ["--out", "{root}/new", "--workers", "0"], 2, "--workers: expected an integer in [1, 256], got 0"),
    (GEN + ["--out", "{root}/new", "--workers", "-3"], 2, "--workers"),
    (GEN + ["--out", "{root}/new", "--ray", "head node"], 2, "--ray: expected HOST:PORT, ray://HOST:PORT, auto or local"),
    (GEN + ["--out", "{root}/new", "--ray", "head:70000"], 2, "got 'head:70000'"),
    (GEN + ["--out", "{root}/new", "--ray", "http://head:8265"], 2, "--ray: expected HOST:PORT"),
    (GEN + ["--out", "{root}/new", "--ray", "127.0.0.1:1"], 2, "cannot reach the Ray cluster at 127.0.0.1:1: Connection refused"),
    (GEN + ["--out", "{root}/data", "--scenarios", "4", "--seed", "7"], 2, "refusing to write into it"),
    (GEN + ["--out", "{root}/data", "--scenarios", "2", "--seed", "3"], 2, "refusing to write into it"),
    (["generate", "--out", "{root}/data", "--scenarios", "4", "--seed", "3"], 2, "config_hash"),
    (GEN + ["--out", "{root}/foreign", "--scenarios", "1"], 2, "is not one nlos generate wrote"),
    (GEN + ["--out", "{root}/stray", "--scenarios", "1"], 2, "no manifest.json, so no dataset owns them"),
    (GEN + ["--out", "{root}/a_file", "--scenarios", "1"], 2, "exists and is not a directory"),
    (GEN + ["--out", "/proc/nlos-cannot-write-here", "--scenarios", "1"], 2, "/proc/nlos-cannot-write-here: cannot create"),
    (GEN + ["--out", "{root}/new", "--scenes", "{root}/binary.toml"], 2, "not UTF-8 text"),
    (GEN + ["--out", "{root}/new", "--scenes", "{root}/adir.toml"], 2, "adir.toml: not a file"),
    (GEN + ["--out", "{root}/new", "--scenes", f"{SCENES}/b1.toml", f"{SCENES}/b1.toml"], 2, "a second scene"),
    (["generate", "--out", "{root}/new", "--config", "{root}/missing.toml"], 2, "missing.toml: no such file"),
    (["generate", "--out", "{root}/new", "--config", "{root}/bad_gen.toml"], 2, "field 'sampler.duration'"),
    (["view", f"{SCENES}/b1.toml", "--time", "-5", "--out", "{root}/v.png"], 2, "--time: expected a finite number in [0.0"),
    (["view", f"{SCENES}/b1.toml", "--time", "nan", "--out", "{root}/v.png"], 2, "got nan"),
    (["view", f"{SCENES}/b1.toml", "--time", "25", "--out", "{root}/v.png"], 2, "past the end of the demo scenario (10.0 s)"),
    (["view", f"{SCENES}/b1.toml", "--ego-speed", "-50", "--out", "{root}/v.png"], 2, "--ego-speed"),
    (["view", f"{SCENES}/b1.toml", "--out", "{root}/x.xyz"], 2, "ending in .png, .pdf, .svg"),
    (["view", f"{SCENES}/b1.toml", "--out", "{root}/adir.toml"], 2, "is a directory"),
    (["view", f"{SCENES}/b1.toml", "--seed", "-1"], 2, "--seed"),
    (["view", "{root}/data/scenario_00000.npz", "--frame", "99", "--out", "{root}/v.png"], 2, "out of range"),
    (["view", "{root}/data/scenario_00000.npz", "--frame", "-1", "--out", "{root}/v.png"], 2, "--frame"),
    (["view", "{root}/nothing.npz"], 2, "nothing.npz: no such file"),
    (["paths", f"{SCENES}/b1.toml", "--from", "-8,-1", "--to", "3,8", "--max-reflections", "9"], 2, "expected an integer in [0, 4]"),
    (["paths", f"{SCENES}/b1.toml", "--from", "-8,-1", "--to", "3,8", "--max-reflections", "-1"], 2, "--max-reflections"),
    (["paths", f"{SCENES}/b1.toml", "--from", "nan,0", "--to", "3,8"], 2, "expected finite X,Y"),
    (["paths", f"{SCENES}/b1.toml", "--from", "inf,0", "--to", "3,8"], 2, "expected finite X,Y"),
    (["paths", f"{SCENES}/b1.toml", "--from", "1e308,1e308", "--to", "3,8"], 2, "within 10000 m of the origin"),
    (["paths", f"{SCENES}/b1.toml", "--from", "1", "--to", "3,8"], 2, "expected X,Y in metres"),
    (["paths", f"{SCENES}/b1.toml", "--from", "-8,-1", "--to", "3,8", "--height", "-5"], 2, "--height: expected a finite number in (0.0"),
    (["paths", f"{SCENES}/b1.toml", "--from", "-8,-1", "--to", "3,8", "--height", "0"], 2, "--height"),
    (["paths", "{root}/binary.toml", "--from", "-8,-1", "--to", "3,8"], 2, "not UTF-8 text"),
    (["scene", "{root}/adir.toml"], 2, "not a file"),
    (["train", "--data", "{root}/data", "--out", "{root}/run", "--config", "{root}/tiny_train.toml"], 2,
     "already holds a run (config.json, metrics.jsonl, best.pt, last.pt); use --resume {root}/run to continue it, --force"),
    (TRAIN + ["--out", "{root}/new", "--resume", "{root}/run"], 2, "argument --resume: not allowed with argument --out"),
    (["train", "--data", "{root}/data"], 2, "one of the arguments --out --resume is required"),
    (RESUME + ["--force"], 2, "--resume continues {root}/run as it was started: --force cannot change it"),
    (RESUME + ["--init", "{root}/run", "--freeze", "heads"], 2, "--init, --freeze cannot change it"),
    (RESUME, 2, "{root}/run: the run finished (1 of 1 epochs, best epoch 1): nothing to resume"),
    (RESUME + ["--quick"], 2, "was started with another configuration (batch_size 4 -> 8;"),
    (["train", "--data", "{root}/data", "--resume", "{root}/adir.toml"], 2, "nothing to resume (it holds no run of nlos train)"),
    (["train", "--data", "{root}/data", "--resume", "{root}/nothing"], 2, "--resume: {root}/nothing: no such directory"),
    (TRAIN + ["--out", "{root}/new", "--init", "{root}/nothing"], 2, "--init: {root}/nothing: no such file"),
    (TRAIN + ["--out", "{root}/new", "--init", "{root}/adir.toml"], 2, "adir.toml: no best.pt in it: not a run of nlos train"),
    (TRAIN + ["--out", "{root}/new", "--init", "{root}/run", "--freeze", "wheels"], 2, "--freeze: invalid choice: 'wheels'"),
    (TRAIN + ["--out", "{root}/new", "--freeze", "heads"], 2, "field 'freeze': applies to loaded layers"),
    (TRAIN + ["--out", "{root}/new", "--init", "{root}/run", "--init-lr-scale", "0"], 2,
     "--init-lr-scale: expected a finite number in (0.0, 100.0]"),
    (TRAIN + ["--out", "{root}/new", "--init", "{root}/run", "--init-lr-scale", "nan"], 2, "got nan"),
    (TRAIN + ["--out", "{root}/new", "--init", "{root}/run_garbage/best.pt"], 2, "cannot be read as a checkpoint"),
    (TRAIN + ["--out", "{root}/new", "--init", "{root}/pointnet2.pt"], 2, "a pointnet2 checkpoint cannot initialise a fusion model"),
    (TRAIN + ["--out", "{root}/new", "--init", "{root}/wide.pt"], 2,
     "another architecture, cannot initialise this model: 97 of the 161 layers it shares"),
    (["train", "--data", "{root}/data", "--out", "{root}/new", "--config", "{root}/bad_train.toml"], 2, "field 'model.query'"),
    (["train", "--data", "{root}/nothing", "--out", "{root}/new", "--quick"], 2, "nothing/manifest.json: file not found"),
    (["train", "--data", "{root}/incomplete", "--out", "{root}/new", "--quick"], 2, "the generation is incomplete"),
    (["train", "--data", "{root}/data", "--out", "{root}/new", "--threads", "0"], 2, "--threads"),
    (["ablate", "--data", "{root}/data", "--out", "{root}/new", "--which", "table5", "--quick"], 2, "--which: invalid choice"),
    (["evaluate", "--run", "{root}/nothing", "--data", "{root}/data"], 2, "nothing: no such directory"),
    (["evaluate", "--run", "{root}/adir.toml", "--data", "{root}/data"], 2, "best.pt: no checkpoint"),
    (["evaluate", "--run", "{root}/run_garbage", "--data", "{root}/data"], 2, "cannot be read as a checkpoint"),
    (["evaluate", "--run", "{root}/run_empty", "--data", "{root}/data"], 2, "empty, truncated or not a torch checkpoint"),
    (GEN + ["--out", "{root}/new", "--conflict", "cpna", "--ego-speed", "5"], 2,
     "field 'ego_speed_kmh': expected 0 (standing) or a speed in [10, 60] km/h for 'cpna', got 5.0"),
    (GEN + ["--out", "{root}/new", "--conflict", "cpta", "--ego-speed", "30"], 2, "in [10, 20] km/h for 'cpta'"),
    (GEN + ["--out", "{root}/new", "--conflict", "corner", "--ego-speed", "70"], 2, "--ego-speed: expected a finite number in [0.0, 60.0] km/h"),
    (GEN + ["--out", "{root}/new", "--ego-speed", "30"], 2, "--ego-speed sets a conflict kind's speed: give --conflict KIND"),
    (GEN + ["--out", "{root}/new", "--conflict", "cpxx"], 2, "invalid choice: 'cpxx'"),
    (GEN + ["--out", "{root}/new", "--radar", "lrr"], 2, "unknown radar preset 'lrr'; presets: paper, mrr"),
    (GEN + ["--out", "{root}/new", "--radar", "{root}/missing.toml"], 2, "missing.toml: file not found"),
    (GEN + ["--out", "{root}/new", "--radar", "{root}/bad_radar.toml"], 2, "field 'radar.fov_deg': expected a value <= 90.0"),
    (GEN + ["--out", "{root}/new", "--radar", "{root}/tiny_gen.toml"], 2, "expected a [radar] table"),
    (["generate", "--out", "{root}/new", "--config", "{root}/bad_conflict.toml"], 2, "field 'sampler.conflict.impact_fraction[1]'"),
    (["generate", "--out", "{root}/new", "--config", "{root}/bad_window.toml"], 2, "field 'sampler.conflict.nlos_lead_s': expected [low, high] with low <= high"),
    (["bench", "--out", "{root}/bench", "--radar", "nope"], 2, "unknown radar preset 'nope'"),
    (["evaluate", "--run", "{root}/run_unsafe", "--data", "{root}/data"], 2, "holds objects other than tensors and plain values"),
    (["evaluate", "--run", "{root}/run_noconfig", "--data", "{root}/data"], 2, "field 'config' is missing"),
    (["evaluate", "--run", "{root}/run_badconfig", "--data", "{root}/data"], 2, "field 'epochs': expected an integer"),
    (["evaluate", "--run", "{root}/run", "--data", "{root}/trainonly"], 2, "no held-out sequences"),
    (["stats", "{root}/nothing"], 2, "manifest.json: file not found"),
    (["stats", "{root}/incomplete"], 2, "the generation is incomplete"),
    (["stats", "{root}/foreign"], 2, "field 'schema'"),
    (["stats", "nuscenes:{root}/data"], 2, "unknown dataset kind 'nuscenes'"),
    (["stats", "{root}/data", "--source-config", "{root}/tiny_gen.toml"], 2, "the synthetic reader takes no configuration"),
    (["bench", "--out", "{root}/bench", "--data", "{root}/data"], 2, "not the dataset this run needs"),
    (["bench", "--out", "{root}/bench", "--config", "{root}/bad_bench.toml"], 2, "field 'gate': expected a value > 0.0"),
    (["bench", "--out", "{root}/a_file"], 2, "exists and is not a directory"),
    (["bench", "--threads", "0"], 2, "--threads"),
    (["nonsense"], 2, "invalid choice: 'nonsense'"),
]


@pytest.mark.parametrize(("argv", "status", "fragment"), CASES, ids=[" ".join(c[0][:3]) + f" #{i}" for i, c in enumerate(CASES)])
def test_bad_input_is_one_line_and_changes_nothing(world, argv, status, fragment, capsys):
    argv = [a.format(root=world) for a in argv]
    fragment = fragment.format(root=world)
    before = _hashes(world)
    assert main(argv) == status
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err and "weights_only=False" not in err
    assert fragment in err, err
    assert _hashes(world) == before


def test_ray_without_the_extra_says_how_to_install_it(world, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # what a missing package looks like to `import ray`
    before = _hashes(world)
    assert main(GEN[:1] + ["--config", str(world / "tiny_gen.toml"), "--out", str(world / "new"), "--ray"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install 'nlos-radar[ray]'" in err, err
    assert _hashes(world) == before


def test_train_into_a_run_with_force_replaces_it(world, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(world / "run", run)
    (run / "metrics.jsonl").write_text("an older run's log\n")
    assert main(["train", "--data", str(world / "data"), "--out", str(run), "--config", str(world / "tiny_train.toml"),
                 "--force"]) == 0
    assert json.loads((run / "metrics.jsonl").read_text().splitlines()[0])["epoch"] == 1


def test_training_without_held_out_data_says_what_it_scored(world, tmp_path, capsys):
    assert main(["train", "--data", str(world / "trainonly"), "--out", str(tmp_path / "r"), "--config",
                 str(world / "tiny_train.toml")]) == 0
    out = capsys.readouterr().out
    assert "training frames: accuracy" in out and "held-out accuracy" not in out
    record = json.loads((tmp_path / "r" / "metrics.jsonl").read_text().splitlines()[0])
    assert record["scored_on"] == "training frames"


def _default_sigint() -> None:
    # an ignored SIGINT is inherited across exec: after in-process Ray or vector-env tests the
    # test process may ignore it, and the child must take Ctrl-C as a terminal would deliver it
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cli(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "nlos", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint, **kw)


def _wait_for(predicate, seconds: float) -> None:
    end = time.monotonic() + seconds
    while not predicate():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.05)


@pytest.mark.slow
def test_ctrl_c_in_a_two_worker_generation_leaves_complete_files_and_resumes_byte_identically(world, tmp_path):
    from sim.dataset import read_manifest, read_scenario

    cfg = tmp_path / "gen.toml"
    cfg.write_text("[sampler]\nduration = 2.0\n\n[camera]\nwidth = 32\nheight = 16\n")
    args = ["generate", "--scenarios", "8", "--workers", "2", "--config", str(cfg)]
    out = tmp_path / "interrupted"
    proc = _cli(*args, "--out", str(out))
    _wait_for(lambda: any(out.glob("scenario_*.npz")), 300)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err and "run the same command again to resume" in err
    names = sorted(p.name for p in out.iterdir())
    assert names[0] == "manifest.json" and all(n.startswith("scenario_") and n.endswith(".npz") for n in names[1:])
    for name in names[1:]:
        with read_scenario(out / name):
            pass
    body = read_manifest(out, require_complete=False)
    assert body["complete"] is False and len(body["scenarios"]) < 8
    done = _cli(*args, "--out", str(out))
    assert done.wait(timeout=600) == 0
    fresh = tmp_path / "fresh"
    assert _cli(*args, "--out", str(fresh)).wait(timeout=600) == 0
    assert _hashes(out) == _hashes(fresh)


@pytest.mark.slow
def test_ctrl_c_in_a_ray_generation_leaves_complete_files_and_resumes_byte_identically(world, tmp_path):
    """As a terminal's Ctrl-C: SIGINT to the whole process group; the Ray tasks still running
    are cancelled before the command exits, and a local run completes the rest."""
    from sim.dataset import read_manifest, read_scenario

    cfg = tmp_path / "gen.toml"
    cfg.write_text("[sampler]\nduration = 1.0\n\n[camera]\nwidth = 32\nheight = 16\n")
    args = ["generate", "--scenarios", "6", "--config", str(cfg)]
    out = tmp_path / "interrupted"
    proc = _cli(*args, "--out", str(out), "--ray", "--workers", "2", start_new_session=True)
    _wait_for(lambda: any(out.glob("scenario_*.npz")), 300)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "run the same command again to resume" in err
    names = sorted(p.name for p in out.iterdir())
    assert names[0] == "manifest.json" and all(n.startswith("scenario_") and n.endswith(".npz") for n in names[1:])
    for name in names[1:]:
        with read_scenario(out / name):
            pass
    assert read_manifest(out, require_complete=False)["complete"] is False and len(names) - 1 < 6
    assert main([*args, "--out", str(out)]) == 0
    assert main([*args, "--out", str(tmp_path / "fresh")]) == 0
    assert _hashes(out) == _hashes(tmp_path / "fresh")


@pytest.mark.slow
def test_a_second_concurrent_writer_is_refused(world, tmp_path, capsys):
    from sim.ownership import LOCK

    out = tmp_path / "busy"
    first = _cli("generate", "--out", str(out), "--scenarios", "4", "--config", str(world / "tiny_gen.toml"))
    try:
        _wait_for(lambda: (out / LOCK).exists(), 120)
        assert main(["generate", "--out", str(out), "--scenarios", "4", "--config", str(world / "tiny_gen.toml")]) == 2
        err = capsys.readouterr().err
        assert f"another generation (pid {first.pid}" in err and len(err.strip().splitlines()) == 1
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=120)


def test_a_closed_pipe_exits_quietly(world):
    proc = _cli("scene", str(SCENES / "b1.toml"))
    proc.stdout.close()  # the reader goes away before anything is written
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 141
    assert err == ""


@pytest.mark.slow
def test_sigterm_ends_a_generation_as_ctrl_c_does_and_releases_the_lock(world, tmp_path):
    from sim.ownership import LOCK

    out = tmp_path / "terminated"
    proc = _cli("generate", "--out", str(out), "--scenarios", "8", "--workers", "2", "--config", str(world / "tiny_gen.toml"))
    _wait_for(lambda: any(out.glob("scenario_*.npz")), 300)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "run the same command again to resume" in err
    assert not (out / LOCK).exists()


def test_a_full_stdout_is_one_line_and_status_2(world):
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "nlos", "scene", str(SCENES / "b1.toml")], stdout=full,
                              stderr=subprocess.PIPE, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == "error: cannot write the output: No space left on device"


def test_an_unwritable_output_is_one_line_naming_it(world, tmp_path, capsys):
    # a file where the picture's folder should be: no permissions needed to make writing fail (tests may run as root)
    (tmp_path / "taken").write_text("")
    assert main(["view", str(SCENES / "b1.toml"), "--out", str(tmp_path / "taken" / "frame.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(tmp_path / "taken") in err and "Traceback" not in err
