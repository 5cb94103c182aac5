"""Fixed-seed, fixed-trial searches pinned to the numbers the search gave when
they were written: a speed-up of the search must leave its tree as it was.

Each case pins the action, the value and the root bounds (bit for bit, as
reprs) and the tree's statistics. Where a change to the search is meant to
change them, update the numbers in the same commit and say why there.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from leader.despot import tree as tree_mod
from leader.despot.benchmark import make_problem
from leader.despot.config import DESPOT_BENCHMARK
from leader.despot.search import Planner

# One worker runs the tests on the classic problems, so their searches compile once in a run
# whose numba cache is cold, not on every worker at the same time.
pytestmark = pytest.mark.xdist_group("despot_problems")

# problem, trials, seed -> (action, value, lower, upper, nodes, expansions, max_depth). Tag re-pinned when
# its default policy became the C++ DESPOT's MODE-MDP on a node's scenarios (the mode of the set, not of
# the exact belief carried in every row): its lower bounds are meant to change; the search is as it was.
PROBLEMS = {
    ("tag", 20, 3): (0, "-6.134028306075123", "-6.134028306075123", "0.530508643407064", 497, 71, 10),
    ("rocksample-7-8", 100, 3): (6, "13.394645511617883", "13.394645511617883", "25.722922614980945", 21144,
                                 1028, 20),
    ("rocksample-11-11", 60, 3): (6, "11.001751043765845", "11.001751043765845", "29.04252751575648", 10973,
                                  411, 14),
}
# seed -> the same, for the driving planner on magic with 20 agents and TTC attention. Re-pinned when
# the crowd's constraint towards the ego became the boxes' exact velocity obstacle (sim2d.gamma): the
# model's agents move differently near the ego, so the trees are meant to change; the search is as it was.
# Re-pinned again when the crowd (and so the model) gained car-following and the model lost its yield
# cone (sim2d.gamma, leader.driving.model): agents ahead of the ego no longer make room for it, agents
# behind follow it, and attentive agents yield at conflicts in the model as in the world.
DRIVING = {
    0: (0, "-3.7240958994221445", "-3.7240958994221445", "-2.988182689052152", 502, 163, 12),
    1: (0, "-4.161299158121145", "-4.161299158121145", "-2.994859101286273", 493, 160, 12),
}


def pinned(result):
    return (result.action, repr(result.value), repr(result.lower), repr(result.upper), result.nodes,
            result.expansions, result.max_depth)


@pytest.mark.parametrize("name, trials, seed", list(PROBLEMS))
def test_benchmark_search_is_pinned(name, trials, seed):
    problem = make_problem(name)
    config = dataclasses.replace(DESPOT_BENCHMARK, time_per_move=None, max_trials=trials,
                                 discount=problem.discount)
    rng = np.random.default_rng(seed)
    _, belief = problem.initial(rng)
    states, weights = belief.sample(config.num_scenarios, rng)
    result = Planner(problem.model, config).search(states, weights, rng)
    assert result.trials == trials
    assert pinned(result) == PROBLEMS[(name, trials, seed)]


@pytest.fixture(scope="module")
def magic_decision():
    from leader.attention import TTCAttention, UniformAttention
    from leader.driving.planner import LEADER_PLANNER, DrivingPlanner
    from scene_factory import magic_decision as busy_decision

    sim, z = busy_decision()
    planner = DrivingPlanner(sim, dataclasses.replace(LEADER_PLANNER, time_per_move=None, max_trials=100))
    b = UniformAttention()(None, z)
    return planner, z, b, TTCAttention()(b, z)


@pytest.mark.parametrize("seed", list(DRIVING))
def test_driving_search_is_pinned(magic_decision, seed):
    planner, z, b, q = magic_decision
    assert int(z.exo_valid.sum()) == 20
    result = planner.plan(z, b, q, np.random.default_rng(seed))
    assert result.trials == 100
    assert pinned(result) == DRIVING[seed]


@pytest.mark.parametrize("name", ["tag", "rocksample-7-8"])
def test_kept_states_and_replays_give_the_same_tree(name):
    """Nodes start from their parent's kept states, or replay from the root
    where none are kept (state_memory_mb = 0, or a small budget that runs out
    mid-search): the trees are the same."""
    problem = make_problem(name)
    trees = []
    for memory in (0.0, 0.5, DESPOT_BENCHMARK.state_memory_mb):
        config = dataclasses.replace(DESPOT_BENCHMARK, time_per_move=None, max_trials=15,
                                     discount=problem.discount, state_memory_mb=memory)
        rng = np.random.default_rng(7)
        _, belief = problem.initial(rng)
        states, weights = belief.sample(config.num_scenarios, rng)
        planner = Planner(problem.model, config)
        result = planner.search(states, weights, rng)
        snapshot = planner.tree.snapshot()
        kept = snapshot["b_int"][:, tree_mod.B_STATES]
        trees.append((result, snapshot, int((kept >= 0).sum())))
    assert trees[0][2] == 0 < trees[1][2] < trees[2][2]  # none, some, all expanded nodes kept
    for result, snapshot, _ in trees[1:]:
        assert pinned(result) == pinned(trees[0][0])
        for table, values in snapshot.items():
            want = trees[0][1][table]
            if table == "b_int":
                values, want = np.delete(values, tree_mod.B_STATES, 1), np.delete(want, tree_mod.B_STATES, 1)
            np.testing.assert_array_equal(values, want, err_msg=table)
