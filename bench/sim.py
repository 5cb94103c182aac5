"""Simulator benchmarks, one JSON line per measurement, peers side by side.

- ``crowd``: the velocity choice alone (neighbour grid + GAMMA/ORCA + a holonomic
  move) on RVO2's circle scenario (agents swap places across a circle) at 50,
  100, 200 and 1000 agents, against ``pyrvo`` (RVO2) on the same scenario,
  parameters and time step. ``pyrvo`` is timed with its preferred velocities set
  from Python every step (what a user does) and as ``do_step`` alone.
- ``world``: the full world step (crowd, ego, collisions, re-planning, spawning)
  with 100 agents on the ``magic`` map (the project's, else SUMMIT's), in place
  and as the pure ``step``, against highway-env's ``highway-v0`` with 100
  vehicles stepped at the same dt.
- ``compile``: numba compile time with a cold cache, in a fresh process.

    .venv/bin/python bench/sim.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim2d import gamma, spatial, world  # noqa: E402

DT = 1.0 / 3.0
# RVO2's parameters for both: neighbour distance, max neighbours, time horizon, radius, max speed.
NEIGHBOUR_DIST, MAX_NEIGHBOURS, HORIZON, RADIUS, MAX_SPEED, PREF_SPEED = 8.0, 5, 3.0, 0.25, 2.0, 1.3


def emit(**row):
    print(json.dumps(row), flush=True)


def circle(n: int):
    # Spaced ~1.2 m apart on the circle, as RVO2's Circle example.
    r = max(10.0, 1.2 * n / (2 * math.pi))
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    start = np.column_stack([r * np.cos(a), r * np.sin(a)])
    return start, -start


@numba.njit(cache=True)
def _crowd_steps(xy, vel, heading, goal, kind, length, width, valid, sees, resp_ego, type_params, resp, steps, cell,
                 bucket_start, items, pref, out):
    n = xy.shape[0]
    for _ in range(steps):
        for i in range(n):
            dx, dy = goal[i, 0] - xy[i, 0], goal[i, 1] - xy[i, 1]
            d = math.hypot(dx, dy)
            s = min(PREF_SPEED, d / DT)
            pref[i, 0], pref[i, 1] = (dx / d * s, dy / d * s) if d > 1e-9 else (0.0, 0.0)
        spatial.grid_build(xy, valid, cell, bucket_start, items)
        gamma.gamma_velocities(xy, vel, heading, kind, length, width, pref, valid, sees, resp_ego, 1e9, 1e9, 0.0, 0.0,
                               0.0, 1.0, 1.0, type_params, resp, 0.0, 0.0, DT, bucket_start, items, cell, out)
        for i in range(n):
            vel[i, 0], vel[i, 1] = out[i, 0], out[i, 1]
            xy[i, 0] += out[i, 0] * DT
            xy[i, 1] += out[i, 1] * DT
            if out[i, 0] * out[i, 0] + out[i, 1] * out[i, 1] > 1e-4:
                heading[i] = math.atan2(out[i, 1], out[i, 0])


def bench_crowd_sim2d(n: int, steps: int) -> float:
    start, goal = circle(n)
    cfg = gamma.GammaConfig(cone_deg=(180.0,) * 3, r_front=(NEIGHBOUR_DIST,) * 3, r_rear=(NEIGHBOUR_DIST,) * 3,
                            max_neighbours=(MAX_NEIGHBOURS,) * 3, time_horizon=(HORIZON,) * 3,
                            max_speed=(MAX_SPEED,) * 3, margin=0.0, ego_margin=0.0)
    side = 2 * RADIUS / math.sqrt(2)   # a square with the disc's area-ish footprint
    args = dict(
        xy=start.copy(), vel=np.zeros((n, 2)), heading=np.arctan2(-start[:, 1], -start[:, 0]), goal=goal,
        kind=np.full(n, 2, dtype=np.int64), length=np.full(n, side), width=np.full(n, side),
        valid=np.ones(n, dtype=np.bool_), sees=np.zeros(n, dtype=np.bool_), resp_ego=np.ones(n),
        type_params=cfg.type_params(), resp=cfg.resp())
    cell = NEIGHBOUR_DIST + 2 * side
    work = (np.zeros(spatial.num_buckets_for(n) + 1, dtype=np.int64), np.zeros(n, dtype=np.int64), np.zeros((n, 2)),
            np.zeros((n, 2)))
    _crowd_steps(*[a.copy() if isinstance(a, np.ndarray) else a for a in args.values()], 2, cell, *work)
    t = time.perf_counter()
    _crowd_steps(*args.values(), steps, cell, *work)
    return n * steps / (time.perf_counter() - t)


def bench_crowd_pyrvo(n: int, steps: int, set_pref: bool) -> float | None:
    try:
        import pyrvo
    except ImportError:
        return None
    start, goal = circle(n)
    sim = pyrvo.RVOSimulator(DT, NEIGHBOUR_DIST, MAX_NEIGHBOURS, HORIZON, HORIZON, RADIUS, MAX_SPEED)
    for p in start:
        sim.add_agent((float(p[0]), float(p[1])))

    def prefs():
        for i in range(n):
            p = sim.get_agent_position(i)
            dx, dy = goal[i, 0] - p.x, goal[i, 1] - p.y
            d = math.hypot(dx, dy)
            s = min(PREF_SPEED, d / DT)
            sim.set_agent_pref_velocity(i, (dx / d * s, dy / d * s) if d > 1e-9 else (0.0, 0.0))

    prefs()
    t = time.perf_counter()
    for _ in range(steps):
        if set_pref:
            prefs()
        sim.do_step()
    return n * steps / (time.perf_counter() - t)


def magic_graph():
    from sim2d.lane_graph import load_lane_graph
    from sim2d.scene import project_scene

    try:
        scene = project_scene("magic")
        route = scene.routes[0]
        return "project magic", scene.lane_graph(), scene.route_path(route), route.seed
    except Exception:
        path = ROOT.parent / "shared" / "maps" / "summit" / "magic.summit.net.xml"
        g = load_lane_graph(path)
        lane = sorted(g.main_component())[0]
        return "summit magic", g, g.candidate_paths(lane, 0.0, length=400.0, lane_changes=False)[0], 0


def bench_world(steps: int):
    name, graph, route, seed = magic_graph()
    crowd = dict(num_cars=70, num_bikes=20, num_pedestrians=10)
    sim = world.Simulator(graph, world.SimConfig(), crowd)
    rng = world.make_streams(seed)
    state = sim.reset(route, rng)

    def accel(s):
        if sim.ego_remaining(s) < 2.0 + s.ego[world.EGO_SPEED] ** 2 / 4.0:
            return -3.0
        return 1.0 if s.ego[world.EGO_SPEED] < 4.0 else 0.0

    for _ in range(20):
        sim.step_inplace(state, accel(state), rng)
    t = time.perf_counter()
    for _ in range(steps):
        sim.step_inplace(state, accel(state), rng)
    inplace = steps / (time.perf_counter() - t)
    agents = float(np.mean(state.exo.valid.sum()))
    t = time.perf_counter()
    for _ in range(steps // 2):
        state = sim.step(state, accel(state), rng)
    pure = (steps // 2) / (time.perf_counter() - t)
    return name, agents, inplace, pure


def bench_highway_env(seconds: float) -> float | None:
    try:
        import gymnasium
        import highway_env  # noqa: F401
    except ImportError:
        return None
    env = gymnasium.make("highway-v0", config={"vehicles_count": 100, "simulation_frequency": 3, "policy_frequency": 3,
                                               "duration": 10_000, "offroad_terminal": False})
    env.reset(seed=0)
    n = 0
    t = time.perf_counter()
    while time.perf_counter() - t < seconds:
        _, _, term, trunc, _ = env.step(1)
        n += 1
        if term or trunc:
            env.reset()
    return n / (time.perf_counter() - t)


def bench_compile() -> float:
    code = ("import time; t = time.perf_counter()\n"
            "import sys; sys.path.insert(0, %r)\n"
            "from sim2d import world\n"
            "from sim2d.scene import project_scene\n"
            "s = project_scene('straight'); r = s.routes[0]\n"
            "sim = world.Simulator(s.lane_graph(), world.SimConfig(), s.crowd_for(r))\n"
            "rng = world.make_streams(0); st = sim.reset(s.route_path(r), rng); sim.step(st, 0.0, rng)\n"
            "print(time.perf_counter() - t)\n" % str(ROOT))
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        cold = float(out.stdout.strip().splitlines()[-1])
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        warm = float(out.stdout.strip().splitlines()[-1])
    return cold, warm


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    args = ap.parse_args()
    scale = 0.1 if args.quick else 1.0
    per_agent = {}
    for n in (50, 100, 200, 1000):
        steps = max(int(scale * 200_000 / n), 20)
        ours = bench_crowd_sim2d(n, steps)
        per_agent[n] = 1.0 / ours
        peer = bench_crowd_pyrvo(n, max(steps // 4, 5), set_pref=True)
        peer_step = bench_crowd_pyrvo(n, max(steps // 4, 5), set_pref=False)
        emit(bench="crowd", impl="sim2d", agents=n, agent_steps_per_s=round(ours))
        if peer is not None:
            emit(bench="crowd", impl="pyrvo", agents=n, agent_steps_per_s=round(peer), variant="pref from Python")
            emit(bench="crowd", impl="pyrvo", agents=n, agent_steps_per_s=round(peer_step), variant="do_step only")
            emit(bench="crowd", impl="ratio", agents=n, speedup_vs_pyrvo=round(ours / peer, 2),
                 speedup_vs_pyrvo_do_step=round(ours / peer_step, 2))
    emit(bench="crowd", impl="sim2d", agents=1000, cost_per_agent_1000_vs_100=round(per_agent[1000] / per_agent[100], 3))
    name, agents, inplace, pure = bench_world(int(3000 * scale) or 100)
    emit(bench="world", impl="sim2d", map=name, agents=agents, steps_per_s=round(inplace),
         agent_steps_per_s=round(inplace * agents), variant="step_inplace")
    emit(bench="world", impl="sim2d", map=name, agents=agents, steps_per_s=round(pure),
         agent_steps_per_s=round(pure * agents), variant="pure step")
    peer = bench_highway_env(3.0 if args.quick else 8.0)
    if peer is not None:
        emit(bench="world", impl="highway-env", map="highway-v0", agents=100, steps_per_s=round(peer, 1),
             agent_steps_per_s=round(peer * 100))
        emit(bench="world", impl="ratio", agents=100, speedup_vs_highway_env=round(inplace / peer, 1),
             speedup_vs_highway_env_pure=round(pure / peer, 1))
    cold, warm = bench_compile()
    emit(bench="compile", impl="sim2d", agents=16, cold_cache_s=round(cold, 2), warm_cache_s=round(warm, 2))


if __name__ == "__main__":
    main()
