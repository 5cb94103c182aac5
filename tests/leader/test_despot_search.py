"""The search on problems with exact answers, importance sampling, determinism."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from leader.despot.config import PlannerConfig
from leader.despot.problems import rocksample, tiger
from leader.despot.search import Planner, compile_model

# One worker runs the tests on the classic problems, so their searches compile once in a run
# whose numba cache is cold, not on every worker at the same time.
pytestmark = pytest.mark.xdist_group("despot_problems")

GAMMA = 0.95
ACCURACY = 0.85
DEPTH = 3
ROLLOUT = 4
EXACT = PlannerConfig(num_scenarios=2000, depth=DEPTH, rollout_depth=ROLLOUT, time_per_move=None,
                      max_trials=10_000, discount=GAMMA)


def exact_tiger(right: float) -> np.ndarray:
    """Q-values at the root of Tiger under the search's own structure: depth
    DEPTH, then (or anywhere instead) the default policy, listening for
    ROLLOUT steps. A NumPy twin of what the search converges to."""
    listen_forever = -(1.0 - GAMMA**ROLLOUT) / (1.0 - GAMMA)

    def q_values(b, d):
        heard_right = b * ACCURACY + (1.0 - b) * (1.0 - ACCURACY)
        post_right = b * ACCURACY / heard_right
        post_left = b * (1.0 - ACCURACY) / (1.0 - heard_right)
        listen = -1.0 + GAMMA * (heard_right * value(post_right, d + 1)
                                 + (1.0 - heard_right) * value(post_left, d + 1))
        open_left = (1.0 - b) * tiger.REWARD_TIGER + b * tiger.REWARD_TREASURE
        open_right = b * tiger.REWARD_TIGER + (1.0 - b) * tiger.REWARD_TREASURE
        return np.array([listen, open_left, open_right])

    def value(b, d):
        if d == DEPTH:
            return listen_forever
        return max(listen_forever, q_values(b, d).max())

    return q_values(right, 0)


@functools.lru_cache(maxsize=None)
def planner(config: PlannerConfig = EXACT) -> Planner:
    return Planner(tiger.make_model(ACCURACY), config)


def tiger_search(right, seed, q=None, config=EXACT):
    rng = np.random.default_rng(seed)
    belief = tiger.TigerBelief(right, ACCURACY)
    states, weights = belief.sample(config.num_scenarios, rng, q)
    return planner(config).search(states, weights, rng)


@pytest.mark.parametrize("right, best", [(0.5, tiger.LISTEN), (0.999, tiger.OPEN_LEFT),
                                         (0.002, tiger.OPEN_RIGHT)])
def test_tiger_best_action_and_value_match_the_exact_solution(right, best):
    exact = exact_tiger(right)
    assert int(np.argmax(exact)) == best
    result = tiger_search(right, seed=1)
    assert result.stop == "gap"
    assert result.action == best
    assert result.value == pytest.approx(exact[best], abs=1.0)
    assert result.lower == pytest.approx(result.upper)


def test_importance_weighted_values_are_unbiased():
    right = 0.3
    exact = exact_tiger(right)
    proposals = {
        "p": None,
        "uniform": np.array([[0.5, 0.5]]),
        "skewed": np.array([[0.1, 0.9]]),
    }
    means = {}
    for name, q in proposals.items():
        found = np.array([tiger_search(right, seed, q).action_lower for seed in range(8)])
        means[name] = found.mean(axis=0)
        # Opening a door ends the episode: its value is the weighted mean reward
        # over the scenarios, the plainest importance-sampling estimate.
        np.testing.assert_allclose(means[name][1:], exact[1:], atol=2.0, err_msg=name)
        assert means[name][tiger.LISTEN] == pytest.approx(exact[tiger.LISTEN], abs=1.0), name
    np.testing.assert_allclose(means["uniform"], means["p"], atol=2.0)


def test_weights_decide_not_the_sample_counts():
    """Scenarios drawn half and half, weighted 0.999 : 0.001, must plan like
    a belief of 0.999."""
    states = np.array([[0.0]] * 50 + [[1.0]] * 50)
    weights = np.concatenate([np.full(50, 0.999 / 50), np.full(50, 0.001 / 50)])
    config = dataclasses.replace(EXACT, num_scenarios=100)
    result = planner(config).search(states, weights, np.random.default_rng(0))
    assert result.action == tiger.OPEN_RIGHT  # the tiger is (almost surely) left


def test_rollout_kernel_matches_a_python_rollout():
    model = rocksample.make_model(7, 8)
    kernels = compile_model(model)
    rng = np.random.default_rng(2)
    states = np.concatenate([rng.integers(0, 7, (20, 2)), rng.integers(0, 2, (20, 8))], axis=1)
    states = states.astype(np.float64)
    rand = rng.random((20, 30))
    prand = rng.random((20, 30))
    got = kernels._rollout_values(states, 5, rand, prand, model.data, GAMMA, 20)
    for k in range(20):
        row = states[k].copy()
        value, scale = 0.0, 1.0
        for t in range(5, 25):
            action = model.default_action(row, t, prand[k, t], model.data)
            reward, _, terminal = model.step(row, action, rand[k, t], model.data)
            value += scale * reward
            scale *= GAMMA
            if terminal:
                break
        assert got[k] == pytest.approx(value)
        # The east policy's return has a closed form too.
        assert got[k] == pytest.approx(10.0 * GAMMA ** (6 - states[k, 0]))


RS_TRIALS = PlannerConfig(num_scenarios=64, depth=20, rollout_depth=20, time_per_move=None,
                          max_trials=40)


def rs_search(config, seed=3):
    problem = rocksample.make_problem(7, 8)
    rng = np.random.default_rng(seed)
    _, belief = problem.initial(rng)
    states, weights = belief.sample(config.num_scenarios, rng)
    plan = Planner(problem.model, config)
    return plan, plan.search(states, weights, rng)


def test_same_seed_and_trial_budget_give_the_same_tree():
    first, a = rs_search(RS_TRIALS)
    second, b = rs_search(RS_TRIALS)
    assert a.trials == b.trials == 40
    assert (a.action, a.value, a.nodes, a.max_depth) == (b.action, b.value, b.nodes, b.max_depth)
    np.testing.assert_array_equal(a.action_lower, b.action_lower)
    for name, table in first.tree.snapshot().items():
        np.testing.assert_array_equal(table, second.tree.snapshot()[name], err_msg=name)


def test_growing_the_tree_changes_nothing():
    big, a = rs_search(RS_TRIALS)
    small, b = rs_search(dataclasses.replace(RS_TRIALS, belief_capacity=8))
    assert small.tree.b_int.shape[0] > 8  # it did grow
    for name, table in big.tree.snapshot().items():
        np.testing.assert_array_equal(table, small.tree.snapshot()[name], err_msg=name)
    assert a.action == b.action


def test_a_full_tree_stops_the_search_cleanly():
    config = dataclasses.replace(RS_TRIALS, belief_capacity=1000, max_belief_nodes=1000)
    plan, result = rs_search(config)
    assert result.stop == "full"
    assert result.nodes <= 1000
    assert 0 <= result.action < plan.model.num_actions
    assert np.isfinite(result.value)


def test_regularisation_prunes_without_harm():
    _, plain = rs_search(RS_TRIALS)
    pruned_plan, pruned = rs_search(dataclasses.replace(RS_TRIALS, regularization=2.0))
    snapshot = pruned_plan.tree.snapshot()
    assert snapshot["b_int"][:, 6].sum() > 0  # some nodes were closed
    assert pruned.lower <= pruned.upper + 1e-9
    assert 0 <= pruned.action < pruned_plan.model.num_actions
    assert plain.lower <= plain.upper + 1e-9


@pytest.mark.parametrize("capacity", [8, 1 << 14])
def test_time_budget_stops_the_search(capacity):
    config = dataclasses.replace(RS_TRIALS, max_trials=None, time_per_move=0.05,
                                 belief_capacity=capacity)
    _, result = rs_search(config)
    assert result.stop in ("time", "gap")
    assert result.trials >= 1


def test_bad_inputs_are_refused():
    plan = planner()
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError):
        plan.search(np.zeros((4, 2)), np.full(4, 0.25), rng)
    with pytest.raises(ValueError):
        plan.search(np.zeros((4, 1)), np.full(4, 0.3), rng)
    with pytest.raises(ValueError):
        plan.search(np.zeros((4, 1)), np.array([1.5, -0.5, 0.0, 0.0]), rng)
    with pytest.raises(ValueError):
        Planner(rocksample.make_model(7, 8), dataclasses.replace(EXACT, discount=0.9))
