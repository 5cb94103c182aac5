"""The evaluation: jobs and seeds, the resumable log, the table's aggregation by hand, curves, kill and resume."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from leader.evaluation import curves, protocol, tables
from sim2d.scene import project_scene

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = Path(__file__).resolve().parent / "fixtures"
TINY = dict(steps=12, trials=3)


def tiny_config(**kw) -> protocol.ProtocolConfig:
    return protocol.ProtocolConfig(**{**dict(planners=("uniform", "ttc"), runs=4, **TINY), **kw})


# ---------------------------------------------------------------------- jobs and seeds
def test_runs_spread_evenly_over_the_fifteen_held_out_routes():
    config = protocol.ProtocolConfig(planners=("uniform", "ttc", "leader"), runs=400)
    jobs = protocol.make_jobs(config, protocol.project_scenes())
    assert len(jobs) == 1200 and len({j.key for j in jobs}) == 1200
    routes = protocol.route_table(protocol.project_scenes())
    assert len(routes) == 15 and all(name.startswith("test-") for _, name in routes)
    per_route = {}
    for j in jobs:
        if j.planner == "ttc":
            per_route[j.scene.key, j.route] = per_route.get((j.scene.key, j.route), 0) + 1
    assert len(per_route) == 15 and set(per_route.values()) == {26, 27}
    # The seed derives from the run index, the same for every planner.
    for j in jobs:
        assert j.seed == protocol.SEED_BASE + j.run
    by_run = {}
    for j in jobs:
        by_run.setdefault(j.run, set()).add((j.scene.key, j.route, j.seed))
    assert all(len(v) == 1 for v in by_run.values())
    # Run index first: any prefix of the job list is balanced over the planners.
    assert [j.planner for j in jobs[:6]] == ["uniform", "ttc", "leader"] * 2


def test_config_checks():
    with pytest.raises(ValueError, match="unknown planner"):
        protocol.ProtocolConfig(planners=("random",))
    with pytest.raises(ValueError, match="unknown crowd setting"):
        protocol.ProtocolConfig(crowd=(("p_martian", 0.5),))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        protocol.ProtocolConfig(crowd=(("p_inattentive", 1.5),))


def test_stress_crowd_reaches_the_simulator():
    config = tiny_config(crowd=protocol.crowd_pairs(protocol.STRESS_CROWD), name="stress")
    job = protocol.make_jobs(config, protocol.project_scenes(["highway"]))[0]
    ep = protocol.job_episode(job, 1)
    for name, value in protocol.STRESS_CROWD.items():
        assert getattr(ep.sim.crowd, name) == value
    # The rest of the route's crowd set-up is kept.
    scene = job.scene.load()
    assert ep.sim.crowd.num_cars == scene.crowd_for(scene.route(job.route))["num_cars"]


def test_a_run_is_reproducible_from_its_job():
    job = protocol.make_jobs(tiny_config(planners=("ttc",), runs=2), protocol.project_scenes(["magic"]))[1]
    a, b = protocol.run_job(job), protocol.run_job(job)
    timing = {"latency_mean_s", "latency_p99_s", "wall_s"}
    assert {k: v for k, v in a.items() if k not in timing} == {k: v for k, v in b.items() if k not in timing}
    assert a["steps"] == TINY["steps"] and a["trials"] == TINY["trials"] and a["seed"] == protocol.SEED_BASE + 1
    scene = job.scene.load()
    assert a["route_length_m"] == pytest.approx(scene.route_path(scene.route(job.route)).length, abs=0.05)


def test_leader_plans_with_a_given_checkpoint(tmp_path):
    """The learned planner through the protocol, on a generator with random weights."""
    import dataclasses

    import torch

    from leader.learning.checkpoint import save_checkpoint
    from leader.learning.networks import Generator, NetConfig

    torch.manual_seed(0)
    net = NetConfig()
    path = save_checkpoint(tmp_path / "g.pt", {f"generator.{k}": v for k, v in Generator(net).state_dict().items()},
                           {"net": dataclasses.asdict(net)})
    config = tiny_config(planners=("leader",), runs=1, steps=4, checkpoint=str(path))
    [job] = protocol.make_jobs(config, protocol.project_scenes(["meskel"]))
    got = protocol.run_job(job)
    assert got["planner"] == "leader" and got["steps"] == 4
    assert got["checkpoint_sha256"] == protocol.checkpoint_digest(str(path)) and len(got["checkpoint_sha256"]) == 16
    assert "`" + got["checkpoint_sha256"] + "`" in tables.markdown([got])


# ---------------------------------------------------------------------- the run log
def row(planner="uniform", map="magic", route="test-0", run=0, **metrics):
    base = dict(steps=10, reward=-1.0, collisions=0, collisions_per_1000_steps=0.0, distance_m=10.0,
                smoothness=5.0, mean_speed=3.0, latency_mean_s=0.01, latency_p99_s=0.02)
    return dict(set="main", planner=planner, map=map, route=route, run=run, max_steps=10, trials=3,
                **{**base, **metrics})


def test_log_tolerates_a_truncated_last_line_and_repairs_it(tmp_path):
    log = protocol.RunLog(tmp_path / "runs.jsonl")
    log.append(row(run=0))
    log.append(row(run=1))
    with open(log.path, "ab") as f:
        f.write(b'{"set": "main", "planner": "unif')
    assert [r["run"] for r in log.read()] == [0, 1]
    log.repair()
    log.append(row(run=2))
    assert [r["run"] for r in log.read()] == [0, 1, 2]
    assert log.path.read_bytes().count(b"\n") == 3


def test_log_counts_a_key_once(tmp_path):
    log = protocol.RunLog(tmp_path / "runs.jsonl")
    log.append(row(run=0, reward=-1.0))
    log.append(row(run=0, reward=-9.0))
    assert len(log.read()) == 1 and log.read()[0]["reward"] == -1.0


def test_resume_refuses_other_settings(tmp_path):
    protocol.check_settings(tmp_path, tiny_config())
    protocol.check_settings(tmp_path, tiny_config(planners=("ttc",), runs=99))  # planners and runs may grow
    with pytest.raises(ValueError, match="trials"):
        protocol.check_settings(tmp_path, tiny_config(trials=7))


# ---------------------------------------------------------------------- the table, by hand
def test_table_aggregation_by_hand(tmp_path):
    rows = [
        row("uniform", "magic", "test-0", 0, reward=-2.0, collisions=1, collisions_per_1000_steps=100.0),
        row("uniform", "magic", "test-1", 1, reward=-4.0),
        row("uniform", "meskel", "test-0", 2, reward=-6.0, distance_m=20.0),
        row("leader", "magic", "test-0", 0, reward=-1.0),
        row("leader", "magic", "test-1", 1, reward=-2.0),
        row("leader", "meskel", "test-0", 2, reward=-3.0, distance_m=16.0),
    ]
    stats = tables.summaries(rows)
    u = stats["all", "uniform"]
    assert u["episodes"] == 3
    assert u["reward"] == pytest.approx(-4.0)
    # sample std of {-2, -4, -6} is 2; 2 * 2 / sqrt(3)
    assert u["reward_2sem"] == pytest.approx(4 / math.sqrt(3))
    assert u["collisions_per_1000_steps"] == pytest.approx(100 / 3)
    assert u["any_collision_share"] == pytest.approx(1 / 3)
    assert u["collisions_per_1000_steps_pooled"] == pytest.approx(1000 * 1 / 30)
    assert stats["magic", "uniform"]["reward"] == pytest.approx(-3.0)
    assert stats["meskel", "leader"]["episodes"] == 1
    # Paired: leader - uniform per run: +1, +2, +3 -> mean 2, std 1, 2 SEM 2 / sqrt(3).
    d = tables.paired(rows, "leader", "uniform")
    assert d["pairs"] == 3 and d["reward"] == pytest.approx(2.0)
    assert d["reward_2sem"] == pytest.approx(2 / math.sqrt(3))
    assert d["distance_m"] == pytest.approx(-4 / 3)

    md = tables.write_tables(rows, tmp_path, "Hand")
    assert (tmp_path / "table.md").read_text().startswith("## Hand")
    assert "| DESPOT-Uniform | 3 | -4.0 ± 2.3 |" in md
    assert "| meskel | LEADER | 1 | -3 |" in md  # one run: no error bar
    got = list(csv.DictReader(io.StringIO((tmp_path / "table.csv").read_text())))
    overall = {r["planner"]: r for r in got if r["scope"] == "all"}
    assert float(overall["leader"]["reward"]) == pytest.approx(-2.0)
    assert float(overall["leader"]["reward_2sem"]) == pytest.approx(2 / math.sqrt(3), rel=1e-5)
    assert {r["scope"] for r in got} == {"all", "magic", "meskel"}


def test_tables_give_all_and_at_fault_collisions_and_na_for_old_rows(tmp_path):
    def new(planner, run, col, fault):
        return row(planner, "magic", f"test-{run}", run, collisions=col, collisions_per_1000_steps=100.0 * col,
                   at_fault_collisions=fault, at_fault_per_1000_steps=100.0 * fault)

    rows = [new("uniform", 0, 2, 1), new("uniform", 1, 1, 0), new("uniform", 2, 0, 0),
            new("leader", 0, 1, 0), new("leader", 1, 0, 0), new("leader", 2, 0, 0)]
    md = tables.markdown(rows, "Hand")
    head = next(x for x in md.splitlines() if x.startswith("| Planner | Runs |"))
    assert "| Collision rate, all [/1000 steps] | At-fault collision rate [/1000 steps] |" in head
    # uniform: all 100 (2 SEM 2 * 100 / sqrt(3) = 115), at fault 33 (2 SEM 2 * 57.7 / sqrt(3) = 67).
    assert "| DESPOT-Uniform | 3 | -1 | 100 ± 115 | 33 ± 67 |" in md
    assert "logged before at-fault" not in md
    # Paired, leader minus uniform: all -100, -100, 0; at fault -100, 0, 0.
    d = tables.paired(rows, "leader", "uniform")
    assert d["collisions_per_1000_steps"] == pytest.approx(-200 / 3)
    assert d["at_fault_per_1000_steps"] == pytest.approx(-100 / 3)
    pair_line = next(x for x in md.splitlines() if x.startswith("| DESPOT-Uniform | 3 | 0 |"))
    assert "| -67 ± 67 | -33 ± 67 |" in pair_line
    csv_rows = {(r["scope"], r["planner"]): r for r in csv.DictReader(io.StringIO(tables.csv_text(rows)))}
    assert float(csv_rows["all", "uniform"]["at_fault_per_1000_steps"]) == pytest.approx(100 / 3, rel=1e-5)
    assert float(csv_rows["all", "uniform"]["at_fault_per_1000_steps_pooled"]) == pytest.approx(1000 / 30, rel=1e-5)

    # A run log from before the at-fault count: its rows have no such field. Never a zero for them.
    old = [row("uniform", "magic", f"test-{k}", k, collisions=1, collisions_per_1000_steps=100.0) for k in range(3)]
    md_old = tables.markdown(old + rows[3:], "Old")
    line = next(x for x in md_old.splitlines() if x.startswith("| DESPOT-Uniform | 3 |"))
    assert line.startswith("| DESPOT-Uniform | 3 | -1 | 100 | n/a |")
    assert "3 of the 6 runs were logged before at-fault collisions were counted" in md_old
    pair_old = next(x for x in md_old.splitlines() if x.startswith("| DESPOT-Uniform | 3 | 0 |"))
    assert "| -67 ± 67 | n/a |" in pair_old
    assert tables.paired(old + rows[3:], "leader", "uniform")["at_fault_per_1000_steps"] is None
    csv_old = {(r["scope"], r["planner"]): r for r in csv.DictReader(io.StringIO(tables.csv_text(old + rows[3:])))}
    assert csv_old["all", "uniform"]["at_fault_per_1000_steps"] == ""
    assert csv_old["all", "uniform"]["at_fault_per_1000_steps_pooled"] == ""
    assert float(csv_old["all", "leader"]["at_fault_per_1000_steps"]) == 0.0  # leader's rows have the field
    tables.write_tables(old, tmp_path, "Old only")


def test_tables_put_the_distance_driven_beside_the_routes_lengths():
    rows = [row(p, "mine", f"test-{k}", k, distance_m=d, route_length_m=length)
            for p, d in (("uniform", 90.0), ("ttc", 110.0)) for k, length in enumerate((249.0, 3690.0))]
    md = tables.markdown(rows, "Mine")
    caption = md.splitlines().index(next(x for x in md.splitlines() if "episodes of at most 10 decisions" in x))
    assert md.splitlines()[caption + 2] == ("Routes of 249-3,690 m, of which an episode drives about its first "
                                            "90-110 m (the travelled distance column, each planner's mean).")
    # A log from before the length was logged: the project scene of the map's name says, or nothing does.
    scene = project_scene("magic")
    length = scene.route_path(scene.route("test-0")).length
    assert f"Routes of {length:,.0f} m, of which" in tables.markdown([row("uniform", "magic", "test-0")])
    old = [{k: v for k, v in r.items() if k != "route_length_m"} for r in rows]
    assert "Routes of" not in tables.markdown(old, "Mine")


def test_tables_pair_each_planner_with_behaviours_with_its_base():
    rows = [row("belief", "magic", "test-0", k, reward=-10.0 - k) for k in range(3)]
    rows += [row("belief_beh", "magic", "test-0", k, reward=-8.0 - 2 * k) for k in range(3)]
    rows += [row("ttc_beh", "magic", "test-0", 0, reward=-1.0)]  # its base is not in the table
    md = tables.markdown(rows, "Hand")
    lines = [x for x in md.splitlines() if x.startswith("| DESPOT-Belief + behaviours")]
    # belief_beh - belief per run: +2, +1, 0 -> mean 1, 2 SEM 2 / sqrt(3) = 1.15.
    assert lines[-1].startswith("| DESPOT-Belief + behaviours (q = b) | DESPOT-Belief (q = b) | 3 | 1.0 ± 1.2 |")
    assert "| DESPOT-TTC + behaviours | DESPOT-TTC |" not in md
    assert "the one it extends" not in tables.markdown(rows[:3], "Hand")


def test_the_ceiling_verdict_reads_the_paired_at_fault_rate():
    def rows(ceiling_rates, uniform_rates):
        out = [row("oracle_yield", run=k, at_fault_per_1000_steps=c, at_fault_collisions=int(c > 0))
               for k, c in enumerate(ceiling_rates)]
        return out + [row("uniform", run=k, at_fault_per_1000_steps=u, at_fault_collisions=int(u > 0))
                      for k, u in enumerate(uniform_rates)]

    # Uniform 10 per 1000 steps in every run, the ceiling 4 or 2: -6.5 +- 1.0 paired, 65 % removed.
    good = rows([4.0, 2.0, 4.0, 4.0], [10.0] * 4)
    verdict = tables.ceiling_verdict(good)
    assert verdict.startswith("Oracle+") and "-6.5 ± 1.0" in verdict and "65% of" in verdict
    assert verdict.endswith("yes.")
    assert verdict in tables.markdown(good, "Contested")
    assert "### Each planner minus DESPOT-Uniform" in tables.markdown(good, "Contested")
    # Half removed on average, but the pairs spread over zero: not kept.
    assert tables.ceiling_verdict(rows([0.0, 20.0, 0.0, 0.0], [10.0] * 4)).endswith("no.")
    # Only a third removed, however tight: not kept.
    assert tables.ceiling_verdict(rows([6.6, 6.7, 6.6, 6.7], [10.0] * 4)).endswith("no.")
    # Without the at-fault count (old rows) or without Uniform, nothing is said.
    assert tables.ceiling_verdict([row("oracle_yield"), row("uniform")]) is None
    assert tables.ceiling_verdict(good[:4]) is None


def test_format_and_interval_verdicts():
    assert tables.fmt(-2.4437, 0.1123) == "-2.44 ± 0.11"
    assert tables.fmt(102.12, 5.2) == "102.1 ± 5.2"
    assert tables.fmt(0.0071, 0.0012) == "0.0071 ± 0.0012"
    assert tables.fmt(0.25, 0.1, scale=1000) == "250 ± 100"
    assert tables.fmt(1.4999999999999998, 4.4e-16) == "1.5"  # a spread that is only rounding is none
    lo = dict(reward=-3.0, reward_2sem=0.1)
    hi = dict(reward=-2.0, reward_2sem=0.1)
    assert tables.apart(hi, lo, "reward") == 1 and tables.apart(lo, hi, "reward") == -1
    assert tables.apart(hi, dict(reward=-2.1, reward_2sem=0.1), "reward") == 0


def test_headline_says_met_or_not():
    def s(reward, col, dist=100.0, smooth=3.0, e=0.01):
        return dict(reward=reward, reward_2sem=e, collisions_per_1000_steps=col, collisions_per_1000_steps_2sem=e,
                    distance_m=dist, distance_m_2sem=e, smoothness=smooth, smoothness_2sem=e)

    stats = {("all", "uniform"): s(-2.4, 0.5), ("all", "ttc"): s(-2.6, 0.6), ("all", "leader"): s(-2.1, 0.2)}
    assert tables.headline(stats)[-1].endswith("yes.")
    stats["all", "leader"] = s(-2.1, 0.2, dist=90.0)  # lost distance
    assert tables.headline(stats)[-1].endswith("no.")


def test_the_headline_line_only_where_leader_meets_uniform_or_ttc():
    runs = [row(p, run=k, reward=-1.0 - k) for p in ("leader", "oracle") for k in range(3)]
    md = tables.markdown(runs, "Mine")
    # LEADER against the ceiling only: the paired rows, but not the paper's claim.
    assert "### LEADER minus each baseline" in md and "| Oracle (true intentions: a ceiling) | 3 | 0 |" in md
    assert "Headline claim" not in md
    assert "Headline claim" not in tables.markdown([row("uniform", run=k) for k in range(3)], "No LEADER")
    md = tables.markdown(runs + [row("ttc", run=k, reward=-2.0) for k in range(3)], "Mine")
    claim = [x for x in md.splitlines() if x.startswith("Headline claim")]
    assert len(claim) == 1 and "LEADER vs DESPOT-TTC" in md and "LEADER vs Oracle" not in md


# ---------------------------------------------------------------------- learning curves
def test_curves_from_the_training_log_fixture(tmp_path):
    c = curves.load_curves(FIXTURES / "train_run")
    assert c.x_name == "updates" and c.source.endswith("curves.csv")
    x, y = c.series["reward"]
    assert len(x) == 40 and np.all(np.diff(x) >= 0)
    assert set(c.series) == {"reward", "collisions_per_1000_steps", "mean_speed"}
    assert c.warmup_until == pytest.approx(900.0)  # updates of the critic-only warm-up count too
    base = {"uniform": dict(reward=-30.0, reward_2sem=2.0, collisions_per_1000_steps=5.0,
                            collisions_per_1000_steps_2sem=1.0, mean_speed=4.0, mean_speed_2sem=0.1)}
    png = curves.plot_curves(c, tmp_path / "curves.png", baselines=base, title="fixture")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_curves_from_jsonl_and_tensorboard(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    with open(run / "log.jsonl", "w") as f:
        for k in range(5):
            f.write(json.dumps(dict(env_steps=100 * k, updates=90 * k, recent_reward=-k, recent_mean_speed=2.0)) + "\n")
        f.write('{"env_steps": 5')  # a live writer's half line
    c = curves.load_curves(run)
    assert c.x_name == "updates" and list(c.series["reward"][1]) == [0, -1, -2, -3, -4]
    assert "collisions_per_1000_steps" not in c.series

    from torch.utils.tensorboard import SummaryWriter

    tb_run = tmp_path / "tb_only"
    w = SummaryWriter(str(tb_run / "tb"))
    for step in range(0, 500, 50):
        w.add_scalar("charts/episodic_return", -step / 100, step)
        w.add_scalar("charts/collision_rate", 3.0, step)
        w.add_scalar("charts/mean_speed", 4.0, step)
    w.close()
    c = curves.load_curves(tb_run)
    assert c.x_name == "env_steps"
    x, y = c.series["reward"]
    assert list(x) == list(range(0, 500, 50)) and y[-1] == pytest.approx(-4.5)
    curves.plot_curves(c, tmp_path / "tb.png")
    with pytest.raises(curves.CurvesError):
        curves.load_curves(tmp_path / "nothing-here")


def test_several_runs_share_one_figure_against_environment_steps(tmp_path):
    from leader_cli.commands import eval as eval_cmd

    rl = tmp_path / "rl_run"
    rl.mkdir()
    with open(rl / "curves.csv", "w") as f:
        f.write("episode,env_steps,updates,reward,collisions_per_1000_steps,mean_speed,steps\n")
        for k in range(1, 30):
            f.write(f"{k},{240 * k},{60 * k},{-100 + k},{5 - k / 10},{k / 10},240\n")
    leader_run = curves.load_curves(FIXTURES / "train_run", x="env_steps")
    assert leader_run.x_name == "env_steps"
    runs = {"LEADER": leader_run, "ESAC": curves.load_curves(rl, x="env_steps")}
    png = curves.plot_curves(runs, tmp_path / "both.png", title="two runs")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(curves.CurvesError, match="different x columns"):
        curves.plot_curves({"a": curves.load_curves(rl), "b": runs["ESAC"]}, tmp_path / "bad.png")
    out = tmp_path / "out"
    assert eval_cmd.main(["--plot-curves", f"leader={FIXTURES / 'train_run'},esac={rl}", "--out", str(out)]) == 0
    assert (out / "curves.png").stat().st_size > 10_000
    assert eval_cmd.main(["--plot-curves", f"{rl},{rl}", "--out", str(out)]) == 2


def test_smooth_is_a_trailing_mean():
    assert list(curves.smooth(np.array([1.0, 3.0, 5.0, 7.0]), 2)) == [1.0, 2.0, 4.0, 6.0]


# ---------------------------------------------------------------------- the command
def eval_cmd(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "leader_cli.commands.eval", "--planners", "uniform,ttc", "--runs", "6",
            "--steps", str(TINY["steps"]), "--trials", str(TINY["trials"]), "--maps", "magic,highway",
            "--out", str(out), *extra]


def children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


@pytest.mark.slow
def test_killed_evaluation_resumes_and_counts_each_run_once(tmp_path):
    """End to end: `leader eval` on two worker processes, SIGKILL mid-run, a cut-off line, then resume."""
    out = tmp_path / "ev"
    log = out / "runs.jsonl"
    proc = subprocess.Popen(eval_cmd(out, "--workers", "2", "--no-progress"), cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline and proc.poll() is None:
            if log.is_file() and log.read_bytes().count(b"\n") >= 3:
                break
            time.sleep(0.05)
        assert proc.poll() is None, f"finished before it could be killed: {proc.stderr.read().decode()[-2000:]}"
        workers = children(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)  # the command only: no chance to shut its pool down
        proc.wait(timeout=30)
        # Orphaned workers leave by themselves instead of waiting for work for ever.
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and any(Path(f"/proc/{w}").exists() for w in workers):
            time.sleep(0.2)
        assert not [w for w in workers if Path(f"/proc/{w}").exists()]
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=30)
        proc.stderr.close()
    first = protocol.RunLog(log).read()
    assert 3 <= len(first) < 12
    with open(log, "ab") as f:
        f.write(b'{"set": "main", "planner": "ttc", "map": "mag')
    done = subprocess.run(eval_cmd(out, "--workers", "1", "--no-progress"), cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["done_before"] == len(first) and summary["ran"] == 12 - len(first)
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    keys = [protocol.row_key(r) for r in lines]
    assert len(keys) == len(set(keys)) == 12
    assert {k[0] for k in keys} == {"uniform", "ttc"} and {k[3] for k in keys} == set(range(6))
    # Run k drives route k mod 10 of magic's five test routes, then highway's.
    assert {(k[1], k[2], k[3]) for k in keys} == {("magic", f"test-{k}", k) for k in range(5)} | {
        ("highway", "test-0", 5)}
    md = (out / "table.md").read_text()
    assert "| DESPOT-Uniform | 6 |" in md and "| highway | DESPOT-TTC | 1 |" in md
    assert (out / "table.csv").is_file() and json.loads((out / "config.json").read_text())["trials"] == 3


def test_command_parses_and_plots_curves(tmp_path):
    import argparse

    from leader_cli.commands import eval as eval_cmd_mod

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    eval_cmd_mod.register(sub)
    args = parser.parse_args(["eval", "--out", str(tmp_path), "--stress", "--runs", "3"])
    assert args.stress and args.runs == 3 and args.func is eval_cmd_mod.run
    args = parser.parse_args(["eval", "--out", str(tmp_path), "--plot-curves", str(FIXTURES / "train_run")])
    assert args.func(args) == 0 and (tmp_path / "curves.png").is_file()
    assert eval_cmd_mod._parse_crowd("p_cut_in=0.4, p_cross=0.2") == {"p_cut_in": 0.4, "p_cross": 0.2}


def test_the_contested_set_runs_as_a_fixture_sized_protocol(tmp_path, monkeypatch):
    """`leader eval --contested`: its own folder and title, its crowd in every run, K reaching the planner."""
    from leader_cli.main import main

    seen = []
    real = protocol.job_episode

    def spy(job, steps):
        ep = real(job, steps)
        seen.append((job.planner, dict(job.crowd), ep.sim.crowd, ep.planner.config.num_scenarios))
        return ep

    monkeypatch.setattr(protocol, "job_episode", spy)
    out = tmp_path / "ev"
    assert main(["eval", "--contested", "--split", "train", "--planners", "uniform,oracle_yield", "--runs", "2",
                 "--steps", "3", "--trials", "3", "--scenarios", "7", "--maps", "tjunction", "--workers", "0",
                 "--no-progress", "--out", str(out)]) == 0
    rows = protocol.RunLog(out / "contested" / protocol.RUNS_FILE).read()
    assert len(rows) == 4 and {r["set"] for r in rows} == {"contested"}
    assert {r["planner"] for r in rows} == {"uniform", "oracle_yield"}
    assert {r["route"] for r in rows} == {"train-0", "train-1"}
    config = json.loads((out / "contested" / protocol.CONFIG_FILE).read_text())
    assert config["scenarios"] == 7 and config["split"] == "train"
    assert {planner for planner, *_ in seen} == {"uniform", "oracle_yield"}
    for _, crowd, sim_crowd, k in seen:
        assert crowd == protocol.CONTESTED_CROWD and k == 7
        for name, value in protocol.CONTESTED_CROWD.items():
            assert getattr(sim_crowd, name) == value
    md = (out / "contested" / "table.md").read_text()
    assert "Contested set (training routes)" in md and "At-fault collision rate" in md
    with pytest.raises(ValueError, match="scenarios must be between 1 and 500"):
        tiny_config(scenarios=0)


def test_summit_missing_is_a_clear_skip(tmp_path, monkeypatch, capsys):
    from leader_cli.commands import eval as eval_cmd_mod

    monkeypatch.setenv("LEADER_SUMMIT_DIR", str(tmp_path / "absent"))
    assert eval_cmd_mod.main(["--out", str(tmp_path / "o"), "--summit", "--no-progress"]) == 0
    assert "not at" in capsys.readouterr().err and not (tmp_path / "o" / "summit" / "runs.jsonl").exists()


# ---------------------------------------------------------------------- real maps and Ray
def test_summit_scenes_have_five_spread_routes(summit_dir, tmp_path):
    from leader.evaluation import summit

    refs = summit.summit_scenes(summit_dir, tmp_path / "cache")
    assert [r.key for r in refs] == ["summit-magic", "summit-meskel_square", "summit-highway"]
    for ref in refs:
        scene = ref.load()
        routes = scene.routes_for("test")
        assert len(routes) == 5 and len({r.start for r in routes}) == 5
        for r in routes:
            assert scene.route_path(r).length >= summit.MIN_ROUTE_LENGTH
    again = summit.summit_scenes(summit_dir, tmp_path / "cache")
    assert [Path(r.source).read_text() for r in again] == [Path(r.source).read_text() for r in refs]


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one local Ray cluster at a time
def test_local_ray_runs_the_protocol(tmp_path):
    pytest.importorskip("ray")
    config = tiny_config(planners=("uniform",), runs=2, steps=6)
    jobs = protocol.make_jobs(config, protocol.project_scenes(["magic"]))
    outcome = protocol.run_protocol(jobs, config, tmp_path, workers=1, ray_address="local", progress=False)
    assert outcome.ran == 2 and not outcome.failed
    rows = protocol.RunLog(tmp_path / "runs.jsonl").read()
    assert sorted(r["run"] for r in rows) == [0, 1] and all(r["steps"] == 6 for r in rows)
