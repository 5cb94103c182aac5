"""The warm start: during warm-up, G's own q learns to imitate DESPOT-TTC's on the replay states."""

import numpy as np
import torch

from leader.attention import TTCAttention
from leader.learning import actors as actors_mod
from leader.learning.learner import Learner, LearnerConfig
from leader.learning.networks import NetConfig
from leader.learning.replay import ReplayBuffer

NET = NetConfig(hidden=32, generator_layers=2, critic_layers=2, noise_dim=4, mix=0.3)
# Below this KL(TTC || q_G) [nats] an agent's q_G is within 0.1 of TTC's q in total variation
# (Pinsker: TV <= sqrt(KL / 2)), a tenth of the whole range, on every intention together.
KL_CLOSE = 0.02


def kl(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Per agent KL(p || q) over the last axis [nats]; p = 0 terms count for nothing."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(p > 0, p * np.log(p / np.maximum(q, 1e-30)), 0.0).sum(-1)


def own_q(learner: Learner, s: dict) -> np.ndarray:
    t = {k: torch.from_numpy(v) for k, v in s.items()}
    with torch.no_grad():
        q, _ = learner.generator.own(t["b"], t["z"], torch.zeros(len(t["b"]), NET.noise_dim), t["mask"], t["h_gen"])
    return q.numpy()


def test_warm_start_fits_the_generator_to_ttc_on_stored_states():
    torch.manual_seed(0)
    # Seed 3: on the crowd that follows in its lane, seed 2's episode met 9 agents where TTC's q is sharp,
    # one short of what the fit below needs to mean something; seed 3's meets 20.
    spec = actors_mod.ActorSpec(maps=("magic",), split="train", trials=5, max_episode_steps=30, net=NET, seed=3)
    actor = actors_mod.PlannerActor(spec, 0)
    s = actor.run(num_steps=29, warmup=True).samples
    # the actor stores TTC's q at warm-up steps: the warm start's target
    last = actor.episode.records[-1]
    np.testing.assert_allclose(s["q_ttc"][-1], TTCAttention()(last.belief, last.obs), rtol=1e-6)
    end = actor.run(num_steps=1, warmup=True)
    assert end.at_boundary
    s = {k: np.concatenate([v, end.samples[k]]) for k, v in s.items()}
    assert len(s["value"]) == 30
    # an episode after warm-up has no target
    assert np.all(actor.run(num_steps=1, warmup=False).samples["q_ttc"] == 0.0)
    mask, target = s["mask"], s["q_ttc"]
    contested = mask.sum(-1) >= 2
    uniform = np.where(mask, 1.0 / np.maximum(mask.sum(-1, keepdims=True), 1), 0.0)
    # the agents where TTC's q says something (far from uniform): the ones the warm start must get right
    sharp = contested & (kl(target, uniform) > 0.1)
    assert sharp.sum() >= 10

    learner = Learner(NET, LearnerConfig(warm_start="ttc", lr_generator=1e-3, batch=32), seed=0)
    replay = ReplayBuffer(100, NET.b_dim, NET.z_dim, 20, 6, NET.hidden)
    replay.add_batch(s)
    before = kl(target, own_q(learner, s))
    assert before[sharp].mean() > 0.1
    rng = np.random.default_rng(0)
    gen0 = [p.detach().clone() for p in learner.generator.parameters()]
    for _ in range(300):
        out = learner.update(replay.sample(32, rng), train_generator=False)
    assert "warm_start_loss" in out and "generator_loss" not in out
    after = kl(target, own_q(learner, s))
    assert after[contested].mean() < KL_CLOSE / 4 and after[contested].mean() < before[contested].mean() / 4
    assert after[sharp].mean() < KL_CLOSE
    assert any(not torch.equal(a, b) for a, b in zip(gen0, learner.generator.parameters()))


def test_no_warm_start_leaves_the_generator_alone_in_warm_up():
    torch.manual_seed(0)
    learner = Learner(NET, LearnerConfig(), seed=0)
    replay = ReplayBuffer(10, NET.b_dim, NET.z_dim, 20, 6, NET.hidden)
    rng = np.random.default_rng(1)
    mask = np.ones((10, 20, 6), bool)
    replay.add_batch(dict(b=rng.random((10, NET.b_dim)).astype(np.float32),
                          z=rng.random((10, NET.z_dim)).astype(np.float32), mask=mask,
                          q=np.full((10, 20, 6), 1 / 6, np.float32), value=rng.random(10).astype(np.float32),
                          h_gen=np.zeros((10, NET.hidden), np.float32), h_critic=np.zeros((10, NET.hidden), np.float32)))
    gen0 = [p.detach().clone() for p in learner.generator.parameters()]
    assert set(learner.update(replay.sample(4, rng), train_generator=False)) == {"critic_loss"}
    assert all(torch.equal(a, b) for a, b in zip(gen0, learner.generator.parameters()))


def _belief_batch(rng, n=64):
    """Samples whose b is far from uniform on every agent: the warm start's target when it imitates b."""
    m = NET.num_intentions
    b = rng.dirichlet(np.full(m, 0.3), size=(n, NET.num_slots)).astype(np.float32).reshape(n, -1)
    flags = np.ones((n, NET.b_dim - b.shape[1]), np.float32)  # every agent and intention valid
    mask = np.ones((n, NET.num_slots, m), bool)
    return dict(b=np.concatenate([b, flags], axis=1), z=rng.random((n, NET.z_dim)).astype(np.float32), mask=mask,
                q=np.full((n, NET.num_slots, m), 1 / m, np.float32), value=rng.random(n).astype(np.float32),
                h_gen=np.zeros((n, NET.hidden), np.float32), h_critic=np.zeros((n, NET.hidden), np.float32))


def test_the_warm_start_takes_its_own_learning_rate_and_leaves_the_games():
    rng = np.random.default_rng(3)
    s = _belief_batch(rng)
    target = s["b"][:, :NET.num_slots * NET.num_intentions].reshape(len(s["b"]), NET.num_slots, -1)
    fits = {}
    for lr in (None, 1e-3):
        torch.manual_seed(0)
        learner = Learner(NET, LearnerConfig(warm_start="belief", lr_generator=1e-4, lr_warm_start=lr, batch=64),
                          seed=0)
        for _ in range(300):
            learner.update(s, train_generator=False)
        fits[lr] = kl(target, own_q(learner, s)).mean()
        assert all(g["lr"] == 1e-4 for g in learner.opt_generator.param_groups)
    # At the game's rate the same updates leave q far from b (0.70 nats when written); at the warm
    # start's own rate, more than twice as close (0.30).
    assert fits[1e-3] < fits[None] / 2
    with np.testing.assert_raises(ValueError):
        LearnerConfig(lr_warm_start=0.0)
