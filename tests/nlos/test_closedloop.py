"""Closed loop: dead reckoning, the online localizer against the offline pipeline, AEB against hand
geometry, and the closedloop command."""

from __future__ import annotations

import copy
import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from nlos.bev import BevConfig
from nlos.cli import main
from nlos.closedloop import ClosedLoopConfig, Odometer, OnlineLocalizer, run_episode
from nlos.data import DataConfig, FrameDataset
from nlos.datasets import open_dataset
from sim.poses import Mount, pose_velocity, sensor_poses
from nlos.models import ModelConfig
from nlos.tracer import TracerConfig
from nlos.train import TrainConfig
from sim.actors import EgoSpec, PedestrianSpec
from sim.camera import CameraConfig
from sim.env import EnvConfig, RadarEnv
from sim.scenario import ScenarioSpec
from sim.scene import builtin_scene
from sim.meshing import load_scene
from sim.simulator import SimulationConfig

FAST = SimulationConfig(max_order=2, patch_spacing=0.5, points_per_part=2)
V20 = 20 / 3.6


def test_the_odometer_dead_reckons_a_constant_turn():
    v, w, dt = 5.0, 0.2, 0.1
    odo = Odometer(np.array([1.0, 2.0, 0.3]), np.array([v, w]), Mount(3.6))
    for _ in range(30):
        odo.update(np.array([v, w]), dt)
    heading = 0.3 + w * 3.0
    r = v / w  # the circle driven, centred left of the start
    expected = np.array([1.0 + r * (math.sin(heading) - math.sin(0.3)), 2.0 + r * (math.cos(0.3) - math.cos(heading))])
    np.testing.assert_allclose(odo.pose[:2], expected, atol=2e-3)
    assert odo.pose[2] == pytest.approx(heading) and odo.distance == pytest.approx(15.0)
    np.testing.assert_allclose(odo.radar_pose[:2], expected + 3.6 * np.array([math.cos(heading), math.sin(heading)]), atol=2e-3)


def test_the_online_localizer_builds_the_samples_of_the_offline_pipeline(tiny_dataset):
    cfg = TrainConfig(data=DataConfig(bev=BevConfig(resolution=1.0), history=3),
                      model=ModelConfig(channels=8, point_hidden=16, image_channels=8, depth_bins=8, heads=2, attention_layers=1))
    seq = next(s for s in open_dataset(tiny_dataset) if s.ego == "dynamic")
    offline = FrameDataset([seq], cfg.data, use_camera=True)
    torch.manual_seed(0)
    online = OnlineLocalizer(cfg.build(), cfg, TracerConfig(), CameraConfig(width=64, height=32))
    online.start(seq.radar_mount)
    pose = np.zeros(3)  # one buffer, moved in place frame by frame, as the closed loop's odometer does
    assert online.radar_velocity() is None
    for k in range(6):
        pose[...] = seq.odometry[k]
        live = online.sample(float(seq.time[k]), seq.points[seq.frame(k)], pose, seq.images[k])
        ref = offline[k]
        if k:
            v = pose_velocity(sensor_poses(seq.odometry, seq.radar_mount), k, seq.time)
            np.testing.assert_allclose(online.radar_velocity(), v, rtol=1e-9)
            assert np.hypot(*v) > 0.5
        assert live.n_query == ref.n_query
        assert torch.equal(live.points, ref.points)  # the K frames, compensated by the same odometry
        assert torch.equal(live.image, ref.image)
        torch.testing.assert_close(live.rays, ref.rays, atol=1e-5, rtol=0)  # camera pose from the mounts
        torch.testing.assert_close(live.camera_origin, ref.camera_origin, atol=1e-5, rtol=0)


def _crossing() -> ScenarioSpec:
    """The ego at 20 km/h on B1's centre line (its body across y = -0.9 .. 0.9 m), its nose
    reaching the edge of a pedestrian crossing at x = -12 m (1.4 m/s, from y = 2.5 to -2.5 m, out
    of the car's way at the end) after 2.15 s."""
    nose0 = -12.0 - 0.3 - V20 * 2.15
    scene = load_scene(builtin_scene("b1.toml")).spec
    ego = EgoSpec(waypoints=((nose0 - 3.6, 0.0), (0.0, 0.0)), speed_knots=((0.0, V20),), corner_radius=0.0)
    ped = PedestrianSpec(waypoints=((-12.0, 2.5), (-12.0, -2.5)), speed=1.4)
    return ScenarioSpec(scene=scene, ego=ego, pedestrians=(ped,), kinds=("custom",), duration=4.0)


def test_the_oracle_brakes_for_the_crossing_pedestrian_that_the_driver_alone_hits():
    cfg = ClosedLoopConfig()
    env = RadarEnv(config=EnvConfig(simulation=FAST))
    alone = run_episode(env, 0, "no_aeb", cfg, scenario=_crossing())
    # the first frame after 2.15 s; the pedestrian (y = -0.58 m) in front of the car
    assert alone.collided and alone.steps == 22 and alone.first_warning is None and alone.min_ttc == 0.0
    assert alone.impact_speed == pytest.approx(V20, rel=0.03)  # the driver holds the speed the odometry reads
    assert alone.pedestrian == 0 and alone.brake_onset is None  # hit the crossing pedestrian, never braked
    aeb = run_episode(env, 0, "oracle", cfg, scenario=_crossing())
    assert not aeb.collided and aeb.false_warnings == 0
    # from the start the pedestrian is on a collision course 2.15 s ahead (< the 3 s threshold)
    assert aeb.first_warning == 0.0
    # full braking from the first frame whose time to collision is under v / 8 + 0.6 = 1.29 s (0.9 s:
    # 1.25 s), and again whenever the driver's speeding up brings it back under that threshold
    assert 1.0 < aeb.min_ttc < 1.25 + 0.02
    assert aeb.steps == 40  # it waits and drives on once the pedestrian is past: the scenario's 4 s
    # it first brakes at 0.9 s, with about 1.25 s to go (the oracle perceives the true pedestrian; its
    # own position is dead-reckoned, so the perceived and the true time differ by the odometry's error)
    assert aeb.pedestrian == -1 and aeb.brake_onset == pytest.approx(0.9)
    assert 1.2 < aeb.brake_ttc < 1.29 and 1.2 < aeb.brake_true_ttc < 1.29


def test_closedloop_writes_its_table_and_needs_a_run_for_the_tracked_policies(tmp_path, capsys):
    config = tmp_path / "closedloop.toml"
    config.write_text("[env.simulation]\nmax_order = 2\npatch_spacing = 0.5\npoints_per_part = 2\n")
    out = tmp_path / "out"
    assert main(["closedloop", "--policies", "no_aeb", "oracle", "--speeds", "20", "--scenarios", "1", "--config", str(config),
                 "--out", str(out)]) == 0
    table = json.loads((out / "closed_loop.json").read_text())
    assert [r[0] for r in table["rows"]] == ["no_aeb", "oracle"]
    record = json.loads((out / "closed_loop_run.json").read_text())
    from nlos.closedloop import METRICS

    assert set(record["oracle"]) >= {*METRICS, "collision_interval", "paired_p"}
    assert list(record["oracle"]["collision_rate"]) == ["20"]
    # without LOS-only there is nothing to pair with
    assert record["oracle"]["paired_p"]["20"] is None
    assert len(record["figures"]) == len(METRICS) and all((out / f).exists() for f in record["figures"])
    # every episode is kept, with what explains a collision
    (episode,) = record["episodes"]["oracle"]["20"]
    assert set(episode) >= {"collided", "impact_speed", "pedestrian", "brake_onset", "brake_ttc", "brake_true_ttc"}
    assert (episode["pedestrian"] >= 0) == episode["collided"]
    assert main(["closedloop", "--policies", "nlos_aware", "--out", str(tmp_path / "x")]) == 2
    assert "need a trained run" in capsys.readouterr().err


def test_an_unknown_policy_is_a_configuration_error():
    with pytest.raises(ValueError, match=r"policies\[1\]': expected one of 'no_aeb'.*got 'brake_always'"):
        dataclasses.replace(ClosedLoopConfig(), policies=("oracle", "brake_always"))


def test_the_summary_scores_collisions_impacts_and_the_paired_test_by_hand():
    from nlos.closedloop import EpisodeResult, _summaries
    from nlos.metrics import wilson_interval

    def episode(collided: bool, impact_kmh: float = 0.0) -> EpisodeResult:
        return EpisodeResult(collided, impact_kmh / 3.6, 100.0, 50, None, 0, 1.0, 0.1)

    # 8 paired scenarios at 40 km/h: LOS-only hits in 0-4, NLOS-aware in 3 only (and more softly)
    los = [episode(True, 35.0), episode(True, 12.0), episode(True, 5.0), episode(True, 25.0), episode(True, 15.0),
           episode(False), episode(False), episode(False)]
    nlos = [episode(False), episode(False), episode(False), episode(True, 8.0), episode(False), episode(False),
            episode(False), episode(False)]
    out = _summaries({"los_only": {40.0: los}, "nlos_aware": {40.0: nlos}}, ClosedLoopConfig())
    ours, theirs = out["nlos_aware"], out["los_only"]
    assert ours["collision_rate"]["40"] == 1 / 8 and theirs["collision_rate"]["40"] == 5 / 8
    assert ours["collision_interval"]["40"] == list(wilson_interval(1, 8))
    # discordant pairs: 4 scenarios only LOS-only hit, none only NLOS-aware: p = 2 / 2^4
    assert ours["paired_p"]["40"] == pytest.approx(2 / 16) and theirs["paired_p"]["40"] == 1.0
    assert ours["impact_speed_kmh"]["40"] == pytest.approx(8.0)
    assert theirs["impact_speed_kmh"]["40"] == pytest.approx((35 + 12 + 5 + 25 + 15) / 5)
    # at 40 km/h: red (35, 25), brown (12, 15), orange (5), green (3 avoided) for LOS-only
    assert theirs["ncap_score"]["40"] == pytest.approx((0 + 0.25 + 0.5 + 0 + 0.25 + 3 * 1.0) / 8)
    assert ours["ncap_score"]["40"] == pytest.approx((7 * 1.0 + 0.5) / 8)


def test_the_physical_limit_knows_a_pedestrian_only_once_the_radar_has_detected_it():
    import dataclasses

    cfg = ClosedLoopConfig()
    env = RadarEnv(config=EnvConfig(simulation=FAST))
    oracle = run_episode(env, 0, "oracle", cfg, scenario=_crossing())
    # the crossing pedestrian is in plain sight: detected in the first frames, it is known as early as the
    # oracle knows it, so both brake alike
    limit = run_episode(env, 0, "physical_limit", cfg, scenario=_crossing())
    assert not limit.collided and limit.brake_onset == pytest.approx(oracle.brake_onset)
    # a radar that can never gather enough points on it never knows it: the driver alone, and the collision
    blind = run_episode(env, 0, "physical_limit", dataclasses.replace(cfg, min_points=10_000), scenario=_crossing())
    alone = run_episode(env, 0, "no_aeb", cfg, scenario=_crossing())
    assert blind.collided and blind.brake_onset is None and blind.steps == alone.steps


class _Phantom:
    """A stand-in localizer: in ``frames`` frames from its ``after``-th of a stream on, one
    mirrored estimate of a pedestrian standing at ``world`` (2,) on the ego's path (what only the
    NLOS-aware policy believes, so it stops short of it and creeps until it vanishes). It counts
    its frames, so a localizer shared between two branches instead of forked would see each
    frame twice."""

    def __init__(self, after: int, frames: int, world: tuple[float, float]):
        self.after, self.frames, self.world = after, frames, np.array([world])

    def start(self, radar_mount) -> None:
        self.n, self.mount = 0, radar_mount

    def fork(self) -> "_Phantom":
        return copy.copy(self)

    def __call__(self, t, points, ego_pose, image):
        from nlos.tracer import SOURCE_MIRRORED, Estimates
        from sim.geometry import to_local

        self.n += 1
        if not self.after <= self.n < self.after + self.frames:
            return Estimates.empty()
        radar = sensor_poses(np.array([ego_pose]), self.mount)[0]
        one = to_local(self.world, radar[:2], radar[2])
        return Estimates(one, np.array([SOURCE_MIRRORED]), one, np.full((1, 2), np.nan), np.full((1, 2), np.nan), np.array([5]))


def test_the_paired_runner_shares_the_prefix_and_gives_every_policy_its_own_run():
    from nlos.closedloop import POLICIES, run_paired

    loop = ClosedLoopConfig()
    env = RadarEnv(config=EnvConfig(simulation=FAST))
    steps = {"n": 0}
    original = RadarEnv.step

    def counted(self, action):
        steps["n"] += 1
        return original(self, action)

    RadarEnv.step = counted
    try:
        together = run_paired(env, 0, POLICIES, loop, _Phantom(3, 20, (-16.0, 0.0)), scenario=_crossing())
        shared = steps["n"]
        alone = {p: run_episode(env, 0, p, loop, _Phantom(3, 20, (-16.0, 0.0)), scenario=_crossing()) for p in POLICIES}
    finally:
        RadarEnv.step = original
    separate = steps["n"] - shared
    for p in POLICIES:
        mine, theirs = dataclasses.asdict(together[p]), dataclasses.asdict(alone[p])
        mine.pop("wall_s"), theirs.pop("wall_s")
        assert mine == theirs, p
    # three ways: the driver alone and LOS-only (which ignores the phantom) collide; NLOS-aware
    # brakes for the phantom before the oracle and the physical limit brake for the pedestrian (0.9 s)
    assert together["no_aeb"].collided and together["los_only"].collided and together["los_only"].brake_onset is None
    assert together["oracle"].brake_onset == pytest.approx(0.9)
    assert together["nlos_aware"].brake_onset is not None and together["nlos_aware"].brake_onset < 0.9
    # the steps before the first braking are taken once, not five times
    assert shared < separate - 4 * 5


def test_closedloop_on_conflict_scenarios_with_conflict_free_drives(tmp_path):
    config = tmp_path / "closedloop.toml"
    config.write_text("[env.simulation]\nmax_order = 2\npatch_spacing = 0.5\npoints_per_part = 2\n")
    out = tmp_path / "out"
    assert main(["closedloop", "--policies", "no_aeb", "oracle", "--speeds", "30", "--scenarios", "2", "--conflicts", "cpnco",
                 "corner", "--conflict-free", "1", "--family", "t_junction", "--config", str(config), "--out", str(out)]) == 0
    record = json.loads((out / "closed_loop_run.json").read_text())
    for policy in ("no_aeb", "oracle"):
        eps = record["episodes"][policy]["30"]
        # the scenarios take the kinds in turn, then the drive with the conflict pedestrian taken out
        assert [e["kind"] for e in eps] == ["cpnco", "corner", "free"]
        assert record[policy]["episodes"]["30"] == 2 and record[policy]["free_drives"]["30"] == 1
        assert record[policy]["free_km"]["30"] > 0.02  # it drives on through the junction
        lo, hi = record[policy]["false_brakings_interval"]["30"]
        assert lo <= record[policy]["false_brakings_per_km"]["30"] <= hi and hi > 0
    # the driver alone holds its speed into every conflict (the run-on lets the bodies touch); the
    # oracle sees the pedestrian through the walls and stops
    no_aeb, oracle = record["episodes"]["no_aeb"]["30"], record["episodes"]["oracle"]["30"]
    assert all(e["collided"] and e["impact_speed"] * 3.6 > 25 for e in no_aeb[:2])
    assert not any(e["collided"] for e in oracle) and all(e["brakings"] >= 1 for e in oracle[:2])
    assert record["no_aeb"]["collision_rate"]["30"] == 1.0 and record["oracle"]["collision_rate"]["30"] == 0.0
    # conflict-free drives are conflict scenarios with the conflict taken out: they need kinds
    assert main(["closedloop", "--policies", "no_aeb", "--speeds", "30", "--conflict-free", "1", "--out", str(tmp_path / "x")]) == 2


def test_onsets_of_warnings_and_braking_events_by_hand():
    from nlos.closedloop import _onsets

    inf = math.inf
    #              0     1     2      3      4     5      6     7     8     9
    flags = [False, True, True, False, True, False, False, False, True, True]
    ttc = np.array([inf, 2.0, 1.5, inf, inf, inf, inf, inf, inf, inf])
    # every rising edge an onset (1, 4, 8); within one step of 1 a pedestrian is on a collision
    # course, within one step of 4 or 8 none: two false
    assert _onsets(flags, ttc, 1, 0.1) == (pytest.approx(0.1), 3, 2)
    # with a gap of 1 step the onset at 4 continues the event of 1-2 (step 3 off only): events 1 and 8
    assert _onsets(flags, ttc, 1, 0.1, gap=1) == (pytest.approx(0.1), 2, 1)
    # with a gap of 3 steps 8 continues 4 too: one event, real
    assert _onsets(flags, ttc, 1, 0.1, gap=3) == (pytest.approx(0.1), 1, 0)
    assert _onsets([False] * 3, ttc[:3], 1, 0.1) == (None, 0, 0)


def test_the_oracle_holds_its_brake_to_a_stop_on_an_obstructed_child():
    # a cpnco scenario at 40 km/h on which the oracle used to collide at 26.5 km/h: it braked in
    # time, released the brake when the falling speed pushed the time to collision past 3 s, and
    # the driver sped up into the child
    from nlos.closedloop import _env_config, _seed, run_paired

    cfg = dataclasses.replace(ClosedLoopConfig(), speeds_kmh=(10.0, 20.0, 30.0, 40.0), conflicts=("cpnco", "corner"))
    env = RadarEnv(families=("t_junction", "cross"), config=_env_config(dataclasses.replace(cfg.env, simulation=FAST), 40.0, False, "cpnco"))
    got = run_paired(env, _seed(cfg, 3, 2), ("no_aeb", "oracle"), cfg)
    assert env.scenario.conflict.kind == "cpnco"
    assert got["no_aeb"].collided and got["no_aeb"].impact_speed * 3.6 > 38  # the driver holds 40 km/h into it
    oracle = got["oracle"]
    assert not oracle.collided and oracle.brakings == 1 and oracle.false_brakings == 0
    assert 1.5 < oracle.brake_true_ttc < 2.0  # it starts braking once stopping takes all the time left
