"""Driving benchmark: the model's speed, the planner's real-time budget, and a first comparison.

    python bench/drive.py                       # everything (about 15-25 minutes on 2 cores)
    python bench/drive.py --parts model,realtime
    python bench/drive.py --parts profile
    python bench/drive.py --parts model-parts       # where a model step's time goes, kernel by kernel
    python bench/drive.py --parts rollouts          # full against light rollouts, side by side
    python bench/drive.py --parts realtime --searches 1,2   # one search per decision against two in threads
    python bench/drive.py --parts paired --rollout-memory 64,0   # carried rollouts or none, the same decisions
    python bench/drive.py --parts closed-loop --rollout-memory 64,0,64,0   # fixed-trial decisions, as training plans
    python bench/drive.py --parts compare --episodes 30 --trials 50 --steps 120 --workers 2

Prints JSON lines:

- ``bench=model``: scenario-steps per second of the driving model with 20
  agents (one core, inside numba);
- ``bench=model_parts`` (only when asked for): microseconds per model step,
  the whole step and its kernels (``sim2d.motion``) added one by one, on
  2,000 recorded steps of the default policy;
- ``bench=profile`` (only when asked for): where a fixed-trial decision's
  time goes, per phase of the search;
- ``bench=rollouts`` (only when asked for): the full model's rollouts against
  the light ones (``DriveConfig.light_rollouts``: agents avoid the ego, not
  each other) on the magic decision's scenarios, interleaved: microseconds per
  rollout step and trials in a 0.3 s search, and their ratios;
- ``bench=realtime``: trials and belief nodes per decision, and decision
  latency mean / p99 at the reference 0.3 s budget, over one episode (with
  ``--light-rollouts``, the light rollouts'; with ``--searches 1,2``, one
  search per decision against two side by side in threads, and the ratio of
  their trials, ``bench=realtime_ratio``);
- ``bench=realtime_paired`` (only when asked for): the realtime decisions of one episode, each
  searched by every planner of ``--rollout-memory`` in turn from the same inputs and random draws
  (the first planner's action drives): trials per decision, also over the decisions where every
  search ran to the clock, search time mean / p99, and the per-decision trials ratio to the last;
- ``bench=closed_loop`` (only when asked for): one episode on magic with TTC at a fixed trial
  budget (``--trials``, as the training actors and the evaluation plan), once per entry of
  ``--rollout-memory`` in turn: milliseconds per closed-loop decision (belief, attention, search)
  and the sum of the planner's values (equal where the trees are), with the ratio to the first;
- ``bench=compare``: per planner (DESPOT-Uniform, DESPOT-TTC, q = b), the
  metrics' means and two standard deviations of the mean over the episodes,
  spread evenly over the 5 training routes of magic, meskel and highway, at a
  fixed trial budget.
"""

from __future__ import annotations

import argparse
import dataclasses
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


def bench_model_parts(repeat: int, steps: int = 2000) -> dict:
    """Where a driving model step's time goes [us per step], over ``steps`` recorded steps of the
    default policy from the magic decision's scenarios: the whole step, and the kernels of
    :mod:`sim2d.motion` added one by one on the same inputs (the rest of the step is its noise,
    its observation key and the copies back)."""
    import math

    import numba

    from leader.driving import model as dm
    from sim2d import gamma, layout, motion

    @numba.njit(cache=False)
    def record(states, data, n):
        rows = np.empty((n, states.shape[1]))
        acts = np.empty(n, np.int64)
        row = states[0].copy()
        k = 0
        for t in range(n):
            if t % 20 == 0:
                row[:] = states[k % states.shape[0]]
                k += 1
            rows[t] = row
            acts[t] = dm.default_action(row, 0, 0.5, data)
            _, _, done = dm.step(row, acts[t], (t * 0.6180339887) % 1.0, data)
            if done:
                row[:] = states[k % states.shape[0]]
                k += 1
        return rows, acts

    @numba.njit(cache=False)
    def load(state, data):
        # The first loop of dm.step without the noise: the state row into the scratch arrays.
        inp, tmp = data.inputs, data.scratch
        seen = 0
        for i in range(inp.valid.shape[0]):
            b = dm.EXO_START + i * dm.EXO_DIM
            tmp.xy[i, 0], tmp.xy[i, 1] = state[b + dm.A_X], state[b + dm.A_Y]
            tmp.heading[i], tmp.speed[i] = state[b + dm.A_H], state[b + dm.A_V]
            tmp.progress[i], tmp.intent[i] = state[b + dm.A_S], int(state[b + dm.A_INTENT])
            tmp.noise[i, 0] = tmp.noise[i, 1] = 0.0
            behaviour = int(state[b + dm.A_BEHAVIOUR])
            tmp.sees_now[i] = inp.sees_ego[i] and behaviour != dm.INATTENTIVE
            tmp.resp_now[i] = inp.params.nonyield_share if behaviour == dm.NONYIELDING else inp.ego_resp[i]
            if tmp.sees_now[i] and inp.params.yield_cos > -1.0:
                dx, dy = state[layout.EGO_X] - tmp.xy[i, 0], state[layout.EGO_Y] - tmp.xy[i, 1]
                d = math.hypot(dx, dy)
                if d > 1e-9 and dx * math.cos(tmp.heading[i]) + dy * math.sin(tmp.heading[i]) < inp.params.yield_cos * d:
                    tmp.sees_now[i] = False
            seen += tmp.sees_now[i]
        return seen

    @numba.njit(cache=False)
    def run(rows, acts, data, part, reps):
        inp, tmp = data.inputs, data.scratch
        row = rows[0].copy()
        ego = rows[0][:dm.EXO_START].copy()
        total = 0.0
        for _ in range(reps):
            for t in range(rows.shape[0]):
                if part == 0:
                    row[:] = rows[t]
                    total += dm.step(row, acts[t], (t * 0.6180339887) % 1.0, data)[0]
                    continue
                total += load(rows[t], data)
                if part == 1:
                    continue
                ego[:] = rows[t][:dm.EXO_START]
                motion.choose_controls(tmp.xy, tmp.heading, tmp.speed, inp.kind, inp.length, inp.width, inp.valid,
                                       tmp.sees_now, tmp.resp_now, inp.pref_speed, inp.cand_points, inp.cand_n,
                                       tmp.intent, tmp.progress, ego, inp.ego_length, inp.ego_width, inp.route,
                                       inp.params.route_n, inp.types,
                                       inp.gp, inp.resp, inp.sp, inp.params.ds, tmp.noise, tmp.no_grid, tmp.no_grid,
                                       tmp.vel, tmp.pref_vel, tmp.path_dir, tmp.path_off, tmp.vstar, tmp.ctrl)
                if part >= 3:
                    total += motion.advance(ego, inp.ego_length, inp.ego_width, 0.0, inp.route, inp.params.route_n,
                                            tmp.xy, tmp.heading, tmp.speed, inp.kind, inp.length, inp.width,
                                            inp.valid, tmp.ctrl, inp.types, inp.sp, inp.params.ds, tmp.collided,
                                            inp.params.front_margin)
                if part >= 4:
                    motion.update_progress(tmp.xy, tmp.speed, inp.valid, inp.cand_points, inp.cand_n, tmp.intent,
                                           tmp.progress, inp.sp, inp.params.ds)
        return total

    planner, z, b = _magic_decision(10)
    states, _ = planner.start_states(z, b, b, np.random.default_rng(0))
    data = planner.model_data(z)
    rows, acts = record(states, data, steps)
    names = ("step", "load", "load+choose_controls", "load+choose+advance", "load+choose+advance+progress")
    cost = {}
    for part, name in enumerate(names):
        run(rows, acts, data, part, 1)
        best = math.inf
        for _ in range(repeat):
            t0 = time.process_time()
            run(rows, acts, data, part, 5)
            best = min(best, (time.process_time() - t0) / (5 * steps) * 1e6)
        cost[name] = round(best, 2)
    attending = sum(load(r, data) for r in rows) / steps
    return dict(bench="model_parts", agents=int(z.exo_valid.sum()), steps=steps, us_per_step=cost,
                agents_attending_to_the_ego=round(float(attending), 2))


def bench_profile(trials: int, rollout_memory_mb: float | None = None) -> dict:
    """Where a fixed-trial decision's time goes (:func:`leader.despot.benchmark.profile_search`)
    on magic with 20 agents and TTC attention, 30 steps in (with ``rollout_memory_mb``, that
    ``PlannerConfig.rollout_memory_mb``)."""

    from leader.attention import TTCAttention
    from leader.despot.benchmark import profile_search
    from leader.driving.planner import DrivingPlanner

    planner, z, b = _magic_decision(trials)
    if rollout_memory_mb is not None:
        planner = DrivingPlanner(planner.sim, dataclasses.replace(planner.config, rollout_memory_mb=rollout_memory_mb))
    rng = np.random.default_rng(0)
    states, weights = planner.start_states(z, b, TTCAttention()(b, z), rng)
    out = profile_search(planner.planner, states, weights, rng, planner.model_data(z))
    return {"bench": "profile", "map": "magic", "planner": "ttc", "agents": int(z.exo_valid.sum()),
            "rollout_memory_mb": planner.config.rollout_memory_mb, **out}


def bench_rollouts(repeat: int, budget: float = 0.3, searches: int = 8) -> dict:
    """Full against light rollouts on the magic decision, interleaved so that both see the same load."""
    import math

    import numba

    from leader.driving import model as dm

    @numba.njit(cache=False)
    def many(states, rand, prand, data, reps, depth):
        row = np.empty(states.shape[1])
        total, steps = 0.0, 0
        for _ in range(reps):
            for k in range(states.shape[0]):
                row[:] = states[k]
                value, n = dm.rollout(row, 1, rand[k], prand[k], data, 0.95, depth)
                total += value
                steps += n
        return total, steps

    planner, z, b = _magic_decision(10)
    rng = np.random.default_rng(0)
    states, weights = planner.start_states(z, b, b, rng)
    depth = planner.config.rollout_depth
    rand, prand = rng.random((len(states), depth + 1)), rng.random((len(states), depth + 1))
    base = planner.model_data(z)
    data = {light: base._replace(inputs=base.inputs._replace(params=base.inputs.params._replace(
        light_rollouts=light))) for light in (False, True)}
    us = {False: math.inf, True: math.inf}
    for light in (False, True):
        many(states, rand, prand, data[light], 1, depth)
    for _ in range(repeat):
        for light in (False, True):
            t0 = time.process_time()
            _, steps = many(states, rand, prand, data[light], 40, depth)
            us[light] = min(us[light], (time.process_time() - t0) / steps * 1e6)
    search = planner.planner
    search.config = dataclasses.replace(search.config, max_trials=None, time_per_move=budget)
    trials = {False: [], True: []}
    for k in range(searches + 1):
        for light in (False, True):
            s_rng = np.random.default_rng(k)
            st, w = planner.start_states(z, b, b, s_rng)
            result = search.search(st, w, s_rng, data[light])
            if k:  # the first search of each loads the compiled search
                trials[light].append(result.trials)
    full, light = float(np.mean(trials[False])), float(np.mean(trials[True]))
    return dict(bench="rollouts", map="magic", agents=int(z.exo_valid.sum()), rollout_depth=depth,
                us_per_rollout_step=dict(full=round(us[False], 2), light=round(us[True], 2)),
                step_speedup=round(us[False] / us[True], 2), budget_s=budget, searches=searches,
                trials_per_search=dict(full=round(full, 1), light=round(light, 1)),
                trials_ratio=round(light / full, 2))


def bench_realtime(steps: int, budget: float, light_rollouts: bool = False, searches: int = 1,
                   rollout_memory_mb: float | None = None) -> dict:

    from leader.attention import make_attention
    from leader.driving.loop import DriveConfig, Episode
    from sim2d.scene import project_scene

    scene = project_scene("magic")
    route = scene.route(0, "train")
    cfg = dataclasses.replace(DriveConfig(max_steps=steps, light_rollouts=light_rollouts),
                              goal_tolerance=0.0).with_searches(searches).with_time(budget)
    if rollout_memory_mb is not None:
        cfg = dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, rollout_memory_mb=rollout_memory_mb))
    ep = Episode(scene, route, make_attention("ttc"), cfg, seed=1)
    results = []
    plan = ep.planner.plan

    def recorded(*args, **kwargs):
        results.append(plan(*args, **kwargs))
        return results[-1]

    ep.planner.plan = recorded
    try:
        ep.step()  # first decision pays for loading the compiled search
        while not ep.done:
            ep.step()
    finally:
        del ep.planner.plan
    recs = ep.records[1:]
    stops = [s for r in results[1:] for s in r.stops]
    lat = np.array([r.latency_s for r in recs])
    trials = np.array([r.trials for r in recs])
    return dict(bench="realtime", map="magic", planner="ttc", light_rollouts=light_rollouts, budget_s=budget,
                searches=searches, rollout_memory_mb=cfg.planner.rollout_memory_mb, decisions=len(recs),
                trials_per_decision=round(float(trials.mean()), 1),
                trials_per_search=round(float(trials.mean()) / searches, 1),
                searches_stopped_on_gap=sum(s == "gap" for s in stops), latency_mean_s=round(float(lat.mean()), 4),
                latency_p99_s=round(float(np.percentile(lat, 99)), 4),
                within_budget_plus_10pct=bool(np.percentile(lat, 99) <= 1.1 * budget))


def bench_paired(steps: int, budget: float, searches: int, memories: list[float]) -> dict:
    """The same decisions planned with each rollout memory (``PlannerConfig.rollout_memory_mb``), in
    turn and in alternating order: one episode on magic with TTC, driven by the first planner, each
    decision also searched by the others from the same inputs and random draws."""

    from leader.attention import make_attention
    from leader.driving.loop import DriveConfig, Episode, planner_for
    from sim2d.scene import project_scene

    scene = project_scene("magic")
    route = scene.route(0, "train")
    base = dataclasses.replace(DriveConfig(max_steps=steps), goal_tolerance=0.0).with_searches(searches).with_time(
        budget)
    configs = [dataclasses.replace(base, planner=dataclasses.replace(base.planner, rollout_memory_mb=m))
               for m in memories]
    ep = Episode(scene, route, make_attention("ttc"), configs[0], seed=1)
    planners = [ep.planner] + [planner_for(ep.sim, c) for c in configs[1:]]
    plans = [p.plan for p in planners]
    results = [[] for _ in memories]

    def paired(z, b, q, rng, *args, **kwargs):
        state = rng.bit_generator.state
        order = range(len(plans)) if len(results[0]) % 2 == 0 else reversed(range(len(plans)))
        out = {}
        for j in order:
            rng.bit_generator.state = state
            t0 = time.perf_counter()
            out[j] = plans[j](z, b, q, rng, *args, **kwargs)
            results[j].append((out[j], time.perf_counter() - t0))
        return out[0]

    ep.planner.plan = paired
    try:
        while not ep.done:
            ep.step()
    finally:
        del ep.planner.plan
    rows = []
    count = len(results[0]) - 1
    both = [t for t in range(1, len(results[0])) if all(all(s == "time" for s in results[j][t][0].stops)
                                                       for j in range(len(memories)))]
    for j, memory in enumerate(memories):
        trials = np.array([r.trials for r, _ in results[j][1:]])
        search_s = np.array([r.time_s for r, _ in results[j][1:]])
        rows.append(dict(rollout_memory_mb=memory, trials_per_decision=round(float(trials.mean()), 1),
                         trials_per_timed_decision=round(float(np.mean([results[j][t][0].trials for t in both])), 1),
                         search_mean_s=round(float(search_s.mean()), 4),
                         search_p99_s=round(float(np.percentile(search_s, 99)), 4),
                         searches_stopped_on_gap=sum(s == "gap" for r, _ in results[j][1:] for s in r.stops)))
    # Two ratios on the decisions every planner searched to the clock: of the mean trials, and the mean of the
    # per-decision ratios (larger where the last planner gets few trials at some decisions).
    of_means = [rows[j]["trials_per_timed_decision"] / rows[-1]["trials_per_timed_decision"]
                for j in range(len(memories))]
    per_decision = [float(np.mean([results[j][t][0].trials / results[-1][t][0].trials for t in both]))
                    for j in range(len(memories))]
    return dict(bench="realtime_paired", map="magic", planner="ttc", budget_s=budget, searches=searches,
                decisions=count, decisions_on_time_for_all=len(both), planners=rows,
                trials_ratio_to_last_on_timed_decisions=[round(r, 3) for r in of_means],
                mean_per_decision_trials_ratio_to_last=[round(r, 3) for r in per_decision])


def bench_closed_loop(steps: int, trials: int, memories: list[float]) -> list[dict]:
    """Fixed-trial decisions of one episode, once per rollout memory (the first decision, which may
    compile, left out)."""
    from leader.attention import make_attention
    from leader.driving.loop import DriveConfig, Episode
    from sim2d.scene import project_scene

    scene = project_scene("magic")
    route = scene.route(0, "train")
    rows = []
    for memory in memories:
        base = DriveConfig(max_steps=steps).with_trials(trials)
        config = dataclasses.replace(base, planner=dataclasses.replace(base.planner, rollout_memory_mb=memory))
        ep = Episode(scene, route, make_attention("ttc"), config, seed=1)
        ep.step()
        values, t0 = [], time.perf_counter()
        while not ep.done:
            values.append(ep.step().value)
        ms = (time.perf_counter() - t0) / max(len(values), 1) * 1e3
        rows.append(dict(bench="closed_loop", map="magic", planner="ttc", trials=trials, rollout_memory_mb=memory,
                         decisions=len(values), ms_per_decision=round(ms, 2), value_sum=float(np.sum(values))))
    for row in rows:
        row["ms_ratio_to_first"] = round(row["ms_per_decision"] / rows[0]["ms_per_decision"], 3)
    return rows


def _episode(job) -> dict:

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
    p.add_argument("--light-rollouts", action="store_true", help="realtime: with the light rollouts")
    p.add_argument("--searches", default="1", help="realtime: independent searches per decision, a comma list "
                                                   "run one after the other (e.g. 1,2: one search against two "
                                                   "side by side, with their ratio)")
    p.add_argument("--rollout-memory", default=None,
                   help="profile, realtime, paired, closed-loop: PlannerConfig.rollout_memory_mb, a comma list run in turn "
                        "(realtime: for each entry of --searches; e.g. 64,0: rollouts carried on and "
                        "memoised against none)")
    a = p.parse_args(argv)
    parts = a.parts.split(",")
    if "model" in parts:
        print(json.dumps(bench_model(a.repeat)), flush=True)
    if "model-parts" in parts:
        print(json.dumps(bench_model_parts(a.repeat)), flush=True)
    memories = [None] if a.rollout_memory is None else [float(m) for m in a.rollout_memory.split(",")]
    if "profile" in parts:
        for memory in memories:
            print(json.dumps(bench_profile(a.profile_trials, memory)), flush=True)
    if "rollouts" in parts:
        print(json.dumps(bench_rollouts(a.repeat, a.budget)), flush=True)
    if "realtime" in parts:
        rows = []
        for searches in (int(s) for s in a.searches.split(",")):
            for memory in memories:
                rows.append(bench_realtime(a.realtime_steps, a.budget, a.light_rollouts, searches, memory))
                print(json.dumps(rows[-1]), flush=True)
        if len(rows) > 1:
            print(json.dumps(dict(bench="realtime_ratio", searches=[r["searches"] for r in rows],
                                  rollout_memory_mb=[r["rollout_memory_mb"] for r in rows],
                                  trials_ratio=[round(r["trials_per_decision"] / rows[0]["trials_per_decision"], 2)
                                                for r in rows])), flush=True)
    if "paired" in parts:
        memories = [64.0, 0.0] if a.rollout_memory is None else [float(m) for m in a.rollout_memory.split(",")]
        for searches in (int(s) for s in a.searches.split(",")):
            print(json.dumps(bench_paired(a.realtime_steps, a.budget, searches, memories)), flush=True)
    if "closed-loop" in parts:
        memories = [64.0, 0.0] if a.rollout_memory is None else [float(m) for m in a.rollout_memory.split(",")]
        for row in bench_closed_loop(a.steps, a.trials, memories):
            print(json.dumps(row), flush=True)
    if "compare" in parts:
        for row in bench_compare(a.planners.split(","), a.episodes, a.trials, a.steps, a.workers):
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
