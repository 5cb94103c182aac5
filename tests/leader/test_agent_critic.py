"""The per-agent critic (NetConfig.critic = "agents") and the critic's paired loss (LearnerConfig.pair_weight)."""

import numpy as np
import pytest
import torch

from leader.learning.encoding import AGENT_FEATURES, EGO_FEATURES
from leader.learning.learner import Learner, LearnerConfig
from leader.learning.networks import Critic, NetConfig, slot_features, slot_features_dim
from leader.learning.train import LEGACY, TrainConfig

N, M = 3, 4
NET = NetConfig(num_slots=N, num_intentions=M, hidden=24, noise_dim=2, generator_layers=2, critic_layers=2,
                critic="agents")


def rows(rng: np.random.Generator, num: int, observed=(True, True, False), net: NetConfig = NET):
    """Encoded b, z and q of ``num`` random states: slots observed as given, every intention valid."""
    seen = np.array(observed)
    belief = rng.dirichlet(np.ones(M), size=(num, N)) * seen[None, :, None]
    valid = np.broadcast_to(seen[None, :, None], (num, N, M)).astype(np.float32)
    parts = [belief.reshape(num, -1), valid.reshape(num, -1)]
    if net.num_behaviours:
        parts.append((rng.dirichlet(np.ones(net.num_behaviours), size=(num, N)) * seen[None, :, None])
                     .reshape(num, -1))
    b = np.concatenate(parts, axis=1).astype(np.float32)
    z = rng.random((num, net.z_dim)).astype(np.float32)
    agents = z[:, EGO_FEATURES:EGO_FEATURES + N * AGENT_FEATURES].reshape(num, N, AGENT_FEATURES)
    agents[..., 0] = seen  # the agent block's valid flag
    agents *= seen[None, :, None]
    q = rng.dirichlet(np.ones(net.q_width), size=(num, N)) * seen[None, :, None]
    return torch.from_numpy(b), torch.from_numpy(z), torch.from_numpy(q.astype(np.float32))


def test_a_q_difference_is_a_sum_of_the_agents_terms_and_an_empty_slot_adds_nothing():
    torch.manual_seed(0)
    critic = Critic(NET)
    b, z, q = rows(np.random.default_rng(0), 6)
    h = torch.randn(6, NET.hidden)
    with torch.no_grad():
        v, h1 = critic(b, z, q, h)
        q2 = q.clone()
        q2[:, 1] = q[:, 1].flip(-1)  # agent 1's attention changed, the others kept
        v2, h2 = critic(b, z, q2, h)
        terms, terms2 = critic.agent_terms(b, z, q), critic.agent_terms(b, z, q2)
        q3 = q.clone()
        q3[:, 2] = 0.7  # the empty slot
        v3, _ = critic(b, z, q3, h)
    torch.testing.assert_close(v2 - v, (terms2 - terms).sum(-1))
    torch.testing.assert_close(terms2[:, [0, 2]], terms[:, [0, 2]])
    assert torch.all(terms[:, 2] == 0.0)
    torch.testing.assert_close(v3, v)
    # the GRU state is the state's alone: q does not reach it
    torch.testing.assert_close(h2, h1)


@pytest.mark.parametrize("behaviours", [0, 3])
def test_slot_features_read_each_slot_from_its_own_blocks(behaviours):
    net = NetConfig(num_slots=N, num_intentions=M, hidden=8, critic="agents", num_behaviours=behaviours)
    b, z, q = rows(np.random.default_rng(1), 4, net=net)
    x, observed = slot_features(net, b, z, q)
    assert x.shape == (4, N, slot_features_dim(net))
    np.testing.assert_array_equal(observed.numpy(), np.broadcast_to([1.0, 1.0, 0.0], (4, N)))
    # the same slot's features from the same slot's blocks, wherever the slot sits
    perm = [2, 0, 1]
    zp = z.clone()
    start = EGO_FEATURES
    agents = z[:, start:start + N * AGENT_FEATURES].reshape(4, N, -1)
    zp[:, start:start + N * AGENT_FEATURES] = agents[:, perm].reshape(4, -1)
    rest = z[:, start + N * AGENT_FEATURES:].reshape(4, N, -1)
    zp[:, start + N * AGENT_FEATURES:] = rest[:, perm].reshape(4, -1)
    bp = torch.cat([b[:, :N * M].reshape(4, N, M)[:, perm].reshape(4, -1),
                    b[:, N * M:2 * N * M].reshape(4, N, M)[:, perm].reshape(4, -1)]
                   + ([b[:, 2 * N * M:].reshape(4, N, -1)[:, perm].reshape(4, -1)] if behaviours else []), dim=1)
    xp, _ = slot_features(net, bp, zp, q[:, perm])
    torch.testing.assert_close(xp, x[:, perm])


def test_bad_critic_options_are_refused():
    with pytest.raises(ValueError, match="critic must be one of flat, agents"):
        NetConfig(critic="deep")
    with pytest.raises(ValueError, match="critic must be one of"):
        TrainConfig(critic="deep")
    with pytest.raises(ValueError, match="pair_weight"):
        LearnerConfig(pair_weight=-1.0)
    with pytest.raises(ValueError, match="pair_weight"):
        TrainConfig(pair_weight=float("nan"))
    # runs saved before these options resume with the paper's critic and no paired loss
    assert LEGACY["critic"] == "flat" and LEGACY["pair_weight"] == 0.0
    assert NetConfig().critic == "flat"  # every checkpoint before it


def extra_rows(rng, num, q_real_zero=()):
    b, z, q = rows(rng, num)
    _, _, q_real = rows(rng, num)
    q_real = q_real.numpy()
    q_real[list(q_real_zero)] = 0.0
    value = rng.normal(size=num).astype(np.float32) * 10
    return dict(b=b.numpy(), z=z.numpy(), q=q.numpy(), mask=np.ones((num, N, M), bool), value=value,
                h_gen=np.zeros((num, NET.hidden), np.float32), h_critic=rng.normal(size=(num, NET.hidden))
                .astype(np.float32), q_real=q_real, value_real=rng.normal(size=num).astype(np.float32) * 10)


def test_the_paired_loss_is_the_q_difference_error_over_rows_with_a_real_plan():
    learner = Learner(NET, LearnerConfig(pair_weight=2.0, value_scale=10.0), seed=0)
    extra = extra_rows(np.random.default_rng(2), 8, q_real_zero=(1, 5))
    t = {k: torch.from_numpy(v) for k, v in extra.items()}
    with torch.no_grad():
        v_alt, _ = learner.critic(t["b"], t["z"], t["q"], t["h_critic"])
        v_real, _ = learner.critic(t["b"], t["z"], t["q_real"], t["h_critic"])
        got = learner.pair_loss(extra)
    keep = [0, 2, 3, 4, 6, 7]
    want = torch.mean(((v_alt - v_real) - (t["value"] - t["value_real"]) / 10.0)[keep] ** 2)
    torch.testing.assert_close(got, want)
    # the same from the agents' terms the caller has already
    with torch.no_grad():
        given = learner.pair_loss(extra, learner.critic.agent_terms(t["b"], t["z"], t["q"]).sum(-1))
    torch.testing.assert_close(given, want)
    # off, or no row with a real plan: no term
    assert Learner(NET, LearnerConfig(), seed=0).pair_loss(extra) is None
    none = dict(extra, q_real=np.zeros_like(extra["q_real"]))
    assert learner.pair_loss(none) is None
    flat = Learner(NetConfig(**{**NET.__dict__, "critic": "flat"}), LearnerConfig(pair_weight=1.0), seed=0)
    with torch.no_grad():
        fa, _ = flat.critic(t["b"], t["z"], t["q"], t["h_critic"])
        fr, _ = flat.critic(t["b"], t["z"], t["q_real"], t["h_critic"])
        torch.testing.assert_close(flat.pair_loss(extra),
                                   torch.mean(((fa - fr) - (t["value"] - t["value_real"]) / 10.0)[keep] ** 2))
    # an update reports it beside the value loss
    batch = {k: v for k, v in extra_rows(np.random.default_rng(3), 8).items() if k not in ("q_real", "value_real")}
    out = learner.update(batch, train_generator=False, critic_extra=extra)
    assert out["pair_loss"] > 0 and "critic_loss" in out


def test_the_per_agent_critic_with_the_paired_loss_recovers_noisy_q_differences():
    """V-hat = a large state level + sum_i w_i(z) q_i[0] + noise common to a pair (shared random numbers)
    + noise of its own. Fitted on pairs (a row and its real plan), the per-agent critic's q-differences
    follow the true ones on new states."""
    torch.manual_seed(0)
    rng = np.random.default_rng(4)
    net = NET
    learner = Learner(net, LearnerConfig(lr_critic=3e-3, pair_weight=1.0, batch=128), seed=0)

    def weight(z):
        agents = z[:, EGO_FEATURES:EGO_FEATURES + N * AGENT_FEATURES].reshape(len(z), N, AGENT_FEATURES)
        return 30.0 * (agents[..., 1] - 0.5) * agents[..., 0]  # per agent, from its own block

    def draw(num):
        b, z, q = (x.numpy() for x in rows(rng, num))
        _, _, q_real = (x.numpy() for x in rows(rng, num))
        level = 200.0 * z[:, 0] + rng.normal(size=num) * 20.0
        w = weight(z)
        value = level + (w * q[..., 0]).sum(-1) + rng.normal(size=num) * 3.0
        value_real = level + (w * q_real[..., 0]).sum(-1) + rng.normal(size=num) * 3.0
        h = np.zeros((num, net.hidden), np.float32)
        return dict(b=b, z=z, q=q, mask=np.ones((num, N, M), bool), value=value.astype(np.float32), h_gen=h,
                    h_critic=h, q_real=q_real, value_real=value_real.astype(np.float32))

    for _ in range(500):
        extra = draw(128)
        batch = {k: v for k, v in draw(128).items() if k not in ("q_real", "value_real")}
        learner.update(batch, train_generator=False, critic_extra=extra)
    test = draw(400)
    t = {k: torch.from_numpy(v) for k, v in test.items()}
    with torch.no_grad():
        h0 = torch.zeros(400, net.hidden)
        diff = (learner.critic(t["b"], t["z"], t["q"], h0)[0] - learner.critic(t["b"], t["z"], t["q_real"], h0)[0])
    true = (weight(test["z"]) * (test["q"][..., 0] - test["q_real"][..., 0])).sum(-1)
    assert np.corrcoef(diff.numpy() * 10.0, true)[0, 1] > 0.9
