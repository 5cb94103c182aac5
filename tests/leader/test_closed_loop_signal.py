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


def test_the_actor_scores_every_q_of_a_decision_by_forks_that_repeat_the_real_episode():
    from leader.learning import actors as actors_mod
    from leader.learning.learner import Learner, LearnerConfig
    from leader.learning.networks import NetConfig

    net = NetConfig(hidden=16, generator_layers=2, critic_layers=2, noise_dim=4)
    spec = actors_mod.ActorSpec(maps=("tjunction",), split="train", trials=5, max_episode_steps=20, net=net,
                                seed=5, counterfactual_every=4, alternatives=("uniform", "resample"),
                                signal="rollout", rollout_horizon=3)
    learner = Learner(net, LearnerConfig(), seed=0)
    w = {f"{name}.{k}": v.numpy().copy() for name, m in (("generator", learner.generator),
                                                        ("critic", learner.critic))
         for k, v in m.state_dict().items()}

    def run():
        actor = actors_mod.PlannerActor(spec, 0)
        actor.run(num_steps=1, warmup=False, weights=w, version=0)  # decision 0, in an episode of G's
        return actor, actor.run(num_steps=9, warmup=False)  # decisions 1-9

    actor, res = run()
    _, again = run()
    cf = res.counterfactual
    # decisions 4 and 8: the real q's row (no pair of its own) and its two alternatives, 3 forks of 3 decisions each
    assert len(cf["value"]) == 6 and res.plans == 9 + 2 * 3 * 3
    real = np.abs(cf["q_real"]).reshape(6, -1).sum(axis=1) == 0
    assert real.tolist() == [True, False, False, True, False, False]
    np.testing.assert_array_equal(cf["value_real"][~real], np.repeat(cf["value"][real], 2))
    for k in cf:
        np.testing.assert_array_equal(cf[k], again.counterfactual[k], err_msg=k)
    # the real q's fork is the real episode's next 3 decisions: the forks touched no real stream
    rewards = [r.reward for r in actor.episode.records[4:7]]
    assert cf["value"][0] == pytest.approx(-sum(r * 0.95 ** k for k, r in enumerate(rewards)), abs=1e-5)
    assert signal.critic_target(2.5) == -2.5


def test_a_tiny_training_run_on_the_closed_loop_signal(tmp_path):
    import json

    from leader.learning import train as train_mod

    config = train_mod.TrainConfig(backend="inprocess", actors=1, maps="tjunction", max_episode_steps=12, trials=4,
                                   hidden=16, generator_layers=2, critic_layers=2, noise_dim=4, warmup_steps=12,
                                   batch=4, buffer_size=200, chunk_steps=6, weights_every=5, log_seconds=0.2,
                                   quiet=True, counterfactual_every=3, counterfactual_q="uniform,resample",
                                   holdout_every=3, holdout_replans=2, check_every=2, check_groups=10,
                                   gate_generator=False, signal="rollout", rollout_horizon=2, total_steps=36, out=str(tmp_path / "run"))
    counters = train_mod.train(config)
    assert counters["env_steps"] == 36 and counters["updates"] > 0
    log = [json.loads(line) for line in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert any(r["generator_loss"] is not None for r in log)
    # the held-out groups' q's scored by forks too (on this quiet map every fork costs the same: no correlation)
    assert counters["critic_check"] is not None and counters["critic_check"]["groups"] >= 1
    with pytest.raises(ValueError, match="counterfactual_every"):
        train_mod.TrainConfig(signal="rollout", counterfactual_every=0, gate_generator=False)
    with pytest.raises(ValueError, match="signal"):
        train_mod.TrainConfig(signal="reward")
