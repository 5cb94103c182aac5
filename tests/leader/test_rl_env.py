"""The Gymnasium environment: the checker, seeding, the planners' loop on the same actions, features, vectors, frames."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
import types
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import leader.rl  # noqa: F401  (registers the environment)
from leader.attention import UniformAttention
from leader.driving import reward
from leader.driving.loop import DriveConfig, Episode, WorldLoop
from leader.metrics import episode_metrics
from leader.observation import BIKE
from leader.rl import env as env_mod
from sim2d import observe as sim_observe
from sim2d.scene import project_scene

from conftest import ROOT
from obs_factory import line, make_obs
from scene_factory import Forced, stopped_car_ahead

SMALL = {"num_cars": 6, "num_bikes": 2, "num_pedestrians": 2}
ONE_CAR = {"num_cars": 1, "num_bikes": 0, "num_pedestrians": 0, "stuck_time": 1e6}


def make(**kwargs):
    kwargs = {"map": "straight", "route": "train-0", "crowd": SMALL, "drive": DriveConfig(max_steps=30), **kwargs}
    return gym.make(env_mod.ENV_ID, **kwargs)


def rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, terminated, truncated, info = env.step(a)
        out += [obs, np.array([r, terminated, truncated, info["collisions"], info["speed"]])]
        if terminated or truncated:
            break
    return out


@pytest.mark.slow
def test_the_gymnasium_checker_passes():
    env = make(render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the [-3, 3] m/s^2 Box is asked for; the checker prefers [-1, 1]
        check_env(env.unwrapped)
        check_env(make(actions="discrete").unwrapped)


def test_reset_with_a_seed_repeats_the_episode_bit_for_bit():
    env = make()
    actions = [np.array([a], np.float32) for a in np.random.default_rng(0).uniform(-3, 3, 30)]
    first, again = rollout(env, 7, actions), rollout(env, 7, actions)
    assert len(first) == len(again) == 61  # 30 steps, then truncated
    for a, b in zip(first, again):
        assert a.tobytes() == b.tobytes()
    other = rollout(env, 8, actions)
    assert first[0].tobytes() != other[0].tobytes()


@pytest.mark.slow
def test_reward_and_collisions_equal_the_planners_closed_loop_on_the_same_actions():
    scene = project_scene("straight")
    route = scene.route("train-0")
    actions = [reward.ACC] * 8 + [reward.CUR, reward.DEC] * 3 + [reward.ACC] * 16
    drive = DriveConfig(max_steps=len(actions)).with_trials(5)
    ep = Episode(scene, route, UniformAttention(), drive, seed=5, crowd=ONE_CAR)
    stopped_car_ahead(ep, 25.0)
    ep.planner = Forced(ep.planner, actions)
    ep.run()
    env = make(actions="discrete", crowd=ONE_CAR, drive=drive)
    _, info0 = env.reset(seed=5)
    stopped_car_ahead(env.unwrapped.loop, 25.0)
    infos, rewards = [], []
    for a in actions:
        _, r, terminated, truncated, info = env.step(a)
        rewards.append(r)
        infos.append(info)
        if terminated or truncated:
            break
    assert rewards == [rec.reward for rec in ep.records]
    assert [i["collisions"] for i in infos] == [rec.collisions for rec in ep.records]
    assert sum(i["collisions"] for i in infos) > 0  # the stopped car is hit
    mine = episode_metrics(actions=[i["action"] for i in infos], rewards=rewards, speeds=[i["speed"] for i in infos],
                           positions=[info0["ego_xy"]] + [i["ego_xy"] for i in infos],
                           collisions=[i["collisions"] for i in infos], latencies=[0.0] * len(infos),
                           at_fault_collisions=[i["at_fault_collisions"] for i in infos]).to_dict()
    theirs = ep.metrics().to_dict()
    drop = ("latency_mean_s", "latency_p99_s")
    assert {k: v for k, v in mine.items() if k not in drop} == {k: v for k, v in theirs.items() if k not in drop}
    assert sum(i["distance"] for i in infos) == pytest.approx(theirs["distance_m"])


def test_the_continuous_actions_at_the_planners_accelerations_are_the_discrete_ones():
    accels = {reward.ACC: 3.0, reward.CUR: 0.0, reward.DEC: -3.0}
    actions = [reward.ACC] * 6 + [reward.CUR, reward.DEC] * 3
    discrete = rollout(make(actions="discrete"), 2, actions)
    continuous = rollout(make(), 2, [np.array([accels[a]], np.float32) for a in actions])
    for a, b in zip(discrete, continuous):
        assert a.tobytes() == b.tobytes()
    assert reward.accel_reward(4.0, 6.0, 1.5, False) == pytest.approx(reward.reward(4.0, 6.0, reward.CUR, False) - 0.05)


def test_features_of_a_hand_made_observation():
    # The ego at (10, 5) heading north at 4 m/s; a bike 20 m ahead heading west at 2 m/s on one path.
    look = env_mod.ObsConfig()
    path = line((10, 25), (-30, 25), 41)  # 1 m spacing
    z = make_obs([((10.0, 25.0), math.pi, 2.0, [path])], num_slots=2, num_intentions=2)
    z = dataclasses.replace(z, ego_xy=np.array([10.0, 5.0]), ego_heading=math.pi / 2, ego_speed=4.0,
                            ego_path=line((10, 5), (10, 105), 101), exo_type=np.array([BIKE, 0]),
                            exo_length=np.array([1.8, 4.0]), exo_width=np.array([0.6, 2.0]))
    f = env_mod.features(z, look, ds=1.0, v_max_steer=0.6, route_left=100.0, time_share=0.25, ego_steer=0.3)
    assert f.shape == (look.size(2, 2),) == (10 + 2 * 26,)
    ego, agent, empty = f[:10], f[10:36], f[36:]
    np.testing.assert_allclose(ego, [0.4, 0.5, 0.5, 0.25, 0.1, 0, 0.2, 0, 0.4, 0], atol=1e-6)
    np.testing.assert_allclose(agent[:12], [1, 0.4, 0, -0.4, 0.2, 0, 1, 0.36, 0.12, 0, 1, 0], atol=1e-6)
    np.testing.assert_allclose(agent[12:19], [1, 0.4, 0.1, 0.4, 0.2, 0.4, 0.4], atol=1e-6)
    np.testing.assert_array_equal(agent[19:], 0)  # intention 2 does not exist
    np.testing.assert_array_equal(empty, 0)


@pytest.mark.parametrize("map_name", ["straight", "magic"])
def test_the_compiled_observation_is_the_numpy_features_of_z_bit_for_bit(map_name):
    # The environment builds its observation in one compiled pass over the world's arrays; features(z) of the
    # planners' z is its NumPy twin, and the two agree to the bit on every state of a random drive.
    env = make(map=map_name, crowd=None, route=None).unwrapped
    rng = np.random.default_rng(3)
    sim = env.drive.sim
    checked = 0
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            loop = env.loop
            ego = loop.state.ego
            route_left = loop.route_length - float(ego[env_mod.world_mod.EGO_PROGRESS])
            want = env_mod.features(env.observation_z(), env.obs_config, sim.ds, sim.ego_max_steer, route_left,
                                    loop.num_steps / env.drive.max_steps, float(ego[env_mod.world_mod.EGO_STEER]))
            assert obs.tobytes() == want.tobytes()
            checked += int(want[env.obs_config.ego_dim()] == 1.0)  # the nearest slot holds an agent
            obs, _, terminated, truncated, _ = env.step(rng.uniform(-3, 3, 1).astype(np.float32))
            done = terminated or truncated
    assert checked > 20


def test_the_compiled_nearest_slots_are_sim2ds_ties_by_id():
    # Slots 0-5: two pairs at equal distances with their ids against slot order, one invalid slot, one far.
    xy = np.array([[3.0, 4.0], [-4.0, 3.0], [0.0, 1.0], [1.0, 0.0], [0.5, 0.5], [30.0, 0.0]])
    valid = np.array([True, True, True, True, False, True])
    agent_id = np.array([9, 2, 7, 5, 1, 3], dtype=np.int64)
    got = env_mod._nearest(0.0, 0.0, xy, valid, agent_id, 4)
    assert got.tolist() == [3, 2, 1, 0]
    state = types.SimpleNamespace(exo=types.SimpleNamespace(xy=xy, valid=valid, agent_id=agent_id),
                                  ego=np.zeros(8))
    assert sim_observe.nearest(state, 4).tolist() == got.tolist()
    assert env_mod._nearest(0.0, 0.0, xy, valid, agent_id, 20).tolist() == sim_observe.nearest(state, 20).tolist()


def test_an_environment_reuses_its_simulator_and_drives_the_fresh_world():
    env = make().unwrapped
    env.reset(seed=4)
    sim = env.loop.sim
    route = env.loop.route
    env.reset(seed=5)
    assert env.loop.sim is sim  # built once: the map arrays take tens of ms
    fresh = WorldLoop(env.scene, route, env.drive, seed=5, crowd=SMALL)
    for t in range(30):
        accel = float(np.float32(3.0 * math.sin(t)))
        env.step(np.array([accel], np.float32))
        fresh.advance(accel)
        assert env.loop.state.ego.tobytes() == fresh.state.ego.tobytes()
        assert np.array_equal(env.loop.state.exo.xy, fresh.state.exo.xy, equal_nan=True)
    with pytest.raises(ValueError, match="simulator given was built for another"):
        WorldLoop(env.scene, route, env.drive, seed=5, crowd=ONE_CAR, sim=sim)


def test_vector_environments_run_sync_and_async():
    fns = [lambda: make(), lambda: make(route="test-0")]
    for cls in (gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv):
        vec = cls(fns)
        try:
            obs, _ = vec.reset(seed=[1, 2])
            assert obs.shape == (2, vec.single_observation_space.shape[0])
            for _ in range(3):
                obs, r, terminated, truncated, info = vec.step(np.zeros((2, 1), np.float32))
            assert r.shape == (2,) and np.isfinite(r).all() and info["collisions"].shape == (2,)
        finally:
            vec.close()


def test_rgb_array_frames_show_the_ego():
    env = make(render_mode="rgb_array", render_size=200)
    env.reset(seed=0)
    env.step(np.array([3.0], np.float32))
    frame = env.render()
    assert frame.shape == (200, 200, 3) and frame.dtype == np.uint8
    red = (frame[..., 0] > 180) & (frame[..., 1] < 110) & (frame[..., 2] < 110)
    ys, xs = np.nonzero(red)
    assert red.sum() > 20 and abs(xs.mean() - 100) < 5 and abs(ys.mean() - 100) < 5  # the ego, centred
    plain = make()
    plain.reset(seed=0)
    assert plain.render() is None


def test_make_imports_the_package_itself_and_bad_input_is_named():
    code = ("import gymnasium, sys; e = gymnasium.make('leader.rl:sim2d/Drive-v0', map='straight', route=0); "
            "assert 'leader.rl' in sys.modules; print(e.reset(seed=1)[0].shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "(1090,)"
    by_path = make(map=str(ROOT / "maps" / "straight.toml"))
    assert by_path.unwrapped.scene.name == "straight"
    with pytest.raises(ValueError, match="actions"):
        make(actions="steer")
    with pytest.raises(Exception, match="no route named"):
        make(route="nowhere")
    env = make(actions="discrete")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="discrete action"):
        env.unwrapped.step(5)
