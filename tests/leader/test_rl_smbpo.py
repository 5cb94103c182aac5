"""SMBPO: the penalty C and the absorbing target by hand, the dynamics ensemble on a known linear system,
imagined rollouts that stop at a collision, and a tiny run that trains, checkpoints and resumes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from leader.rl import smbpo
from leader.rl import train as rl_train

TINY = rl_train.RLConfig(algo="smbpo", maps="straight", total_steps=120, learning_starts=40, batch=16, hidden=16,
                         buffer_size=300, max_episode_steps=30, quiet=True, log_seconds=0.0, model_period=40,
                         model_updates=5, model_hidden=16, rollout_batch=4, horizon=3)


def test_the_penalty_and_the_absorbing_value_by_hand():
    # r_max = 0, r_min = -1.1, gamma = 0.9, H = 2: C = 1.1 / 0.81 - 0 = 1.358..., V = -C / 0.1.
    c = smbpo.penalty(0.0, -1.1, 0.9, 2)
    assert c == pytest.approx(1.1 / 0.81)
    assert smbpo.unsafe_value(c, 0.9) == pytest.approx(-13.580246913580247)
    # r_max = 1, r_min = -1, gamma = 0.5, H = 1: C = 2 / 0.5 - 1 = 3, V = -6.
    assert smbpo.penalty(1.0, -1.0, 0.5, 1) == 3.0 and smbpo.unsafe_value(3.0, 0.5) == -6.0
    with pytest.raises(ValueError, match="r_min"):
        smbpo.penalty(-1.0, 0.0, 0.9, 10)

    rewards = torch.tensor([[1.0], [1.0], [-2.0], [0.5]])
    next_v = torch.tensor([[10.0], [10.0], [10.0], [10.0]])
    dones = torch.tensor([[0.0], [1.0], [0.0], [1.0]])
    unsafe = torch.tensor([[0.0], [0.0], [1.0], [1.0]])
    target = smbpo.absorbing_target(rewards, next_v, dones, unsafe, 0.5, -6.0)
    # safe: r + gamma (1 - done) V'; into an unsafe state: r + gamma * V_unsafe, whatever V' and done say.
    assert target[:, 0].tolist() == [6.0, 1.0, -5.0, -2.5]


def test_the_ensemble_fits_a_known_linear_system(one_thread):
    rng = np.random.default_rng(0)
    d, a, n = 3, 1, 2000
    drift = np.array([[0.1, 0.0, -0.2], [0.0, 0.05, 0.1], [0.2, -0.1, 0.0]], dtype=np.float32)
    push = np.array([[0.5, -0.3, 0.2]], dtype=np.float32)
    obs = rng.uniform(-1, 1, (n, d)).astype(np.float32)
    act = rng.uniform(-1, 1, (n, a)).astype(np.float32)
    nxt = obs + obs @ drift + act @ push + 0.01 * rng.standard_normal((n, d)).astype(np.float32)
    rew = (obs[:, :1] - 0.5 * act).astype(np.float32)
    torch.manual_seed(0)
    model = smbpo.DynamicsEnsemble(d, a, num_members=5, hidden=32)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    nll = model.fit((obs, act, nxt, rew), 1500, 128, opt, np.random.default_rng(1))
    assert np.mean(nll[-50:]) < np.mean(nll[:50]) - 2.0  # nats per value
    test_obs = torch.as_tensor(rng.uniform(-0.8, 0.8, (200, d)), dtype=torch.float32)
    test_act = torch.as_tensor(rng.uniform(-0.8, 0.8, (200, a)), dtype=torch.float32)
    with torch.no_grad():
        mean, logvar = model(test_obs, test_act)
    want_delta = test_obs @ torch.as_tensor(drift) + test_act @ torch.as_tensor(push)
    want_reward = test_obs[:, :1] - 0.5 * test_act
    for member in range(5):
        assert torch.allclose(mean[member, :, :d], want_delta, atol=0.05)
        assert torch.allclose(mean[member, :, d:], want_reward, atol=0.05)
    assert float(logvar.max()) < float(model.max_logvar.detach().max()) + 1e-6


def test_imagined_rollouts_stop_at_a_collision_and_carry_the_absorbing_value():
    # A known system: x grows by 1 a step; x >= 3 is a collision. Starts 0, 1.5, -10: the second
    # collides at its second step, the first at its third, and nothing is imagined beyond.
    start = torch.tensor([[0.0], [1.5], [-10.0]])
    members_seen = []

    def step(obs, actions, members):
        members_seen.append(members)
        return obs + 1.0, -torch.ones(len(obs))

    batch = smbpo.imagine(start, 5, act=lambda o: torch.zeros(len(o), 1), step=step,
                          is_unsafe=lambda o: o[:, 0] >= 3.0, num_members=5, generator=torch.Generator().manual_seed(0))
    lengths = [len(m) for m in members_seen]
    assert lengths == [3, 3, 2, 1, 1]  # the second start leaves after step 2, the first after step 3
    assert batch.unsafe.tolist().count(True) == 2
    assert batch.next_obs[batch.unsafe, 0].tolist() == [3.5, 3.0]
    assert all(int(m.max()) < 5 for m in members_seen)
    # The unsafe transitions' targets are the absorbing one; the others bootstrap.
    value_unsafe = smbpo.unsafe_value(smbpo.penalty(-1.0, -1.0, 0.9, 5), 0.9)
    target = smbpo.absorbing_target(batch.rewards[:, None], torch.full((len(batch.obs), 1), 7.0),
                                    torch.zeros(len(batch.obs), 1), batch.unsafe[:, None].float(), 0.9, value_unsafe)
    assert torch.allclose(target[batch.unsafe, 0], torch.tensor(-1.0 + 0.9 * value_unsafe))
    assert torch.allclose(target[~batch.unsafe, 0], torch.tensor(-1.0 + 0.9 * 7.0))


def test_a_tiny_run_trains_checkpoints_and_resumes(tmp_path):
    out = tmp_path / "run"
    config = dataclasses.replace(TINY, out=str(out))
    counters = rl_train.train(config)
    assert counters["env_steps"] == 120 and counters["updates"] > 50
    assert (out / "last.pt").is_file() and any((out / "tb").iterdir())

    saved = rl_train.RLTrainer(rl_train.resolve_config(dict(out=str(out), resume=True, quiet=True)))
    model = saved.model
    assert isinstance(model, smbpo.SMBPO) and saved.counters == counters
    assert model.last_model_fit is not None and model.reward_range[0] <= model.reward_range[1]
    assert model.penalty > 0
    fresh = rl_train.make_model(config, rl_train.make_vec_env(config))
    assert any(not torch.equal(a, b) for a, b in zip(model.dynamics.state_dict().values(),
                                                      fresh.dynamics.state_dict().values()))
    saved.log_files.close()
    saved.env.close()

    more = rl_train.train(rl_train.resolve_config(dict(out=str(out), resume=True, total_steps=160, quiet=True)))
    assert more["env_steps"] == 160 and more["updates"] > counters["updates"]

    # The evaluation's planner smbpo drives this run's policy.
    from leader.rl.env import DriveEnv
    from leader.rl.policy import load_smbpo

    policy = load_smbpo(checkpoint=out)
    obs, _ = DriveEnv(map="straight").reset(seed=0)
    action = policy.act(obs)
    assert action.shape == (1,) and -3.0 <= float(action[0]) <= 3.0
