"""The closed-loop signal: forks of an episode, each driven a few decisions by one candidate attention."""

import dataclasses

import numpy as np
import pytest

from leader.attention import make_attention
from leader.driving.loop import DriveConfig, Episode
from leader.evaluation import alignment, protocol
from leader.learning import closed_loop_signal as signal
from sim2d.scene import resolve_scene


def _episode(name="belief_beh", steps=12, seed=3):
    scene = resolve_scene("tjunction")
    config = dataclasses.replace(DriveConfig().with_trials(8), max_steps=steps)
    return Episode(scene, scene.routes_for("train")[0], make_attention(name, evaluation=True), config, seed=seed)


def _same(a, b):
    return (a.action == b.action and a.value == b.value and a.reward == b.reward
            and np.array_equal(a.ego_xy, b.ego_xy) and np.array_equal(a.belief, b.belief)
            and np.array_equal(a.q, b.q))


def test_a_fork_repeats_its_episode_bit_for_bit_and_leaves_it_alone():
    ep = _episode()
    for _ in range(3):
        ep.step()
    ego, exo = ep.state.ego.copy(), ep.state.exo.xy.copy()
    fork = ep.fork()
    ahead = [fork.step() for _ in range(4)]
    assert len(ep.records) == 3 and len(fork.records) == 7
    np.testing.assert_array_equal(ep.state.ego, ego)
    np.testing.assert_array_equal(ep.state.exo.xy, exo)
    assert all(_same(a, b) for a, b in zip(ahead, [ep.step() for _ in range(4)]))


def test_a_fork_refuses_an_attention_of_another_model():
    ep = _episode()
    with pytest.raises(ValueError, match="behaviours"):
        ep.fork(make_attention("uniform", evaluation=True))


def test_the_same_candidate_scores_the_same_and_the_episode_does_not_move():
    ep = _episode()
    for _ in range(2):
        ep.step()
    names = ["uniform_beh", "belief_beh", "uniform_beh"]
    config = signal.RolloutConfig(horizon=4)
    first = signal.scores(ep, [make_attention(n, evaluation=True) for n in names], config)
    again = signal.scores(ep, [make_attention(n, evaluation=True) for n in names], config)
    assert first.shape == (3, len(signal.FIELDS)) and len(ep.records) == 2
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first[0], first[2])
    assert (first[:, 3] == 4).all()
    # the return is the discounted sum of the fork's rewards
    fork = ep.fork(make_attention("belief_beh", evaluation=True))
    rewards = [fork.step().reward for _ in range(4)]
    assert first[1, 0] == pytest.approx(sum(r * 0.95 ** k for k, r in enumerate(rewards)), abs=1e-12)


def test_a_fork_stops_where_the_episode_ends():
    ep = _episode(steps=3)
    ep.step()
    s = signal.rollout(ep, make_attention("belief_beh", evaluation=True), signal.RolloutConfig(horizon=10))
    assert s.steps == 2


def test_first_then_gives_its_q_once_then_the_attention_after_it():
    ep = _episode()
    rec = ep.step()
    then = make_attention("belief_beh", evaluation=True)
    m = rec.q.shape[1]
    q = alignment.attention_q(make_attention("uniform_beh", evaluation=True), rec)
    first = signal.FirstThen(q, then, m)
    np.testing.assert_array_equal(first(rec.belief, rec.obs), q[:, :m])
    np.testing.assert_array_equal(first.behaviour_q(rec.behaviour[0], rec.obs), q[:, m:])
    np.testing.assert_array_equal(first(rec.belief, rec.obs), then(rec.belief, rec.obs))
    with pytest.raises(ValueError, match="both or neither"):
        signal.FirstThen(q[:, :m], then, m)
    with pytest.raises(ValueError, match="horizon"):
        signal.RolloutConfig(horizon=0)


def _row(planner, run, at_fault):
    return dict(planner=planner, map="m", route="r", run=run, steps=80, reward=-50.0, collisions=at_fault,
                collisions_per_1000_steps=1000 * at_fault / 80, at_fault_collisions=at_fault,
                at_fault_per_1000_steps=1000 * at_fault / 80, distance_m=80.0, smoothness=1.0, mean_speed=3.0,
                latency_mean_s=0.05, latency_p99_s=0.1)


def test_a_higher_return_that_goes_with_fewer_collisions_follows_safety():
    names = ["uniform_beh", "belief_beh", "critical_beh"]
    # 3 decisions x 3 attentions x (ret, at_fault, collisions, steps): critical best, uniform worst
    scores = np.zeros((3, 3, 4))
    scores[..., 3] = 10
    scores[:, :, 0] = [[-30.0, -10.0, -5.0], [-25.0, -12.0, -6.0], [-28.0, -11.0, -4.0]]
    scores[0, 0, 1] = 1
    rows = ([_row("uniform_beh", k, 3) for k in range(3)] + [_row("belief_beh", k, 1) for k in range(3)]
            + [_row("critical_beh", k, 0) for k in range(3)])
    s = alignment.rollout_summary(scores, names, rows)
    assert s["g_choice"] == "critical_beh" and s["reference"] == "belief_beh"
    assert s["rank_correlation"] == pytest.approx(1.0)
    assert s["signal"]["uniform_beh"]["forks_at_fault"] == 1
    assert s["signal"]["uniform_beh"]["ret_minus_reference"] == pytest.approx(-50.0 / 3)
    assert s["verdict"].startswith("the closed-loop signal follows")
    # the same forks set against a closed loop where the order is reversed: it does not follow
    flipped = ([_row("uniform_beh", k, 0) for k in range(3)] + [_row("belief_beh", k, 1) for k in range(3)]
               + [_row("critical_beh", k, 3) for k in range(3)])
    s = alignment.rollout_summary(scores, names, flipped)
    assert s["rank_correlation"] == pytest.approx(-1.0) and s["verdict"].startswith("the closed-loop signal does not")
    with pytest.raises(ValueError, match="3 attentions x 4"):
        alignment.rollout_summary(np.zeros((2, 3, 2)), names)


def test_two_attentions_at_a_few_decisions_of_the_protocol_bit_for_bit():
    config = protocol.ProtocolConfig(planners=("belief_beh",), runs=1, steps=6, trials=3, split="train")
    jobs = protocol.make_jobs(config, protocol.project_scenes(["straight"]))
    names = ("uniform_beh", "belief_beh")
    cfg = signal.RolloutConfig(horizon=2)
    forks, where = alignment.rollouts_at_decisions(jobs, names, every=3, config=cfg)
    assert forks.shape == (2, 2, 4) and [w["t"] for w in where] == [0, 3]
    again, _ = alignment.rollouts_at_decisions(jobs, names, every=3, config=cfg)
    np.testing.assert_array_equal(forks, again)
