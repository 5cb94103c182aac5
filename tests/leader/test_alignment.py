"""The objective's alignment: V-hat of hand-made attentions at the same decisions, against their closed loop."""

import numpy as np
import pytest

from leader.evaluation import alignment, protocol


def _row(planner, run, at_fault, reward, collisions=None):
    c = at_fault if collisions is None else collisions
    return dict(planner=planner, map="m", route="r", run=run, steps=80, reward=reward, collisions=c,
                collisions_per_1000_steps=1000 * c / 80, at_fault_collisions=at_fault,
                at_fault_per_1000_steps=1000 * at_fault / 80, distance_m=80.0, smoothness=1.0, mean_speed=3.0,
                latency_mean_s=0.05, latency_p99_s=0.1)


def test_a_lower_vhat_that_goes_with_fewer_collisions_is_aligned():
    names = ["uniform_beh", "belief_beh", "critical_beh"]
    # 4 decisions x 3 attentions x 2 replans: critical lowest everywhere, belief highest
    base = np.array([[-10.0, -5.0, -12.0]] * 4)
    vhat = np.stack([base, base + 0.5], axis=2)
    rows = ([_row("uniform_beh", k, a, -100) for k, a in enumerate([1, 2, 1, 2])]
            + [_row("belief_beh", k, a, -90) for k, a in enumerate([3, 4, 3, 4])]
            + [_row("critical_beh", k, a, -80) for k, a in enumerate([0, 0, 0, 1])])
    s = alignment.summary(vhat, names, rows)
    assert s["decisions"] == 4 and s["replans"] == 2 and s["reference"] == "belief_beh"
    assert s["g_choice"] == "critical_beh" and s["vhat"]["critical_beh"]["g_picks"] == 1.0
    assert s["vhat"]["uniform_beh"]["minus_reference"] == pytest.approx(-5.0)
    assert s["vhat"]["belief_beh"]["minus_reference"] == 0.0
    assert s["replan_noise_sd"] == pytest.approx(np.sqrt(0.125))
    assert s["rank_correlation"] == pytest.approx(1.0)
    assert s["safest"] == "critical_beh" and s["g_choice_among_safest"]
    assert s["loop"]["belief_beh"]["runs"] == 4
    assert s["verdict"].startswith("the objective follows")


def test_a_lower_vhat_that_goes_with_more_collisions_is_not():
    names = ["uniform_beh", "belief_beh"]
    vhat = np.array([[[-10.0], [-5.0]], [[-11.0], [-6.0]], [[-9.0], [-4.0]]])
    rows = ([_row("uniform_beh", k, a, -100) for k, a in enumerate([3, 2, 3])]
            + [_row("belief_beh", k, a, -60) for k, a in enumerate([0, 0, 1])])
    s = alignment.summary(vhat, names, rows)
    assert s["g_choice"] == "uniform_beh" and s["replan_noise_sd"] is None
    assert s["rank_correlation"] is None  # two attentions: no rank correlation to speak of
    assert s["safest"] == "belief_beh" and not s["g_choice_among_safest"]
    assert s["verdict"].startswith("not enough")
    assert alignment.spearman([1, 2, 3], [3, 2, 1]) == pytest.approx(-1.0)
    assert alignment.spearman([1, 1, 1], [3, 2, 1]) is None


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match="2 attentions"):
        alignment.summary(np.zeros((3, 3, 1)), ["a", "b"])
    with pytest.raises(ValueError, match="no decisions"):
        alignment.summary(np.zeros((0, 2, 1)), ["a", "b"])
    with pytest.raises(ValueError, match="at least 1"):
        alignment.vhat_at_decisions([], every=0)


def test_two_attentions_at_a_few_decisions_bit_for_bit():
    config = protocol.ProtocolConfig(planners=("belief_beh",), runs=1, steps=6, trials=3, split="train")
    jobs = protocol.make_jobs(config, protocol.project_scenes(["straight"]))
    names = ("uniform_beh", "belief_beh")
    vhat, where = alignment.vhat_at_decisions(jobs, names, every=3, replans=2)
    assert vhat.shape == (2, 2, 2) and [w["t"] for w in where] == [0, 3]
    assert np.isfinite(vhat).all()
    again, _ = alignment.vhat_at_decisions(jobs, names, every=3, replans=2)
    np.testing.assert_array_equal(vhat, again)
    s = alignment.summary(vhat, names)
    assert set(s["vhat"]) == set(names) and "verdict" not in s


def test_the_command_writes_its_summary_and_values(tmp_path, capsys):
    import json

    from leader_cli.main import main

    loop = tmp_path / "runs.jsonl"
    loop.write_text("".join(json.dumps(_row(p, k, a, -50.0)) + "\n"
                            for p, a in (("uniform_beh", 1), ("belief_beh", 0)) for k in range(3)))
    common = ["eval", "--diagnose", "alignment", "--maps", "straight", "--split", "train", "--runs", "1",
              "--steps", "4", "--trials", "3", "--every", "2", "--replans", "2", "--out", str(tmp_path),
              "--no-progress"]
    assert main(common + ["--planners", "uniform_beh,belief_beh", "--loop", str(loop)]) == 0
    saved = json.loads((tmp_path / "alignment.json").read_text())
    [s] = saved["planners"]
    assert saved["settings"]["reference"] == "belief_beh" and saved["settings"]["replans"] == 2
    assert s["decisions"] == 2 and s["loop"]["uniform_beh"]["runs"] == 3
    values = np.load(tmp_path / "alignment.npz")
    assert values["vhat"].shape == (2, 2, 2) and list(values["t"]) == [0, 2]
    capsys.readouterr()
    assert main(common + ["--planners", "oracle"]) == 2
    assert "hand-made attentions" in capsys.readouterr().err
    assert main(common + ["--loop", str(tmp_path / "missing.jsonl")]) == 2
    assert "no such run log" in capsys.readouterr().err
