"""Training: a smoke run end to end, the command line, kill and resume, export and the shipped checkpoint."""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from leader.learning import train as train_mod
from leader.learning.checkpoint import CheckpointError, load_checkpoint, source_commit
from leader.learning.replay import ReplayBuffer, Sample
from leader.learning.shipped import SHIPPED, load_learned_attention

TINY = dict(backend="inprocess", actors=1, maps="straight", max_episode_steps=20, trials=5, hidden=16,
            generator_layers=2, critic_layers=2, noise_dim=4, warmup_steps=40, batch=8, buffer_size=500,
            chunk_steps=7, weights_every=5, log_seconds=0.5, quiet=True, counterfactual_every=0,
            gate_generator=False)
# Counterfactual decisions, held-out groups and a gate loose enough to open within a tiny run.
TINY_COUNTERFACTUAL = dict(TINY, counterfactual_every=3, holdout_every=2, holdout_replans=3, counterfactual_buffer=300,
                           check_every=5, check_groups=20, gate_generator=True, gate_correlation=-1.0, gate_sign=0.0,
                           gate_min_groups=2, gate_ceiling_share=0.0, gate_min_z=0.0)


def tiny_args(**over) -> list[str]:
    opts = {**TINY_COUNTERFACTUAL, "total_steps": 100, "checkpoint_steps": 20, **over}
    args = []
    for k, v in opts.items():
        flag = "--" + k.replace("_", "-")
        if v is True:
            args.append(flag)
        elif v is False:
            args += ["--no-" + flag[2:]] if k == "gate_generator" else []
        else:
            args += [flag, str(v)]
    return args


def train_command() -> list[str]:
    """``leader train`` through the project's CLI where it offers it, else the command module itself."""
    from leader_cli import main

    if "train" in main.COMMANDS:
        return [sys.executable, "-m", "leader_cli.main", "train"]
    return [sys.executable, "-m", "leader_cli.commands.train"]


def test_smoke_run_end_to_end(tmp_path):
    config = train_mod.TrainConfig(**TINY, total_steps=60, out=str(tmp_path / "run"))
    counters = train_mod.train(config)
    assert counters["env_steps"] == 60 and counters["episodes"] == 3
    assert counters["updates"] > 0
    run = tmp_path / "run"
    with open(run / "curves.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["episode"]) for r in rows] == [1, 2, 3]
    assert rows[0]["phase"] == "warmup" and rows[-1]["phase"] == "learned"
    assert all(np.isfinite(float(r[k])) for r in rows for k in ("reward", "collisions_per_1000_steps", "mean_speed"))
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert log[-1]["env_steps"] == 60 and any(r["generator_loss"] is not None for r in log)
    assert any(p.name.startswith("events.out.tfevents") for p in (run / "tb").iterdir())
    tensors, meta = load_checkpoint(run / "last.pt")
    assert meta["counters"]["env_steps"] == 60 and meta["replay"]["replay.size"] == 60
    assert json.loads((run / "config.json").read_text())["maps"] == "straight"

    # export: networks and metadata only, usable as the learned attention of an episode
    small = train_mod.export_checkpoint(run, tmp_path / "leader.pt")
    st, sm = load_checkpoint(small)
    assert not any(k.startswith(("replay.", "opt_", "actor_weights.")) for k in st)
    assert small.stat().st_size < (run / "last.pt").stat().st_size

    # the critic's fit to its replay buffer reads the run's checkpoint and refuses the exported one
    from leader.evaluation.diagnostics import replay_fit

    fit = replay_fit(run)
    assert fit["all"]["samples"] == 60 and fit["oldest_fifth"]["samples"] == fit["newest_fifth"]["samples"] == 12
    assert fit["all"]["r2"] <= 1.0 and fit["all"]["rmse"] >= 0.0 and fit["updates"] == meta["updates"]
    with pytest.raises(CheckpointError, match="no replay buffer"):
        replay_fit(small)
    from leader.attention import make_attention
    from leader.driving.loop import DriveConfig, Episode
    from sim2d.scene import project_scene

    att = make_attention("leader", seed=3, checkpoint=small)
    scene = project_scene("straight")
    ep = Episode(scene, scene.routes_for("train")[0], att,
                 DriveConfig(max_steps=3, num_slots=20).with_trials(5), seed=1)
    while not ep.done:
        rec = ep.step()
        valid = rec.obs.path_valid & rec.obs.exo_valid[:, None]
        assert np.all(rec.q[~valid] == 0.0)
        assert np.allclose(rec.q.sum(-1)[valid.any(-1)], 1.0)


def test_config_options_and_resume_rules(tmp_path):
    import argparse

    from leader_cli import flags

    parser = argparse.ArgumentParser()
    flags.add_fields(parser, train_mod.TrainConfig, suppress=True)
    given = vars(parser.parse_args(["--hours", "0.25", "--trials", "7", "--maps", "straight", "--quiet"]))
    assert given == {"hours": 0.25, "trials": 7, "maps": "straight", "quiet": True}
    config = train_mod.resolve_config(given)
    assert config.hours == 0.25 and config.trials == 7 and config.actors == 2
    with pytest.raises(ValueError, match="backend"):
        train_mod.TrainConfig(backend="threads")
    assert train_mod.TrainConfig(ray_address="auto").actor_backend == "ray"
    with pytest.raises(CheckpointError, match="no run to resume"):
        train_mod.resolve_config({"resume": True, "out": str(tmp_path / "nothing")})
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({**json.loads(json.dumps(train_mod.TrainConfig().__dict__)),
                                                 "trials": 7}))
    resumed = train_mod.resolve_config({"resume": True, "out": str(run), "hours": 0.1})
    assert resumed.trials == 7 and resumed.hours == 0.1 and resumed.resume
    with pytest.raises(ValueError, match="trials"):
        train_mod.resolve_config({"resume": True, "out": str(run), "trials": 9})


@pytest.mark.slow
def test_kill_and_resume_repeats_the_uninterrupted_run(tmp_path):
    """SIGKILL a running ``leader train`` after its first checkpoint; --resume reaches the same
    weights, counters and curves as a run that was never interrupted."""
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    subprocess.run([*train_command(), *tiny_args(out=whole)], check=True, env=env, timeout=300)

    proc = subprocess.Popen([*train_command(), *tiny_args(out=killed)], env=env)
    ckpt = killed / "last.pt"
    deadline = time.time() + 300
    while not ckpt.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    _, at_kill = load_checkpoint(ckpt)
    assert at_kill["counters"]["env_steps"] < 100

    subprocess.run([*train_command(), *tiny_args(out=killed), "--resume"], check=True, env=env, timeout=300)
    a, ma = load_checkpoint(whole / "last.pt")
    b, mb = load_checkpoint(ckpt)
    drop = ("train_seconds",)
    assert {k: v for k, v in ma["counters"].items() if k not in drop} == \
        {k: v for k, v in mb["counters"].items() if k not in drop}
    assert ma["updates"] == mb["updates"] == ma["counters"]["updates"]
    # both record the code they were trained on, the resumed run once (the same code in both processes)
    assert ma["commit"] == mb["commit"] == source_commit() and mb["commits"] == [source_commit()]
    for key in a:
        if key.startswith(("generator.", "critic.", "opt_", "replay.", "actor_weights.")):
            assert torch.equal(a[key], b[key]), key

    def curves(run):
        with open(run / "curves.csv", newline="") as f:
            return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]

    assert curves(whole) == curves(killed)


@pytest.mark.slow
@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_ctrl_c_checkpoints_and_resumes(tmp_path, sig, status):
    """SIGINT (Ctrl-C) or SIGTERM (a scheduler's stop) to a running ``leader train`` with an actor process:
    it stops with exit status 130 (143), writes a checkpoint at least as far as the last one, leaves no
    process behind, and resumes."""
    run = tmp_path / "run"
    total = 4000  # far more than the run reaches before the signal
    args = tiny_args(out=run, backend="process", total_steps=total, checkpoint_steps=20)
    # A shell starts background jobs with SIGINT ignored, and a child inherits that: give the run the default
    # handler, as a terminal's Ctrl-C finds it, however the tests themselves were started.
    proc = subprocess.Popen([*train_command(), *args], stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    ckpt = run / "last.pt"
    deadline = time.time() + 300
    while not ckpt.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be interrupted"
    _, before = load_checkpoint(ckpt)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == status, err[-2000:]
    assert "interrupted: checkpoint written to" in err and "--resume" in err
    _, after = load_checkpoint(ckpt)
    assert 0 < before["counters"]["env_steps"] <= after["counters"]["env_steps"] < total
    assert "interrupted" not in after["counters"]
    subprocess.run([*train_command(), *args, "--resume", "--total-steps", str(after["counters"]["env_steps"] + 10)],
                   check=True, timeout=300)
    _, resumed = load_checkpoint(ckpt)
    assert resumed["counters"]["env_steps"] >= after["counters"]["env_steps"] + 10


@pytest.mark.slow
def test_resume_of_a_corrupt_checkpoint_is_a_clear_error(tmp_path):
    run = tmp_path / "run"
    train_mod.train(train_mod.TrainConfig(**TINY, total_steps=20, out=str(run)))
    data = (run / "last.pt").read_bytes()
    (run / "last.pt").write_bytes(data[: len(data) // 3])
    result = subprocess.run([*train_command(), "--out", str(run), "--resume", "--quiet"], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2
    assert "last.pt" in result.stderr and "cannot be read as a checkpoint" in result.stderr
    shutil.rmtree(run)


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(CheckpointError, match="no such file"):
        load_learned_attention(tmp_path / "none.pt")


@pytest.mark.skipif(not SHIPPED.is_file(), reason="no shipped checkpoint in this checkout")
def test_shipped_checkpoint_loads_and_attends():
    from obs_factory import line, make_obs

    att = load_learned_attention(seed=0)
    cfg = att.generator.config
    assert (cfg.num_slots, cfg.num_intentions) == (20, 6)
    assert SHIPPED.stat().st_size < 8_000_000
    obs = make_obs([((20.0, 15.0), -1.57, 4.0, [line((20, 15), (20, -25)), line((20, 15), (-20, 15))])],
                   num_slots=20, num_intentions=6)
    b = np.zeros((20, 6))
    b[0, :2] = 0.5
    q = att(b, obs)
    assert q.shape == (20, 6) and np.isclose(q[0].sum(), 1.0) and np.all(q[0, 2:] == 0) and np.all(q[1:] == 0)


def test_replay_add_batch_matches_add():
    rng = np.random.default_rng(0)
    one = ReplayBuffer(5, 4, 3, 2, 3, 2)
    many = ReplayBuffer(5, 4, 3, 2, 3, 2)
    rows = [Sample(b=rng.random(4), z=rng.random(3), mask=rng.random((2, 3)) > 0.5, q=rng.random((2, 3)),
                   value=float(rng.normal()), h_gen=rng.random(2), h_critic=rng.random(2)) for _ in range(8)]
    for s in rows:
        one.add(s)
    many.add_batch({k: np.array([getattr(s, k) for s in rows[:3]]) for k in Sample.__dataclass_fields__})
    many.add_batch({k: np.array([getattr(s, k) for s in rows[3:]]) for k in Sample.__dataclass_fields__})
    assert (one.size, one.cursor, one.total_added) == (many.size, many.cursor, many.total_added)
    for k in one._data:
        np.testing.assert_array_equal(one._data[k], many._data[k])
