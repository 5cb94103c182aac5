"""The defensive mixture q = (1 - mix) q_G + mix b: weights p/q under 1/mix, what checkpoints load, ESS."""

import dataclasses
import json

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from leader.despot import importance
from leader.learning import train as train_mod
from leader.learning.checkpoint import load_checkpoint
from leader.learning.encoding import encode_belief, encode_obs, intention_mask
from leader.learning.learned_attention import LearnedAttention
from leader.learning.learner import Learner, LearnerConfig, load_generator
from leader.learning.networks import Generator, NetConfig, defensive_mixture, masked_softmax
from leader.learning.shipped import SHIPPED, load_learned_attention
from conftest import checkpoint_with_and_without
from obs_factory import line, make_obs

N, M = 3, 4
# Rounding of float32 arithmetic on the bound 1/mix.
REL_TOL = 1e-5


def weights(belief: np.ndarray, q: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """p/q as the planner forms it: p the belief normalised on the valid intentions (uniform without mass)."""
    b = np.where(mask, np.maximum(belief, 0.0), 0.0)
    total = b.sum(-1, keepdims=True)
    uniform = mask / np.maximum(mask.sum(-1, keepdims=True), 1)
    p = np.where(total > 0, b / np.where(total > 0, total, 1.0), uniform)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(p > 0, p / q, 0.0), p


# Entries that are often exactly zero, sometimes small, sometimes large: adversarial for ratios. Float32
# values, as the generator sees the belief. Not below 1e-6 of the largest: a belief entry that float32
# cannot represent after normalisation (under 1e-38) has no ratio to bound in the generator, and the
# planner's own floor (leader.driving.planner.Q_FLOOR) keeps its q positive.
entries = st.one_of(st.just(0.0), st.floats(float(np.float32(1e-6)), 1.0, width=32), st.floats(1.0, 1e6, width=32))


@settings(max_examples=300, deadline=None)
@given(belief=hnp.arrays(np.float64, (2, N, M), elements=entries),
       q_raw=hnp.arrays(np.float64, (2, N, M), elements=entries),
       mask=hnp.arrays(np.bool_, (2, N, M)),
       mix=st.floats(0.01, 1.0))
def test_every_weight_stays_under_one_over_mix(belief, q_raw, mask, mix):
    qg = np.where(mask, q_raw, 0.0)
    total = qg.sum(-1, keepdims=True)
    # G's q: any distribution on the valid intentions, zeros included (a row without mass: all on the first valid)
    first = np.cumsum(mask, -1) == 1
    qg = np.where(total > 0, qg / np.where(total > 0, total, 1.0), (first & mask).astype(float))
    q = defensive_mixture(torch.from_numpy(qg).float(), torch.from_numpy(belief).float(), torch.from_numpy(mask),
                          mix).double().numpy()
    assert np.all(q[~mask] == 0.0)
    rows = mask.any(-1)
    np.testing.assert_allclose(q.sum(-1)[rows], 1.0, atol=1e-5)
    w, p = weights(belief, q, mask)
    assert np.all(q[p > 0] > 0.0)
    assert w.max() <= (1.0 + REL_TOL) / mix
    # and so every contested agent keeps an IS sample share of at least mix
    assert np.all(importance.ess_share(p[rows], q[rows]) >= mix * (1.0 - REL_TOL))


def scene_obs():
    return make_obs([((20.0, 15.0), -1.57, 4.0, [line((20, 15), (20, -25)), line((20, 15), (-20, 15)),
                                                  line((20, 15), (40, 15))]),
                     ((30.0, -5.0), 1.57, 2.0, [line((30, -5), (30, 30)), line((30, -5), (0, -5))])],
                    num_slots=N, num_intentions=M)


def saturated_generator(cfg: NetConfig) -> Generator:
    """A generator whose own q is (numerically) one-hot: the shipped G's failure, pushed to the limit."""
    torch.manual_seed(0)
    gen = Generator(cfg)
    with torch.no_grad():
        gen.head[-1].weight.mul_(1e4)
        gen.head[-1].bias.copy_(torch.linspace(-3e3, 3e3, cfg.q_dim))
    return gen


def test_the_learned_attention_mixes_what_the_generator_says():
    obs = scene_obs()
    belief = np.zeros((N, M))
    belief[0, :3] = [1.0, 0.0, 0.0]
    belief[1, :2] = [0.0, 1.0]
    mask = intention_mask(obs)
    for mix in (0.1, 0.3):
        gen = saturated_generator(NetConfig(num_slots=N, num_intentions=M, hidden=16, generator_layers=2, mix=mix))
        q = LearnedAttention(gen, seed=1)(belief, obs)
        own, _ = gen.own(torch.from_numpy(encode_belief(belief, obs))[None], torch.from_numpy(encode_obs(obs))[None],
                         torch.zeros(1, 16), torch.from_numpy(mask)[None], gen.initial_state())
        assert own.max() > 0.999  # G alone would put everything on one intention
        w, _ = weights(belief, q, mask)
        assert w.max() <= (1.0 + REL_TOL) / mix
        assert np.all(q[~mask] == 0.0)


def test_mix_zero_is_the_generator_alone_bit_for_bit():
    cfg = NetConfig(num_slots=N, num_intentions=M, hidden=16, generator_layers=2)
    torch.manual_seed(3)
    gen = Generator(cfg)
    b, z = torch.rand(5, cfg.b_dim), torch.rand(5, cfg.z_dim)
    eps, mask, h = torch.randn(5, cfg.noise_dim), torch.rand(5, N, M) > 0.3, gen.initial_state(5)
    assert torch.equal(gen(b, z, eps, mask, h)[0], gen.own(b, z, eps, mask, h)[0])
    q = masked_softmax(torch.randn(5, N, M), mask)
    assert defensive_mixture(q, b[:, : cfg.q_dim].view(5, N, M), mask, 0.0) is q


def test_checkpoints_carry_the_mix_and_old_ones_load_as_zero(tmp_path):
    cfg = NetConfig(num_slots=N, num_intentions=M, hidden=16, generator_layers=2, critic_layers=2, mix=0.25)
    path, old, tensors, meta = checkpoint_with_and_without(tmp_path, cfg, "mix")
    assert load_generator(tensors, meta).config.mix == 0.25
    assert load_learned_attention(path, mix=0.5).generator.config.mix == 0.5
    # a checkpoint saved before the mixture existed has no mix: G alone, and a run resumes from it
    assert load_learned_attention(old).generator.config.mix == 0.0
    Learner(dataclasses.replace(cfg, mix=0.0), LearnerConfig(), seed=1).load(*load_checkpoint(old))
    if SHIPPED.is_file():
        assert load_learned_attention().generator.config.mix == 0.0


def test_new_runs_mix_and_old_runs_resume_without(tmp_path):
    assert train_mod.TrainConfig().net().mix == train_mod.TrainConfig().mix > 0.0
    run = tmp_path / "run"
    run.mkdir()
    saved = {k: v for k, v in dataclasses.asdict(train_mod.TrainConfig()).items() if k not in ("mix", "warm_start")}
    (run / "config.json").write_text(json.dumps(saved))
    resumed = train_mod.resolve_config({"resume": True, "out": str(run)})
    assert resumed.mix == 0.0 and resumed.warm_start == "none"


def test_training_logs_the_actors_sample_share_and_the_warm_start(tmp_path):
    from test_train import TINY

    config = train_mod.TrainConfig(**{**TINY, "log_seconds": 1e-3}, total_steps=60, out=str(tmp_path / "run"))
    assert config.mix == 0.3 and config.warm_start == "ttc"
    train_mod.train(config)
    log = [json.loads(line) for line in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    shares = [r["ess_share"] for r in log if r["ess_share"] is not None]
    assert shares and all(0.0 < s <= 1.0 + 1e-9 for s in shares)
    assert any(r["warm_start_loss"] is not None for r in log)
    _, meta = load_checkpoint(tmp_path / "run" / "last.pt")
    assert meta["net"]["mix"] == 0.3 and meta["learner"]["warm_start"] == "ttc"
