"""Where a planner collides: the contact face, the classes on hand-made records, and a rigged collision."""

from __future__ import annotations

import json
import math

import pytest

from leader.attention import UniformAttention
from leader.driving import reward
from leader.driving.loop import DriveConfig, Episode
from leader.evaluation import collisions as col
from leader.evaluation import diagnostics, protocol
from scene_factory import Forced, stopped_car_ahead


@pytest.mark.parametrize("xy, bearing, face", [
    ((5.0, 0.0), 0.0, "front"),
    ((-5.0, 0.0), 180.0, "rear"),
    ((0.0, 2.0), 90.0, "left"),
    ((0.0, -2.0), -90.0, "right"),
    # 3 m ahead and 2 m left of a 4.5 x 1.8 box: 0.75 m beyond the front, 1.1 m beyond the left side.
    ((3.0, 2.0), math.degrees(math.atan2(2.0, 3.0)), "left"),
    ((3.0, 1.0), math.degrees(math.atan2(1.0, 3.0)), "front"),
])
def test_contact_face_by_hand(xy, bearing, face):
    assert col.contact_face((0.0, 0.0), 0.0, 4.5, 1.8, xy) == (pytest.approx(bearing), face)


def test_contact_face_follows_the_ego_heading_and_position():
    # Heading north from (10, 10): a point 3 m east of it is on its right.
    b, face = col.contact_face((10.0, 10.0), math.pi / 2, 4.5, 1.8, (13.0, 10.0))
    assert b == pytest.approx(-90.0) and face == "right"
    assert col.wrap_deg(270.0) == -90.0 and col.wrap_deg(-180.0) == 180.0


def _record(**kw):
    base = dict(ego_speed_after=3.0, braking=False, face="front", struck_by_agent=False, inattentive=False,
                non_yielding=False, cut_in=False, crossing=False, observed=True, belief_right=True)
    return dict(base, **kw)


@pytest.mark.parametrize("record, expected", [
    (_record(), "planner"),
    (_record(ego_speed_after=0.2), "stopped_struck"),
    (_record(ego_speed_after=0.2, inattentive=True, observed=False), "stopped_struck"),  # the first rule wins
    (_record(braking=True, face="rear", struck_by_agent=True), "stopped_struck"),
    (_record(braking=True, face="left", struck_by_agent=True), "stopped_struck"),
    (_record(braking=True, struck_by_agent=True), "planner"),  # braking into what is ahead is still the ego's doing
    (_record(braking=True, face="left"), "side_swept"),  # the ego's own motion closed the gap at its side
    (_record(face="right", struck_by_agent=True), "side_swept"),  # not braking
    (_record(inattentive=True), "rule_breaker"),
    (_record(non_yielding=True, observed=False), "rule_breaker"),
    (_record(cut_in=True), "rule_breaker"),
    (_record(crossing=True, belief_right=False), "rule_breaker"),
    (_record(observed=False, belief_right=False), "unobserved"),
    (_record(belief_right=False), "misread"),
])
def test_classify_by_hand(record, expected):
    assert col.classify(record) == expected


def test_summary_counts_classes_faces_and_suspects():
    recs = [dict(_record(ego_speed_after=0.1), agent_type="car", **{"class": "stopped_struck", "crowd_suspect": True}),
            dict(_record(inattentive=True, face="left"), agent_type="bike",
                 **{"class": "rule_breaker", "crowd_suspect": False})]
    s = col.CollisionTally("x", episodes=4, steps=200, episodes_with_collision=1, records=recs).summary()
    assert s["collisions"] == 2 and s["collisions_per_1000_steps"] == pytest.approx(10.0)
    assert s["classes"] == dict(stopped_struck=1, rule_breaker=1, unobserved=0, misread=0, side_swept=0, planner=0)
    assert s["class_shares"]["rule_breaker"] == 0.5 and s["crowd_suspect"] == 1
    assert s["faces"] == dict(front=1, left=1, right=0, rear=0)
    assert s["agent_types"] == dict(car=1, bike=1, pedestrian=0) and s["flags"]["inattentive"] == 1


def _ram_the_stopped_car(job):
    """The straight road's one car stopped 12 m ahead on the ego's route, and an ego that only accelerates."""
    scene = job.scene.load()
    crowd = {"num_cars": 1, "num_bikes": 0, "num_pedestrians": 0, "stuck_time": 1e6}
    ep = Episode(scene, scene.route(job.route), UniformAttention(), DriveConfig(max_steps=job.steps).with_trials(3),
                 seed=job.seed, crowd=crowd)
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
    # The car backs off a little as the ego comes (it sees the ego), so the ego closes on it at less than its speed.
    assert 0.0 < first["closing_speed"] < first["ego_speed_before"] and 0.0 <= first["gap_before"] < 1.0
    assert first["ego_closes"] > 0.0 > first["agent_closes"] and not first["struck_by_agent"]
    assert first["observed"] and first["true_intention"] == 0 and first["belief_favourite"] == 0
    assert not any(first[f] for f in col.RULE_FLAGS)
    assert first["class"] == "planner" and not first["crowd_suspect"]
    path = diagnostics.write_json(tmp_path / "collisions.json", col.payload({"uniform": tally}, dict(runs=1)))
    saved = json.loads(path.read_text())
    assert set(saved) == {"settings", "planners", "collisions"}
    assert saved["planners"][0]["classes"]["planner"] >= 1
    assert saved["collisions"][0]["class"] == "planner"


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
