"""The generator and critic over the agents' behaviours as well as their intentions
(``NetConfig.num_behaviours``): the networks, the synthetic minimax, the actors and the checkpoint."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from leader.driving.model import NUM_BEHAVIOURS
from leader.learning import actors as actors_mod
from leader.learning import train as train_mod
from leader.learning.learned_attention import LearnedAttention
from leader.learning.learner import Learner, LearnerConfig, load_generator
from leader.learning.networks import Generator, NetConfig

N, M, B = 2, 3, NUM_BEHAVIOURS
NET = NetConfig(num_slots=N, num_intentions=M, hidden=32, noise_dim=4, generator_layers=2, critic_layers=2,
                num_behaviours=B)
# Agent 1 has an invalid intention; both are observed, so all their behaviours are valid.
MASK = np.array([[True, True, True, True, True, True], [True, True, False, True, True, True]])
# The best q: a known attention over the intentions and a proposal that nearly always samples agent
# 0's inattentive hypothesis and agent 1's yielding one (the synthetic value is lowest there).
Q_STAR = np.array([[0.6, 0.3, 0.1, 0.05, 0.9, 0.05], [0.2, 0.8, 0.0, 0.9, 0.05, 0.05]])
SCALE = 20.0


def states(rng, num):
    """Encoded b (belief, valid flags, behaviour belief) and z, random."""
    belief = np.where(MASK[:, :M], rng.dirichlet(np.ones(M), size=(num, N)), 0.0)
    belief /= belief.sum(-1, keepdims=True)
    beh = rng.dirichlet(np.ones(B), size=(num, N))
    b = np.concatenate([belief.reshape(num, -1), np.broadcast_to(MASK[:, :M].ravel(), (num, N * M)),
                        beh.reshape(num, -1)], axis=1)
    return b.astype(np.float32), rng.random((num, NET.z_dim)).astype(np.float32)


def attentions(rng, num):
    """q's over each agent's simplex of valid intentions and, apart, over its behaviours."""
    conc = rng.choice([0.3, 1.0, 3.0], size=(num, 1, 1))
    q = np.where(MASK, rng.gamma(np.broadcast_to(conc, (num, N, M + B))), 0.0)
    q[..., :M] /= q[..., :M].sum(-1, keepdims=True)
    q[..., M:] /= q[..., M:].sum(-1, keepdims=True)
    return q.astype(np.float32)


def true_value(b, q):
    return 5.0 * b[:, 0] - 3.0 * b[:, -1] + SCALE * ((q - Q_STAR) ** 2).sum(axis=(1, 2))


def generator_q(learner, b, z):
    return attention_of(learner.generator, b, z)


def attention_of(generator, b, z):
    mask = torch.from_numpy(np.broadcast_to(MASK, (len(b), N, M + B)).copy())
    with torch.no_grad():
        q, _ = generator(torch.from_numpy(b), torch.from_numpy(z), torch.zeros(len(b), NET.noise_dim), mask,
                         generator.initial_state(len(b)))
    return q.numpy()


def test_the_generator_gives_one_distribution_over_intentions_and_one_over_behaviours():
    rng = np.random.default_rng(1)
    b, z = states(rng, 16)
    belief = NET.belief_q(torch.from_numpy(b)).numpy()
    for mix in (0.0, 0.3):
        q = attention_of(Generator(dataclasses.replace(NET, mix=mix)), b, z)
        assert q.shape == (16, N, M + B)
        assert np.all(q[:, ~MASK] == 0.0)
        np.testing.assert_allclose(q[..., :M].sum(-1), 1.0, rtol=1e-6)
        np.testing.assert_allclose(q[..., M:].sum(-1), 1.0, rtol=1e-6)
        # The defensive mixture holds for each group: every weight b / q is at most 1 / mix.
        assert np.all(q[:, MASK] >= mix * belief[:, MASK] - 1e-6)
    assert NET.b_dim == 2 * N * M + N * B and NET.q_dim == N * (M + B)
    np.testing.assert_array_equal(belief[..., M:], b[:, 2 * N * M:].reshape(-1, N, B))


def test_critic_recovers_behaviour_differences_and_the_generator_moves_to_the_best_proposal(one_thread):
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    learner = Learner(NET, LearnerConfig(lr_critic=3e-3, lr_generator=1e-3, batch=128), seed=0)
    b, z = states(rng, 512)

    def draw(train_generator):
        idx = rng.integers(0, len(b), size=128)
        q = attentions(rng, 128)
        zeros = np.zeros((128, NET.hidden), np.float32)
        batch = dict(b=b[idx], z=z[idx], mask=np.broadcast_to(MASK, (128, N, M + B)).copy(), q=q,
                     value=true_value(b[idx], q).astype(np.float32), h_gen=zeros, h_critic=zeros)
        return learner.update(batch, train_generator)

    for _ in range(1000):
        draw(False)
    hb, hz = states(rng, 400)
    q1, q2 = attentions(rng, 400), attentions(rng, 400)
    # Differences in the behaviour proposals alone (same intention attention).
    q2[..., :M] = q1[..., :M]
    with torch.no_grad():
        def critic(q):
            v, _ = learner.critic(torch.from_numpy(hb), torch.from_numpy(hz), torch.from_numpy(q),
                                  learner.critic.initial_state(len(hb)))
            return v.numpy() * learner.config.value_scale
        got = critic(q1) - critic(q2)
    want = true_value(hb, q1) - true_value(hb, q2)
    assert np.corrcoef(want, got)[0, 1] > 0.85

    def distance(q):
        return float(np.sqrt(((q[..., M:] - Q_STAR[..., M:]) ** 2).sum(axis=(1, 2))).mean())

    start = distance(generator_q(learner, hb, hz))
    for _ in range(200):
        draw(True)
    q = generator_q(learner, hb, hz)
    end = distance(q)
    assert start > 0.5 and end < 0.3 * start
    # Each agent's most proposed behaviour is the best one, at every held-out state.
    assert np.all(q[..., M:].argmax(-1) == Q_STAR[..., M:].argmax(-1))


SPEC_NET = NetConfig(hidden=16, generator_layers=2, critic_layers=2, noise_dim=4, num_behaviours=B)
SPEC = actors_mod.ActorSpec(maps=("straight",), split="train", trials=5, max_episode_steps=8, net=SPEC_NET, seed=5,
                            counterfactual_every=2, holdout_every=2, holdout_replans=2)


def weights(net):
    learner = Learner(net, LearnerConfig(), seed=0)
    return {f"{name}.{k}": v.numpy().copy() for name, m in (("generator", learner.generator),
                                                           ("critic", learner.critic))
            for k, v in m.state_dict().items()}


def test_actors_plan_with_the_generators_behaviour_proposal_and_record_both():
    actor = actors_mod.PlannerActor(SPEC, 0)
    res = actor.run(num_steps=6, warmup=False, weights=weights(SPEC_NET), version=1)
    s = res.samples
    width = SPEC_NET.num_intentions + B
    assert s["q"].shape[1:] == (20, width) and s["mask"].shape[1:] == (20, width)
    assert s["b"].shape[1] == SPEC_NET.b_dim
    assert np.all(s["q"][~s["mask"]] == 0.0)
    valid = s["mask"][..., -1]
    np.testing.assert_allclose(s["q"][..., -B:].sum(-1)[valid], 1.0, rtol=1e-5)
    # The planner drew the behaviours from the generator's proposal, and the episode recorded it:
    # every sample's q is one of the episode's decisions' (held-out decisions are not samples).
    recorded = [actors_mod.joint_q(r) for r in actor.episode.records]
    assert all(r.behaviour is not None for r in actor.episode.records)
    for q in s["q"]:
        assert any(np.allclose(q, r, rtol=1e-6, atol=1e-7) for r in recorded)
    # Counterfactual alternatives and held-out groups carry a behaviour proposal too.
    assert len(res.counterfactual["q"]) + len(res.heldout["q"]) > 0
    for part in (res.counterfactual, res.heldout):
        if len(part["q"]):
            assert part["q"].shape[1:] == (20, width) and np.isfinite(part["value"]).all()
    # Warm-up (an episode started in warm-up): uniform over intentions, the behaviour belief as the
    # behaviour proposal.
    assert actor.run(num_steps=8, warmup=False).at_boundary
    warm = actor.run(num_steps=2, warmup=True)
    q, mask = warm.samples["q"], warm.samples["mask"]
    beh_belief = warm.samples["b"][:, -20 * B:].reshape(-1, 20, B)
    on = mask[..., -1]
    np.testing.assert_allclose(q[..., -B:][on], beh_belief[on] / beh_belief[on].sum(-1, keepdims=True), rtol=1e-5)


def test_a_checkpoint_over_behaviours_loads_as_such_and_attends_over_both():
    learner = Learner(SPEC_NET, LearnerConfig(), seed=2)
    gen = load_generator(learner.tensors(), learner.meta())
    assert gen.config.num_behaviours == B
    old_meta = learner.meta()
    old_meta["net"] = {k: v for k, v in old_meta["net"].items() if k != "num_behaviours"}
    plain = Learner(dataclasses.replace(SPEC_NET, num_behaviours=0), LearnerConfig(), seed=2)
    assert load_generator(plain.tensors(), old_meta).config.num_behaviours == 0  # checkpoints before it
    attention = LearnedAttention(gen, seed=1, deterministic=True)
    assert attention.behaviour_q is not None
    from leader.driving.loop import DriveConfig, Episode
    from sim2d.scene import project_scene

    scene = project_scene("straight")
    ep = Episode(scene, scene.route(0, "train"), attention, DriveConfig(max_steps=3).with_trials(5), seed=3)
    rec = ep.step()
    assert rec.behaviour is not None and rec.behaviour[1].shape == (20, B)
    with pytest.raises(ValueError, match="attend"):
        attention(rec.belief, rec.obs)
    assert LearnedAttention(plain.generator).behaviour_q is None


def test_train_config_turns_the_behaviours_on():
    assert train_mod.TrainConfig().net().num_behaviours == 0
    assert train_mod.TrainConfig(behaviours=True).net().num_behaviours == B
    assert train_mod.LEGACY["behaviours"] is False


def test_the_critic_diagnosis_reads_a_checkpoint_over_behaviours(tmp_path):
    """``leader eval --diagnose critic`` replans the decisions of a generator over behaviours too, the
    hand-made q's with the behaviour belief as their proposal."""
    import json

    from leader.learning.checkpoint import save_checkpoint
    from leader_cli.commands import eval as eval_cmd

    net = dataclasses.replace(SPEC_NET, num_slots=20, num_intentions=6)
    learner = Learner(net, LearnerConfig(), seed=4)
    checkpoint = save_checkpoint(tmp_path / "beh.pt", learner.tensors(), learner.meta())
    out = tmp_path / "diag"
    rc = eval_cmd.main(["--diagnose", "critic", "--checkpoint", str(checkpoint), "--runs", "1", "--steps", "4",
                        "--every", "2", "--trials", "5", "--maps", "straight", "--no-progress", "--out", str(out)])
    assert rc == 0
    summary = json.loads((out / "critic_check.json").read_text())["planners"][0]
    assert summary["decisions"] == 2
    raw = np.load(out / "critic_check.npz")
    assert np.isfinite(raw["planner"]).all() and np.isfinite(raw["critic"]).all()
