"""Intention belief: Bayes by hand, restarts, stable ids, convergence."""

import math

import numpy as np
import pytest

from leader.belief import BeliefConfig, IntentionBelief, bayes_update, likelihood


def test_likelihood_and_bayes_by_hand():
    cfg = BeliefConfig(sigma_heading=0.1, sigma_position=1.0, floor=1e-3)
    pred = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.1], [50.0, 0.0, 3.0]])
    lik = likelihood(pred, np.array([0.0, 0.0, 0.0]), cfg)
    assert lik[0] == pytest.approx(1.0)
    assert lik[1] == pytest.approx(math.exp(-0.5) * math.exp(-0.5))
    assert lik[2] == pytest.approx(1e-6)  # both factors floored
    post = bayes_update(np.array([0.5, 0.5, 0.0]), lik, np.array([True, True, False]))
    assert post[2] == 0.0
    assert post[0] == pytest.approx(1.0 / (1.0 + math.exp(-1.0)))


def test_heading_error_wraps():
    cfg = BeliefConfig()
    lik = likelihood(np.array([[0.0, 0.0, math.pi - 0.01]]), np.array([0.0, 0.0, -math.pi + 0.01]), cfg)
    assert lik[0] > 0.9


def step(belief, ids, versions, poses, preds, m=3):
    valid = np.zeros((len(ids), m), bool)
    valid[:, :2] = True
    return belief.update(ids, versions, valid, poses, preds)


def test_converges_to_the_true_intention_and_follows_ids():
    rng = np.random.default_rng(0)
    belief = IntentionBelief(3)
    # Two agents; intention 0 goes straight (+x), intention 1 turns (+y).
    pose = {7: np.array([0.0, 0.0, 0.0]), 9: np.array([0.0, 10.0, 0.0])}
    true = {7: 1, 9: 0}
    order = [7, 9]
    b = None
    for t in range(12):
        order = order[::-1]  # the agents swap rows every step
        poses = np.array([pose[a] for a in order])
        preds = np.zeros((2, 3, 3))
        for k, a in enumerate(order):
            x, y, _ = pose[a]
            preds[k, 0] = (x + 1.0, y, 0.0)
            preds[k, 1] = (x, y + 1.0, math.pi / 2)
        b = step(belief, np.array(order), np.zeros(2, int), poses, preds)
        for k, a in enumerate(order):
            nxt = preds[k, true[a]].copy()
            nxt[:2] += rng.normal(0, 0.05, 2)
            pose[a] = nxt
    rows = {a: b[k] for k, a in enumerate(order)}
    assert rows[7][1] > 0.99 and rows[9][0] > 0.99
    assert np.all(b[:, 2] == 0.0)


def test_new_candidate_set_restarts():
    belief = IntentionBelief(3)
    preds = np.array([[[1.0, 0.0, 0.0], [0.0, 1.0, 1.5], [0, 0, 0]]])
    step(belief, [1], [0], np.zeros((1, 3)), preds)
    b = step(belief, [1], [0], np.array([[1.0, 0.0, 0.0]]), preds)
    assert b[0, 0] > 0.9
    b = step(belief, [1], [1], np.array([[1.0, 0.0, 0.0]]), preds)
    np.testing.assert_allclose(b[0], [0.5, 0.5, 0.0])


def test_empty_slots_and_shape_check():
    belief = IntentionBelief(3)
    b = step(belief, [-1, 4], [0, 0], np.zeros((2, 3)), np.zeros((2, 3, 3)))
    assert np.all(b[0] == 0.0) and b[1].sum() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="intentions per agent"):
        belief.update([1], [0], np.ones((1, 2), bool), np.zeros((1, 3)), np.zeros((1, 2, 3)))
