"""Checkpoints: round trip, atomic writes, corrupt and mismatched files; the replay buffer."""

import numpy as np
import pytest
import torch

from leader.learning.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from leader.learning.learner import Learner, LearnerConfig, load_generator
from leader.learning.networks import NetConfig
from leader.learning.replay import ReplayBuffer, Sample

NET = NetConfig(num_slots=2, num_intentions=3, hidden=16, generator_layers=2, critic_layers=2)


def fill(buf, n, rng):
    for _ in range(n):
        mask = np.ones((2, 3), bool)
        buf.add(Sample(b=rng.random(NET.b_dim), z=rng.random(NET.z_dim), mask=mask, q=np.full((2, 3), 1 / 3),
                       value=float(rng.normal()), h_gen=np.zeros(16), h_critic=np.zeros(16)))


def test_replay_ring_and_state():
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(5, NET.b_dim, NET.z_dim, 2, 3, 16)
    fill(buf, 7, rng)
    assert len(buf) == 5 and buf.cursor == 2 and buf.total_added == 7
    other = ReplayBuffer(5, NET.b_dim, NET.z_dim, 2, 3, 16)
    other.load_state_dict(buf.state_dict())
    a = buf.sample(4, np.random.default_rng(1))
    b = other.sample(4, np.random.default_rng(1))
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_learner_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(64, NET.b_dim, NET.z_dim, 2, 3, 16)
    fill(buf, 64, rng)
    learner = Learner(NET, LearnerConfig(batch=8), seed=3)
    for k in range(3):
        learner.update(buf.sample(8, rng), train_generator=k > 0)
    path = save_checkpoint(tmp_path / "ck.pt", learner.tensors(), learner.meta())
    tensors, meta = load_checkpoint(path)
    again = Learner(NET, LearnerConfig(batch=8), seed=99)
    again.load(tensors, meta, str(path))
    assert again.updates == 3
    for (k, v), (_, w) in zip(learner.generator.state_dict().items(), again.generator.state_dict().items()):
        assert torch.equal(v, w), k
    # the same next update from both
    batch = buf.sample(8, np.random.default_rng(5))
    assert learner.update(batch, True) == again.update(batch, True)
    gen = load_generator(tensors, meta)
    assert sum(p.numel() for p in gen.parameters()) == sum(p.numel() for p in learner.generator.parameters())


def test_corrupt_and_mismatched(tmp_path):
    learner = Learner(NET, LearnerConfig(), seed=0)
    path = save_checkpoint(tmp_path / "ck.pt", learner.tensors(), learner.meta())
    data = path.read_bytes()
    broken = tmp_path / "broken.pt"
    broken.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_checkpoint(broken)
    with pytest.raises(CheckpointError, match="no such file"):
        load_checkpoint(tmp_path / "none.pt")
    tensors, meta = load_checkpoint(path)
    other = Learner(NetConfig(num_slots=2, num_intentions=3, hidden=8, generator_layers=2, critic_layers=2),
                    LearnerConfig(), seed=0)
    with pytest.raises(CheckpointError, match="network sizes"):
        other.load(tensors, meta, str(path))
    torch.save({"x": torch.zeros(1)}, tmp_path / "plain.pt")
    with pytest.raises(CheckpointError, match="not a LEADER checkpoint"):
        load_checkpoint(tmp_path / "plain.pt")


def test_code_in_a_file_is_refused(tmp_path):
    class Evil:
        def __reduce__(self):
            return (print, ("ran code",))

    torch.save({"__meta__": "{}", "evil": Evil()}, tmp_path / "evil.pt")
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_checkpoint(tmp_path / "evil.pt")


def test_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    learner = Learner(NET, LearnerConfig(), seed=0)
    path = save_checkpoint(tmp_path / "ck.pt", learner.tensors(), learner.meta())
    before = path.read_bytes()

    def boom(*a, **k):
        raise KeyboardInterrupt  # a kill in the middle of the write

    monkeypatch.setattr(torch, "save", boom)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(path, learner.tensors(), learner.meta())
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck.pt"]


def test_the_source_commit_is_recorded_and_carried_over_on_resume():
    from leader.learning.checkpoint import COMMIT, source_commit, with_commit

    mine = source_commit()
    assert mine and mine != "unknown"
    if not mine.startswith("leader-py"):  # a git checkout: 12 hex digits, perhaps +dirty
        int(mine.split("+")[0], 16)
        assert len(mine.split("+")[0]) == 12
    fresh = with_commit({"updates": 3})
    assert fresh[COMMIT] == mine and fresh["commits"] == [mine] and fresh["updates"] == 3
    assert with_commit({}, fresh)["commits"] == [mine]  # resumed on the same code: listed once
    older = with_commit({}, {COMMIT: "0123456789ab", "commits": ["0123456789ab"]})
    assert older[COMMIT] == "0123456789ab" and older["commits"] == ["0123456789ab", mine]
    unrecorded = with_commit({}, {"updates": 1})  # a checkpoint from before commits were recorded
    assert unrecorded[COMMIT] == "not recorded" and unrecorded["commits"] == ["not recorded", mine]
