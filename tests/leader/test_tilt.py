"""A generator that tilts the belief (NetConfig.tilt): q_G = b at the start, within exp(+-2 tilt) of b always."""

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from leader.learning import train as train_mod
from leader.learning.checkpoint import load_checkpoint
from leader.learning.learner import Learner, LearnerConfig, load_generator
from leader.learning.networks import Generator, NetConfig, by_group, normalise_on
from conftest import checkpoint_with_and_without

N, M, B = 4, 5, 3
REL_TOL = 1e-5


def inputs(cfg: NetConfig, batch: int, seed: int):
    """Random encoded beliefs (zeros included), observations, noise and masks in the generator's layout."""
    g = torch.Generator().manual_seed(seed)
    b = torch.rand(batch, cfg.b_dim, generator=g)
    b = torch.where(torch.rand(batch, cfg.b_dim, generator=g) < 0.3, torch.zeros_like(b), b)
    mask = torch.rand(batch, N, cfg.q_width, generator=g) > 0.3
    z = torch.rand(batch, cfg.z_dim, generator=g)
    eps = torch.randn(batch, cfg.noise_dim, generator=g)
    return b, z, eps, mask


def belief_of(cfg: NetConfig, b: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return by_group(normalise_on, cfg.num_intentions, cfg.belief_q(b), mask)


@pytest.mark.parametrize("behaviours", [0, B])
def test_a_tilting_generator_starts_at_the_belief(behaviours):
    cfg = NetConfig(num_slots=N, num_intentions=M, hidden=16, generator_layers=2, noise_dim=4,
                    num_behaviours=behaviours, tilt=0.7)
    torch.manual_seed(1)
    gen = Generator(cfg)
    b, z, eps, mask = inputs(cfg, 16, seed=2)
    q, _ = gen.own(b, z, eps, mask, gen.initial_state(16))
    target = belief_of(cfg, b, mask)
    torch.testing.assert_close(q, target, atol=1e-6, rtol=1e-5)
    assert torch.all(q[~mask] == 0.0)
    # a generator without a tilt does not (its head starts at random)
    plain = Generator(dataclasses.replace(cfg, tilt=0.0))
    assert not torch.allclose(plain.own(b, z, eps, mask, plain.initial_state(16))[0], target, atol=1e-3)


@pytest.mark.parametrize("tilt", [0.25, 1.0, 3.0])
def test_the_tilt_bounds_every_weight_however_the_head_is_trained(tilt):
    cfg = NetConfig(num_slots=N, num_intentions=M, hidden=16, generator_layers=2, noise_dim=4,
                    num_behaviours=B, tilt=tilt)
    torch.manual_seed(3)
    gen = Generator(cfg)
    with torch.no_grad():  # the head pushed to saturation, as an adversarial critic would
        gen.head[-1].weight.normal_(0.0, 1e3)
        gen.head[-1].bias.normal_(0.0, 1e3)
    b, z, eps, mask = inputs(cfg, 64, seed=4)
    q, _ = gen.own(b, z, eps, mask, gen.initial_state(64))
    p = belief_of(cfg, b, mask)
    seen = p > 0
    ratio = (p[seen] / q[seen]).double()
    bound = math.exp(2 * tilt)
    assert ratio.max() <= bound * (1 + REL_TOL) and ratio.min() >= (1 - REL_TOL) / bound
    # it is not a belief in disguise: the saturated head does move q away from b
    assert ratio.max() > 1.5 ** min(tilt, 1.0)


def test_the_tilt_is_refused_where_it_means_nothing():
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="tilt must be"):
            NetConfig(tilt=bad)


def test_checkpoints_carry_the_tilt_and_old_ones_load_without(tmp_path):
    cfg = NetConfig(num_slots=N, num_intentions=M, hidden=16, generator_layers=2, noise_dim=4, tilt=0.5)
    _, old, tensors, meta = checkpoint_with_and_without(tmp_path, cfg, "tilt")
    assert load_generator(tensors, meta).config.tilt == 0.5
    assert load_generator(*load_checkpoint(old)).config.tilt == 0.0
    # the training option reaches the network, and a run saved before it resumes without one
    assert train_mod.TrainConfig(tilt=0.5).net().tilt == 0.5
    run = tmp_path / "run"
    run.mkdir()
    saved = {k: v for k, v in dataclasses.asdict(train_mod.TrainConfig()).items() if k != "tilt"}
    (run / "config.json").write_text(json.dumps(saved))
    assert train_mod.resolve_config({"resume": True, "out": str(run)}).tilt == 0.0


def test_the_game_moves_a_tilted_generator_towards_the_better_q():
    """On a synthetic critic whose value falls with q's mass on intention 0, G's steps move q_G off it,
    but never further than the tilt allows."""
    cfg = NetConfig(num_slots=N, num_intentions=M, hidden=16, generator_layers=2, noise_dim=4, tilt=0.5)
    learner = Learner(cfg, LearnerConfig(lr_generator=1e-2), seed=0)
    b, z, eps, mask = inputs(cfg, 32, seed=5)
    mask[..., :2] = True
    p = belief_of(cfg, b, mask)
    with torch.no_grad():
        before = learner.generator.own(b, z, eps, mask, learner.generator.initial_state(32))[0][..., 0].mean()
    for _ in range(200):
        q, _ = learner.generator.own(b, z, eps, mask, learner.generator.initial_state(32))
        loss = q[..., 0].mean()  # the generator minimises the critic's value: here, q's mass on intention 0
        learner.opt_generator.zero_grad()
        loss.backward()
        learner.opt_generator.step()
    with torch.no_grad():
        q = learner.generator.own(b, z, eps, mask, learner.generator.initial_state(32))[0]
    assert q[..., 0].mean() < 0.8 * before
    seen = p > 0
    assert (p[seen] / q[seen]).max() <= math.exp(2 * cfg.tilt) * (1 + REL_TOL)
