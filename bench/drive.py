"""Driving benchmark: the model's speed, the planner's real-time budget, and a first comparison.

    python bench/drive.py                       # everything (about 15-25 minutes on 2 cores)
    python bench/drive.py --parts model,realtime
    python bench/drive.py --parts profile
    python bench/drive.py --parts compare --episodes 30 --trials 50 --steps 120 --workers 2

Prints JSON lines:

- ``bench=model``: scenario-steps per second of the driving model with 20
  agents (one core, inside numba);
- ``bench=profile`` (only when asked for): where a fixed-trial decision's
  time goes, per phase of the search;
- ``bench=realtime``: trials and belief nodes per decision, and decision
  latency mean / p99 at the reference 0.3 s budget, over one episode;
- ``bench=compare``: per planner (DESPOT-Uniform, DESPOT-TTC, q = b), the
  metrics' means and two standard deviations of the mean over the episodes,
  spread evenly over the 5 training routes of magic, meskel and highway, at a
  fixed trial budget.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
MAPS = ("magic", "meskel", "highway")


def _magic_decision(trials: int):
    """A decision on magic, route train-0, 30 steps in (20 agents): the planner with a fixed trial budget,
    the observation and the uniform belief."""
    import dataclasses

    from leader.attention import UniformAttention
    from leader.driving.observe import observe
    from leader.driving.planner import LEADER_PLANNER, DrivingPlanner
    from sim2d import world as W
    from sim2d.scene import project_scene

    scene = project_scene("magic")
    route = scene.route(0, "train")
    sim = W.Simulator(scene.lane_graph(), W.SimConfig(), scene.crowd_for(route))
    streams = W.make_streams(1)
    state = sim.reset(scene.route_path(route), streams)
    for _ in range(30):
        sim.step_inplace(state, 0.0, streams)
    z = observe(state, sim.config.ds)
    planner = DrivingPlanner(sim, dataclasses.replace(LEADER_PLANNER, time_per_move=None, max_trials=trials))
    return planner, z, UniformAttention()(None, z)


def bench_model(repeat: int) -> dict:
    import numba

    from leader.driving import model as dm

    @numba.njit(cache=False)
    def run(states, data, num_steps):
        row = states[0].copy()
        total = 0.0
        k = 0
        for t in range(num_steps):
            if t % 30 == 0:
                row[:] = states[k % states.shape[0]]
                k += 1
            r, _, done = dm.step(row, t % 3, ((t * 0.6180339887) % 1.0), data)
            total += r
            if done:
                row[:] = states[k % states.shape[0]]
                k += 1
        return total

    planner, z, b = _magic_decision(10)
    states, _ = planner.start_states(z, b, b, np.random.default_rng(0))
    data = planner.model_data(z)
    run(states, data, 10)
    best = 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        run(states, data, 200_000)
        best = max(best, 200_000 / (time.perf_counter() - t0))
    return dict(bench="model", agents=int(z.exo_valid.sum()), scenario_steps_per_s=round(best))


def bench_profile(trials: int) -> dict:
    """Where a fixed-trial decision's time goes (:func:`leader.despot.benchmark.profile_search`)
    on magic with 20 agents and TTC attention, 30 steps in."""
    from leader.attention import TTCAttention
    from leader.despot.benchmark import profile_search

    planner, z, b = _magic_decision(trials)
    rng = np.random.default_rng(0)
    states, weights = planner.start_states(z, b, TTCAttention()(b, z), rng)
    out = profile_search(planner.planner, states, weights, rng, planner.model_data(z))
    return {"bench": "profile", "map": "magic", "planner": "ttc", "agents": int(z.exo_valid.sum()), **out}


def bench_realtime(steps: int, budget: float) -> dict:
    import dataclasses

    from leader.attention import make_attention
    from leader.driving.loop import DriveConfig, Episode
    from sim2d.scene import project_scene

    scene = project_scene("magic")
    route = scene.route(0, "train")
    cfg = dataclasses.replace(DriveConfig(max_steps=steps), goal_tolerance=0.0).with_time(budget)
    ep = Episode(scene, route, make_attention("ttc"), cfg, seed=1)
    ep.step()  # first decision pays for loading the compiled search
    while not ep.done:
        ep.step()
    recs = ep.records[1:]
    lat = np.array([r.latency_s for r in recs])
    trials = np.array([r.trials for r in recs])
    return dict(bench="realtime", map="magic", planner="ttc", budget_s=budget, decisions=len(recs),
                trials_per_decision=float(trials.mean()), latency_mean_s=round(float(lat.mean()), 4),
                latency_p99_s=round(float(np.percentile(lat, 99)), 4),
                within_budget_plus_10pct=bool(np.percentile(lat, 99) <= 1.1 * budget))


def _episode(job) -> dict:
    import dataclasses

    from leader.attention import make_attention
    from leader.driving.loop import DriveConfig, Episode
    from sim2d.scene import project_scene

    planner, map_name, route_name, seed, trials, steps = job
    scene = project_scene(map_name)
    cfg = dataclasses.replace(DriveConfig(max_steps=steps)).with_trials(trials)
    ep = Episode(scene, scene.route(route_name), make_attention(planner, seed=seed), cfg, seed=seed)
    m = ep.run()
    return dict(planner=planner, map=map_name, route=route_name, seed=seed, **m.to_dict())


def bench_compare(planners, episodes: int, trials: int, steps: int, workers: int) -> list[dict]:
    from leader.metrics import summarise
    from sim2d.scene import project_scene

    routes = [(m, r.name) for m in MAPS for r in project_scene(m).routes_for("train")]
    jobs = []
    for planner in planners:
        for k in range(episodes):
            m, r = routes[k % len(routes)]
            jobs.append((planner, m, r, 1000 + k, trials, steps))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        rows = list(pool.map(_episode, jobs))
    wall = time.perf_counter() - t0
    out = []
    for planner in planners:
        mine = [r for r in rows if r["planner"] == planner]
        s = summarise([{k: r[k] for k in r if k not in ("planner", "map", "route", "seed")} for r in mine])
        out.append(dict(bench="compare", planner=planner, trials=trials, max_steps=steps,
                        **{k: (round(v, 4) if isinstance(v, float) else v) for k, v in s.items()}))
    out.append(dict(bench="compare", wall_s=round(wall, 1), episodes=len(rows), workers=workers))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--parts", default="model,realtime,compare")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--realtime-steps", type=int, default=90)
    p.add_argument("--budget", type=float, default=0.3, help="planning time per decision [s]")
    p.add_argument("--planners", default="uniform,ttc,belief")
    p.add_argument("--episodes", type=int, default=30, help="episodes per planner")
    p.add_argument("--trials", type=int, default=50, help="trial budget per decision in the comparison")
    p.add_argument("--steps", type=int, default=120, help="decisions per episode in the comparison")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--profile-trials", type=int, default=300, help="trials of the profiled decision")
    a = p.parse_args(argv)
    parts = a.parts.split(",")
    if "model" in parts:
        print(json.dumps(bench_model(a.repeat)), flush=True)
    if "profile" in parts:
        print(json.dumps(bench_profile(a.profile_trials)), flush=True)
    if "realtime" in parts:
        print(json.dumps(bench_realtime(a.realtime_steps, a.budget)), flush=True)
    if "compare" in parts:
        for row in bench_compare(a.planners.split(","), a.episodes, a.trials, a.steps, a.workers):
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
