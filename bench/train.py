"""Training benchmark: actor and learner throughput, generator latency, and LEADER against its baselines.

Prints one JSON line per result:

- ``actors``: planner decisions per second per actor and in total, with 1 and
  2 local actor processes (fixed trial budget, the training routes);
- ``learner``: learner updates per second (critic + generator step, one thread);
- ``generator_latency``: one step of the learned attention (encoding + G) on one
  CPU thread, median and 99th percentile;
- ``compare``: DESPOT-Uniform, DESPOT-TTC and LEADER (the shipped checkpoint,
  or ``--checkpoint``) on every training route of the maps, the same episode
  seeds for every planner, at the same trial budget; mean and two standard
  errors of the mean (``leader.metrics.summarise``) per planner, over all maps
  and per map.

    python bench/train.py                      # everything, about 15 minutes on 2 cores
    python bench/train.py --skip-compare       # throughput only
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time


def emit(**row) -> None:
    """One JSON line; NaN (an error bar of a single episode) becomes null."""
    clean = {k: (None if isinstance(v, float) and v != v else v) for k, v in row.items()}
    print(json.dumps(clean), flush=True)


def bench_actors(maps, trials, seconds, max_actors):
    from leader.learning import actors as actors_mod
    from leader.learning.networks import NetConfig

    spec = actors_mod.ActorSpec(maps=tuple(maps), split="train", trials=trials, max_episode_steps=240,
                                net=NetConfig(), seed=0)
    for n in range(1, max_actors + 1):
        backend = actors_mod.ProcessActors(spec, n, [0] * n)
        try:
            # warm: each process builds its scenes and loads the compiled planner once
            for i in range(n):
                backend.submit(i, num_steps=3, warmup=True)
            got = 0
            while got < n:
                got += len(backend.poll(timeout=5.0))
            steps = [0] * n
            busy = [0.0] * n
            t0 = time.perf_counter()
            for i in range(n):
                backend.submit(i, num_steps=10, warmup=True)
            while time.perf_counter() - t0 < seconds:
                for r in backend.poll(timeout=5.0):
                    steps[r.actor] += r.steps
                    busy[r.actor] += r.plan_seconds
                    backend.submit(r.actor, num_steps=10, warmup=True)
            wall = time.perf_counter() - t0
            pending = n
            while pending:
                pending -= len(backend.poll(timeout=5.0))
        finally:
            backend.close()
        emit(bench="actors", actors=n, trials=trials, maps=",".join(maps), seconds=round(wall, 1),
             steps_per_second_total=sum(steps) / wall,
             steps_per_second_per_actor=[s / wall for s in steps])


def bench_learner(updates):
    import numpy as np
    import torch

    from leader.learning.learner import Learner, LearnerConfig
    from leader.learning.networks import NetConfig

    torch.set_num_threads(1)
    net = NetConfig()
    learner = Learner(net, LearnerConfig(), seed=0)
    rng = np.random.default_rng(0)
    n = learner.config.batch
    mask = rng.random((n, net.num_slots, net.num_intentions)) < 0.5
    mask[..., 0] = True
    q = mask / mask.sum(-1, keepdims=True)
    batch = dict(b=rng.random((n, net.b_dim), dtype=np.float32), z=rng.random((n, net.z_dim), dtype=np.float32),
                 mask=mask, q=q.astype(np.float32), value=rng.normal(size=n).astype(np.float32),
                 h_gen=np.zeros((n, net.hidden), np.float32), h_critic=np.zeros((n, net.hidden), np.float32))
    for train_generator in (False, True):
        learner.update(batch, train_generator)
        t0 = time.perf_counter()
        for _ in range(updates):
            learner.update(batch, train_generator)
        dt = time.perf_counter() - t0
        emit(bench="learner", batch=n, hidden=net.hidden, threads=1,
             step="critic+generator" if train_generator else "critic only", updates_per_second=updates / dt)


def bench_generator(checkpoint, calls):
    import numpy as np
    import torch

    from leader.attention import make_attention
    from leader.driving.loop import DriveConfig, Episode
    from leader.learning.networks import Generator, NetConfig
    from leader.learning.learned_attention import LearnedAttention
    from sim2d.scene import project_scene

    torch.set_num_threads(1)
    scene = project_scene("magic")
    ep = Episode(scene, scene.routes_for("train")[0], make_attention("uniform"),
                 dataclasses.replace(DriveConfig().with_trials(20), max_steps=10), seed=1)
    rec = None
    while not ep.done:
        rec = ep.step()
    try:
        att = make_attention("leader", seed=0, checkpoint=checkpoint)
        source = "shipped" if checkpoint is None else str(checkpoint)
    except Exception:
        att, source = LearnedAttention(Generator(NetConfig()), seed=0), "random weights"
    for _ in range(20):
        att(rec.belief, rec.obs)
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        att(rec.belief, rec.obs)
        times.append(time.perf_counter() - t0)
    t = np.array(times) * 1e3
    emit(bench="generator_latency", weights=source, threads=1, agents=int(rec.obs.exo_valid.sum()),
         calls=calls, median_ms=float(np.median(t)), p99_ms=float(np.percentile(t, 99)))


def _episode(job):
    import torch

    from leader.attention import make_attention
    from leader.driving.loop import DriveConfig, Episode
    from sim2d.scene import project_scene

    torch.set_num_threads(1)
    planner, map_name, route_name, seed, trials, max_steps, checkpoint = job
    scene = project_scene(map_name)
    route = scene.route(route_name)
    config = dataclasses.replace(DriveConfig().with_trials(trials), max_steps=max_steps)
    ep = Episode(scene, route, make_attention(planner, seed=seed, checkpoint=checkpoint), config, seed=seed)
    m = ep.run()
    return dict(planner=planner, map=map_name, route=route_name, seed=seed, **m.to_dict())


def bench_compare(maps, planners, episodes, max_steps, trials, workers, checkpoint, seed_base=1000):
    import multiprocessing as mp

    from leader.metrics import summarise
    from sim2d.scene import project_scene

    jobs = [(p, m, r.name, seed_base + k, trials, max_steps, checkpoint)
            for m in maps for r in project_scene(m).routes_for("train") for k in range(episodes) for p in planners]
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(workers) as pool:
        rows = pool.map(_episode, jobs, chunksize=1)
    wall = time.perf_counter() - t0
    keys = ("reward", "collisions_per_1000_steps", "collisions_per_1000_steps_pooled", "any_collision_share",
            "distance_m", "smoothness", "mean_speed", "latency_mean_s")
    for scope in ["all", *maps]:
        for p in planners:
            sel = [r for r in rows if r["planner"] == p and (scope == "all" or r["map"] == scope)]
            s = summarise(sel)
            out = {"episodes": s["episodes"], "steps": sum(r["steps"] for r in sel)}
            for k in keys:
                out[k] = s[k]
                if k + "_2sem" in s:
                    out[k + "_2sem"] = s[k + "_2sem"]
            emit(bench="compare", maps=scope, planner=p, trials=trials, max_steps=max_steps, seed_base=seed_base,
                 **out)
    emit(bench="compare_wall", seconds=round(wall, 1), episodes=len(rows), workers=workers)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--maps", default="magic,meskel,highway")
    p.add_argument("--trials", type=int, default=50, help="planner trial budget per decision")
    p.add_argument("--actor-seconds", type=float, default=40.0, help="measuring time per actor count [s]")
    p.add_argument("--max-actors", type=int, default=2)
    p.add_argument("--updates", type=int, default=50, help="learner updates timed")
    p.add_argument("--calls", type=int, default=300, help="generator calls timed")
    p.add_argument("--episodes", type=int, default=2, help="episodes per route and planner")
    p.add_argument("--max-steps", type=int, default=120, help="decisions per comparison episode")
    p.add_argument("--workers", type=int, default=2, help="processes for the comparison episodes")
    p.add_argument("--seed-base", type=int, default=1000, help="episode k of a route uses seed SEED_BASE + k")
    p.add_argument("--planners", default="uniform,ttc,leader")
    p.add_argument("--checkpoint", default=None, help="LEADER checkpoint (default: the shipped one)")
    p.add_argument("--skip-speed", action="store_true", help="only the comparison")
    p.add_argument("--skip-compare", action="store_true", help="only the throughput figures")
    a = p.parse_args(argv)
    maps = [m for m in a.maps.split(",") if m]
    if not a.skip_speed:
        bench_actors(maps, a.trials, a.actor_seconds, a.max_actors)
        bench_learner(a.updates)
        bench_generator(a.checkpoint, a.calls)
    if not a.skip_compare:
        bench_compare(maps, a.planners.split(","), a.episodes, a.max_steps, a.trials, a.workers, a.checkpoint, a.seed_base)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
