"""The RL baselines on fixtures and in a short run: the abort at the default threshold on critics of known
value, plain SAC as ESAC's learner without the abort, SMBPO's C against its bound and its classifier's
rates, the interval logs, and a smoke test of learning (a short ``leader train-rl`` moves the ego)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from leader.driving.loop import DriveConfig
from leader.rl import esac, smbpo
from leader.rl import train as rl_train
from leader.rl.env import DriveEnv
from leader.rl.policy import load_policy
from leader_cli import main as cli

EMPTY = "num_cars=0,num_bikes=0,num_pedestrians=0"
"""No other road user: on it a learner that drives earns more than one that stands still, step for step."""


def _critics_valued(policy, values):
    """Make critic i output ``values[i]`` for every state and action (its last layer a constant)."""
    with torch.no_grad():
        for q, v in zip(policy.critic.q_networks, values):
            q[-1].weight.zero_()
            q[-1].bias.fill_(v)


@pytest.mark.parametrize("values, brakes", [((-150.0, -250.0, -180.0), True),   # the minimum is under -200
                                            ((-150.0, -199.0, -180.0), False),  # every critic is over it
                                            ((-201.0, -201.0, -201.0), True)])
def test_the_abort_at_its_default_threshold_judges_the_ensemble_minimum(values, brakes):
    env = DriveEnv(map="straight", drive=DriveConfig(max_steps=20))
    model = esac.make_esac(env, n_critics=3, hidden=16, seed=0, learning_starts=0)
    assert model.policy.abort_threshold == esac.DEFAULT_ABORT_THRESHOLD == -200.0
    _critics_valued(model.policy, values)
    obs, _ = env.reset(seed=2)
    with torch.no_grad():
        proposed = model.policy.actor(torch.as_tensor(obs)[None], deterministic=True)
    action, _ = model.predict(obs, deterministic=True)
    if brakes:
        assert action.tolist() == [-3.0] and model.policy.num_aborts == 1
    else:
        assert action.tolist() == pytest.approx((3.0 * proposed[0]).tolist()) and model.policy.num_aborts == 0
        assert action[0] != -3.0
    assert model.policy.num_decisions == 1 and model.policy.value_sum == pytest.approx(min(values))


def test_plain_sac_is_the_esac_learner_with_two_critics_and_no_abort():
    config = rl_train.RLConfig(algo="sac", maps="straight", hidden=16)
    model = rl_train.make_model(config, rl_train.make_vec_env(config))
    policy = model.policy
    assert isinstance(policy, esac.ESACPolicy) and policy.abort_threshold is None
    assert len(policy.critic.q_networks) == 2 and policy.critic.n_critics == 2
    assert rl_train.policy_networks(config) == ("actor",)
    _critics_valued(policy, (-1e9, -1e9))  # what would make ESAC brake does not touch SAC
    obs = model.env.reset()
    with torch.no_grad():
        proposed = policy.actor(torch.as_tensor(obs), deterministic=True)
    action, _ = model.predict(obs, deterministic=True)
    assert action[0].tolist() == pytest.approx((3.0 * proposed[0]).tolist()) and policy.num_aborts == 0


def test_a_fixed_c_is_charged_and_the_bound_still_reported():
    env = DriveEnv(map="straight", drive=DriveConfig(max_steps=20))
    bound_run = smbpo.make_smbpo(env, hidden=16, seed=0)
    fixed_run = smbpo.make_smbpo(env, smbpo=smbpo.SMBPOConfig(penalty_c=50.0), hidden=16, seed=0)
    for model in (bound_run, fixed_run):
        model.reward_range = [-1.1, 0.0]
    bound = 1.1 / 0.99**10  # (r_max - r_min) / gamma^H - r_max at gamma 0.99, H 10
    assert bound_run.penalty_bound == fixed_run.penalty_bound == pytest.approx(bound)
    assert bound_run.penalty == pytest.approx(bound) and fixed_run.penalty == 50.0
    # A predicted collision charges -C / (1 - gamma) after the step's reward, whatever V' says.
    target = smbpo.absorbing_target(torch.tensor([[-1.0]]), torch.tensor([[0.0]]), torch.tensor([[0.0]]),
                                    torch.tensor([[1.0]]), 0.99, smbpo.unsafe_value(fixed_run.penalty, 0.99))
    assert target.item() == pytest.approx(-1.0 - 0.99 * 50.0 / 0.01)
    with pytest.raises(ValueError, match="penalty_c"):
        smbpo.SMBPOConfig(penalty_c=-1.0)


def test_the_classifier_rates_on_known_calls():
    predicted = np.array([1, 1, 0, 0, 0, 1, 0, 0], dtype=bool)
    happened = np.array([1, 0, 1, 0, 0, 0, 0, 0], dtype=bool)
    rates = smbpo.classifier_rates(predicted, happened)
    assert rates["false_positive_rate"] == 2 / 6 and rates["true_positive_rate"] == 1 / 2
    assert rates["predicted_share"] == 3 / 8 and rates["collision_share"] == 2 / 8
    assert smbpo.classifier_rates(predicted[3:5], happened[3:5])["true_positive_rate"] is None


def test_the_logs_carry_the_abort_share_the_speed_and_smbpo_s_c_and_classifier(tmp_path):
    base = rl_train.RLConfig(maps="straight", total_steps=90, learning_starts=30, batch=16, hidden=16, n_critics=3,
                             buffer_size=200, max_episode_steps=30, quiet=True, log_seconds=0.0, model_period=20,
                             model_updates=3, model_hidden=16, rollout_batch=4, horizon=2)
    # ESAC with an abort that always brakes: the share is 1 once the policy acts, and the speed falls to 0.
    esac_out = tmp_path / "esac"
    rl_train.train(dataclasses.replace(base, out=str(esac_out), abort_threshold=1e9))
    rows = [json.loads(line) for line in (esac_out / "log.jsonl").read_text().splitlines()]
    judged = [r for r in rows if r["policy_decisions"]]
    assert judged and all(r["abort_share"] == 1.0 and r["pessimistic_value"] < 1e9 for r in judged)
    assert all(r["interval_mean_speed"] >= 0.0 for r in rows if r["interval_mean_speed"] is not None)
    assert not (esac_out / "model_fits.jsonl").exists()

    smbpo_out = tmp_path / "smbpo"
    rl_train.train(dataclasses.replace(base, algo="smbpo", out=str(smbpo_out)))
    rows = [json.loads(line) for line in (smbpo_out / "log.jsonl").read_text().splitlines()]
    learned = [r for r in rows if r.get("penalty_c") is not None]
    assert learned and all(r["penalty_c"] == r["penalty_bound"] > 0 for r in learned)
    assert all(r["abort_share"] is None for r in rows)
    fits = [json.loads(line) for line in (smbpo_out / "model_fits.jsonl").read_text().splitlines()]
    assert len(fits) >= 2 and [f["env_steps"] for f in fits] == sorted(f["env_steps"] for f in fits)
    for fit in fits:
        assert fit["penalty_c"] == pytest.approx(smbpo.penalty(fit["r_max"], fit["r_min"], 0.99, 2))
        assert 0.0 <= fit["fit_false_positive_rate"] <= 1.0
        assert fit["reward_error_safe"] >= 0.0 and fit["reward_std_safe"] > 0.0
        assert 0.0 <= fit["reward_positive_safe"] <= 1.0
    assert all(0.0 <= f["heldout_false_positive_rate"] <= 1.0 for f in fits[1:])  # from the second fit on


@pytest.mark.parametrize("algo", ["sac", "esac"])
def test_a_short_run_on_a_tiny_map_learns_to_drive(algo, tmp_path):
    # A smoke test of learning, not a timing: a few hundred steps of leader train-rl on the straight map
    # with no other road user, then the trained policy, acting deterministically, drives a fresh episode.
    # A policy that stands still (or creeps: under 1 m/s on average) fails it.
    out = tmp_path / algo
    assert cli.main(["train-rl", "--algo", algo, "--maps", "straight", "--crowd", EMPTY, "--total-steps", "600",
                     "--learning-starts", "100", "--hidden", "32", "--batch", "64", "--max-episode-steps", "60",
                     "--buffer-size", "1000", "--n-critics", "3", "--quiet", "--log-seconds", "0",
                     "--out", str(out)]) == 0
    policy = load_policy(algo, out)
    env = DriveEnv(map="straight", crowd={"num_cars": 0, "num_bikes": 0, "num_pedestrians": 0},
                   drive=DriveConfig(max_steps=60))
    obs, _ = env.reset(seed=12345)
    speeds, distance, done = [], 0.0, False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        speeds.append(info["speed"])
        distance += info["distance"]
        done = terminated or truncated
    assert np.mean(speeds) > 1.0 and distance > 20.0
