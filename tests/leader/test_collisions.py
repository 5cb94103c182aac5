"""Where a planner collides: the classes on hand-made records, the loop's contact geometry, rigged collisions."""

from __future__ import annotations

import json
import math

import pytest

import numpy as np

from leader import metrics
from leader.attention import UniformAttention
from leader.driving import loop, reward
from leader.driving.loop import DriveConfig, Episode, WorldLoop
from leader.evaluation import collisions as col
from leader.evaluation import diagnostics, protocol
from scene_factory import Forced, stopped_car_ahead
from sim2d import world as world_mod
from sim2d.scene import project_scene

ONE_CAR = {"num_cars": 1, "num_bikes": 0, "num_pedestrians": 0, "stuck_time": 1e6}


def test_wrap_deg():
    assert col.wrap_deg(270.0) == -90.0 and col.wrap_deg(-180.0) == 180.0


def _record(ego_drove=False, **kw):
    """A hand-made record: by default the agent's motion closed the gap (``ego_drove``: the ego's did)."""
    closes = dict(ego_closes=0.8, agent_closes=0.1) if ego_drove else dict(ego_closes=0.1, agent_closes=0.8)
    base = dict(ego_speed_after=3.0, braking=False, face="front", inattentive=False, non_yielding=False,
                cut_in=False, crossing=False, observed=True, belief_right=True, **closes)
    out = dict(base, **kw)
    return dict(out, struck_by_agent=out["agent_closes"] > out["ego_closes"])


@pytest.mark.parametrize("record, expected", [
    (_record(), "planner"),  # the agent came onto the moving ego's front
    (_record(ego_speed_after=0.2), "stopped_struck"),
    (_record(ego_speed_after=0.2, inattentive=True, observed=False), "stopped_struck"),  # the first rule wins
    (_record(braking=True, face="rear"), "stopped_struck"),
    (_record(braking=True, face="left"), "stopped_struck"),
    (_record(braking=True), "planner"),  # braking, but the contact is at its front: at fault
    (_record(braking=True, face="left", ego_drove=True), "side_swept"),  # the ego's own motion closed it
    (_record(face="right"), "side_swept"),  # not braking
    (_record(face="rear", inattentive=True), "rule_breaker"),
    (_record(face="left", non_yielding=True, observed=False), "rule_breaker"),
    (_record(face="left", cut_in=True), "rule_breaker"),
    (_record(face="right", crossing=True, belief_right=False), "rule_breaker"),
    (_record(observed=False, belief_right=False), "unobserved"),
    (_record(belief_right=False), "misread"),
    # The ego drove into a slower agent ahead: its own fault, whatever the agent attends to.
    (_record(ego_drove=True), "ego_into_agent"),
    (_record(ego_drove=True, inattentive=True), "ego_into_agent"),
    (_record(ego_drove=True, non_yielding=True, observed=False), "ego_into_agent"),
    (_record(ego_drove=True, braking=True, ego_speed_after=0.6), "ego_into_agent"),
    # A stopped ego that crept into a standing agent ahead was not struck.
    (_record(ego_drove=True, ego_speed_after=0.2, inattentive=True), "ego_into_agent"),
    # At fault elsewhere than driving into an agent ahead: never a rule breaker's doing.
    (_record(inattentive=True), "planner"),  # a moving ego's front, the agent closing: at fault
    (_record(face="left", ego_drove=True, crossing=True), "side_swept"),
    (_record(face="left", ego_drove=True, inattentive=True, belief_right=False), "misread"),
])
def test_classify_by_hand(record, expected):
    assert col.classify(record) == expected


@pytest.mark.parametrize("record", [
    _record(ego_drove=True, inattentive=True), _record(inattentive=True), _record(face="left", ego_drove=True),
    _record(ego_drove=True, ego_speed_after=0.2), _record(face="rear", ego_drove=True, non_yielding=True)])
def test_at_fault_collisions_are_never_stopped_struck_or_rule_breakers(record):
    assert col.is_at_fault(record)
    assert col.classify(record) not in ("stopped_struck", "rule_breaker")


def test_summary_counts_classes_faces_and_suspects():
    recs = [dict(_record(ego_speed_after=0.1), agent_type="car", at_fault=False,
                 **{"class": "stopped_struck", "crowd_suspect": True}),
            dict(_record(inattentive=True, face="left"), agent_type="bike", at_fault=False,
                 **{"class": "rule_breaker", "crowd_suspect": False}),
            dict(_record(ego_drove=True, inattentive=True), agent_type="car", at_fault=True,
                 **{"class": "ego_into_agent", "crowd_suspect": False})]
    s = col.CollisionTally("x", episodes=4, steps=200, episodes_with_collision=2, records=recs).summary()
    assert s["collisions"] == 3 and s["collisions_per_1000_steps"] == pytest.approx(15.0)
    assert s["at_fault"] == 1 and s["at_fault_per_1000_steps"] == pytest.approx(5.0)
    assert s["classes"] == dict(stopped_struck=1, ego_into_agent=1, rule_breaker=1, unobserved=0, misread=0,
                                side_swept=0, planner=0)
    assert s["class_shares"]["rule_breaker"] == pytest.approx(1 / 3) and s["crowd_suspect"] == 1
    assert s["faces"] == dict(front=2, left=1, right=0, rear=0)
    assert s["agent_types"] == dict(car=2, bike=1, pedestrian=0) and s["flags"]["inattentive"] == 2


def _ram_the_stopped_car(job):
    """The straight road's one car stopped 12 m ahead on the ego's route, and an ego that only accelerates."""
    scene = job.scene.load()
    ep = Episode(scene, scene.route(job.route), UniformAttention(), DriveConfig(max_steps=job.steps).with_trials(3),
                 seed=job.seed, crowd=ONE_CAR)
    i = stopped_car_ahead(ep, 12.0)
    ep.state.exo.sees_ego[i], ep.state.exo.ego_resp[i] = True, 1.0
    ep.planner = Forced(ep.planner, [reward.ACC] * job.steps)
    return ep


def test_a_rigged_collision_is_recorded_and_written(tmp_path):
    config = protocol.ProtocolConfig(planners=("uniform",), runs=1, steps=15, trials=3, split="train")
    jobs = protocol.make_jobs(config, protocol.project_scenes(["straight"]))
    tally = col.collisions(jobs, make_episode=_ram_the_stopped_car)["uniform"]
    assert tally.episodes == 1 and tally.episodes_with_collision == 1
    first = tally.records[0]
    assert first["planner"] == "uniform" and first["map"] == "straight" and first["route"] == jobs[0].route
    assert first["agent_type"] == "car" and first["face"] == "front" and abs(first["bearing_deg"]) < 5.0
    assert first["action"] == "ACC" and first["recent_actions"][-1] == "ACC"
    assert len(first["recent_actions"]) <= col.RECENT_ACTIONS
    assert first["ego_speed_after"] >= first["ego_speed_before"] > col.STOPPED_SPEED
    # The car stands (a leader takes no avoidance towards its follower), so the ego closes on it at its own speed.
    assert first["closing_speed"] == pytest.approx(first["ego_speed_before"]) and first["agent_speed"] == 0.0
    assert 0.0 <= first["gap_before"] < first["ego_closes"] and first["agent_closes"] == pytest.approx(0.0)
    assert not first["struck_by_agent"]
    assert first["observed"] and first["true_intention"] == 0 and first["belief_favourite"] == 0
    assert not any(first[f] for f in col.RULE_FLAGS)
    assert first["at_fault"] and first["class"] == "ego_into_agent" and not first["crowd_suspect"]
    path = diagnostics.write_json(tmp_path / "collisions.json", col.payload({"uniform": tally}, dict(runs=1)))
    saved = json.loads(path.read_text())
    assert set(saved) == {"settings", "planners", "collisions"}
    assert saved["planners"][0]["classes"]["ego_into_agent"] >= 1
    assert saved["planners"][0]["at_fault"] == saved["planners"][0]["collisions"] >= 1
    assert saved["collisions"][0]["class"] == "ego_into_agent" and saved["collisions"][0]["at_fault"]


def test_ramming_an_inattentive_car_ahead_is_the_egos_fault_in_the_metrics_and_the_diagnosis():
    # The same stopped car, now inattentive and non-yielding: the ego still drove into it.
    scene = project_scene("straight")
    ep = Episode(scene, scene.route(0, "train"), UniformAttention(), DriveConfig(max_steps=15).with_trials(3),
                 seed=1, crowd=ONE_CAR)
    i = stopped_car_ahead(ep, 12.0)
    ep.state.exo.ego_resp[i] = 0.0
    ep.planner = Forced(ep.planner, [reward.ACC] * 15)
    found = col.episode_collisions(ep)
    assert found and all(r["inattentive"] and r["non_yielding"] for r in found)
    assert all(r["at_fault"] and r["class"] == "ego_into_agent" for r in found)
    m = ep.metrics()
    assert m.collisions == len(found) and m.at_fault_collisions == m.collisions
    assert m.at_fault_per_1000_steps == pytest.approx(m.collisions_per_1000_steps)
    assert sum(r.at_fault_collisions for r in ep.records) == m.at_fault_collisions


def _placed(loop, ego_x, car_x, car_speed=0.0):
    """The world of ``loop`` with its one car and the ego on the straight road's x axis, heading east."""
    st = loop.state
    i = int(np.flatnonzero(st.exo.valid)[0])
    st.ego[[world_mod.EGO_X, world_mod.EGO_Y, world_mod.EGO_HEADING]] = ego_x, 0.0, 0.0
    st.exo.xy[i], st.exo.heading[i], st.exo.speed[i] = (car_x, 0.0), 0.0, car_speed
    return int(st.exo.agent_id[i]), i


@pytest.mark.parametrize("ego_move, car_x, car_move, face, at_fault", [
    (1.0, -6.0, 3.0, "rear", False),  # rear-ended in lane: the car behind closes on the moving ego
    (2.0, 6.0, 0.3, "front", True),  # into a slower car ahead
    (0.1, 6.0, -1.6, "front", False),  # a standing ego struck at its front (the car comes back at it)
])
def test_the_loop_classifies_a_contact_from_the_world_before_and_after_its_step(ego_move, car_x, car_move, face,
                                                                                at_fault):
    scene = project_scene("straight")
    w = WorldLoop(scene, scene.route(0, "train"), DriveConfig(), seed=1, crowd=ONE_CAR)
    agent_id, i = _placed(w, 0.0, car_x)
    before = loop.StepStart(w.state)
    w.state.ego[world_mod.EGO_X] += ego_move
    w.state.ego[world_mod.EGO_SPEED] = 3.0 * ego_move
    w.state.exo.xy[i, 0] += car_move
    hit = loop.contact(before, w.state, agent_id)
    assert hit.agent_id == agent_id and hit.slot == i and hit.face == face
    lengths = w.state.ego[world_mod.EGO_LENGTH] + w.state.exo.length[i]
    assert hit.gap_before == pytest.approx(abs(car_x) - 0.5 * lengths)
    assert hit.ego_closes + hit.agent_closes > hit.gap_before > 0.0  # apart before the step, overlapping after
    toward = 1.0 if car_x > 0 else -1.0
    assert hit.ego_closes == pytest.approx(toward * ego_move, abs=1e-6)
    assert hit.agent_closes == pytest.approx(-toward * car_move, abs=1e-6)
    assert hit.ego_speed_after == pytest.approx(3.0 * ego_move)
    assert hit.at_fault == at_fault == metrics.at_fault(hit.ego_speed_after, face, hit.ego_closes, hit.agent_closes)


def test_the_command_writes_collisions_json_on_the_training_routes(tmp_path, capsys):
    from leader_cli.commands import eval as eval_cmd

    rc = eval_cmd.main(["--diagnose", "collisions", "--planners", "oracle", "--runs", "1", "--steps", "2",
                        "--trials", "3", "--maps", "straight", "--split", "train", "--no-progress",
                        "--out", str(tmp_path)])
    assert rc == 0
    saved = json.loads((tmp_path / "collisions.json").read_text())
    assert saved["settings"]["split"] == "train" and saved["settings"]["diagnose"] == "collisions"
    assert saved["planners"][0]["planner"] == "oracle" and saved["planners"][0]["steps"] == 2
    assert set(saved["planners"][0]["classes"]) == set(col.CLASSES)
    line = json.loads(capsys.readouterr().out.splitlines()[0])
    assert line["planner"] == "oracle" and "classes" in line


def test_the_diagnosis_runs_the_stress_crowd_when_asked(tmp_path):
    from leader.evaluation import protocol
    from leader_cli.commands import eval as eval_cmd

    args = ["--diagnose", "collisions", "--planners", "uniform", "--runs", "1", "--steps", "2", "--trials", "3",
            "--maps", "straight", "--split", "train", "--no-progress"]
    assert eval_cmd.main(args + ["--stress", "--out", str(tmp_path / "s")]) == 0
    saved = json.loads((tmp_path / "s" / "collisions.json").read_text())
    assert saved["settings"]["crowd"] == protocol.STRESS_CROWD
    assert eval_cmd.main(args + ["--out", str(tmp_path / "m")]) == 0
    assert json.loads((tmp_path / "m" / "collisions.json").read_text())["settings"]["crowd"] == {}
    assert eval_cmd.main(args + ["--summit", "--out", str(tmp_path / "x")]) == 2
