"""The gymnasium environment: API conformance, determinism, collisions and braking against hand
geometry, junction passing, observation contents, rendering and vector environments."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim
from sim.actors import EgoSpec, PedestrianSpec
from sim.env import ENV_ID, EnvConfig, RadarEnv, RewardConfig, advance, step_reward
from sim.route import Route, SpeedProfile
from sim.sampler import SamplerConfig
from sim.scenario import ScenarioSpec
from sim.scene import builtin_scene
from sim.meshing import load_scene
from sim.simulator import SimulationConfig

#: A lighter simulation (2nd order, coarser wall patches, fewer body scatterers): the geometry
#: tests need the ego's and pedestrians' motion, not the radar's fidelity.
FAST = EnvConfig(simulation=SimulationConfig(max_order=2, patch_spacing=0.5, points_per_part=2))

# hand geometry of the B1 testbed and the default car
LANE_Y = -1.375  # the inbound lane: a quarter of the 5.5 m road right of its centre line
FRONT, REAR, HALF_WIDTH = 3.6, 0.9, 0.9  # nose and rear bumper from the rear axle, half the car's width (m)
RADIUS = SamplerConfig().pedestrian_radius
V20 = 20 / 3.6


def _crossing(x0: float, speed: float, ped_x: float = -12.0, duration: float = 4.0) -> ScenarioSpec:
    """The ego driving straight in along B1's lane from ``x0`` (rear axle) at ``speed``; one
    pedestrian crossing the road at ``ped_x`` from the left sidewalk (y = 2.5) to the right one
    (y = -2.5) at 1.4 m/s from t = 0."""
    scene = load_scene(builtin_scene("b1.toml")).spec
    ego = EgoSpec(waypoints=((x0, LANE_Y), (0.0, LANE_Y)), speed_knots=((0.0, speed),), corner_radius=0.0)
    ped = PedestrianSpec(waypoints=((ped_x, 2.5), (ped_x, -2.5)), speed=1.4)
    return ScenarioSpec(scene=scene, ego=ego, pedestrians=(ped,), kinds=("custom",), duration=duration)


def _contact(nose: float, ped: np.ndarray) -> bool:
    """Whether a pedestrian disc at ``ped`` (2,) touches the car whose nose is at x = ``nose``,
    in the lane: distance from the disc's centre to the axis-aligned rectangle below ``RADIUS``."""
    dx = max(0.0, ped[0] - nose, (nose - FRONT - REAR) - ped[0])
    dy = max(0.0, (LANE_Y - HALF_WIDTH) - ped[1], ped[1] - (LANE_Y + HALF_WIDTH))
    return math.hypot(dx, dy) < RADIUS


def _run(env: RadarEnv, actions, **reset) -> list[tuple]:
    """(obs, reward, terminated, truncated, info) of every step, the reset as step 0."""
    obs, info = env.reset(**reset)
    out = [(obs, 0.0, False, False, info)]
    for a in actions:
        obs, r, term, trunc, info = env.step(np.array([a], dtype=np.float32))
        out.append((obs, r, term, trunc, info))
        if term or trunc:
            break
    return out


def test_check_env_passes():
    env = gym.make(ENV_ID, render_mode="rgb_array", config=FAST)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # the only complaints allowed: the asymmetric action range and the unbounded RCS, SNR and odometry
    # (a ResourceWarning here comes from the collector finalising another test's object, not the checker)
    allowed = ("symmetric and normalized", "infinity")
    complaints = [str(w.message) for w in caught if not issubclass(w.category, ResourceWarning)]
    assert all(any(a in c for a in allowed) for c in complaints), complaints


def test_import_registers_the_environment_without_loading_it():
    probe = f"print({ENV_ID!r} in gymnasium.registry, 'sim.env' in sys.modules, 'trimesh' in sys.modules)"
    for first in ("import sys, sim, gymnasium", "import sys, gymnasium, sim"):  # either import order registers
        out = subprocess.run([sys.executable, "-c", f"{first}; {probe}"], capture_output=True, text=True, check=True).stdout.split()
        assert out == ["True", "False", "False"], first
    # until gymnasium is imported, sim does not load it
    code = "import sys, sim; print('gymnasium' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split() == ["False"]
    assert isinstance(gym.make(ENV_ID).unwrapped, sim.RadarEnv)


def test_same_seed_and_actions_reproduce_the_episode_byte_for_byte_and_other_seeds_differ():
    env = RadarEnv(config=FAST)
    actions = [1.0, -3.0, 0.5, 2.0]
    a, b = _run(env, actions, seed=7), _run(env, actions, seed=7)
    c = _run(env, actions, seed=8)
    for (oa, ra, *_ , ia), (ob, rb, *_, ib) in zip(a, b):
        assert all(oa[k].tobytes() == ob[k].tobytes() for k in oa)
        assert ra == rb
        assert ia["ego_pose"].tobytes() == ib["ego_pose"].tobytes()
        assert ia["pedestrians"]["position"].tobytes() == ib["pedestrians"]["position"].tobytes()
    assert a[-1][0]["radar"].tobytes() != c[-1][0]["radar"].tobytes()
    assert a[0][4]["ego_pose"].tobytes() != c[0][4]["ego_pose"].tobytes()  # another scenario altogether


def test_a_pedestrian_stepping_into_the_lane_is_hit_at_the_frame_hand_geometry_predicts():
    # nose at t*: the disc's edge; chosen so that t* = 2.45 s falls between frames
    nose0 = -12.0 - RADIUS - V20 * 2.45
    scenario = _crossing(nose0 - FRONT, V20)
    times = np.arange(1, 41) * 0.1
    peds = np.column_stack([np.full(len(times), -12.0), 2.5 - 1.4 * times])
    expected = next(k for k, (t, p) in enumerate(zip(times, peds), 1) if _contact(nose0 + V20 * t, p))
    assert expected == 25  # at 2.5 s, the pedestrian (y = -1.0) in the middle of the lane

    steps = _run(RadarEnv(config=FAST), [0.0] * 40, seed=0, options={"scenario": scenario})
    assert len(steps) - 1 == expected
    *_, r, term, trunc, info = steps[-1]
    assert term and not trunc and info["collision"] and info["collided_with"] == 0
    assert info["impact_speed"] == pytest.approx(V20)
    assert not any(s[4]["collision"] for s in steps[:-1])
    cfg = RewardConfig()
    assert r == pytest.approx(cfg.progress * V20 * 0.1 - cfg.collision - cfg.collision_per_mps * V20)


@pytest.mark.parametrize("brake_at, hit", [(1.0, False), (2.2, True)])
def test_full_braking_from_20_kmh_avoids_the_pedestrian_only_with_enough_distance(brake_at, hit):
    nose0 = -12.0 - RADIUS - V20 * 2.45
    k = round(brake_at / 0.1)
    steps = _run(RadarEnv(config=FAST), [0.0] * k + [-8.0] * 40, seed=0, options={"scenario": _crossing(nose0 - FRONT, V20)})
    *_, term, trunc, info = steps[-1]
    # stopping distance v^2 / (2 a) after cruising to the braking point
    stop = nose0 + V20 * brake_at + V20**2 / 16
    assert (stop > -12.0 - RADIUS) == hit  # the hand prediction of each case
    assert info["collision"] == hit
    if hit:
        assert term and 0 < info["impact_speed"] < V20
    else:
        assert trunc and not term and info["time"] == pytest.approx(4.0)
        assert info["ego_speed"] == 0.0
        assert info["ego_pose"][0] + FRONT == pytest.approx(stop, abs=1e-6)
        assert not steps[-1][0]["odometry"].any()  # a standing car's wheels read nothing


def test_the_junction_is_passed_when_the_rear_leaves_the_crossing_road():
    # B2 (open far side): driving straight on, the junction ends at the crossing road's far face
    # (x = 5.5 m); the rear bumper passes it when the rear axle is at 6.4 m
    scene = load_scene(builtin_scene("b2.toml")).spec
    ego = EgoSpec(waypoints=((-10.0, LANE_Y), (40.0, LANE_Y)), speed_knots=((0.0, 5.0),), corner_radius=0.0)
    scenario = ScenarioSpec(scene=scene, ego=ego, duration=8.0)
    steps = _run(RadarEnv(config=FAST), [0.0] * 80, seed=0, options={"scenario": scenario})
    expected = math.ceil((6.4 + 10.0) / 5.0 / 0.1 - 1e-9)
    assert len(steps) - 1 == expected
    *_, r, term, trunc, info = steps[-1]
    assert term and info["junction_passed"] and not info["collision"]
    assert r == pytest.approx(RewardConfig().progress * 0.5)


def test_advance_integrates_the_acceleration_and_stops_at_zero():
    knots, v = advance(((0.0, 2.0),), 0.0, 0.1, -8.0)
    assert v == pytest.approx(1.2) and knots == ((0.0, 2.0), (0.1, v))
    knots, v = advance(((0.0, 5.0),), 0.0, 1.0, -8.0)
    assert v == 0.0 and knots[1] == pytest.approx((5.0 / 8.0, 0.0)) and knots[2] == (1.0, 0.0)
    profile = SpeedProfile(*(np.array(x) for x in zip(*knots)))
    assert profile.distance(np.array(1.0)) == pytest.approx(5.0**2 / 16)
    knots, v = advance(((0.0, 1.0),), 0.0, 0.5, 2.0)
    assert v == pytest.approx(2.0) and len(knots) == 2


def test_harsh_braking_costs_only_beyond_its_threshold():
    cfg = RewardConfig(progress=1.0, harsh_decel=4.0, harsh_brake=2.0)
    assert step_reward(cfg, 0.5, 4.0, 0.1, None) == pytest.approx(0.5)
    assert step_reward(cfg, 0.5, 8.0, 0.1, None) == pytest.approx(0.5 - 2.0 * 4.0 * 0.1)


def test_the_observation_keeps_the_strongest_points_and_info_labels_them():
    env = RadarEnv(config=EnvConfig(simulation=FAST.simulation, max_points=16))
    obs, info = env.reset(seed=3)
    det = env._frame.detections
    assert len(det) > 16 and info["radar_dropped"] == len(det) - 16
    assert obs["radar_mask"].sum() == 16
    strongest = np.sort(det.points[:, 4])[-16:]
    assert np.array_equal(np.sort(obs["radar"][:, 4]), strongest)
    kept = np.isin(det.points[:, 4], strongest)
    assert np.array_equal(info["radar_label"], det.label[kept])
    assert obs in env.observation_space


def test_the_camera_is_observed_only_when_asked_for():
    assert "camera" not in RadarEnv(config=FAST).observation_space.spaces
    env = RadarEnv(config=EnvConfig(simulation=FAST.simulation, use_camera=True))
    obs, _ = env.reset(seed=1)
    assert obs["camera"].shape == (160, 320, 3) and obs["camera"].dtype == np.uint8 and obs["camera"].std() > 0


def test_render_draws_the_ego_footprint_to_scale():
    cfg = EnvConfig(simulation=FAST.simulation, render_size=200, render_extent=40.0)
    env = RadarEnv(config=cfg, render_mode="rgb_array")
    env.reset(seed=2)
    img = env.render()
    assert img.shape == (200, 200, 3) and img.dtype == np.uint8
    green = np.all(img == np.array([0x2C, 0xA0, 0x2C]), axis=2).sum()
    assert green * (40.0 / 200) ** 2 == pytest.approx(4.5 * 1.8, rel=0.1)
    assert RadarEnv(config=FAST).render() is None


def test_vector_environments_step_like_single_ones():
    def make():
        return gym.make(ENV_ID, config=FAST)

    actions = np.array([[0.5], [-2.0]], dtype=np.float32)
    single = []
    for i in range(2):
        env = make()
        env.reset(seed=11 + i)
        single.append(env.step(actions[i])[0]["radar"])
    # spawned workers: Embree's thread pool does not survive a fork of a process that has used it
    # (a forked worker can hang in its first ray query)
    for vec in (gym.vector.SyncVectorEnv([make, make]), gym.vector.AsyncVectorEnv([make, make], context="spawn")):
        vec.reset(seed=11)
        obs, reward, term, trunc, info = vec.step(actions)
        vec.close()
        assert np.array_equal(obs["radar"], np.stack(single))
        assert info["pedestrians"]["position"].shape == (2, 3, 2)


@pytest.mark.parametrize("family", ["cross", "y_junction"])
def test_episodes_are_drawn_from_junction_families(family):
    env = RadarEnv(families=[family], config=FAST)
    obs, info = env.reset(seed=5)
    assert env.scenario.scene.name.startswith(family) and obs in env.observation_space
    # the route leaves the junction by an arm: passing it ends the episode somewhere along the route
    assert 0.0 < env._ep.exit_s < Route.from_waypoints(np.asarray(env.scenario.ego.waypoints), env.scenario.ego.corner_radius).total_length


@pytest.mark.slow
def test_stable_baselines3_checks_the_environment_and_ppo_trains_on_it():
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = RadarEnv(config=EnvConfig(simulation=FAST.simulation, max_points=64))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its advice on the asymmetric action range and the unbounded columns
        sb3_check_env(env)
    model = PPO("MultiInputPolicy", env, n_steps=512, batch_size=128, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=2048)
    assert model.num_timesteps >= 2048
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert action in env.action_space


@pytest.mark.parametrize("action", [np.array([np.nan], dtype=np.float32), np.zeros(3, dtype=np.float32),
                                    np.zeros((2, 2), dtype=np.float32), None, "brake"])
def test_an_action_outside_the_action_space_is_refused(action):
    env = RadarEnv(config=FAST)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action: expected"):
        env.step(action)


def test_stepping_after_the_end_raises_until_the_next_reset():
    env = RadarEnv(config=FAST)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(1, dtype=np.float32))
        done = terminated or truncated
    with pytest.raises(RuntimeError, match="the episode has ended"):
        env.step(np.zeros(1, dtype=np.float32))
    env.reset(seed=1)
    env.step(np.zeros(1, dtype=np.float32))
