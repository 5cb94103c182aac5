"""Independent searches side by side (``PlannerConfig.searches``): what they answer, and that it is reproducible."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from leader.despot.config import PlannerConfig
from leader.despot.problems import rocksample
from leader.despot.search import Planner, _copy_data

# One worker runs the tests on the classic problems, so their searches compile once in a run
# whose numba cache is cold, not on every worker at the same time.
pytestmark = pytest.mark.xdist_group("despot_problems")

ONE = PlannerConfig(num_scenarios=64, depth=20, rollout_depth=20, time_per_move=None, max_trials=60)


@pytest.fixture(scope="module")
def problem():
    model = rocksample.make_model(7, 8)
    return model, rocksample.RockBelief(0, 3, np.full(8, 0.5), model.data)


def _start(belief, seed, k=ONE.num_scenarios):
    return belief.sample(k, np.random.default_rng(seed))


def test_two_searches_answer_the_mean_of_two_single_searches(problem):
    model, belief = problem
    states, weights = _start(belief, 1)
    single = Planner(model, ONE)
    rng = np.random.default_rng(7)
    # Search 0 draws its random tables first, then search 1: the same draws as two searches in turn.
    first = single.search(states, weights, rng)
    second = single.search(states, weights, rng)
    both = Planner(model, dataclasses.replace(ONE, searches=2)).search(states, weights, np.random.default_rng(7))
    mean = np.mean([first.action_lower, second.action_lower], axis=0)
    np.testing.assert_array_equal(both.action_lower, mean)
    np.testing.assert_array_equal(both.action_upper, np.mean([first.action_upper, second.action_upper], axis=0))
    assert both.action == int(np.argmax(mean))
    assert both.value == mean[both.action]
    assert both.trials == first.trials + second.trials == 2 * ONE.max_trials
    assert both.nodes == first.nodes + second.nodes
    assert both.max_depth == max(first.max_depth, second.max_depth)


def test_each_search_may_take_its_own_start_states(problem):
    model, belief = problem
    (s0, w0), (s1, w1) = _start(belief, 1), _start(belief, 2)
    single = Planner(model, ONE)
    rng = np.random.default_rng(9)
    first, second = single.search(s0, w0, rng), single.search(s1, w1, rng)
    both = Planner(model, dataclasses.replace(ONE, searches=2)).search(
        np.stack([s0, s1]), np.stack([w0, w1]), np.random.default_rng(9))
    np.testing.assert_array_equal(both.action_lower, np.mean([first.action_lower, second.action_lower], axis=0))


def test_parallel_searches_are_reproducible_bit_for_bit(problem):
    model, belief = problem
    states, weights = _start(belief, 4)
    cfg = dataclasses.replace(ONE, searches=3)
    runs = [Planner(model, cfg).search(states, weights, np.random.default_rng(11)) for _ in range(2)]
    again = Planner(model, cfg)
    runs += [again.search(states, weights, np.random.default_rng(11)) for _ in range(2)]
    for r in runs[1:]:
        np.testing.assert_array_equal(r.action_lower, runs[0].action_lower)
        assert (r.action, r.trials, r.nodes, r.expansions) == (runs[0].action, runs[0].trials, runs[0].nodes,
                                                              runs[0].expansions)


def test_a_clock_budget_holds_for_every_search(problem):
    model, belief = problem
    states, weights = _start(belief, 5)
    cfg = dataclasses.replace(ONE, searches=2, max_trials=None, time_per_move=0.05)
    result = Planner(model, cfg).search(states, weights, np.random.default_rng(1))
    assert result.stop == "time" and result.trials >= 2
    assert np.all(np.isfinite(result.action_lower))


def test_the_copies_of_the_data_are_their_own_and_keep_their_types():
    from leader.driving import model as dm

    data = dm.empty_data(3, 2, 5, 4)
    frozen = np.arange(3.0)
    frozen.flags.writeable = False
    data = data._replace(inputs=data.inputs._replace(length=frozen))
    copy = _copy_data(data)
    assert type(copy) is type(data) and type(copy.scratch) is type(data.scratch)
    assert copy.inputs.params == data.inputs.params
    for a, b in zip(_arrays(data), _arrays(copy)):
        assert not np.shares_memory(a, b)
        assert (a.dtype, a.shape, a.flags.writeable) == (b.dtype, b.shape, b.flags.writeable)
        np.testing.assert_array_equal(a, b)
    assert not copy.inputs.length.flags.writeable


def _arrays(value):
    if isinstance(value, np.ndarray):
        return [value]
    if isinstance(value, tuple):
        return [a for v in value for a in _arrays(v)]
    return []


def test_bad_settings_and_shapes_are_refused(problem):
    model, belief = problem
    with pytest.raises(ValueError, match="searches must be at least 1"):
        PlannerConfig(searches=0)
    states, weights = _start(belief, 1)
    with pytest.raises(ValueError, match=r"states for 2 searches must be \(2, K"):
        Planner(model, dataclasses.replace(ONE, searches=2)).search(np.stack([states] * 3), np.stack([weights] * 3),
                                                                     np.random.default_rng(0))
    with pytest.raises(ValueError, match="states must be"):
        Planner(model, ONE).search(np.stack([states] * 2), weights, np.random.default_rng(0))


def test_the_driving_planner_gives_each_search_start_states_of_its_own():
    from leader.attention import TTCAttention
    from leader.driving.planner import LEADER_PLANNER, DrivingPlanner
    from scene_factory import magic_decision

    sim, z = magic_decision()
    b = np.where(z.path_valid, 1.0, 0.0)
    b /= np.maximum(b.sum(axis=1, keepdims=True), 1.0)
    q = TTCAttention()(b, z)
    cfg = dataclasses.replace(LEADER_PLANNER, searches=2, max_trials=20, time_per_move=None)
    planner = DrivingPlanner(sim, cfg)
    runs = [planner.plan(z, b, q, np.random.default_rng(5)) for _ in range(2)]
    np.testing.assert_array_equal(runs[0].action_lower, runs[1].action_lower)
    assert runs[0].trials == 40 and runs[0].nodes == runs[1].nodes
    # plan draws search 0's start states, then search 1's, then their random tables.
    rng = np.random.default_rng(5)
    (s0, w0), (s1, w1) = (planner.start_states(z, b, q, rng) for _ in range(2))
    assert not np.array_equal(s0, s1)
    by_hand = planner.planner.search(np.stack([s0, s1]), np.stack([w0, w1]), rng, planner.model_data(z))
    np.testing.assert_array_equal(by_hand.action_lower, runs[0].action_lower)


def test_the_protocol_passes_the_searches_on_and_logs_them_only_when_set():
    from leader.evaluation import protocol

    assert "searches" not in protocol.ProtocolConfig(planners=("uniform",), runs=2).settings()
    config = protocol.ProtocolConfig(planners=("uniform",), runs=2, searches=2)
    assert config.settings()["searches"] == 2
    jobs = protocol.make_jobs(config, protocol.project_scenes(["straight"]))
    assert jobs and all(job.searches == 2 for job in jobs)
    episode = protocol.job_episode(jobs[0], 2)
    assert episode.config.planner.searches == 2 and episode.planner.config.searches == 2
    with pytest.raises(ValueError, match="searches must be at least 1"):
        protocol.ProtocolConfig(planners=("uniform",), runs=2, searches=0)
