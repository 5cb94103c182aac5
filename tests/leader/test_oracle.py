"""The true-intention ceiling: evaluation only, b = q = the truth, and its row in the tables."""

from __future__ import annotations

import numpy as np
import pytest

from leader import attention
from leader.attention import make_attention, planner, planner_names
from leader.driving.loop import DriveConfig, Episode
from leader.evaluation import oracle, protocol, tables
from leader.evaluation.truth import true_intentions
from leader_cli.main import main
from sim2d.scene import project_scene


def test_only_the_evaluation_can_build_the_oracle():
    assert planner("oracle").evaluation_only
    assert "oracle" not in planner_names() and "oracle" in planner_names(evaluation=True)
    with pytest.raises(ValueError, match="evaluation only"):
        make_attention("oracle")
    assert isinstance(make_attention("oracle", evaluation=True), oracle.OracleAttention)
    # The commands that are not the evaluation do not offer it, nor does the view.
    with pytest.raises(SystemExit):
        main(["drive", "--planner", "oracle", "--steps", "1"])
    from viz.session import PLANNERS as VIEW_PLANNERS

    assert "oracle" not in VIEW_PLANNERS.values()
    with pytest.raises(ValueError, match="view"):
        attention.PlannerSpec("x", "X", "leader.attention:_uniform", evaluation_only=True, in_view=True)


def test_the_oracle_refuses_to_plan_without_the_truth():
    scene = project_scene("straight")
    ep = Episode(scene, scene.routes_for("train")[0], make_attention("oracle", evaluation=True),
                 DriveConfig(max_steps=2).with_trials(3), seed=1)
    with pytest.raises(RuntimeError, match="true intentions"):
        ep.step()


def test_oracle_inputs_by_hand():
    truth = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    belief = np.array([[0.9, 0.1, 0.0], [0.7, 0.3, 0.0], [0.0, 0.0, 0.0]])
    valid = np.array([[True, True, False], [True, True, False], [False, False, False]])
    b, q = oracle.oracle_inputs(truth, belief, valid)
    np.testing.assert_array_equal(b, [[0, 1, 0], [0.7, 0.3, 0], [0, 0, 0]])
    np.testing.assert_array_equal(q, [[0, 1, 0], [0.5, 0.5, 0], [0, 0, 0]])


def test_the_ceiling_plans_with_the_truth_in_the_protocol():
    config = protocol.ProtocolConfig(planners=("oracle", "uniform"), runs=1, steps=6, trials=3)
    job = protocol.make_jobs(config, protocol.project_scenes(["magic"]))[0]
    assert job.planner == "oracle"
    ep = protocol.job_episode(job, steps=6)
    assert isinstance(ep, oracle.OracleEpisode)
    contested = 0
    while not ep.done:
        truth = true_intentions(ep)
        rec = ep.step()
        known = truth.any(axis=1)
        np.testing.assert_array_equal(rec.belief[known], truth[known])
        np.testing.assert_array_equal(rec.q[known], truth[known])
        contested += int(((rec.obs.path_valid & rec.obs.exo_valid[:, None]).sum(axis=1) >= 2)[known].sum())
    assert contested > 0  # the truth decided something: some agents had a choice
    row = protocol.run_job(job)
    assert row["planner"] == "oracle" and row["steps"] == 6


def test_the_wider_ceiling_tells_the_model_who_attends_and_yields_and_nothing_else_does():
    """oracle_yield: the intentions as the oracle, and each observed agent's attention to the ego and its
    share of the avoidance in the planner's model; every other episode leaves the model's assumption
    (everyone attends and yields fully) alone."""
    from leader.evaluation.truth import true_yielding

    crowd = {**project_scene("magic").crowd_for(project_scene("magic").routes_for("test")[0]),
             **protocol.STRESS_CROWD}
    config = protocol.ProtocolConfig(planners=("oracle_yield",), runs=1, steps=4, trials=3,
                                     crowd=protocol.crowd_pairs(protocol.STRESS_CROWD), name="stress")
    job = protocol.make_jobs(config, protocol.project_scenes(["magic"]))[0]
    ep = protocol.job_episode(job, steps=4)
    assert isinstance(ep, oracle.YieldingOracleEpisode) and ep.sim.crowd.p_inattentive == crowd["p_inattentive"]
    seen = []
    plan = ep.planner.plan

    def spy(z, b, q, rng, yielding=None):
        seen.append((yielding, ep.planner.model_data(z, yielding).inputs))
        return plan(z, b, q, rng, yielding)

    ep.planner.plan = spy
    hidden = 0
    while not ep.done:
        sees, resp = true_yielding(ep)
        ids = ep.observe().exo_id
        ep.step()
        (given_sees, given_resp), inputs = seen[-1]
        np.testing.assert_array_equal(given_sees, sees)
        np.testing.assert_array_equal(inputs.sees_ego, sees)
        np.testing.assert_array_equal(inputs.ego_resp, resp)
        # slot by slot the agents the decision observed
        exo = ep.records[-1].obs
        assert np.array_equal(exo.exo_id, ids)
        hidden += int((~sees).sum() + (resp < 1.0).sum())
    assert hidden > 0  # the stress crowd has agents that do not attend or do not yield
    plain = Episode(project_scene("magic"), project_scene("magic").routes_for("test")[0], make_attention("uniform"),
                    DriveConfig(max_steps=1).with_trials(3), seed=1, crowd=crowd)
    assert plain.model_yielding() is None
    with pytest.raises(ValueError, match="yielding must be two"):
        plain.planner.model_data(plain.observe(), (np.ones(3, bool), np.ones(3)))


def _row(planner, run, collisions_per_1000_steps):
    return dict(set="main", planner=planner, map="magic", route="test-0", run=run, max_steps=10, trials=3,
                steps=10, reward=-1.0, collisions=0, collisions_per_1000_steps=collisions_per_1000_steps,
                distance_m=10.0, smoothness=5.0, mean_speed=3.0, latency_mean_s=0.01, latency_p99_s=0.02)


def test_tables_label_the_ceiling_and_give_each_planner_its_share_of_the_gap():
    rows = [_row("uniform", k, c) for k, c in enumerate((6.0, 8.0))]
    rows += [_row("ttc", k, c) for k, c in enumerate((5.0, 5.0))]
    rows += [_row("oracle", k, c) for k, c in enumerate((2.0, 2.0))]
    md = tables.markdown(rows)
    assert "Oracle (true intentions: a ceiling)" in md
    # Uniform 7, TTC 5, oracle 2: TTC takes (7 - 5) / (7 - 2) = 40 % of the gap.
    assert "Share of that gap each planner takes: DESPOT-TTC 40%." in md
    assert tables.headroom(tables.summaries(rows[:4])) == []  # no ceiling, no share
