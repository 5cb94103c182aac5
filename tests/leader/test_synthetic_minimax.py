"""The critic and the generator on a problem whose value depends on q in a known way.

V(b, z, q) = c(b, z) + SCALE * sum_i |q_i - q*_i|^2, lowest at a known q* (agent 1
has an invalid intention). The critic, trained with the learner's own update on
samples (b, z, q, V) with q drawn over the simplex, must recover the
*differences* V(q1) - V(q2) at a state (what the generator's gradient uses;
c(b, z) is there so that levels alone do not suffice). The generator, trained
against it with the learner's generator step, must then move to q*.
"""

import numpy as np
import pytest
import torch

from leader.learning.learner import Learner, LearnerConfig
from leader.learning.networks import NetConfig

N, M = 2, 3
NET = NetConfig(num_slots=N, num_intentions=M, hidden=32, noise_dim=4, generator_layers=2, critic_layers=2)
MASK = np.array([[True, True, True], [True, True, False]])
Q_STAR = np.array([[0.6, 0.3, 0.1], [0.2, 0.8, 0.0]])
SCALE = 20.0  # value per unit squared distance, in V-hat units (the learner divides by value_scale = 10)


def true_value(b: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(S,) the known value: a state-dependent level plus the squared distance of q to q*."""
    return 5.0 * b[:, 0] - 3.0 * b[:, 3] + SCALE * ((q - Q_STAR) ** 2).sum(axis=(1, 2))


def states(rng: np.random.Generator, num: int) -> tuple[np.ndarray, np.ndarray]:
    """Encoded b (belief then valid flags) and z, random."""
    belief = np.where(MASK, rng.dirichlet(np.ones(M), size=(num, N)), 0.0)
    belief /= belief.sum(-1, keepdims=True)
    b = np.concatenate([belief.reshape(num, -1), np.broadcast_to(MASK.ravel(), (num, N * M))], axis=1)
    return b.astype(np.float32), rng.random((num, NET.z_dim)).astype(np.float32)


def attentions(rng: np.random.Generator, num: int) -> np.ndarray:
    """q's over the whole simplex of each agent's valid intentions, corners and middle alike."""
    conc = rng.choice([0.3, 1.0, 3.0], size=(num, 1, 1))
    q = np.where(MASK, rng.gamma(np.broadcast_to(conc, (num, N, M))), 0.0)
    return (q / q.sum(-1, keepdims=True)).astype(np.float32)


def batch_of(b, z, q, value) -> dict[str, np.ndarray]:
    zeros = np.zeros((len(b), NET.hidden), np.float32)
    return dict(b=b, z=z, mask=np.broadcast_to(MASK, (len(b), N, M)).copy(), q=q,
                value=value.astype(np.float32), h_gen=zeros, h_critic=zeros)


def generator_q(learner: Learner, b, z) -> np.ndarray:
    mask = torch.from_numpy(np.broadcast_to(MASK, (len(b), N, M)).copy())
    with torch.no_grad():
        q, _ = learner.generator(torch.from_numpy(b), torch.from_numpy(z), torch.zeros(len(b), NET.noise_dim), mask,
                                 learner.generator.initial_state(len(b)))
    return q.numpy()


def critic_value(learner: Learner, b, z, q) -> np.ndarray:
    with torch.no_grad():
        v, _ = learner.critic(torch.from_numpy(b), torch.from_numpy(z), torch.from_numpy(q),
                              learner.critic.initial_state(len(b)))
    return v.numpy() * learner.config.value_scale


def distance_to_best(q: np.ndarray) -> float:
    return float(np.sqrt(((q - Q_STAR) ** 2).sum(axis=(1, 2))).mean())


def test_critic_recovers_q_differences_and_generator_moves_to_the_best_q(one_thread):
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    learner = Learner(NET, LearnerConfig(lr_critic=3e-3, lr_generator=1e-3, batch=128), seed=0)
    b, z = states(rng, 512)

    def draw(train_generator: bool) -> dict:
        idx = rng.integers(0, len(b), size=128)
        q = attentions(rng, 128)
        return learner.update(batch_of(b[idx], z[idx], q, true_value(b[idx], q)), train_generator)

    for _ in range(600):
        draw(train_generator=False)

    # q-differences at held-out states
    hb, hz = states(rng, 400)
    q1, q2 = attentions(rng, 400), attentions(rng, 400)
    true_diff = true_value(hb, q1) - true_value(hb, q2)
    critic_diff = critic_value(learner, hb, hz, q1) - critic_value(learner, hb, hz, q2)
    assert np.corrcoef(true_diff, critic_diff)[0, 1] > 0.9
    assert np.mean(np.sign(true_diff) == np.sign(critic_diff)) > 0.8

    start = distance_to_best(generator_q(learner, hb, hz))
    for _ in range(150):
        draw(train_generator=True)
    end = distance_to_best(generator_q(learner, hb, hz))
    assert start > 0.3
    assert end < 0.3 * start and end < 0.15


def closed_loop_return(b: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(S,) a known closed-loop return: a state's level, less the further q is from the safe q*."""
    return -5.0 * b[:, 0] + 2.0 * b[:, 3] - SCALE * ((q - Q_STAR) ** 2).sum(axis=(1, 2))


def train_on_returns(target, seed: int = 0) -> tuple[float, float]:
    """G's distance to q* before and after the learner trains on the closed-loop signal's rows, each
    row's value ``target(return)``, the critic reading those rows alone (as with --signal rollout)."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    learner = Learner(NET, LearnerConfig(lr_critic=3e-3, lr_generator=1e-3, batch=128, critic_on_replay=False),
                      seed=seed)
    b, z = states(rng, 512)

    def draw(train_generator: bool) -> None:
        idx = rng.integers(0, len(b), size=128)
        q = attentions(rng, 128)
        rows = batch_of(b[idx], z[idx], q, np.vectorize(target)(closed_loop_return(b[idx], q)))
        learner.update(batch_of(b[idx], z[idx], q, np.full(128, np.nan)), train_generator, critic_extra=rows)

    for _ in range(600):
        draw(train_generator=False)
    hb, hz = states(rng, 400)
    start = distance_to_best(generator_q(learner, hb, hz))
    for _ in range(150):
        draw(train_generator=True)
    return start, distance_to_best(generator_q(learner, hb, hz))


def test_on_the_closed_loop_signal_the_generator_moves_to_the_safer_q_and_with_the_sign_flipped_away(one_thread):
    from leader.learning.closed_loop_signal import critic_target

    # the on-policy rows' values are NaN: a critic that read them would fail, so it reads the signal's rows alone
    start, end = train_on_returns(critic_target)
    assert start > 0.3 and end < 0.3 * start and end < 0.15
    start, end = train_on_returns(lambda ret: -critic_target(ret))
    assert end > start


def test_a_critic_of_the_signal_alone_needs_its_rows():
    learner = Learner(NET, LearnerConfig(critic_on_replay=False), seed=0)
    rng = np.random.default_rng(0)
    b, z = states(rng, 4)
    q = attentions(rng, 4)
    with pytest.raises(ValueError, match="critic_extra"):
        learner.update(batch_of(b, z, q, np.zeros(4)), train_generator=False)
