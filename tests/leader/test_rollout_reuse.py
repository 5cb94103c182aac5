"""Rollouts carried on from parent to child (``PlannerConfig.rollout_memory_mb``,
``Model.rollout_reuse``): the same rollout values, and so the same trees, as rollouts run afresh."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from leader.attention import TTCAttention, UniformAttention
from leader.despot import tree as tree_mod
from leader.driving import model as dm
from leader.driving.planner import LEADER_PLANNER, DrivingPlanner
from scene_factory import magic_decision

DISCOUNT = LEADER_PLANNER.discount
DEPTH = LEADER_PLANNER.rollout_depth


@pytest.fixture(scope="module")
def magic():
    """A decision on magic 30 steps in (20 agents), with TTC attention's proposal."""
    sim, z = magic_decision()
    b = UniformAttention()(None, z)
    return sim, z, b, TTCAttention()(b, z)


def stepped(row, depth, rand, prand, data, rollout_depth):
    """The search's own rollout loop in Python: (value, steps, rewards, actions, terminal)."""
    value, scale = 0.0, 1.0
    rewards, actions = [], []
    for t in range(rollout_depth):
        col = depth + t
        action = dm.default_action(row, col, prand[col], data)
        reward, _, terminal = dm.step(row, action, rand[col], data)
        rewards.append(reward)
        actions.append(action)
        value += scale * reward
        scale *= DISCOUNT
        if terminal:
            return value, t + 1, rewards, actions, True
    return value, rollout_depth, rewards, actions, False


def _planner(sim, memory_mb=LEADER_PLANNER.rollout_memory_mb, light=False, trials=60):
    config = dataclasses.replace(LEADER_PLANNER, time_per_move=None, max_trials=trials, rollout_memory_mb=memory_mb)
    return DrivingPlanner(sim, config, light_rollouts=light)


def _start(magic, seed):
    """The default-memory planner on magic, its kernels and data, a generator and K start states from it."""
    sim, z, b, q = magic
    planner = _planner(sim)
    rng = np.random.default_rng(seed)
    states, _ = planner.start_states(z, b, q, rng)
    return planner.planner.kernels, planner.model_data(z), rng, states


def test_a_recorded_rollout_and_its_shift_are_the_stepped_loop(magic):
    k, data, rng, states = _start(magic, 3)
    rand, prand = rng.random((len(states), 2 * DEPTH + 2)), rng.random((len(states), 2 * DEPTH + 2))
    store = tree_mod.Tree(8, dm.NUM_ACTIONS, 8, states.shape[1], 0, 2 * len(states), DEPTH)
    roll = store.roll
    shifted = 0
    for s in range(len(states)):
        depth = 1 + s % 3
        row = states[s].copy()
        got = k._recorded_rollout(row, depth, s, rand, prand, data, DISCOUNT, DEPTH, roll, s)
        want_row = states[s].copy()
        value, steps, rewards, actions, terminal = stepped(want_row, depth, rand[s], prand[s], data, DEPTH)
        assert got == (value, steps)
        assert list(store.roll_meta[s, :2]) == [steps, terminal]
        np.testing.assert_array_equal(store.roll_reward[s, :steps], rewards)
        np.testing.assert_array_equal(store.roll_action[s, :steps], actions)
        if not terminal:
            np.testing.assert_array_equal(store.roll_state[s], want_row)
            np.testing.assert_array_equal(row, want_row)
        # The child under the rollout's first action, one column on: its shift is its own rollout.
        child = states[s].copy()
        _, _, done = dm.step(child, actions[0], rand[s, depth], data)
        if done:
            continue
        fresh = stepped(child.copy(), depth + 1, rand[s], prand[s], data, DEPTH)
        scratch = np.empty_like(child)
        r = len(states) + s
        value, taken = k._shifted_rollout(scratch, depth + 1, s, rand, prand, data, DISCOUNT, DEPTH, roll, s, r)
        assert value == fresh[0]
        assert taken == (0 if terminal else 1)
        assert list(store.roll_meta[r, :2]) == [fresh[1], fresh[4]]
        np.testing.assert_array_equal(store.roll_reward[r, :fresh[1]], fresh[2])
        np.testing.assert_array_equal(store.roll_action[r, :fresh[1]], fresh[3])
        shifted += 1
    assert shifted > 0


def test_a_leafs_carried_rollouts_are_fresh_rollouts_of_every_action(magic):
    """Every action's step and child rollout (:func:`_carried_rollouts`) against the stepped loop: the
    first action's carried on from the parent's stored rollout, twins (a stopped ego: DEC and CUR lead
    to the same state) taking one rollout, the rest afresh."""
    k, data, rng, states = _start(magic, 5)
    states[1:3, dm.layout.EGO_SPEED] = 0.0
    n, dim, depth = len(states), states.shape[1], 2
    rand, prand = rng.random((n, depth + DEPTH + 1)), rng.random((n, depth + DEPTH + 1))
    store = tree_mod.Tree(8, dm.NUM_ACTIONS, n, dim, 0, 8 * n, DEPTH)
    counts = np.zeros(tree_mod.NUM_COUNTS, np.int64)
    roll = store.roll
    for s in range(n - 1):  # the leaf's rollouts (the last scenario has none stored)
        row = states[s].copy()
        store.roll_row[s] = k._new_roll_row(roll, counts, row, depth, s)
        value, _ = k._recorded_rollout(row, depth, s, rand, prand, data, DISCOUNT, DEPTH, roll, store.roll_row[s])
        k._memo_add(roll, store.roll_row[s], value)
    store.roll_row[n - 1] = -1
    na = dm.NUM_ACTIONS
    carried = (np.empty((na, n, dim)), np.empty((na, n)), np.empty((na, n), np.int64), np.zeros((na, n), np.bool_),
               np.empty((na, n)), np.empty((na, n), np.int64), np.zeros((na, n), np.bool_), np.empty(dim))
    scen = np.arange(n, dtype=np.int32)
    k._carried_rollouts(scen, counts, 0, n, depth, states.copy(), rand, prand, data, na, DISCOUNT, DEPTH, roll,
                        carried)
    seen, reward, obs, term, value, rows, done = carried[:7]
    for s in range(n):
        for a in range(na):
            row = states[s].copy()
            want = dm.step(row, a, rand[s, depth], data)
            np.testing.assert_array_equal(seen[a, s], row)
            assert (reward[a, s], obs[a, s], term[a, s]) == want
            assert done[a, s] == (not want[2])
            if not want[2]:
                assert value[a, s] == stepped(row.copy(), depth + 1, rand[s], prand[s], data, DEPTH)[0]
                if rows[a, s] >= 0:
                    np.testing.assert_array_equal(store.roll_start[rows[a, s]], row)
    assert counts[tree_mod.C_SHIFTED] > 0
    assert counts[tree_mod.C_TWINS] >= 2


def test_a_twin_is_another_action_with_the_same_state_and_a_rollout():
    from leader.despot.search import compile_model
    from leader.driving.planner import make_model

    k = compile_model(make_model(1, 1, 2))
    rng = np.random.default_rng(0)
    seen = rng.integers(0, 2, (3, 4, 2)).astype(np.float64)
    done = rng.random((3, 4)) < 0.7
    term = rng.random((3, 4)) < 0.2
    for a in range(3):
        for i in range(4):
            same = [b for b in range(3) if b != a and done[b, i] and not term[b, i]
                    and np.array_equal(seen[b, i], seen[a, i])]
            assert k._twin(seen, done, term, 3, a, i) == (same[0] if same else -1)


def test_the_memo_finds_a_rollout_by_its_start_state_depth_and_scenario_bit_for_bit():
    """The rollout memo (:func:`_memo_find`, :func:`_memo_add`) against a dictionary."""
    from leader.despot.search import compile_model
    from leader.driving.planner import make_model

    k = compile_model(make_model(1, 1, 2))
    rng = np.random.default_rng(1)
    store = tree_mod.Tree(8, 3, 8, 4, 0, 40, 2)
    roll = store.roll
    counts = np.zeros(tree_mod.NUM_COUNTS, np.int64)
    assert store.roll_memo.shape[0] >= 80
    want = {}
    pool = rng.integers(-1, 2, (6, 4)).astype(np.float64)
    for _ in range(60):
        state, depth, scenario = pool[rng.integers(6)].copy(), int(rng.integers(3)), int(rng.integers(2))
        key = (state.tobytes(), depth, scenario)
        got = k._memo_find(roll, state, depth, scenario)
        assert got == want.get(key, -1)
        if got < 0:
            r = k._new_roll_row(roll, counts, state, depth, scenario)
            if r >= 0:
                k._memo_add(roll, r, float(r))
                want[key] = r
    assert 0 < len(want) == counts[tree_mod.C_ROLLS]
    zero = np.zeros(4)
    r = k._new_roll_row(roll, counts, zero, 9, 0)
    k._memo_add(roll, r, 0.0)
    assert k._memo_find(roll, zero.copy(), 9, 0) == r
    assert k._memo_find(roll, -zero, 9, 0) == -1  # -0.0 == 0.0, but not bit for bit


def test_a_search_after_another_is_the_search_alone(magic):
    """The memo and the store start empty in every search: a planner that searched another
    decision first grows the same tree as a fresh one."""
    sim, z, b, q = magic
    used = _planner(sim)
    used.plan(z, b, b, np.random.default_rng(11))  # another proposal: other start states and tables
    first = used.plan(z, b, q, np.random.default_rng(0))
    fresh = _planner(sim)
    second = fresh.plan(z, b, q, np.random.default_rng(0))
    assert used.planner.tree.counts[tree_mod.C_MEMO] > 0
    assert (first.action, first.value, first.lower, first.upper, first.nodes) == (
        second.action, second.value, second.lower, second.upper, second.nodes)
    for table, values in used.planner.tree.snapshot().items():
        np.testing.assert_array_equal(values, fresh.planner.tree.snapshot()[table], err_msg=table)


@pytest.mark.parametrize("seed", [0, 1])
def test_carried_rollouts_give_the_same_tree(magic, seed):
    """With the store, with none, and with one that runs out mid-search: the same trees bit for bit."""
    sim, z, b, q = magic
    runs = []
    for memory in (0.0, 0.05, LEADER_PLANNER.rollout_memory_mb):
        planner = _planner(sim, memory)
        result = planner.plan(z, b, q, np.random.default_rng(seed))
        tree = planner.planner.tree
        runs.append((result, tree.snapshot(), int(tree.counts[tree_mod.C_SHIFTED]),
                     int(tree.counts[tree_mod.C_ROLLS]), tree.roll_state.shape[0],
                     int(tree.counts[tree_mod.C_ROLLOUT_STEPS]), int(tree.counts[tree_mod.C_REPLAY_STEPS]),
                     int(tree.counts[tree_mod.C_MEMO])))
    (base, want, shifted0, _, _, steps0, replays0, _) = runs[0]
    assert shifted0 == 0
    assert runs[2][6] == 0 < replays0  # with every rollout stored, no leaf replays its states
    assert 0 < runs[1][4] == runs[1][3] < runs[2][3] < runs[2][4]  # a small store fills, the default one not
    assert 0 < runs[1][2] < runs[2][2]
    assert runs[2][7] > 0  # the default store finds other nodes' rollouts
    assert runs[2][5] < runs[1][5] < steps0
    for result, snapshot, *_ in runs[1:]:
        assert (result.action, result.value, result.lower, result.upper, result.trials, result.nodes,
                result.expansions, result.max_depth) == (base.action, base.value, base.lower, base.upper,
                                                         base.trials, base.nodes, base.expansions, base.max_depth)
        np.testing.assert_array_equal(result.action_lower, base.action_lower)
        for table, values in snapshot.items():
            np.testing.assert_array_equal(values, want[table], err_msg=table)


def test_light_rollouts_are_never_carried_on(magic):
    sim, z, b, q = magic
    planner = _planner(sim, light=True, trials=20)
    assert not planner.planner.reuses_rollouts(planner.model_data(z))
    planner.plan(z, b, q, np.random.default_rng(0))
    assert planner.planner.tree.counts[tree_mod.C_SHIFTED] == 0
    full = _planner(sim, trials=20)
    assert full.planner.reuses_rollouts(full.model_data(z))
