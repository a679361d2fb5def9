"""`nlos stats`, `nlos train` and `nlos evaluate` on real-data specs (fixtures of each format)."""

from __future__ import annotations

import json
import zlib
from pathlib import Path

import pytest
from test_ghost import _basic, _lidar, _write
from test_radarscenes import make_scenes, write_sequence
from test_rosbag import write_bag

from nlos.cli import main
from nlos.datasets import open_dataset

# appended to the tiny configuration's [model] table
RADAR_ONLY = """use_camera = false
query = "radar"
key = "radar"
value = "radar"
"""


@pytest.fixture()
def specs(tmp_path):
    ghost = _write(tmp_path / "scenario-1_a_train.h5", radar=_basic(), lidar=_lidar([0.0, 0.1], [[5, 1, 0.2], [6, 1, 0.3]]))
    scenes = tmp_path / "radarscenes"
    for i in range(1, 5):
        write_sequence(scenes / f"sequence_{i}", scenes={**make_scenes(), "category": "train" if i < 4 else "validation"})
    bags = tmp_path / "bags"
    bags.mkdir()
    for i in range(5):
        write_bag(bags / f"drive_{i}.bag", 1)
    return {"ghost": f"ghost:{ghost}", "radarscenes": f"radarscenes:{scenes}", "rosbag": f"rosbag:{bags}"}


@pytest.mark.parametrize("kind", ["ghost", "radarscenes", "rosbag"])
def test_stats_reads_every_kind(specs, kind, capsys):
    sequences = open_dataset(specs[kind])
    assert main(["stats", specs[kind], "--json"]) == 0
    # strict JSON: an undefined figure (no surface truth on real data) is null, never a bare NaN
    report = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(f"not JSON: {c}"))
    n_points = sum(len(s.points) for s in sequences)
    unknown = sum(int((s.labels < 0).sum()) for s in sequences)
    assert report["frames"] == sum(s.n_frames for s in sequences)
    assert (report["points"], report["unlabelled_points"]) == (n_points - unknown, unknown)
    for reason, n in report["ignored_by_reader"].items():
        assert n == sum(s.extra["ignored"][reason] for s in sequences)
    assert main(["stats", specs[kind]]) == 0
    assert "sequences" in capsys.readouterr().out


def test_splits_of_the_source_or_a_deterministic_one(specs):
    assert [s.split for s in open_dataset(specs["radarscenes"])] == ["train"] * 3 + ["val"]
    # bags carry no split: a hash of the name holds about one in five out, whatever else is there
    bags = Path(specs["rosbag"].removeprefix("rosbag:"))
    splits = {s.name: s.split for s in open_dataset(specs["rosbag"])}
    assert splits == {f"drive_{i}.bag": "val" if zlib.crc32(f"drive_{i}.bag".encode()) % 5 == 4 else "train"
                      for i in range(5)}
    (bags / "drive_0.bag").unlink()
    assert {s.name: s.split for s in open_dataset(specs["rosbag"])} == {k: v for k, v in splits.items() if k != "drive_0.bag"}


def test_train_and_evaluate_on_radarscenes(specs, tmp_path, capsys, tiny_train_toml):
    config = tmp_path / "radar_only.toml"
    config.write_text(tiny_train_toml + RADAR_ONLY)
    run = tmp_path / "run"
    assert main(["train", "--data", specs["radarscenes"], "--out", str(run), "--config", str(config)]) == 0
    assert "best epoch 1 of 1" in capsys.readouterr().out
    assert main(["evaluate", "--run", str(run), "--data", specs["radarscenes"], "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    held = open_dataset(specs["radarscenes"], ("val",))
    assert report["all"]["points"] == sum(int((s.labels >= 0).sum()) for s in held)


def test_a_camera_model_on_camera_less_data_is_a_clear_error(specs, tmp_path, capsys, tiny_train_toml):
    config = tmp_path / "camera.toml"
    config.write_text(tiny_train_toml)
    assert main(["train", "--data", specs["ghost"], "--out", str(tmp_path / "run"), "--config", str(config)]) == 2
    assert "no calibrated camera images" in capsys.readouterr().err


def test_reader_configuration_from_a_file_reaches_the_reader(specs, tmp_path, capsys):
    from test_rosbag import TOPICS

    good = tmp_path / "bag.toml"
    good.write_text(f'camera_topic = "{TOPICS["camera"]}"\nodometry_topic = "{TOPICS["odometry"]}"\nradar_xy = [1.5, 0.2]\n')
    from nlos.datasets import load_source_config

    cfg = load_source_config(specs["rosbag"], good)
    seq = open_dataset(specs["rosbag"], config=cfg)[0]
    assert seq.images is not None and seq.odometry is not None and (seq.radar_mount.x, seq.radar_mount.y) == (1.5, 0.2)
    missing = tmp_path / "missing.toml"
    missing.write_text('camera_topic = "/nothing"\n')
    assert main(["stats", specs["rosbag"], "--source-config", str(missing)]) == 2
    assert "/nothing" in capsys.readouterr().err
    typo = tmp_path / "typo.toml"
    typo.write_text('radar_topik = "/x"\n')
    assert main(["stats", specs["rosbag"], "--source-config", str(typo)]) == 2
    err = capsys.readouterr().err
    assert "typo.toml" in err and "radar_topik" in err

