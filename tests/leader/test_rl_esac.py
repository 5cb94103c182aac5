"""ESAC: the ensemble's pessimistic value, the safety abort, and a tiny run that trains, checkpoints and resumes."""

from __future__ import annotations

import csv
import dataclasses
import tempfile

import numpy as np
import pytest
import torch

from leader.driving.loop import DriveConfig
from leader.rl import esac
from leader.rl import train as rl_train
from leader.rl.env import DriveEnv
from leader_cli import main as cli
from sim2d import crowd as crowd_mod

TINY = rl_train.RLConfig(maps="straight", total_steps=160, learning_starts=40, batch=16, hidden=16, n_critics=3,
                         buffer_size=400, max_episode_steps=30, quiet=True, log_seconds=0.0)


def small_env():
    return DriveEnv(map="straight", drive=DriveConfig(max_steps=20),
                    crowd={"num_cars": 4, "num_bikes": 0, "num_pedestrians": 2})


@pytest.mark.parametrize("threshold", [1e9, -1e9])
def test_the_abort_brakes_below_its_threshold_and_only_then(threshold):
    env = small_env()
    model = esac.make_esac(env, n_critics=3, abort_threshold=threshold, hidden=16, seed=0, learning_starts=0)
    obs, _ = env.reset(seed=1)
    policy = model.policy
    with torch.no_grad():
        o = torch.as_tensor(obs)[None]
        proposed = policy.actor(o, deterministic=True)
        q = torch.cat(policy.critic(o, proposed), dim=1)
        assert policy.pessimistic_value(o, proposed).item() == q.min().item()
    action, _ = model.predict(obs, deterministic=True)
    if threshold > 0:
        assert action.tolist() == [-3.0] and policy.num_aborts == 1
    else:
        assert action.tolist() == pytest.approx((3.0 * proposed[0]).tolist()) and policy.num_aborts == 0
    assert policy.num_decisions == 1


def test_the_abort_brakes_while_training_too():
    env = small_env()
    model = esac.make_esac(env, n_critics=2, abort_threshold=1e9, hidden=16, seed=0, learning_starts=10,
                           batch_size=8, buffer_size=100)
    model.learn(total_timesteps=30)
    actions = model.replay_buffer.actions[:30, 0, 0]
    assert np.all(actions[11:] == -1.0)  # scaled: full braking once the policy acts
    assert not np.all(actions[:10] == -1.0)  # random warm-up


def test_a_tiny_run_trains_checkpoints_and_resumes(tmp_path):
    out = tmp_path / "run"
    config = dataclasses.replace(TINY, out=str(out))
    counters = rl_train.train(config)
    assert counters["env_steps"] == 160 and counters["updates"] > 100 and counters["episodes"] >= 4
    assert (out / "last.pt").is_file() and (out / "config.json").is_file() and any((out / "tb").iterdir())

    # What a resumed run starts from is what was saved: counters, networks, optimisers, replay.
    saved = rl_train.RLTrainer(rl_train.resolve_config(dict(out=str(out), resume=True, quiet=True)))
    assert saved.counters == counters
    assert saved.model.num_timesteps == 160 and saved.model._n_updates == counters["updates"]
    fresh = rl_train.make_model(config, rl_train.make_vec_env(config))
    changed = [not torch.equal(a, b) for a, b in zip(saved.model.policy.state_dict().values(),
                                                      fresh.policy.state_dict().values())]
    assert any(changed)  # trained, and loaded as trained
    assert saved.model.replay_buffer.size() == 159  # the step that hit the budget is not stored
    saved.log_files.close()
    saved.env.close()

    more = rl_train.train(rl_train.resolve_config(dict(out=str(out), resume=True, total_steps=220, quiet=True)))
    assert more["env_steps"] == 220 and more["updates"] > counters["updates"]
    assert more["episodes"] >= counters["episodes"]
    with open(out / "curves.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["episode"]) for r in rows] == list(range(1, more["episodes"] + 1))
    assert {r["map"] for r in rows} == {"straight"}


def test_the_command_refuses_what_is_not_built(capsys, tmp_path):
    assert cli.main(["train-rl", "--algo", "ppo", "--out", str(tmp_path / "x")]) == 2
    assert "algo must be one of esac, smbpo" in capsys.readouterr().err
    with pytest.raises(ValueError, match="ensemble"):
        esac.make_esac(small_env(), n_critics=1)
    with pytest.raises(ValueError, match="n_critics"):
        rl_train.RLConfig(n_critics=1)


@pytest.mark.parametrize("algo", rl_train.ALGOS)
def test_a_learner_writes_no_sb3_folder_in_the_temporary_folder(algo, tmp_path, monkeypatch):
    # SB3's default logger makes gettempdir()/SB3-<date> at every learn() without a TensorBoard folder.
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    config = dataclasses.replace(TINY, algo=algo, total_steps=30, learning_starts=10, buffer_size=100,
                                 model_period=10, model_updates=2, rollout_batch=4, horizon=2)
    model = rl_train.make_model(config, rl_train.make_vec_env(config))
    model.learn(total_timesteps=30)
    assert model.logger.name_to_value.get("train/critic_loss") is not None  # values still recorded
    assert not list(tmp_path.glob("SB3-*"))


def test_crowd_settings_reach_every_environment_merged_onto_each_route():
    config = rl_train.RLConfig(maps="straight,magic", crowd="stress")
    venv = rl_train.make_vec_env(config)
    venv.seed(3)
    venv.reset()
    for env in venv.envs:
        env = env.unwrapped
        own = crowd_mod.CrowdConfig.from_table(env.scene.crowd_for(env.scene.route(env.loop.route.name)))
        got = env.loop.sim.crowd
        for name, value in crowd_mod.STRESS_OVERRIDES.items():
            assert getattr(got, name) == value
        assert (got.num_cars, got.num_pedestrians) == (own.num_cars, own.num_pedestrians)
    plain = rl_train.make_vec_env(rl_train.RLConfig(maps="straight"))
    plain.reset()
    assert plain.envs[0].unwrapped.loop.sim.crowd.p_inattentive == crowd_mod.CrowdConfig().p_inattentive
    with pytest.raises(ValueError, match="--crowd: 'p_cross=lots'"):
        rl_train.RLConfig(crowd="p_cross=lots")
