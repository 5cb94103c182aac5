"""Generator and critic: masking, shapes, and gradients through a frozen critic."""

import numpy as np
import torch

from leader.learning.encoding import encode_belief, encode_obs, intention_mask
from leader.learning.networks import Critic, Generator, NetConfig, masked_softmax
from obs_factory import line, make_obs


def test_masked_softmax_keeps_off_invalid():
    torch.manual_seed(0)
    logits = torch.randn(5, 4, 3) * 50.0
    mask = torch.rand(5, 4, 3) > 0.5
    mask[0, 0] = False
    q = masked_softmax(logits, mask)
    assert torch.all(q[~mask] == 0.0)
    rows = mask.any(-1)
    assert torch.allclose(q.sum(-1)[rows], torch.ones(int(rows.sum())))
    assert torch.all(q.sum(-1)[~rows] == 0.0)


def test_encoding_sizes_and_generator_output():
    cfg = NetConfig(num_slots=4, num_intentions=3, hidden=32)
    obs = make_obs([((20.0, 15.0), -1.57, 4.0, [line((20, 15), (20, -25)), line((20, 15), (-20, 15))])])
    b = np.array([[0.7, 0.3, 0.0]] + [[0, 0, 0]] * 3)
    bz, zz = encode_belief(b, obs), encode_obs(obs)
    assert bz.shape == (cfg.b_dim,) and zz.shape == (cfg.z_dim,)
    assert np.all(np.isfinite(zz))
    gen = Generator(cfg)
    mask = torch.from_numpy(intention_mask(obs))[None]
    q, h = gen(torch.from_numpy(bz)[None], torch.from_numpy(zz)[None], torch.randn(1, cfg.noise_dim),
               mask, gen.initial_state())
    assert q.shape == (1, 4, 3) and h.shape == (1, 32)
    assert torch.all(q[~mask] == 0.0) and torch.allclose(q[0, 0].sum(), torch.tensor(1.0))


def test_generator_learns_to_attend_where_the_critic_is_lowest():
    """A critic fitted to V = 1 - 2 q[0, 2] (value lowest with all attention on
    intention 2 of agent 0), then frozen: minimising C moves G's q there."""
    torch.manual_seed(0)
    cfg = NetConfig(num_slots=2, num_intentions=3, hidden=32, generator_layers=3, critic_layers=2)
    batch = 64
    b = torch.rand(batch, cfg.b_dim)
    z = torch.rand(batch, cfg.z_dim)
    mask = torch.ones(batch, 2, 3, dtype=torch.bool)
    critic = Critic(cfg)
    opt_c = torch.optim.Adam(critic.parameters(), lr=3e-3)
    for _ in range(300):
        q = masked_softmax(torch.randn(batch, 2, 3) * 3.0, mask)
        v, _ = critic(b, z, q, critic.initial_state(batch))
        loss = ((v - (1.0 - 2.0 * q[:, 0, 2])) ** 2).mean()
        opt_c.zero_grad()
        loss.backward()
        opt_c.step()
    assert loss.item() < 0.02
    for p in critic.parameters():
        p.requires_grad_(False)
    gen = Generator(cfg)
    opt_g = torch.optim.Adam(gen.parameters(), lr=1e-3)
    q0, _ = gen(b, z, torch.randn(batch, cfg.noise_dim), mask, gen.initial_state(batch))
    for _ in range(150):
        q, _ = gen(b, z, torch.randn(batch, cfg.noise_dim), mask, gen.initial_state(batch))
        v, _ = critic(b, z, q, critic.initial_state(batch))
        opt_g.zero_grad()
        v.mean().backward()
        opt_g.step()
    q1, _ = gen(b, z, torch.randn(batch, cfg.noise_dim), mask, gen.initial_state(batch))
    assert q0[:, 0, 2].mean() < 0.5
    assert q1[:, 0, 2].mean() > 0.9
