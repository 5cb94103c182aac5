"""The RL baselines in the evaluation protocol: a tiny ESAC checkpoint gets rows in ``leader eval``, equal to a
direct DriveEnv rollout of the same policy on the same seeds; the policies are never attentions."""

from __future__ import annotations

import json

import pytest
import torch

from leader import attention
from leader.driving.loop import DriveConfig
from leader.evaluation import protocol
from leader.metrics import episode_metrics
from leader.rl import train as rl_train
from leader.rl.env import DriveEnv
from leader_cli import main as cli

STEPS = 8


@pytest.fixture(scope="module")
def esac_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("esac") / "run"
    rl_train.train(rl_train.RLConfig(out=str(out), maps="straight", total_steps=60, learning_starts=20, batch=16,
                                     hidden=16, n_critics=2, buffer_size=100, max_episode_steps=30, quiet=True))
    return out


def direct_rollout(checkpoint, route: str, seed: int) -> dict:
    """The policy of a run, loaded as training left it, driving DriveEnv by hand."""
    config = rl_train.resolve_config(dict(out=str(checkpoint.parent), resume=True))
    model = rl_train.make_model(config, rl_train.make_vec_env(config))
    rl_train.load_state(checkpoint, model)
    env = DriveEnv(map="straight", route=route, split="test", drive=DriveConfig(max_steps=STEPS))
    obs, info = env.reset(seed=seed)
    actions, rewards, speeds, positions, collisions, at_fault = [], [], [], [info["ego_xy"]], [], []
    done = False
    while not done:
        with torch.no_grad():
            action, _ = model.policy.predict(obs, deterministic=True)
        obs, r, terminated, truncated, info = env.step(action)
        actions.append(info["action"]), rewards.append(r), speeds.append(info["speed"])
        positions.append(info["ego_xy"]), collisions.append(info["collisions"])
        at_fault.append(info["at_fault_collisions"])
        done = terminated or truncated
    return episode_metrics(actions, rewards, speeds, positions, collisions, [0.0] * len(actions),
                           at_fault_collisions=at_fault).to_dict()


def test_an_esac_checkpoint_gets_rows_equal_to_a_direct_rollout(esac_run, tmp_path):
    checkpoint = esac_run / "last.pt"
    out = tmp_path / "eval"
    args = ["eval", "--planners", "uniform,esac", "--rl-checkpoint", f"esac={checkpoint}", "--runs", "2",
            "--steps", str(STEPS), "--trials", "5", "--workers", "0", "--maps", "straight", "--out", str(out),
            "--no-progress"]
    assert cli.main(args) == 0
    rows = protocol.RunLog(out / "runs.jsonl").read()
    assert sorted(r["planner"] for r in rows) == ["esac", "esac", "uniform", "uniform"]
    assert "ESAC" in (out / "table.md").read_text()
    assert json.loads((out / "config.json").read_text())["rl_checkpoints"] == {"esac": str(checkpoint)}
    uniform = {r["run"]: r for r in rows if r["planner"] == "uniform"}
    for row in (r for r in rows if r["planner"] == "esac"):
        assert (row["route"], row["seed"]) == (uniform[row["run"]]["route"], uniform[row["run"]]["seed"])
        assert row["checkpoint_sha256"] == protocol.checkpoint_digest(str(checkpoint))
        want = direct_rollout(checkpoint, row["route"], row["seed"])
        got = {k: row[k] for k in want if not k.startswith("latency")}
        assert got == {k: v for k, v in want.items() if not k.startswith("latency")}
    # Run again: resumed, nothing to do.
    assert cli.main(args) == 0 and len(protocol.RunLog(out / "runs.jsonl").read()) == 4


def test_rl_policies_are_never_attentions_and_need_their_checkpoint(esac_run, tmp_path):
    from leader.learning.checkpoint import CheckpointError

    assert "esac" not in attention.planner_names() and "smbpo" in attention.planner_names(evaluation=True)
    for name in ("esac", "smbpo", "sac"):
        with pytest.raises(ValueError, match="driving policy, not an attention"):
            attention.make_attention(name, evaluation=True)
    # plain SAC, the ablation, is evaluated as the other two are; an ESAC run is not one
    from leader.rl.policy import load_sac

    with pytest.raises(CheckpointError, match="trained with --algo esac, not sac"):
        load_sac(checkpoint=esac_run)
    with pytest.raises(ValueError, match="--rl-checkpoint esac="):
        protocol.ProtocolConfig(planners=("uniform", "esac"))
    with pytest.raises(ValueError, match="not an RL policy planner"):
        protocol.ProtocolConfig(planners=("uniform",), rl_checkpoints=(("ttc", "x.pt"),))
    from leader.learning.checkpoint import CheckpointError
    from leader.rl.policy import load_smbpo

    with pytest.raises(CheckpointError, match="trained with --algo esac, not smbpo"):
        load_smbpo(checkpoint=esac_run)
    assert cli.main(["eval", "--planners", "esac", "--rl-checkpoint", f"esac={esac_run}", "--diagnose", "attention",
                     "--runs", "1", "--out", str(tmp_path / "d"), "--no-progress"]) == 2


def test_an_exported_policy_is_small_and_acts_as_the_run(esac_run, tmp_path, capsys):
    small = tmp_path / "esac.pt"
    assert cli.main(["train-rl", "--out", str(esac_run), "--export", str(small)]) == 0
    assert "exported" in capsys.readouterr().err
    payload = torch.load(small, weights_only=True)
    assert payload["format"] == rl_train.POLICY_FORMAT and set(payload) == {"format", "meta", "policy"}
    assert {k.split(".")[0] for k in payload["policy"]} == {"actor", "critic"}  # the abort's critics, no targets
    assert json.loads(payload["meta"])["counters"]["env_steps"] == 60
    assert small.stat().st_size < (esac_run / "last.pt").stat().st_size / 3

    from leader.rl.policy import load_esac

    run, exported = load_esac(checkpoint=esac_run), load_esac(checkpoint=small)
    env = DriveEnv(map="straight", split="test", drive=DriveConfig(max_steps=STEPS))
    obs, _ = env.reset(seed=3)
    for _ in range(STEPS):
        a = run.act(obs)
        assert a.tobytes() == exported.act(obs).tobytes()
        o = torch.as_tensor(obs)[None]
        with torch.no_grad():
            assert torch.equal(run.policy.pessimistic_value(o, o[:, :1]), exported.policy.pessimistic_value(o, o[:, :1]))
        obs, *_ = env.step(a)
    assert run.policy.num_aborts == exported.policy.num_aborts

    out = tmp_path / "eval"
    assert cli.main(["eval", "--planners", "esac", "--rl-checkpoint", f"esac={small}", "--runs", "1", "--steps",
                     str(STEPS), "--workers", "0", "--maps", "straight", "--out", str(out), "--no-progress"]) == 0
    row, = protocol.RunLog(out / "runs.jsonl").read()
    want = direct_rollout(esac_run / "last.pt", row["route"], row["seed"])
    assert {k: row[k] for k in want if not k.startswith("latency")} == {
        k: v for k, v in want.items() if not k.startswith("latency")}


def test_bad_policy_files_are_named_with_the_reason(esac_run, tmp_path):
    from leader.learning.checkpoint import CheckpointError
    from leader.rl.policy import load_esac

    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="junk.pt: cannot be read"):
        load_esac(checkpoint=junk)
    with pytest.raises(CheckpointError, match=r"leader.pt: not a leader-rl-checkpoint-v1 or leader-rl-policy-v1"):
        load_esac(checkpoint=rl_train.Path(attention.__file__).parent / "learning" / "data" / "leader.pt")
    small = tmp_path / "esac.pt"
    rl_train.export_policy(esac_run, small)
    payload = torch.load(small, weights_only=True)
    payload["policy"] = {k: v for k, v in payload["policy"].items() if not k.startswith("critic.")}
    torch.save(payload, tmp_path / "no_critics.pt")
    with pytest.raises(CheckpointError, match="no_critics.pt: its policy does not fit .* missing"):
        load_esac(checkpoint=tmp_path / "no_critics.pt")
    meta = json.loads(payload["meta"])
    payload["meta"] = json.dumps({**meta, "config": {**meta["config"], "warp_drive": True}})
    torch.save(payload, tmp_path / "newer.pt")
    with pytest.raises(CheckpointError, match="newer.pt: its run config has settings .* not know: warp_drive"):
        load_esac(checkpoint=tmp_path / "newer.pt")
    with pytest.raises(CheckpointError, match="not a leader-rl-checkpoint-v1 file"):
        rl_train.export_policy(small, tmp_path / "again.pt")  # exports come from a run's checkpoint
    with pytest.raises(CheckpointError, match="is the checkpoint being exported"):
        rl_train.export_policy(esac_run, esac_run / "last.pt")
    with pytest.raises(CheckpointError, match="nowhere.pt: no such file"):
        load_esac(checkpoint=tmp_path / "nowhere.pt")


def test_the_shipped_policy_is_the_default_of_an_rl_planner_listed_without_one():
    from types import SimpleNamespace

    from leader.rl.policy import load_policy, shipped_policy
    from leader_cli.commands import eval as eval_cmd

    shipped = shipped_policy("esac")
    if shipped is None:
        pytest.skip("no ESAC policy ships in leader/rl/data")
    args = SimpleNamespace(rl_checkpoint=None, planners="uniform,esac", diagnose=None)
    # Recorded by name, not by this clone's path, so that a log reads (and resumes) the same anywhere.
    assert eval_cmd.rl_checkpoints_of(args) == (("esac", "shipped"),)
    given = SimpleNamespace(rl_checkpoint="esac=elsewhere.pt", planners="uniform,esac", diagnose=None)
    assert eval_cmd.rl_checkpoints_of(given) == (("esac", "elsewhere.pt"),)
    assert shipped_policy("no-such-algo") is None
    policy = load_policy("esac", shipped)
    assert policy.algo == "esac"
    assert load_policy("esac", "shipped").path == shipped
    from leader.learning.checkpoint import CheckpointError

    with pytest.raises(CheckpointError, match="no no-such-algo policy ships"):
        load_policy("no-such-algo", "shipped")
