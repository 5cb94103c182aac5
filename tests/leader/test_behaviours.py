"""Behaviour hypotheses: each agent's attention to the ego and yielding as hidden state of the planner."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from leader.attention import (BehaviourAttention, BeliefAttention, TTCAttention, UniformAttention, make_attention,
                              planner_names)
from leader.driving import model as dm
from leader.driving import reward
from leader.driving.loop import DriveConfig, Episode
from leader.driving.observe import observe
from leader.driving.planner import LEADER_PLANNER, DrivingPlanner, behaviour_prior
from sim2d import crowd as crowd_mod
from sim2d import world as world_mod
from sim2d.scene import project_scene
from test_driving import QUIET, N, M, _true_model_step, crossing_obs

RARE = {"num_cars": 12, "num_bikes": 4, "num_pedestrians": 2, "p_inattentive": 0.4, "p_nonyielding": 0.5}


def test_the_prior_is_the_crowds_rates():
    c = crowd_mod.CrowdConfig(p_inattentive=0.3, p_nonyielding=0.2)
    p = behaviour_prior(c)
    np.testing.assert_allclose(p, [0.7 * 0.8, 0.3, 0.7 * 0.2])
    assert p.sum() == pytest.approx(1.0)


def test_behaviour_slots_drive_the_model_as_the_simulator_drives_its_agents():
    """The truth put into the state's behaviour slots (not into the inputs) makes one model step one world step."""
    scene = project_scene("magic")
    route = scene.route(0, "train")
    sim = world_mod.Simulator(scene.lane_graph(), QUIET, RARE)
    streams = world_mod.make_streams(5)
    state = sim.reset(scene.route_path(route), streams)
    planner = DrivingPlanner(sim, dataclasses.replace(LEADER_PLANNER, time_per_move=None, max_trials=10),
                             num_slots=N, noise=False, yield_cone_deg=None,
                             front_margin=0.0)
    kinds = set()
    compared = 0
    for t in range(10):
        obs = observe(state, QUIET.ds, N)
        row, true_data = _true_model_step(planner, state, obs)
        data = planner.model_data(obs)
        data = data._replace(inputs=data.inputs._replace(pref_speed=true_data.inputs.pref_speed))
        for i in np.flatnonzero(obs.exo_valid):
            sees, resp = true_data.inputs.sees_ego[i], true_data.inputs.ego_resp[i]
            kind = dm.INATTENTIVE if not sees else (dm.NONYIELDING if resp < 1.0 else dm.YIELDS)
            row[dm.EXO_START + i * dm.EXO_DIM + dm.A_BEHAVIOUR] = kind
            kinds.add(kind)
        action = (reward.ACC, reward.CUR, reward.DEC)[t % 3]
        dm.step(row, action, 0.25, data)
        sim.step_inplace(state, reward.acceleration(action), streams)
        for i in np.flatnonzero(obs.exo_valid):
            j = np.flatnonzero((state.exo.agent_id == int(obs.exo_id[i])) & state.exo.valid)
            if len(j) == 0:
                continue
            b = dm.EXO_START + i * dm.EXO_DIM
            np.testing.assert_allclose(row[b + dm.A_X: b + dm.A_V + 1],
                                       [*state.exo.xy[j[0]], state.exo.heading[j[0]], state.exo.speed[j[0]]],
                                       atol=1e-9)
            compared += 1
    assert kinds == {dm.YIELDS, dm.INATTENTIVE, dm.NONYIELDING}
    assert compared > 50


@pytest.fixture(scope="module")
def planner():
    scene = project_scene("straight")
    sim = world_mod.Simulator(scene.lane_graph(), world_mod.SimConfig(),
                              {"num_cars": 0, "num_bikes": 0, "num_pedestrians": 0, "p_inattentive": 0.1})
    return DrivingPlanner(sim, dataclasses.replace(LEADER_PLANNER, time_per_move=None, max_trials=200),
                          num_slots=N)


def test_joint_weights_are_the_product_of_both_ratios(planner):
    obs = crossing_obs()
    b = np.zeros((N, M))
    b[0, :2] = (0.9, 0.1)
    q = np.zeros((N, M))
    q[0, :2] = (0.2, 0.8)
    pb = np.tile([0.8, 0.1, 0.1], (N, 1))
    qb = np.tile([1 / 3, 1 / 3, 1 / 3], (N, 1))
    states, w = planner.start_states(obs, b, q, np.random.default_rng(0), behaviour=(pb, qb))
    theta = states[:, dm.EXO_START + dm.A_INTENT].astype(int)
    kind = states[:, dm.EXO_START + dm.A_BEHAVIOUR].astype(int)
    assert set(kind) <= {0, 1, 2} and len(set(kind)) > 1
    qq = (1 - 1e-3) * q[0, :2] + 1e-3 * 0.5
    qqb = (1 - 1e-3) * qb[0] + 1e-3 / 3
    ratio = b[0, theta] / qq[theta] * pb[0, kind] / qqb[kind]
    np.testing.assert_allclose(w, ratio / ratio.sum())
    np.testing.assert_allclose(states[:, dm.EXO_START + dm.A_S], obs.path_s[0, theta])
    # Empty slots keep the default behaviour.
    assert np.all(states[:, dm.EXO_START + dm.EXO_DIM + dm.A_BEHAVIOUR] == dm.YIELDS)


def test_without_behaviours_every_agent_yields_and_the_draws_do_not_change(planner):
    obs = crossing_obs()
    b = np.zeros((N, M))
    b[0, :2] = (0.6, 0.4)
    q = UniformAttention()(b, obs)
    s1, w1 = planner.start_states(obs, b, q, np.random.default_rng(4))
    assert np.all(s1[:, dm.EXO_START + dm.A_BEHAVIOUR] == dm.YIELDS)
    with pytest.raises(ValueError, match="behaviour belief and proposal"):
        planner.start_states(obs, b, q, np.random.default_rng(4), behaviour=(np.ones((N, 2)), np.ones((N, 2))))
    with pytest.raises(ValueError, match="not both"):
        planner.plan(obs, b, q, np.random.default_rng(4), yielding=(np.ones(N, bool), np.ones(N)),
                     behaviour=(np.ones((N, 3)) / 3, np.ones((N, 3)) / 3))


def test_the_rare_hypothesis_drawn_lowers_the_value_of_a_car_crossing_ahead(planner):
    """The ego at its speed limit, 6 m/s, with a car 5 m to its right and 6 m ahead crossing its path
    at 3 m/s: an attentive car stops for it (a crossing is a conflict: the crowd's attention
    decides); one that does not see the ego runs into it whatever the ego does. Scenarios drawn all
    yielding miss that; drawn uniformly over the behaviours they hold it, and their weights price it
    at the crowd's rate."""
    from leader.observation import DrivingObs
    from obs_factory import line

    paths = np.zeros((N, M, 64, 2))
    num = np.ones((N, M), np.int64)
    valid = np.zeros((N, M), bool)
    pts = line((6.0, -5.0), (6.0, 58.0), 64)
    paths[0, 0] = pts
    num[0, 0], valid[0, 0] = 64, True
    exo_valid = np.zeros(N, bool)
    exo_valid[0] = True
    xy = np.zeros((N, 2))
    xy[0] = (6.0, -5.0)
    speed = np.zeros(N)
    speed[0] = 3.0
    heading = np.zeros(N)
    heading[0] = np.pi / 2
    obs = DrivingObs(
        ego_xy=np.zeros(2), ego_heading=0.0, ego_speed=6.0, ego_length=4.5, ego_width=1.8,
        ego_path=line((0, 0), (150, 0), 151), ego_s=0.0, exo_valid=exo_valid,
        exo_id=np.where(exo_valid, 3, -1), exo_xy=xy, exo_heading=heading, exo_speed=speed,
        exo_length=np.full(N, 4.5), exo_width=np.full(N, 1.8), exo_type=np.zeros(N, np.int64),
        paths=paths, path_num_points=num, path_valid=valid, path_s=np.zeros((N, M)),
        path_version=np.zeros(N, np.int64))
    b = valid / np.maximum(valid.sum(axis=1, keepdims=True), 1)
    pb = np.tile(behaviour_prior(planner.sim.crowd), (N, 1))
    values = {}
    for name, qb in (("yields", np.tile([1.0, 0.0, 0.0], (N, 1))), ("uniform", np.full((N, 3), 1 / 3))):
        values[name] = [planner.plan(obs, b, b, np.random.default_rng(s), behaviour=(pb, qb)).value
                        for s in range(4)]
    # Every scenario yields: nothing to fear. Uniform draws hold the inattentive car in about a
    # third of the scenarios, weighed down to the crowd's 10 %: the value drops by about
    # 10 % of a collision's charge (20 (v^2 + 0.5) plus the terminal 20).
    assert max(values["yields"]) > -1.0
    assert np.mean(values["uniform"]) < np.mean(values["yields"]) - 5.0


def test_behaviour_proposals():
    obs = crossing_obs()
    bb = np.zeros((N, 3))
    bb[0] = (0.9, 0.05, 0.05)
    uniform = BehaviourAttention(UniformAttention(), "uniform", "u").behaviour_q(bb, obs)
    np.testing.assert_allclose(uniform[0], 1 / 3)
    assert not uniform[1:].any()
    belief = BehaviourAttention(BeliefAttention(), "belief", "b").behaviour_q(bb, obs)
    np.testing.assert_allclose(belief[0], bb[0])
    # The crossing car meets the ego within the horizon on its cut-in path: TTC oversamples it.
    ttc = BehaviourAttention(TTCAttention(), "ttc", "t").behaviour_q(bb, obs)
    np.testing.assert_allclose(ttc[0], 1 / 3)
    far = crossing_obs()
    far.exo_xy[0] = (500.0, 500.0)
    far.paths[0] += 500.0
    np.testing.assert_allclose(BehaviourAttention(TTCAttention(), "ttc", "t").behaviour_q(bb, far)[0], bb[0])
    with pytest.raises(ValueError, match="behaviour proposal"):
        BehaviourAttention(UniformAttention(), "sometimes", "x")


def test_the_critical_proposal_oversamples_one_agent_only():
    obs = crossing_obs()
    for field in ("paths", "path_num_points", "path_valid", "exo_heading", "exo_speed", "exo_xy"):
        getattr(obs, field)[1] = getattr(obs, field)[0]
    obs.exo_valid[1] = True
    obs.exo_id[1] = 8
    obs.exo_xy[1] += (4.0, 0.0)
    obs.paths[1] += (4.0, 0.0)
    bb = np.zeros((N, 3))
    bb[:2] = (0.9, 0.05, 0.05)
    score = np.where(obs.path_valid, TTCAttention().scores(obs), 0.0)[:2].max(axis=1)
    assert score.min() > 1.0 / 30.0 and score[0] != score[1]  # both may meet the ego, one sooner
    every = make_attention("ttc_beh").behaviour_q(bb, obs)
    np.testing.assert_allclose(every[:2], 1 / 3)
    one = make_attention("critical_beh").behaviour_q(bb, obs)
    top = int(np.argmax(score))
    np.testing.assert_allclose(one[top], 1 / 3)
    np.testing.assert_allclose(one[1 - top], bb[1 - top])


def test_an_episode_with_behaviour_attention_records_and_updates_its_belief():
    scene = project_scene("magic")
    route = scene.route(0, "train")
    assert {"uniform_beh", "ttc_beh", "belief_beh"} <= set(planner_names())
    crowd = {**scene.crowd_for(route), **RARE}
    ep = Episode(scene, route, make_attention("belief_beh"), DriveConfig(max_steps=12).with_trials(20), seed=2,
                 crowd=crowd)
    ep.run()
    prior = behaviour_prior(ep.sim.crowd)
    first = ep.records[0]
    v = first.obs.exo_valid
    np.testing.assert_allclose(first.behaviour[0][v], np.broadcast_to(prior, (v.sum(), 3)))
    assert not first.behaviour[0][~v].any()
    for r in ep.records:
        bb, qb = r.behaviour
        np.testing.assert_allclose(bb[r.obs.exo_valid].sum(axis=1), 1.0)
        np.testing.assert_allclose(qb, bb)
    plain = Episode(scene, route, make_attention("uniform"), DriveConfig(max_steps=2).with_trials(20), seed=2,
                    crowd=crowd)
    assert plain.step().behaviour is None


def test_the_learned_attention_with_behaviours_keeps_its_q_and_names_its_checkpoint():
    from leader.attention import planner
    from leader.learning.learned_attention import LearnedAttention

    a = make_attention("leader_beh", seed=1)
    assert isinstance(a.base, LearnedAttention) and a.proposal == "belief"
    assert planner("leader_beh").learned and planner("leader").learned and not planner("uniform_beh").learned
