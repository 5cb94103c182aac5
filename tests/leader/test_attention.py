"""Uniform, belief and time-to-collision attention."""

import numpy as np
import pytest

from leader.attention import (BeliefAttention, TTCAttention, UniformAttention, positions_along,
                              time_to_collision)
from obs_factory import line, make_obs


def crossing_scene():
    # An agent 20 m ahead and 15 m to the left, heading south at 4 m/s: its
    # "cross" intention runs over the ego's path, "away" turns off to the west.
    start = np.array([20.0, 15.0])
    cross = line(start, (20.0, -25.0))
    away = line(start, (-20.0, 15.0))
    far = ((60.0, 40.0), 0.0, 3.0, [line((60, 40), (100, 40))])
    return make_obs([(start, -np.pi / 2, 4.0, [away, cross]), far])


def test_positions_along_by_hand():
    pts = np.array([[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [10.0, 10.0]]])
    out = positions_along(pts, np.array([3]), np.array([5.0]), np.array([2.0]), np.array([1.0, 5.0, 100.0]))
    np.testing.assert_allclose(out[0], [[7.0, 0.0], [10.0, 5.0], [10.0, 10.0]])


def test_time_to_collision():
    times = np.arange(1, 11) * 1.0
    ego = np.column_stack([times, np.zeros(10)])
    exo = np.stack([np.column_stack([np.full(10, 5.0), 5.0 - times]),   # meets at t = 5
                    np.column_stack([times, np.full(10, 30.0)])])       # never
    ttc = time_to_collision(ego, exo, np.array([1.0, 1.0]), times)
    assert ttc[0] == 5.0 and np.isinf(ttc[1])


def test_ttc_attends_to_the_crossing_intention():
    obs = crossing_scene()
    b = np.array([[0.9, 0.1, 0.0], [1.0, 0.0, 0.0], [0, 0, 0], [0, 0, 0]])
    q = TTCAttention()(b, obs)
    assert q[0, 1] > 0.85  # the crossing path, however unlikely under b
    assert q[0, 0] > 0.0  # the floor keeps the other alive
    assert q[0, 2] == 0.0 and np.all(q[2:] == 0.0)
    np.testing.assert_allclose(q[:2].sum(axis=1), 1.0)


def test_uniform_and_belief():
    obs = crossing_scene()
    b = np.array([[0.9, 0.1, 0.0], [1.0, 0.0, 0.0], [0, 0, 0], [0, 0, 0]])
    np.testing.assert_allclose(UniformAttention()(b, obs)[0], [0.5, 0.5, 0.0])
    np.testing.assert_allclose(BeliefAttention()(b, obs), b)


def test_registry_names_labels_and_constructors():
    from leader import attention

    assert attention.planner_names() == ("uniform", "ttc", "belief", "leader", "uniform_beh", "ttc_beh",
                                         "belief_beh", "critical_beh", "leader_beh")
    assert [attention.planner(n).label for n in ("uniform", "ttc", "leader")] == [
        "DESPOT-Uniform", "DESPOT-TTC", "LEADER"]
    # The evaluation-only entries are the two ceilings; the names above leave them out.
    assert [p.name for p in attention.PLANNERS if p.evaluation_only] == ["oracle", "oracle_yield"]
    for name, kind in (("uniform", UniformAttention), ("ttc", TTCAttention), ("belief", BeliefAttention),
                       ("uniform_beh", attention.BehaviourAttention), ("critical_beh", attention.BehaviourAttention)):
        att = attention.make_attention(name, seed=4, checkpoint=None)
        assert isinstance(att, kind) and att.name == name
    # Each planner with behaviour hypotheses names the one it extends.
    assert {p.name: p.base for p in attention.PLANNERS if p.base} == {
        "uniform_beh": "uniform", "ttc_beh": "ttc", "belief_beh": "belief", "critical_beh": "belief_beh",
        "leader_beh": "leader"}
    with pytest.raises(ValueError, match="unknown planner 'astrologer': choose from uniform, ttc, belief, leader, uniform_beh"):
        attention.make_attention("astrologer")
    with pytest.raises(ValueError, match="entry_point must be 'module:attribute'"):
        attention.PlannerSpec("x", "X", "leader.attention")


# Every planner as its two choices (attention over intentions, behaviours), and its registry name.
PAIRS = {("uniform", "none"): "uniform", ("uniform", "uniform"): "uniform_beh", ("ttc", "none"): "ttc",
         ("ttc", "ttc"): "ttc_beh", ("belief", "none"): "belief", ("belief", "belief"): "belief_beh",
         ("belief", "critical"): "critical_beh", ("leader", "none"): "leader", ("leader", "belief"): "leader_beh"}
CEILINGS = {("oracle", "none"): "oracle", ("oracle", "truth"): "oracle_yield"}
IN_VIEW = {"uniform", "ttc", "belief", "leader", "belief_beh", "leader_beh"}


def test_resolve_names_every_planner_by_its_two_choices():
    from leader import attention

    assert attention.attention_names() == ("uniform", "ttc", "belief", "leader")
    assert attention.attention_names(evaluation=True) == ("uniform", "ttc", "belief", "leader", "oracle")
    assert attention.behaviour_names() == ("none", "belief", "uniform", "ttc", "critical")
    assert attention.behaviour_names(evaluation=True)[-1] == "truth"
    for evaluation, pairs in ((False, PAIRS), (True, {**PAIRS, **CEILINGS})):
        for planner in attention.attention_names(evaluation):
            for behaviours in attention.behaviour_names(evaluation):
                if (planner, behaviours) in pairs:
                    assert attention.resolve(planner, behaviours, evaluation=evaluation) == pairs[planner, behaviours]
                else:
                    with pytest.raises(ValueError, match=f"planner '{planner}' has no behaviours '{behaviours}'"):
                        attention.resolve(planner, behaviours, evaluation=evaluation)
    # Every attention of the registry is one pair; the RL policies are none.
    assert sorted({**PAIRS, **CEILINGS}.values()) == sorted(p.name for p in attention.PLANNERS if not p.policy)
    assert {attention.planner(name).attention for name in PAIRS.values()} == set(attention.attention_names())


def test_the_default_behaviours_follow_the_measurements():
    from leader import attention

    assert {p: attention.resolve(p) for p in attention.attention_names()} == {
        "uniform": "uniform", "ttc": "ttc", "belief": "belief_beh", "leader": "leader_beh"}
    assert attention.DEFAULT_PLANNER == "belief" and attention.resolve(attention.DEFAULT_PLANNER) == "belief_beh"
    assert attention.resolve("oracle", evaluation=True) == "oracle"


def test_the_view_offers_the_measured_pairs_only():
    from leader import attention

    offered = {attention.resolve(p, b, view=True) for (p, b) in PAIRS if PAIRS[p, b] in IN_VIEW}
    assert offered == IN_VIEW == {p.name for p in attention.PLANNERS if p.in_view}
    assert attention.behaviour_names(view=True) == ("none", "belief")
    with pytest.raises(ValueError, match=r"planner 'uniform' with behaviours 'uniform' \(DESPOT-Uniform \+ "
                                         r"behaviours\) is not offered in the view .* in the view uniform takes "
                                         "behaviours none$"):
        attention.resolve("uniform", "uniform", view=True)
    with pytest.raises(ValueError, match="'belief' with behaviours 'critical'.* is not offered in the view"):
        attention.resolve("belief", "critical", view=True)


def test_resolve_says_what_is_wrong_and_what_is_valid():
    from leader import attention

    cases = {
        ("uniform", "belief"): "planner 'uniform' has no behaviours 'belief': with uniform choose behaviours none or "
                               "uniform",
        ("belief", "ttc"): "planner 'belief' has no behaviours 'ttc': with belief choose behaviours none, belief or "
                           "critical",
        ("astrologer", None): "unknown planner 'astrologer': choose from uniform, ttc, belief, leader",
        ("belief", "psychic"): "unknown behaviours 'psychic': choose from none, belief, uniform, ttc, critical",
        ("belief", "truth"): "unknown behaviours 'truth': choose from none, belief, uniform, ttc, critical",
        ("oracle", "truth"): "planner 'oracle' (Oracle (true intentions: a ceiling)) is for evaluation only: run it "
                             "with leader eval",
        ("esac", None): "planner 'esac' (ESAC (RL)) is a driving policy, not an attention: only leader eval runs it",
        ("belief_beh", None): "'belief_beh' is the run-log name of planner 'belief' with behaviours 'belief': give "
                              "those two",
    }
    for (planner, behaviours), message in cases.items():
        with pytest.raises(ValueError) as raised:
            attention.resolve(planner, behaviours)
        assert str(raised.value).startswith(message), str(raised.value)
    # The RL policies are not offered outside the evaluation, even there not as an attention.
    for name in ("esac", "smbpo", "sac"):
        assert name not in attention.attention_names(evaluation=True) and name in attention.planner_names(True)
