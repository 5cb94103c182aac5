"""The evaluation-only truth path and the belief diagnostic: hand-made scores, the truth on a map, one short replay."""

import ast
import json
import math
from pathlib import Path

import numpy as np
import pytest

import leader
from leader.evaluation import belief_check as bc
from leader.evaluation import protocol
from leader.evaluation.truth import true_intentions
from leader.observation import BIKE, CAR, PEDESTRIAN


def _one(belief, truth_col, valid=None, kind=CAR, age=0):
    b = np.array([belief], dtype=float)
    v = np.array([valid if valid is not None else [True] * len(belief)])
    t = np.zeros_like(b)
    t[0, truth_col] = 1.0
    return bc.belief_stats(b, t, v, np.array([kind]), np.array([age]))


def test_scores_of_one_agent_by_hand():
    s = _one([0.7, 0.2, 0.1], truth_col=1)
    assert s["contested"].sum() == 1
    assert s["log_loss"].sum() == pytest.approx(-math.log(0.2))
    assert s["brier"].sum() == pytest.approx(0.7 ** 2 + 0.8 ** 2 + 0.1 ** 2)
    assert s["truth_low"].sum() == 0 and s["favourite_wrong"].sum() == 1
    rel = s["reliability"].sum(axis=(0, 1))  # bins x (count, max b, right)
    np.testing.assert_allclose(rel[3], [1, 0.7, 0])  # 0.7-0.8 is the fourth bin (after <0.5, 0.5-0.6, 0.6-0.7)
    assert rel.sum(axis=0)[0] == 1


def test_a_zero_belief_on_the_truth_is_clipped_and_invalid_intentions_are_ignored():
    valid = [True, True, False]
    s = _one([1.0, 0.0, 0.0], truth_col=1, valid=valid)
    assert s["log_loss"].sum() == pytest.approx(-math.log(bc.PROB_CLIP))
    assert s["brier"].sum() == pytest.approx(2.0)
    assert s["truth_low"].sum() == 1 and s["favourite_wrong"].sum() == 1
    # a single valid intention is not contested: nothing is scored
    lone = _one([1.0, 0.0, 0.0], truth_col=0, valid=[True, False, False])
    assert all(lone[k].sum() == 0 for k in bc.SUM_KEYS) and lone["reliability"].sum() == 0


def test_grid_places_types_and_ages_and_the_summary_pools_them():
    # four agents: a car at age 0, a bike at age 4, a pedestrian at age 7, a car at age 30; slot 4 empty.
    valid = np.array([[1, 1, 0], [1, 1, 1], [1, 1, 0], [1, 1, 0], [0, 0, 0]], dtype=bool)
    b = np.array([[0.5, 0.5, 0], [0.2, 0.3, 0.5], [0.95, 0.05, 0], [0.85, 0.15, 0], [0, 0, 0]])
    truth = np.zeros_like(b)
    truth[[0, 1, 2, 3], [0, 2, 0, 1]] = 1.0
    kind = np.array([CAR, BIKE, PEDESTRIAN, CAR, CAR])
    age = np.array([0, 4, 7, 30, 0])
    s = bc.belief_stats(b, truth, valid, kind, age)
    assert s["contested"][CAR, 0] == 1 and s["contested"][BIKE, 1] == 1
    assert s["contested"][PEDESTRIAN, 2] == 1 and s["contested"][CAR, 3] == 1
    tally = bc.BeliefTally("uniform")
    tally.add(s)
    tally.add(s)  # pooling is adding: the rates stay, the counts double
    out = tally.summary()
    assert out["contested"] == 8
    ll = [-math.log(0.5), -math.log(0.5), -math.log(0.95), -math.log(0.15)]
    assert out["log_loss"] == pytest.approx(np.mean(ll))
    brier = [0.5, 0.04 + 0.09 + 0.25, 2 * 0.05 ** 2, 2 * 0.85 ** 2]
    assert out["brier"] == pytest.approx(np.mean(brier))
    # argmax of the tie [0.5, 0.5] is the first intention, the truth: right
    assert out["favourite_wrong"] == pytest.approx(0.25) and out["truth_below_0_01"] == 0
    rel = {r["bin"]: r for r in out["reliability"]}
    assert rel["0.5-0.6"]["count"] == 4 and rel["0.5-0.6"]["accuracy"] == 1.0  # the tied car and the bike
    assert rel["0.8-0.9"]["count"] == 2 and rel["0.8-0.9"]["accuracy"] == 0
    assert rel["0.9-1.0"]["mean_max_b"] == pytest.approx(0.95) and rel["0.9-1.0"]["accuracy"] == 1
    assert out["by_type"]["car"]["contested"] == 4 and out["by_type"]["bike"]["log_loss"] == pytest.approx(-math.log(0.5))
    assert list(out["by_age"]) == ["0-2", "3-5", "6-11", "12+"]
    assert out["by_age"]["12+"]["favourite_wrong"] == 1.0 and out["by_age"]["0-2"]["contested"] == 2
    other = bc.BeliefTally("uniform", episodes=1, steps=3)
    other.add(s)
    tally.merge(other)
    assert tally.summary()["contested"] == 12 and tally.summary()["log_loss"] == pytest.approx(np.mean(ll))


def test_candidate_age_counts_from_each_version_change():
    ages = bc.CandidateAge()
    ids, valid = np.array([7, 9]), np.array([True, True])
    assert ages(0, ids, np.array([0, 0]), valid).tolist() == [0, 0]
    assert ages(1, ids, np.array([0, 0]), valid).tolist() == [1, 1]
    assert ages(2, ids, np.array([1, 0]), valid).tolist() == [0, 2]  # agent 7's candidate set changed
    assert ages(5, ids[::-1], np.array([0, 1]), valid).tolist() == [5, 3]  # slots swapped, ids followed


def _drive(steps=12):
    config = protocol.ProtocolConfig(planners=("uniform",), runs=1, steps=steps, trials=5, split="train")
    job = protocol.make_jobs(config, protocol.project_scenes(["magic"]))[0]
    return protocol.job_episode(job, job.steps)


def test_true_intentions_are_the_worlds_own_in_the_slots_the_planner_saw():
    ep = _drive()
    checked = 0
    while not ep.done:
        exo = ep.state.exo
        world = {int(a): (int(k), int(n)) for a, k, n, v in
                 zip(exo.agent_id, exo.intent, exo.cand_n[np.arange(len(exo.intent)), exo.intent], exo.valid) if v}
        truth = true_intentions(ep)
        rec = ep.step()
        z = rec.obs
        assert truth.shape == rec.belief.shape
        for i in range(z.num_slots):
            if not z.exo_valid[i]:
                assert not truth[i].any()
                continue
            k, n = world[int(z.exo_id[i])]
            assert truth[i].sum() == 1 and truth[i, k] == 1 and z.path_valid[i, k] and n >= 2
            checked += 1
    assert checked > 20


def _reads_the_truth(tree: ast.AST) -> list[int]:
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr == "true_intent":
            lines.append(node.lineno)
        elif isinstance(node, ast.Attribute) and node.attr == "intent" and (
                (isinstance(node.value, ast.Attribute) and node.value.attr == "exo")
                or (isinstance(node.value, ast.Name) and node.value.id == "exo")):
            lines.append(node.lineno)
        elif isinstance(node, ast.Constant) and node.value in ("true_intent", "intent"):
            lines.append(node.lineno)
    return lines


def test_only_the_evaluation_reads_the_true_intentions():
    root = Path(leader.__file__).parent
    allowed = root / "evaluation"
    offenders = []
    for path in sorted(root.rglob("*.py")):
        if allowed in path.parents:
            continue
        lines = _reads_the_truth(ast.parse(path.read_text(), filename=str(path)))
        offenders += [f"{path.relative_to(root.parent)}:{n}" for n in lines]
    assert not offenders, "the true intention is read outside leader/evaluation/: " + ", ".join(offenders)


def test_the_scan_catches_a_reader():
    assert _reads_the_truth(ast.parse("k = obs.true_intent[0]\nj = state.exo.intent\ngetattr(o, 'true_intent')"))


def test_belief_diagnosis_writes_its_files(tmp_path, capsys):
    from leader_cli.commands import eval as eval_cmd

    rc = eval_cmd.main(["--diagnose", "belief", "--split", "train", "--runs", "2", "--steps", "4", "--trials", "5",
                        "--maps", "magic", "--no-progress", "--out", str(tmp_path)])
    assert rc == 0
    saved = json.loads((tmp_path / "belief_check.json").read_text())
    assert saved["settings"]["split"] == "train" and saved["settings"]["planners"] == ["uniform"]
    (row,) = saved["planners"]
    assert row["planner"] == "uniform" and row["episodes"] == 2 and row["steps"] == 8
    for key in ("contested", "log_loss", "brier", "truth_below_0_01", "favourite_wrong", "reliability", "by_type",
                "by_age"):
        assert key in row
    assert row["contested"] > 0 and 0 <= row["favourite_wrong"] <= 1
    assert set(row["by_type"]) == {"car", "bike", "pedestrian"}
    assert sum(r["count"] for r in row["reliability"]) == row["contested"]
    assert (tmp_path / "belief_check.png").stat().st_size > 0
    assert '"log_loss"' in capsys.readouterr().out
