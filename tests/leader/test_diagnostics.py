"""The evaluation's attention and collision diagnostics, on hand-made decisions and one short replay."""

import json

import numpy as np
import pytest

from leader.evaluation import diagnosis
from leader.evaluation import diagnostics as dg
from leader.evaluation import protocol


def test_attention_stats_by_hand():
    # agent 0: contested, three intentions; agent 1: one intention (not contested); agent 2: padding.
    valid = np.array([[True, True, True], [True, False, False], [False, False, False]])
    b = np.array([[0.5, 0.3, 0.2], [1.0, 0, 0], [0, 0, 0]])
    q = np.array([[0.1, 0.8, 0.1], [1.0, 0, 0], [0.3, 0.3, 0.4]])
    ttc = np.array([[0.1, 2.0, 0.5], [1.0, 0, 0], [9.0, 9.0, 9.0]])
    s = dg.attention_stats(q, b, ttc, valid)
    assert s["contested"] == 1
    assert s["max_q"] == pytest.approx(0.8)
    assert s["agree_b"] == 0  # q favours intention 1, b intention 0
    assert s["ttc_untied"] == 1 and s["agree_ttc"] == 1
    assert s["b_at_q"] == pytest.approx(0.3)
    second = 0.25 / 0.1 + 0.09 / 0.8 + 0.04 / 0.1
    assert s["agent_ess"] == pytest.approx(1.0 / second)
    assert s["log_ess"] == pytest.approx(-np.log(second))


def test_attention_stats_q_equal_b_has_full_ess_and_ties_are_not_counted():
    valid = np.array([[True, True], [True, True]])
    b = np.array([[0.6, 0.4], [0.5, 0.5]])
    ttc = np.array([[1.0, 1.0], [3.0, 1.0]])  # agent 0's TTC is tied
    s = dg.attention_stats(b.copy(), b, ttc, valid)
    assert s["contested"] == 2
    assert s["agent_ess"] == pytest.approx(2.0)
    assert s["log_ess"] == pytest.approx(0.0, abs=1e-12)
    assert s["ttc_untied"] == 1 and s["agree_ttc"] == 1


def test_no_contested_agent_gives_zero_counts():
    valid = np.array([[True, False]])
    s = dg.attention_stats(np.array([[1.0, 0]]), np.array([[1.0, 0]]), np.array([[1.0, 0]]), valid)
    assert s["contested"] == 0 and s["log_ess"] == 0.0


def test_short_replay_counts_steps_and_collisions_like_the_episode():
    config = protocol.ProtocolConfig(planners=("uniform",), runs=1, steps=6, trials=5)
    jobs = protocol.make_jobs(config, protocol.project_scenes(["magic"]))
    result = dg.diagnose(jobs)["uniform"]
    metrics = protocol.job_episode(jobs[0], jobs[0].steps).run()
    summary = result.summary()
    assert summary["episodes"] == 1 and summary["steps"] == 6
    assert summary["collisions"] == metrics.to_dict()["collisions"]
    # uniform attention over two or more intentions never puts more than 1/2 on one
    assert summary["contested_agent_decisions"] > 0 and summary["mean_max_q"] <= 0.5 + 1e-9


def test_critic_summary_of_a_perfect_and_of_a_blind_critic():
    rng = np.random.default_rng(0)
    truth = rng.normal(size=(50, 3))
    replans = truth[:, :, None] + np.array([-0.1, 0.0, 0.1])  # the same spread around every decision's value
    perfect = dg.critic_summary(replans, truth)
    assert perfect["level_correlation"] == pytest.approx(1.0)
    assert perfect["level_r2"] == pytest.approx(1.0)
    assert perfect["leader_minus_uniform"]["correlation"] == pytest.approx(1.0)
    assert perfect["leader_minus_uniform"]["sign_agreement"] == 1.0
    within = 0.01  # var of (-0.1, 0, 0.1) with ddof=1
    assert perfect["vhat_noise_share"] == pytest.approx(within / replans[:, 0, :].var())
    blind = dg.critic_summary(replans, np.zeros((50, 3)))
    assert blind["level_correlation"] is None and blind["level_r2"] < 0.1


def test_difference_ceiling_recovers_known_signal_and_noise():
    rng = np.random.default_rng(1)
    signal = rng.normal(scale=2.0, size=(4000, 1))          # var 4: what a critic could predict
    diff = signal + rng.normal(scale=3.0, size=(4000, 4))   # var 9 of search noise per realisation
    out = dg.difference_ceiling(diff)
    assert out["noise_var"] == pytest.approx(9.0, rel=0.05)
    assert out["signal_var"] == pytest.approx(4.0, rel=0.1)
    assert out["ceiling_single"] == pytest.approx(np.sqrt(4 / 13), abs=0.02)
    assert out["ceiling_mean"] == pytest.approx(np.sqrt(4 / (4 + 9 / 4)), abs=0.02)
    # the best critic (the expected difference) reaches the single-realisation ceiling, and no more
    best = np.corrcoef(signal[:, 0], diff[:, 0])[0, 1]
    assert best == pytest.approx(out["ceiling_single"], abs=0.03)
    # pure noise: nothing to predict
    assert dg.difference_ceiling(rng.normal(size=(4000, 3)))["ceiling_single"] < 0.1
    assert dg.difference_ceiling(diff[:, :1])["ceiling_single"] is None
    with pytest.raises(ValueError, match="decisions x replans"):
        dg.difference_ceiling(diff[:, 0])


def test_diagnose_critic_writes_its_summary_and_raw_values(tmp_path):
    from leader_cli.commands import eval as eval_cmd

    out = tmp_path / "new" / "folder"
    rc = eval_cmd.main(["--diagnose", "critic", "--runs", "1", "--steps", "4", "--every", "2", "--trials", "5",
                        "--maps", "straight", "--no-progress", "--out", str(out)])
    assert rc == 0
    summary = json.loads((out / "critic_check.json").read_text())["planners"][0]
    raw = np.load(out / "critic_check.npz")
    assert raw["planner"].shape == (summary["decisions"], 3, 3) and raw["critic"].shape == (summary["decisions"], 3)
    assert set(summary["leader_minus_ttc"]) >= {"correlation", "noise_var", "signal_var", "ceiling_single"}


def test_diagnose_command_writes_its_file_and_names_bad_input(tmp_path, capsys):
    from leader_cli.commands import eval as eval_cmd

    rc = eval_cmd.main(["--diagnose", "attention", "--planners", "ttc", "--runs", "1", "--steps", "3",
                        "--trials", "5", "--maps", "magic", "--no-progress", "--out", str(tmp_path)])
    assert rc == 0
    saved = json.loads((tmp_path / "diagnostics.json").read_text())
    assert saved["settings"]["planners"] == ["ttc"] and saved["planners"][0]["steps"] == 3
    assert eval_cmd.main(["--diagnose", "replay", "--out", str(tmp_path)]) == 2
    assert "--run-dir" in capsys.readouterr().err
    assert eval_cmd.main(["--diagnose", "replay", "--run-dir", str(tmp_path), "--out", str(tmp_path)]) == 2
    assert "last.pt" in capsys.readouterr().err


def test_collision_summary_by_hand():
    d = dg.PlannerDiagnostics("x", episodes=2, steps=100, collision_speeds=[0.0, 3.0])
    s = d.summary()
    assert s["collisions"] == 2 and s["collisions_per_1000_steps"] == pytest.approx(20.0)
    assert s["collision_penalty_per_episode"] == pytest.approx((20 * 0.5 + 20 * 9.5) / 2)
    assert s["collisions_ego_stopped_share"] == 0.5 and s["collision_speed_mean"] == pytest.approx(1.5)


def test_a_diagnosis_refuses_what_it_cannot_look_into(tmp_path):
    config = protocol.ProtocolConfig(planners=("ttc",), runs=1)
    with pytest.raises(ValueError, match="no diagnosis 'replay'"):
        diagnosis.diagnose("replay", config, ["magic"], tmp_path)
    with pytest.raises(ValueError, match="every"):
        diagnosis.diagnose("critic", config, ["magic"], tmp_path, every=0)
    with pytest.raises(ValueError, match="esac drive without one"):
        diagnosis.check_planners(["ttc", "esac"])
    assert set(diagnosis.DIAGNOSIS_FILES) == set(diagnosis.DIAGNOSES)
