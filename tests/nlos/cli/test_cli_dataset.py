"""``nlos generate``, ``nlos stats`` and ``nlos view`` on a tiny dataset, and their clean errors."""

from __future__ import annotations

import contextlib
import io
import json
import math
import subprocess
import sys

import pytest

from nlos.cli import main

from conftest import SCENES


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Four 3-frame scenarios (one of each split group) generated through the command line: (directory, stdout)."""
    root = tmp_path_factory.mktemp("cli")
    cfg = root / "tiny.toml"
    cfg.write_text("[sampler]\nduration = 0.3\n\n[camera]\nwidth = 32\nheight = 16\n")
    out = root / "data"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["generate", "--out", str(out), "--scenarios", "4", "--seed", "1", "--config", str(cfg),
                   "--scenes", str(SCENES / "b1.toml"), str(SCENES / "b2.toml")])
    assert rc == 0
    return out, buf.getvalue()


def test_generate_writes_manifest_and_files(dataset):
    out, stdout = dataset
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json"] + [f"scenario_0000{i}.npz" for i in range(4)]
    assert "frames/s" in stdout
    assert "4 scenarios (4 generated, 0 already complete)" in stdout
    assert "12 frames" in stdout  # 4 scenarios x 3 frames at 10 Hz
    man = json.loads((out / "manifest.json").read_text())
    assert man["seed"] == 1 and man["config"]["sampler"]["duration"] == 0.3
    assert man["config"]["camera"]["width"] == 32 and man["config"]["camera"]["height"] == 16
    assert [e["frames"] for e in man["scenarios"]] == [3, 3, 3, 3]
    assert {e["ego"] for e in man["scenarios"]} == {"static", "dynamic"}


def test_generate_again_resumes(dataset, capsys, tmp_path):
    out, _ = dataset
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    cfg = tmp_path / "tiny.toml"
    cfg.write_text("[sampler]\nduration = 0.3\n\n[camera]\nwidth = 32\nheight = 16\n")
    assert main(["generate", "--out", str(out), "--scenarios", "4", "--seed", "1", "--config", str(cfg),
                 "--scenes", str(SCENES / "b1.toml"), str(SCENES / "b2.toml")]) == 0
    assert "(0 generated, 4 already complete)" in capsys.readouterr().out
    # the same configuration from another file: nothing changes, the manifest included
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_generate_on_a_local_ray_instance_writes_the_same_files(dataset, tmp_path):
    """``--ray`` without an address starts a local instance of ``--workers`` CPUs (in a process of
    its own, as a user runs it), shows progress and the summary, and writes the very same bytes."""
    out, _ = dataset
    ray_out = tmp_path / "ray"
    proc = subprocess.run([sys.executable, "-m", "nlos", "generate", "--out", str(ray_out), "--scenarios", "4", "--seed", "1",
                           "--config", str(out.parent / "tiny.toml"), "--scenes", str(SCENES / "b1.toml"),
                           str(SCENES / "b2.toml"), "--ray", "--workers", "2"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "4 scenarios (4 generated, 0 already complete)" in proc.stdout
    assert "scenarios: 100%" in proc.stderr and "Traceback" not in proc.stderr
    assert {p.name: p.read_bytes() for p in ray_out.iterdir()} == {p.name: p.read_bytes() for p in out.iterdir()}


def test_stats_json(dataset, capsys):
    out, _ = dataset
    assert main(["stats", str(out), "--json"]) == 0
    text = capsys.readouterr().out
    assert len(text.strip().splitlines()) == 1
    r = json.loads(text)
    for key in ("points_per_frame", "class_share", "clutter_ratio", "surface_coverage", "surface_concentration"):
        assert key in r
    assert set(r["class_share"]) == {"0", "1", "2", "3", "4", "5"}
    assert sum(r["class_share"].values()) == pytest.approx(1.0)
    assert set(r["clutter_ratio"]) == {"static", "dynamic"}
    assert all(0.0 <= v <= 1.0 for v in r["clutter_ratio"].values())
    man = json.loads((out / "manifest.json").read_text())
    assert r["frames"] == 12 and r["points"] == sum(e["points"] for e in man["scenarios"])
    assert r["points_per_frame"] == pytest.approx(r["points"] / 12)
    for v in r["surface_coverage"].values():
        assert math.isnan(v) or 0.0 <= v <= 1.0


def test_stats_table(dataset, capsys):
    out, _ = dataset
    assert main(["stats", str(out)]) == 0
    text = capsys.readouterr().out
    assert "paper (real)" in text and "clutter ratio (ego-static)" in text


def test_view_a_frame(dataset, capsys, tmp_path):
    out, _ = dataset
    png = tmp_path / "x.png"
    assert main(["view", str(out / "scenario_00000.npz"), "--frame", "1", "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "points" in capsys.readouterr().out


def test_view_frame_out_of_range_is_a_clean_error(dataset, capsys, tmp_path):
    out, _ = dataset
    path = out / "scenario_00000.npz"
    assert main(["view", str(path), "--frame", "99", "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "99" in err
    assert not (tmp_path / "x.png").exists()


def test_stats_of_a_directory_without_manifest(tmp_path, capsys):
    assert main(["stats", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "manifest.json") in err


def test_view_a_truncated_file_is_a_clean_error(dataset, capsys, tmp_path):
    out, _ = dataset
    bad = tmp_path / "bad.npz"
    data = (out / "scenario_00001.npz").read_bytes()
    bad.write_bytes(data[: len(data) // 2])
    assert main(["view", str(bad), "--out", str(tmp_path / "x.png")]) == 2
    assert str(bad) in capsys.readouterr().err


def test_stats_reports_the_nlos_window_of_a_conflict_dataset(tmp_path, capsys):
    import numpy as np

    from sim.dataset import read_scenario
    from sim.stats import HIDDEN_ROLES

    cfg = tmp_path / "tiny.toml"
    cfg.write_text("camera_enabled = false\n")
    out = tmp_path / "conflicts"
    # the plan's first three entries: two standing egos, then one driving at 10 km/h
    assert main(["generate", "--out", str(out), "--scenarios", "3", "--config", str(cfg), "--scenes", str(SCENES / "b1.toml"),
                 "--conflict", "cpta", "--ego-speed", "10"]) == 0
    capsys.readouterr()
    assert main(["stats", str(out), "--json"]) == 0
    window = json.loads(capsys.readouterr().out)["nlos_window"]
    assert set(window) == {"testbed @ 0 km/h", "testbed @ 10 km/h"}
    assert window["testbed @ 0 km/h"]["scenarios"] == 2 and window["testbed @ 10 km/h"]["scenarios"] == 1
    # the NLOS pedestrian-frames, counted again from the files' own flags
    frames = 0
    for path in sorted(out.glob("scenario_*.npz")):
        with read_scenario(path) as f:
            hidden = np.array([k in HIDDEN_ROLES for k in f.meta["pedestrian_kinds"]])
            frames += int((f["ped_nlos_observed"] & ~f["ped_los"])[:, hidden].sum())
    assert sum(w["nlos_pedestrian_frames"] for w in window.values()) == frames
    assert main(["stats", str(out)]) == 0
    assert "physical NLOS lead of the hidden pedestrians" in capsys.readouterr().out
