"""Node kernels of the DESPOT tree against NumPy twins; importance sampling; config."""

from __future__ import annotations

import numpy as np
import pytest

from leader.despot import importance
from leader.despot import tree as T
from leader.despot.config import PlannerConfig
from leader.driving.planner import LEADER_PLANNER as LEADER


def small_tree(rng, num_actions=3, children=(2, 0, 3)):
    """A root with one action node per action and the given children each,
    random bounds everywhere; returns (tree, child index ranges)."""
    tree = T.Tree(32, num_actions, 8)
    b_int, b_float, q_int, q_float = tree.b_int, tree.b_float, tree.q_int, tree.q_float
    b_int[0] = [-1, 0, 0, 8, 0, 0, 0, -1]
    lo = rng.normal(size=1)[0]
    b_float[0] = [1.0, lo, lo, lo + 50.0, lo + 60.0]
    nb_ = 1
    ranges = []
    for a, count in enumerate(children):
        q_int[a] = [0, a, nb_, count]
        step = rng.normal()
        q_float[a] = [step, -np.inf, np.inf, np.inf]
        for c in range(nb_, nb_ + count):
            lower = rng.normal()
            upper = lower + rng.uniform(0.0, 5.0)
            b_int[c] = [a, 1, 0, 1, -1, c, 0, -1]
            b_float[c] = [rng.uniform(0.05, 0.3), lower - 1.0, lower, upper, upper + 1.0]
        ranges.append(range(nb_, nb_ + count))
        nb_ += count
    tree.counts[T.C_BELIEF] = nb_
    tree.counts[T.C_ACTION] = num_actions
    return tree, ranges


def test_action_backup_matches_numpy():
    rng = np.random.default_rng(1)
    tree, ranges = small_tree(rng)
    lam = 0.5
    for q, kids in enumerate(ranges):
        kids = list(kids)
        T._update_action(tree.q_int, tree.q_float, tree.b_float, q, lam)
        step = tree.q_float[q, T.Q_STEP]
        assert tree.q_float[q, T.Q_LOWER] == pytest.approx(
            step + tree.b_float[kids, T.B_LOWER].sum())
        assert tree.q_float[q, T.Q_UPPER] == pytest.approx(
            step + tree.b_float[kids, T.B_UPPER].sum())
        assert tree.q_float[q, T.Q_UTILITY] == pytest.approx(
            step + lam + tree.b_float[kids, T.B_UTILITY].sum())


def test_belief_backup_matches_numpy_and_only_tightens():
    rng = np.random.default_rng(2)
    tree, ranges = small_tree(rng)
    for q in range(len(ranges)):
        T._update_action(tree.q_int, tree.q_float, tree.b_float, q, 0.0)
    before = tree.b_float[0].copy()
    T._update_belief(tree.b_int, tree.b_float, tree.q_float, 0, 3)
    q = tree.q_float[:3]
    default = before[T.B_DEFAULT]
    assert tree.b_float[0, T.B_LOWER] == pytest.approx(
        max(before[T.B_LOWER], default, q[:, T.Q_LOWER].max()))
    assert tree.b_float[0, T.B_UPPER] == pytest.approx(
        min(before[T.B_UPPER], max(default, q[:, T.Q_UPPER].max())))
    assert tree.b_float[0, T.B_UTILITY] == pytest.approx(
        min(before[T.B_UTILITY], max(default, q[:, T.Q_UTILITY].max())))
    # A second backup with looser children changes nothing.
    tree.q_float[:3, T.Q_LOWER] -= 100.0
    tree.q_float[:3, T.Q_UPPER] += 100.0
    after = tree.b_float[0].copy()
    T._update_belief(tree.b_int, tree.b_float, tree.q_float, 0, 3)
    np.testing.assert_array_equal(tree.b_float[0], after)


def test_weu_and_selection_match_numpy():
    rng = np.random.default_rng(3)
    tree, ranges = small_tree(rng)
    b = tree.b_float
    xi = 0.95
    root_gap = b[0, T.B_UPPER] - b[0, T.B_LOWER]
    for c in range(1, tree.num_belief):
        expected = (b[c, T.B_UPPER] - b[c, T.B_LOWER]) - xi * b[c, T.B_WEIGHT] * root_gap
        assert T._weu(b, c, xi) == pytest.approx(expected)
    for q, kids in enumerate(ranges):
        kids = list(kids)
        got = T._best_weu_child(tree.q_int, b, q, xi)
        if not kids:
            assert got == -1
        else:
            weus = [T._weu(b, c, xi) for c in kids]
            assert got == kids[int(np.argmax(weus))]
    tree.q_float[:3, T.Q_UPPER] = [1.0, 3.0, 3.0]  # ties go to the first
    assert T._best_upper_action(tree.b_int, tree.q_float, 0, 3) == 1


def test_backup_walks_to_the_root():
    rng = np.random.default_rng(4)
    tree, ranges = small_tree(rng)
    leaf = ranges[2][0]
    T._backup(tree.b_int, tree.b_float, tree.q_int, tree.q_float, leaf, 3, 0.0)
    kids = list(ranges[2])
    step = tree.q_float[2, T.Q_STEP]
    assert tree.q_float[2, T.Q_LOWER] == pytest.approx(step + tree.b_float[kids, T.B_LOWER].sum())
    assert tree.b_float[0, T.B_LOWER] >= tree.q_float[2, T.Q_LOWER]


def test_pruning_closes_a_node_whose_default_cannot_be_beaten():
    rng = np.random.default_rng(5)
    tree, ranges = small_tree(rng)
    c = ranges[0][0]
    tree.b_float[c, T.B_UTILITY] = tree.b_float[c, T.B_DEFAULT] + 0.1
    assert not T._prune(tree.b_int, tree.b_float, tree.q_int, tree.q_float, c, 3, 0.0)
    assert T._prune(tree.b_int, tree.b_float, tree.q_int, tree.q_float, c, 3, 1.0)
    assert tree.b_int[c, T.B_CLOSED] == 1
    assert tree.b_float[c, T.B_LOWER] == tree.b_float[c, T.B_UPPER] == tree.b_float[c, T.B_DEFAULT]


def test_tree_grows_by_doubling_and_respects_its_cap():
    tree = T.Tree(4, 2, 4)
    tree.counts[T.C_NEED_BELIEF] = 9
    tree.counts[T.C_NEED_ACTION] = 5
    tree.counts[T.C_NEED_SCEN] = 17
    assert tree.reserve(max_belief=100)
    assert tree.b_int.shape[0] == 16 and tree.q_int.shape[0] == 8 and tree.scen.shape[0] == 32
    tree.counts[T.C_NEED_BELIEF] = 101
    assert not tree.reserve(max_belief=100)
    assert tree.b_int.shape[0] == 16


def test_independent_sampling_weights_are_products_of_ratios():
    rng = np.random.default_rng(6)
    p = np.array([[0.7, 0.3, 0.0], [0.2, 0.5, 0.3]])
    q = np.array([[0.5, 0.5, 0.0], [1 / 3, 1 / 3, 1 / 3]])
    values, weights = importance.sample_independent(p, 20000, rng, q)
    raw = (p[0, values[:, 0]] / q[0, values[:, 0]]) * (p[1, values[:, 1]] / q[1, values[:, 1]])
    np.testing.assert_allclose(weights, raw / raw.sum())
    assert np.all(values[:, 0] < 2)  # zero-probability values are never drawn
    # Draws follow q; weighted, they follow p.
    for v in range(2):
        drawn = np.bincount(values[:, v], minlength=3) / len(values)
        weighted = np.bincount(values[:, v], weights=weights, minlength=3)
        np.testing.assert_allclose(drawn, q[v], atol=0.015)
        np.testing.assert_allclose(weighted, p[v], atol=0.015)


def test_sampling_from_the_belief_gives_equal_weights():
    values, weights = importance.sample_independent(np.array([[0.25, 0.75]]), 8,
                                                    np.random.default_rng(0))
    np.testing.assert_allclose(weights, 1 / 8)
    again, _ = importance.sample_independent(np.array([[0.25, 0.75]]), 8,
                                             np.random.default_rng(0))
    np.testing.assert_array_equal(values, again)


@pytest.mark.parametrize("q", [
    np.array([[1.0, 0.0]]),  # zero where p is positive
    np.array([[0.5, 0.6]]),  # not a distribution
    np.array([[0.5, 0.25, 0.25]]),  # wrong shape
])
def test_bad_proposals_are_refused(q):
    with pytest.raises(ValueError):
        importance.sample_independent(np.array([[0.5, 0.5]]), 4, np.random.default_rng(0), q)


def test_config_checks_and_presets():
    assert LEADER.num_scenarios == 5 and LEADER.depth == 12 and LEADER.rollout_depth == 20
    default = PlannerConfig()
    assert (default.num_scenarios, default.depth, default.discount, default.xi,
            default.regularization) == (500, 90, 0.95, 0.95, 0.0)
    for bad in ({"num_scenarios": 0}, {"discount": 0.0}, {"xi": 1.5},
                {"time_per_move": None, "max_trials": None}, {"time_per_move": -1.0},
                {"regularization": -0.1}, {"max_belief_nodes": 1}):
        with pytest.raises(ValueError):
            PlannerConfig(**bad)
