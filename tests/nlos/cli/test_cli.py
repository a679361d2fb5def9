"""The ``nlos`` command: scene and path queries, the BEV picture, and clear errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from nlos.cli import main

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "sim"))
from image_source import image_source_paths  # noqa: E402

from conftest import ROOT, SCENES  # noqa: E402


def test_scene_json(capsys, b1):
    assert main(["scene", str(SCENES / "b1.toml"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"reflectors", "bounds"}
    segs = np.array(out["reflectors"])
    assert segs.shape == (len(b1.reflectors), 4)
    x0, y0, x1, y1 = out["bounds"]
    assert 32.5 < x1 - x0 < 34.5 and 52.5 < y1 - y0 < 54.5


def test_paths_json_matches_independent_image_source(capsys, b2):
    assert main(["paths", str(SCENES / "b2.toml"), "--from", "-8,-1", "--to", "3,8", "--max-reflections", "2", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)["paths"]
    ref = image_source_paths(b2.reflectors.segments, b2.reflectors.normal, np.array([-8.0, -1.0]), np.array([3.0, 8.0]), 2)
    assert len(got) == len(ref) > 0
    assert sorted((tuple(p["reflectors"]), round(p["length"], 3)) for p in got) == sorted(
        (p["reflectors"], round(p["length"], 3)) for p in ref
    )
    for p in got:
        assert len(p["points"]) == len(p["reflectors"])


def test_view_writes_a_png(tmp_path, capsys):
    out = tmp_path / "frame.png"
    assert main(["view", str(SCENES / "b1.toml"), "--seed", "1", "--time", "4", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "points" in capsys.readouterr().out


def test_bad_scene_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[layout]\nroad_width = "wide"\n')
    assert main(["scene", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "layout.road_width" in err and "number" in err


def test_python_dash_m_runs():
    res = subprocess.run([sys.executable, "-m", "nlos", "scene", str(SCENES / "b2.toml"), "--json"],
                         capture_output=True, text=True, cwd=ROOT, check=True)
    assert len(json.loads(res.stdout)["reflectors"]) > 20


@pytest.mark.parametrize("argv", [["generate", "--out", "x"], ["sweep", "ego_speed", "--values", "10", "--run", "."],
                                  ["closedloop"], ["bench"]])
def test_every_simulating_command_takes_a_radar_preset_or_file(argv, tmp_path):
    from nlos.cli import build_parser

    args = build_parser().parse_args(argv + ["--radar", "mrr"])
    assert args.radar.max_range == pytest.approx(64.0) and args.radar.fov_deg == 45.0
    own = tmp_path / "radar.toml"
    own.write_text("[radar]\nrange_bins = 512\n")
    args = build_parser().parse_args(argv + ["--radar", str(own)])
    assert args.radar.max_range == pytest.approx(512 * 0.07)


def test_a_radar_table_may_start_from_a_preset_in_any_configuration(tmp_path):
    from nlos.bench.config import load_bench_config
    from sim.radar import load_radar, radar_preset
    from sim.schema import ConfigError

    own = tmp_path / "radar.toml"
    own.write_text('[radar]\npreset = "mrr"\nsnr_ref_db = 30.0\n')
    radar = load_radar(str(own))
    assert radar.range_resolution == radar_preset("mrr").range_resolution and radar.snr_ref_db == 30.0
    bench = tmp_path / "bench.toml"
    bench.write_text('[generation.simulation.radar]\npreset = "mrr"\n\n[train.data.bev]\nx_max = 66.0\ny_min = -48.0\n'
                     'y_max = 48.0\nresolution = 1.0\n')
    cfg = load_bench_config(bench)
    assert cfg.generation.simulation.radar == radar_preset("mrr")
    assert cfg.train.data.bev.x_max == 66.0 and cfg.generation.sampler == load_bench_config(None).generation.sampler
    bench.write_text('[generation.simulation.radar]\npreset = "lidar"\n')
    with pytest.raises(ConfigError, match=r"bench.toml: field 'generation.simulation.radar.preset': unknown radar preset 'lidar'"):
        load_bench_config(bench)
    bench.write_text('[generation.simulation.radar]\npreset = "mrr"\n')  # the quick model's grid cannot hold 64 m
    with pytest.raises(ConfigError, match="train.data.bev"):
        load_bench_config(bench)
