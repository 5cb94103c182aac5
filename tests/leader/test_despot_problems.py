"""Tag and RockSample models, their beliefs, and the planner on them."""

from __future__ import annotations

import dataclasses
import itertools
import json

import numpy as np
import pytest

from leader_cli import main as cli
from leader.despot.belief import ParticleBelief
from leader.despot.config import DESPOT_BENCHMARK, PlannerConfig
from leader.despot.episode import episode_generators, run_episode
from leader.despot.problems import rocksample, tag
from leader.despot.search import Planner

# One worker runs the tests on the classic problems, so their searches compile once in a run
# whose numba cache is cold, not on every worker at the same time.
pytestmark = pytest.mark.xdist_group("despot_problems")

GAMMA = 0.95


@pytest.fixture(scope="module")
def tag_model():
    return tag.make_model()


def opponent_transitions(data) -> np.ndarray:
    """trans[robot, opponent, next] rebuilt from the model's gather tables."""
    in_cells, in_prob = data[tag.D_IN_CELLS], data[tag.D_IN_PROB]
    n = tag.NUM_CELLS
    trans = np.zeros((n, n, n))
    for r, c, j in itertools.product(range(n), range(n), range(in_cells.shape[2])):
        if in_prob[r, c, j] > 0:
            trans[r, in_cells[r, c, j], c] += in_prob[r, c, j]
    return trans


def test_tag_floor_and_opponent(tag_model):
    cells = tag.floor_cells()
    assert len(cells) == 29 and len({tuple(c) for c in cells}) == 29
    trans = opponent_transitions(tag_model.data)
    np.testing.assert_allclose(trans.sum(axis=2), 1.0)
    index = {tuple(c): i for i, c in enumerate(cells)}
    robot, opp = index[(0, 0)], index[(3, 1)]
    # Away along x (0.4); away along y is a wall, so it stays (0.4 + 0.2).
    assert trans[robot, opp, index[(4, 1)]] == pytest.approx(0.4)
    assert trans[robot, opp, opp] == pytest.approx(0.6)
    robot, opp = index[(6, 0)], index[(6, 3)]  # same column: 0.2 each way along x
    assert trans[robot, opp, index[(5, 3)]] == pytest.approx(0.2)
    assert trans[robot, opp, index[(7, 3)]] == pytest.approx(0.2)
    assert trans[robot, opp, index[(6, 4)]] == pytest.approx(0.4)
    # The step draws from the same distribution.
    rng = np.random.default_rng(0)
    belief = tag.TagBelief(robot, np.full(29, 1 / 29), tag_model.data)
    counts = np.zeros(29)
    for u in rng.random(4000):
        row = belief.row(opp)
        reward, _, terminal = tag.step(row, tag.NORTH, u, tag_model.data)
        assert reward == tag.REWARD_MOVE and not terminal
        counts[int(row[1])] += 1
    np.testing.assert_allclose(counts / 4000, trans[robot, opp], atol=0.03)


def test_tag_rewards(tag_model):
    belief = tag.TagBelief(5, np.full(29, 1 / 29), tag_model.data)
    assert tag.step(belief.row(5), tag.TAG, 0.5, tag_model.data)[::2] == (10.0, True)
    assert tag.step(belief.row(6), tag.TAG, 0.5, tag_model.data)[::2] == (-10.0, False)
    row = belief.row(20)
    assert tag.step(row, tag.WEST, 0.5, tag_model.data)[0] == -1.0
    assert int(row[0]) == 4


def test_tag_belief_is_exact_bayes(tag_model):
    trans = opponent_transitions(tag_model.data)
    rng = np.random.default_rng(1)
    prior = rng.dirichlet(np.ones(29))
    belief = tag.TagBelief(3, prior, tag_model.data)
    for action in (tag.EAST, tag.TAG):
        robot_after = tag_model.data[tag.D_MOVE][3, action]
        twin = prior.copy()
        if action == tag.TAG:
            twin[3] = 0.0  # the episode went on: the tag missed
        twin = twin @ trans[3]
        twin[robot_after] = 0.0
        np.testing.assert_allclose(belief.update(action, robot_after).opponent, twin / twin.sum())
    seen = belief.update(tag.EAST, 4 + tag.OBS_SEEN)
    assert seen.robot == 4 and seen.opponent[4] == 1.0


def test_tag_default_policy_is_a_set_policy_and_the_model_says_so(tag_model):
    """Tag's policy reads a node's scenarios as a set (rollout_group defines it); a model that says so and
    also hands the search a per-scenario rollout, or none at all, is refused by name."""
    assert tag_model.set_policy and tag_model.rollout is None and tag_model.rollout_reuse is None
    with pytest.raises(ValueError, match="'tag'.*set policy"):
        dataclasses.replace(tag_model, rollout=tag.rollout_group)
    with pytest.raises(ValueError, match="'tag'.*set policy"):
        dataclasses.replace(tag_model, rollout_group=None)


def test_tag_upper_bound_is_above_the_mdp_value(tag_model):
    """A NumPy value iteration of the fully observable game bounds what any
    robot can get; the heuristic must not fall under it."""
    move = tag_model.data[tag.D_MOVE]
    trans = opponent_transitions(tag_model.data)
    value = np.zeros((29, 29))
    same = np.eye(29, dtype=bool)
    for _ in range(600):
        q = [np.where(same & (a == tag.TAG), 10.0,
                      (-10.0 if a == tag.TAG else -1.0)
                      + GAMMA * np.einsum("rop,rp->ro", trans, value[move[:, a]]))
             for a in range(5)]
        value = np.max(q, axis=0)
    belief = tag.TagBelief(0, np.full(29, 1 / 29), tag_model.data)
    for r, o in itertools.product(range(29), range(29)):
        row = belief.row(o)
        row[0] = r
        assert tag.upper_bound(row, 0, GAMMA, tag_model.data) >= value[r, o] - 1e-9


def test_particle_belief_tracks_the_exact_one(tag_model):
    rng = np.random.default_rng(2)
    exact = tag.TagBelief(10, np.full(29, 1 / 29), tag_model.data)
    states, _ = exact.sample(4000, rng)
    particles = ParticleBelief(tag_model, states, rng)
    for action in (tag.EAST, tag.EAST, tag.NORTH):
        robot_after = int(tag_model.data[tag.D_MOVE][exact.robot, action])
        exact = exact.update(action, robot_after)
        particles = particles.update(action, robot_after)
    histogram = np.bincount(particles.particles[:, 1].astype(int), minlength=29)
    assert 0.5 * np.abs(histogram / histogram.sum() - exact.opponent).sum() < 0.06


def test_rocksample_layouts():
    np.testing.assert_array_equal(rocksample.layout(7, 8)[[0, 7]], [[2, 0], [1, 6]])
    assert rocksample.layout(11, 11).shape == (11, 2)
    big = rocksample.layout(15, 15)
    assert len({tuple(c) for c in big}) == 15 and (0, 7) not in {tuple(c) for c in big}
    np.testing.assert_array_equal(big, rocksample.layout(15, 15))


# The C++ DESPOT's fixed layouts (examples/cpp_models/rock_sample/src/base/base_rock_sample.cpp,
# BaseRockSample::Init_N_K), rock i at row i.
CXX_LAYOUTS = {
    (4, 4): [[3, 1], [2, 1], [1, 3], [1, 0]],
    (5, 5): [[2, 4], [0, 4], [3, 3], [2, 2], [4, 1]],
    (5, 7): [[1, 0], [2, 1], [1, 2], [2, 2], [4, 2], [0, 3], [3, 4]],
    (7, 8): [[2, 0], [0, 1], [3, 1], [6, 3], [2, 4], [3, 4], [5, 5], [1, 6]],
    (11, 11): [[0, 3], [0, 7], [1, 8], [2, 4], [3, 3], [3, 8], [4, 3], [5, 8], [6, 1], [9, 3], [9, 9]],
}


@pytest.mark.parametrize("size,num_rocks", sorted(CXX_LAYOUTS))
def test_rocksample_fixed_layouts_are_the_cxx_despots(size, num_rocks):
    np.testing.assert_array_equal(rocksample.layout(size, num_rocks), CXX_LAYOUTS[(size, num_rocks)])


def test_rocksample_plays_a_given_layout_and_refuses_a_bad_one():
    # The C++'s (15, 15) drawn at -r 1, one rock per row.
    rocks = [[7, 12], [8, 12], [2, 8], [9, 8], [0, 8], [1, 11], [6, 6], [10, 9], [0, 1], [6, 7],
             [6, 4], [6, 9], [0, 11], [0, 10], [7, 9]]
    problem = rocksample.make_problem(15, 15, rocks=rocks)
    data = problem.model.data
    np.testing.assert_array_equal(data[rocksample.D_ROCKS], rocks)
    for i, (x, y) in enumerate(rocks):
        assert data[rocksample.D_GRID][x, y] == i
    assert (data[rocksample.D_GRID] >= 0).sum() == 15
    default = rocksample.make_model(7, 8)
    given = rocksample.make_model(7, 8, rocks=CXX_LAYOUTS[(7, 8)])
    for a, b in zip(default.data, given.data):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="distinct"):
        rocksample.make_model(5, 2, rocks=[[1, 1], [1, 1]])
    with pytest.raises(ValueError, match="grid"):
        rocksample.make_model(5, 2, rocks=[[1, 1], [5, 0]])
    with pytest.raises(ValueError, match="shape"):
        rocksample.make_model(5, 2, rocks=[[1, 1]])


def test_rocksample_step():
    model = rocksample.make_model(7, 8)
    data = model.data
    row = np.array([6.0, 3.0] + [1.0] * 8)
    assert rocksample.step(row.copy(), rocksample.EAST, 0.5, data)[::2] == (10.0, True)
    assert rocksample.step(row.copy(), rocksample.WEST, 0.5, data)[0] == 0.0
    at_rock = np.array([6.0, 3.0] + [1.0] * 8)  # rock 3 lies at (6, 3)
    assert rocksample.step(at_rock, rocksample.SAMPLE, 0.5, data)[0] == 10.0
    assert at_rock[2 + 3] == 0.0
    assert rocksample.step(at_rock, rocksample.SAMPLE, 0.5, data)[0] == -10.0
    empty = np.array([0.0, 0.0] + [1.0] * 8)
    assert rocksample.step(empty.copy(), rocksample.SAMPLE, 0.5, data)[0] == -100.0
    assert rocksample.step(empty.copy(), rocksample.SOUTH, 0.5, data)[0] == -100.0
    # A check reads right with the efficiency at that distance.
    eff = data[rocksample.D_EFFICIENCY][0, 0, 7]
    assert eff == pytest.approx(0.5 * (1 + 2 ** (-np.hypot(1, 6) / 20)))
    reads = [rocksample.step(empty, rocksample.CHECK + 7, u, data)[1] for u in np.linspace(0, 1, 1000, endpoint=False)]
    assert np.mean(np.array(reads) == rocksample.OBS_GOOD) == pytest.approx(eff, abs=0.002)


def test_rocksample_upper_bound_is_the_known_rocks_value():
    """Brute force over every order of visiting the good rocks on a small grid."""
    model = rocksample.make_model(5, 3)
    rocks = rocksample.layout(5, 3)

    def best(pos, good):
        value = 10.0 * GAMMA ** (5 - pos[0] - 1)
        for order_len in range(1, len(good) + 1):
            for order in itertools.permutations(good, order_len):
                t, here, total = 0, pos, 0.0
                for i in order:
                    t += abs(here[0] - rocks[i][0]) + abs(here[1] - rocks[i][1])
                    total += 10.0 * GAMMA**t
                    t += 1
                    here = rocks[i]
                total += 10.0 * GAMMA ** (t + 5 - here[0] - 1)
                value = max(value, total)
        return value

    for x, y in ((0, 2), (4, 4), tuple(rocks[1])):
        for bits in itertools.product((0.0, 1.0), repeat=3):
            row = np.array([x, y, *bits], dtype=np.float64)
            good = [i for i in range(3) if bits[i]]
            assert rocksample.upper_bound(row, 0, GAMMA, model.data) == pytest.approx(
                best((x, y), good))


def test_rocksample_belief():
    model = rocksample.make_model(7, 8)
    belief = rocksample.RockBelief(0, 3, np.full(8, 0.5), model.data)
    eff = model.data[rocksample.D_EFFICIENCY][0, 3, 2]
    checked = belief.update(rocksample.CHECK + 2, rocksample.OBS_GOOD)
    assert checked.good[2] == pytest.approx(eff)
    assert checked.good[[0, 1, 3]] == pytest.approx([0.5] * 3)
    moved = checked.update(rocksample.NORTH, rocksample.OBS_NONE)
    assert (moved.x, moved.y) == (0, 4)
    sampled = rocksample.RockBelief(2, 0, np.full(8, 0.5), model.data).update(
        rocksample.SAMPLE, rocksample.OBS_NONE)
    assert sampled.good[0] == 0.0


def test_planner_beats_a_random_policy_on_rocksample_7_8():
    problem = rocksample.make_problem(7, 8)
    config = PlannerConfig(num_scenarios=32, depth=30, rollout_depth=10, time_per_move=None,
                           max_trials=30)
    planner = Planner(problem.model, config)
    planned = [run_episode(problem, planner, w, p).discounted_return
               for w, p in episode_generators(7, 4)]
    randoms = []
    for world_rng, _ in episode_generators(7, 20):
        state, _ = problem.initial(world_rng)
        total, scale = 0.0, 1.0
        for _ in range(problem.max_steps):
            action = int(world_rng.integers(problem.model.num_actions))
            reward, _, terminal = rocksample.step(state, action, world_rng.random(),
                                                  problem.model.data)
            total += scale * reward
            scale *= GAMMA
            if terminal:
                break
        randoms.append(total)
    assert np.mean(planned) > 10.0
    assert np.mean(planned) > np.mean(randoms) + 20.0


def test_bench_command_prints_one_json_line(capsys):
    status = cli.main(["bench", "despot", "--problem", "tag", "--trials", "3", "--episodes", "2",
                       "--scenarios", "20", "--max-steps", "5", "--no-progress"])
    assert status == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("problem", "time_per_move", "episodes", "reward", "reward_se", "trials_per_s",
                "nodes_per_s"):
        assert key in line
    assert line["problem"] == "tag" and line["episodes"] == 2 and line["max_trials"] == 3
    with pytest.raises(SystemExit):
        cli.main(["bench", "despot", "--problem", "nowhere", "--episodes", "1"])


def test_benchmark_episodes_on_a_particle_belief_track_it_and_refuse_a_negative_count():
    """``particles=N``: the agent's belief is a particle filter of N draws from the exact one (the C++
    DESPOT keeps one), the same seed giving the same episodes; a negative count is refused by name."""
    from leader.despot import benchmark

    config = dataclasses.replace(DESPOT_BENCHMARK, num_scenarios=20)
    runs = [benchmark.run("tag", episodes=2, time_per_move=None, max_trials=3, seed=4, config=config,
                          max_steps=6, progress=False, particles=300) for _ in range(2)]
    assert runs[0]["belief"] == "300 particles" and runs[0]["reward"] == runs[1]["reward"]
    exact = benchmark.run("tag", episodes=2, time_per_move=None, max_trials=3, seed=4, config=config,
                          max_steps=6, progress=False)
    assert exact["belief"] == "exact"
    _, belief = benchmark.with_particle_belief(benchmark.make_problem("tag"), 300).initial(
        np.random.default_rng(0))
    assert isinstance(belief, ParticleBelief) and len(belief.particles) == 300
    with pytest.raises(ValueError, match="particles"):
        benchmark.run("tag", episodes=1, max_trials=3, time_per_move=None, particles=-1, progress=False)


def stepped_rollout(model, row, depth, rand, prand, rollout_depth):
    """The search's own rollout loop in Python: the twin of a model's ``rollout``."""
    value, scale = 0.0, 1.0
    for t in range(rollout_depth):
        col = depth + t
        action = model.default_action(row, col, prand[col], model.data)
        reward, _, terminal = model.step(row, action, rand[col], model.data)
        value += scale * reward
        scale *= GAMMA
        if terminal:
            return value, t + 1
    return value, rollout_depth


def tag_rows(model, rng, num):
    """Rows of Tag beliefs met along a few random histories, with opponents from them."""
    rows = []
    belief = tag.TagBelief(int(rng.integers(tag.NUM_CELLS)), np.full(tag.NUM_CELLS, 1 / 29), model.data)
    for _ in range(num):
        rows.append(belief.row(int(rng.choice(tag.NUM_CELLS, p=belief.opponent))))
        action = int(rng.integers(tag.NUM_ACTIONS))
        truth = rows[-1].copy()
        _, obs, terminal = model.step(truth, action, rng.random(), model.data)
        if not terminal:
            belief = belief.update(action, int(obs))
    return rows


def test_rocksamples_own_rollout_equals_the_stepped_policy_bit_for_bit():
    model = rocksample.make_model(7, 8)
    rng = np.random.default_rng(5)
    for _ in range(40):
        row = np.concatenate([rng.integers(0, 7, 2), rng.integers(0, 2, 8)]).astype(np.float64)
        rand, prand = rng.random(30), rng.random(30)
        for rollout_depth in (0, 3, 20):
            got = rocksample.rollout(row.copy(), 2, rand, prand, model.data, GAMMA, rollout_depth)
            assert got == stepped_rollout(model, row.copy(), 2, rand, prand, rollout_depth)


def mode_mdp_rollout(data, rows, ks, weights, depth, rand, rollout_depth):
    """The C++ DESPOT's ``DefaultPolicy::RecursiveValue`` with its ``ModeStatePolicy`` on Tag, in plain
    Python: (each row's discounted return, the steps taken in all)."""
    move, cdf, cells, mdp = data[tag.D_MOVE], data[tag.D_OPP_CDF], data[tag.D_OPP_CELLS], data[tag.D_MDP_ACTION]
    values = [0.0] * len(rows)
    steps = [0]

    def recurse(part, robot, t, scale):
        if t == rollout_depth:
            steps[0] += len(part) * rollout_depth
            return
        mass, mode, most = {}, part[0][1], 0.0
        for j, o in part:
            mass[o] = mass.get(o, 0.0) + weights[ks[j]]
            if mass[o] > most:
                most, mode = mass[o], o
        action = int(mdp[robot, mode])
        new_robot = int(move[robot, action])
        parts = {False: [], True: []}
        for j, o in part:
            if action == tag.TAG and o == robot:
                values[j] += scale * tag.REWARD_TAG
                steps[0] += t + 1
                continue
            values[j] += scale * (tag.REWARD_MISS if action == tag.TAG else tag.REWARD_MOVE)
            x = int(np.argmax(rand[ks[j], depth + t] < cdf[robot, o]))
            o = int(cells[robot, o, x])
            parts[o == new_robot].append((j, o))
        for seen in (False, True):
            if parts[seen]:
                recurse(parts[seen], new_robot, t + 1, scale * GAMMA)

    recurse([(j, int(row[1])) for j, row in enumerate(rows)], int(rows[0][0]), 0, 1.0)
    return values, steps[0]


@pytest.mark.parametrize("uniform", [True, False])
def test_tags_group_rollout_is_the_cxx_mode_mdp_rollout(tag_model, uniform):
    """A node's scenarios rolled out together follow the C++ DESPOT's MODE-MDP policy on their set: the
    same returns, bit for bit, and the same steps as its recursion over observation parts, with equal
    weights (ties go to the first cell to reach the top) and unequal ones."""
    rng = np.random.default_rng(6)
    depth, cols = 2, 60
    for base in tag_rows(tag_model, rng, 6):
        rows = np.repeat(base[None, :], 40, axis=0)
        rows[:, 1] = rng.integers(tag.NUM_CELLS, size=40)
        ks = rng.permutation(60)[:40]
        weights = np.full(60, 1 / 60) if uniform else rng.random(60)
        rand, prand = rng.random((60, cols)), rng.random((60, cols))
        members = rng.permutation(40)
        for m in (1, 7, 40):
            for rollout_depth in (0, 2, 40):
                values = np.full(m, np.nan)
                steps = tag.rollout_group(rows.copy(), members, m, ks, weights, depth, rand, prand, tag_model.data,
                                          GAMMA, rollout_depth, values)
                want, want_steps = mode_mdp_rollout(tag_model.data, rows[members[:m]], ks[:m], weights, depth,
                                                    rand, rollout_depth)
                assert values.tolist() == want
                assert steps == want_steps


def test_tags_group_rollout_follows_the_set_not_a_scenarios_hidden_opponent(tag_model):
    """A scenario whose opponent hides in the room, among scenarios whose opponents are at the corridor's
    west end, follows them (one action for the set), and so returns what it would not alone."""
    data = tag_model.data
    rows = np.array([[16, 0], [16, 0], [16, 0], [16, 27]], dtype=np.float64)  # the robot at (6, 1)
    rand = np.random.default_rng(7).random((4, 60))
    together = np.empty(4)
    tag.rollout_group(rows.copy(), np.arange(4), 4, np.arange(4), np.ones(4), 0, rand, rand, data, GAMMA, 40,
                      together)
    alone = np.empty(1)
    tag.rollout_group(rows.copy(), np.array([3]), 1, np.array([3]), np.ones(4), 0, rand, rand, data, GAMMA, 40,
                      alone)
    assert data[tag.D_MDP_ACTION][16, 0] != data[tag.D_MDP_ACTION][16, 27]
    assert together[3] != alone[0]



def test_a_tag_trees_kept_states_rerun_its_leaves_rollouts(tag_model):
    """The profile's yardstick for a set policy reruns the rollouts of a search's expanded nodes from the
    states the tree kept, with the search's own random tables: those are the rollouts the nodes got as
    leaves (their default values, to rounding), and the kernel that times them runs the same ones."""
    from leader.despot import tree as tree_mod

    config = PlannerConfig(num_scenarios=100, depth=30, rollout_depth=30, max_trials=15, time_per_move=None,
                           discount=GAMMA)
    planner = Planner(tag_model, config)
    rng = np.random.default_rng(8)
    belief = tag.TagBelief(3, np.full(tag.NUM_CELLS, 1 / tag.NUM_CELLS), tag_model.data)
    states, weights = belief.sample(config.num_scenarios, rng)
    state = rng.bit_generator.state
    planner.search(states, weights, rng)
    rng.bit_generator.state = state  # the search's tables, drawn again
    columns = config.depth + config.rollout_depth
    rand, prand = rng.random((len(states), columns)), rng.random((len(states), columns))
    tree = planner.tree
    checked, total = 0, 0.0
    for b in range(int(tree.counts[tree_mod.C_BELIEF])):
        first = tree.b_int[b, tree_mod.B_STATES]
        if first < 0 or tree.b_int[b, tree_mod.B_FIRST_CHILD] < 0:
            continue
        n, start, depth = (int(tree.b_int[b, f]) for f in (tree_mod.B_SCEN_COUNT, tree_mod.B_SCEN_START,
                                                             tree_mod.B_DEPTH))
        ks = tree.scen[start:start + n].astype(np.int64)
        values = np.empty(n)
        tag.rollout_group(tree.states[first:first + n].copy(), np.arange(n), n, ks, weights, depth, rand, prand,
                          tag_model.data, GAMMA, config.rollout_depth, values)
        default = sum(weights[k] * v for k, v in zip(ks, values)) * GAMMA**depth
        assert default == pytest.approx(tree.b_float[b, tree_mod.B_DEFAULT], rel=1e-12, abs=1e-12)
        checked += 1
        total += values.sum()
    assert checked > 3
    unit = np.zeros(tree_mod.NUM_COUNTS, np.int64)
    unit[tree_mod.C_BELIEF] = tree.counts[tree_mod.C_BELIEF]
    got = planner.kernels._unit_tree_rollouts(tree.b_int, tree.scen, tree.states, weights, rand, prand,
                                              tag_model.data, GAMMA, config.rollout_depth, unit)
    assert got == pytest.approx(total, rel=1e-12) and unit[tree_mod.C_ROLLOUT_STEPS] > 0
