"""The radar mount from ``[simulation.radar]``: neutral by default, applied to the whole scenario
when set (poses, truth, the file's record), validated field by field."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.camera import CameraConfig
from sim.generate import GenerationConfig, load_generation_config, simulate_scenario
from sim.radar import RadarConfig
from sim.plan import PlannedScenario
from sim.sampler import SamplerConfig
from sim.schema import ConfigError

TINY = GenerationConfig(sampler=SamplerConfig(duration=0.3), camera=CameraConfig(width=32, height=16))
DEFAULT_MOUNT = (3.6, 0.0, 0.6, 0.0)


def _with_mount(mount) -> GenerationConfig:
    sim = TINY.simulation
    return dataclasses.replace(TINY, simulation=dataclasses.replace(sim, radar=dataclasses.replace(sim.radar, mount=mount)))


@pytest.fixture(scope="module")
def scenes(b1, b2):
    return {"B1": b1.spec, "B2": b2.spec}


@pytest.fixture(scope="module")
def default_run(scenes):
    return simulate_scenario(PlannedScenario(3, "dynamic", "train"), scenes, TINY, seed=2)


def test_the_default_keeps_the_scenarios_mount(default_run):
    meta, _ = default_run
    assert RadarConfig().mount is None
    assert meta["radar"]["mount"] == list(DEFAULT_MOUNT) == meta["scenario"]["ego"]["radar_mount"]


def test_the_default_mount_set_explicitly_simulates_the_same_bytes(scenes, default_run):
    meta, arrays = default_run
    meta2, arrays2 = simulate_scenario(PlannedScenario(3, "dynamic", "train"), scenes, _with_mount(DEFAULT_MOUNT), seed=2)
    assert sorted(arrays) == sorted(arrays2)
    for name in arrays:
        assert arrays[name].tobytes() == arrays2[name].tobytes(), name
    assert {k: v for k, v in meta.items() if k != "config_hash"} == {k: v for k, v in meta2.items() if k != "config_hash"}


def test_a_configured_mount_places_the_radar_on_the_ego(scenes, default_run):
    mount = (2.9, -0.8, 0.45, -30.0)
    meta, arrays = simulate_scenario(PlannedScenario(3, "dynamic", "train"), scenes, _with_mount(mount), seed=2)
    assert meta["radar"]["mount"] == list(mount) == meta["scenario"]["ego"]["radar_mount"]
    ego, radar = arrays["ego_pose"], arrays["radar_pose"]
    c, s = np.cos(ego[:, 2]), np.sin(ego[:, 2])
    np.testing.assert_allclose(radar[:, 0], ego[:, 0] + c * mount[0] - s * mount[1], atol=1e-9)
    np.testing.assert_allclose(radar[:, 1], ego[:, 1] + s * mount[0] + c * mount[1], atol=1e-9)
    np.testing.assert_allclose(radar[:, 2], mount[2])
    np.testing.assert_allclose(radar[:, 3], ego[:, 2] + math.radians(mount[3]), atol=1e-12)
    # the same scenario seen from elsewhere: other detections
    assert arrays["radar_points"].tobytes() != default_run[1]["radar_points"].tobytes()


def test_a_mount_from_toml_is_validated_per_component(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text("[simulation.radar]\nmount = [3.7, 0.7, 0.5, 25.0]\nrange_resolution = 0.15\nfov_deg = 75.0\n")
    radar = load_generation_config(good).simulation.radar
    assert radar.mount == (3.7, 0.7, 0.5, 25.0) and radar.range_resolution == 0.15 and radar.fov_deg == 75.0
    for body, fragment in (("mount = [3.7, 0.7, 0.0, 25.0]", "mount[2]': expected z (m) in [0.05, 5.0]"),
                           ("mount = [3.7, 0.7, 0.5, 200.0]", "mount[3]': expected yaw (deg) in [-180.0, 180.0]"),
                           ("mount = [3.7, 0.7, 0.5]", "expected an array of 4 values")):
        bad = tmp_path / "bad.toml"
        bad.write_text(f"[simulation.radar]\n{body}\n")
        with pytest.raises(ConfigError) as info:
            load_generation_config(bad)
        assert fragment in str(info.value) and str(bad) in str(info.value)
