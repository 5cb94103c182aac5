"""The warm start beside counterfactual decisions and the gate: which rows carry q_ttc, when G steps,
what an old run resumes with."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from leader.learning import train as train_mod
from leader.learning.learner import Learner, LearnerConfig
from leader.learning.networks import NetConfig
from leader.learning.replay import FIELDS, ReplayBuffer

NET = NetConfig(num_slots=2, num_intentions=3, hidden=8, generator_layers=1, critic_layers=1, noise_dim=2, mix=0.3)


def rows(n, rng, q_ttc=True):
    out = dict(b=rng.random((n, NET.b_dim)).astype(np.float32), z=rng.random((n, NET.z_dim)).astype(np.float32),
               mask=np.ones((n, 2, 3), bool), q=np.full((n, 2, 3), 1 / 3, np.float32),
               value=rng.random(n).astype(np.float32), h_gen=np.zeros((n, 8), np.float32),
               h_critic=np.zeros((n, 8), np.float32))
    if q_ttc:
        out["q_ttc"] = rng.random((n, 2, 3)).astype(np.float32)
    return out


def test_only_the_on_policy_buffer_keeps_q_ttc():
    rng = np.random.default_rng(0)
    on = ReplayBuffer(4, NET.b_dim, NET.z_dim, 2, 3, 8)
    cf = ReplayBuffer(4, NET.b_dim, NET.z_dim, 2, 3, 8, prefix="cf_replay", optional=())
    batch = rows(3, rng)
    on.add_batch(batch)
    cf.add_batch(batch)
    np.testing.assert_array_equal(on.rows()["q_ttc"], batch["q_ttc"])
    assert set(cf.rows()) == set(FIELDS)
    # a checkpoint from before the warm start: q_ttc reads as zeros
    old = {k: v for k, v in on.state_dict().items() if "q_ttc" not in k}
    again = ReplayBuffer(4, NET.b_dim, NET.z_dim, 2, 3, 8)
    again.load_state_dict(old)
    assert len(again) == 3 and not again.rows()["q_ttc"].any()
    with pytest.raises(ValueError, match="optional"):
        ReplayBuffer(4, NET.b_dim, NET.z_dim, 2, 3, 8, optional=("group",))


def test_warm_start_beside_the_counterfactual_rows_and_not_when_gated():
    rng = np.random.default_rng(1)
    torch.manual_seed(0)
    learner = Learner(NET, LearnerConfig(warm_start="ttc"), seed=0)
    gen0 = [p.detach().clone() for p in learner.generator.parameters()]
    # gated after warm-up: the critic alone
    out = learner.update(rows(4, rng), train_generator=False, critic_extra=rows(4, rng, q_ttc=False), warm_up=False)
    assert set(out) == {"critic_loss"}
    assert all(torch.equal(a, b) for a, b in zip(gen0, learner.generator.parameters()))
    # in warm-up: the critic over both, and the warm start's step
    out = learner.update(rows(4, rng), train_generator=False, critic_extra=rows(4, rng, q_ttc=False), warm_up=True)
    assert set(out) == {"critic_loss", "warm_start_loss"}
    assert any(not torch.equal(a, b) for a, b in zip(gen0, learner.generator.parameters()))
    with pytest.raises(ValueError, match="warm-up"):
        learner.update(rows(4, rng), train_generator=True, warm_up=True)


def test_an_old_run_resumes_without_any_of_the_newer_options(tmp_path):
    run = tmp_path / "old"
    run.mkdir()
    saved = {k: v for k, v in dataclasses.asdict(train_mod.TrainConfig()).items() if k not in train_mod.LEGACY}
    (run / "config.json").write_text(json.dumps(saved))
    resumed = train_mod.resolve_config({"resume": True, "out": str(run)})
    assert {k: getattr(resumed, k) for k in train_mod.LEGACY} == train_mod.LEGACY
    assert resumed.net().mix == 0.0 and resumed.learner().warm_start == "none"
