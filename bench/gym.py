"""Gymnasium benchmark: ``sim2d/Drive-v0`` beside highway-env, one JSON line per measurement.

- ``bench=env``: environment steps per second with a uniformly random policy
  (the action space's own sampler, seeded), on each project map with its
  default crowd, and on highway-env's ``intersection-v0`` and ``roundabout-v0``
  at their defaults, in one process (``mode=single``, per core) and in
  Gymnasium's vector environments of 1 and 2 copies (``mode=sync`` and
  ``mode=async``; steps count every copy's). Episodes that end are reset
  (the vector environments do it themselves).
- ``bench=sac``: Stable-Baselines3 SAC gradient updates per second on
  ``sim2d/Drive-v0`` (magic, batch 256, the ``leader train-rl`` networks:
  two hidden layers of 256), after a short fill of the replay with random
  actions; with SAC's two critics and with ESAC's five.

Every row carries ``vs_intersection``: its steps (or updates) per second over
highway-env ``intersection-v0``'s single-process steps per second in the same
run (wall clock), and single-process rows also ``vs_intersection_cpu``, the
same ratio per CPU-second of the process. Wall-clock rates read slower on a
loaded machine; ``sps_cpu`` (steps per CPU-second of the process, one thread:
steps per second per core) much less so. Vector rows are wall clock only (the
async copies run in child processes). The first line (``bench=machine``)
gives the load average and the versions.

    python bench/gym.py                                # about 2 minutes
    python bench/gym.py --seconds 1 --maps magic --parts env
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

MAPS = ("magic", "meskel", "highway")
HIGHWAY_ENVS = ("intersection-v0", "roundabout-v0")
REFERENCE = "intersection-v0"
MODES = ("single", "sync", "async")


def emit(**row) -> None:
    print(json.dumps(row), flush=True)


def env_maker(name: str):
    """A picklable constructor of one environment: a project map's Drive-v0 or a highway-env id."""
    return _Maker(name)


class _Maker:
    def __init__(self, name: str):
        self.name = name

    def __call__(self):
        import gymnasium as gym

        if self.name in HIGHWAY_ENVS:
            import highway_env  # noqa: F401  (registers its environments)

            return gym.make(self.name)
        import leader.rl  # noqa: F401  (registers sim2d/Drive-v0)

        return gym.make("sim2d/Drive-v0", map=self.name)


def time_single(name: str, seconds: float, seed: int) -> dict:
    env = env_maker(name)()
    env.action_space.seed(seed)
    env.reset(seed=seed)
    steps = episodes = 0

    def run(budget: float) -> tuple[int, float, float]:
        nonlocal episodes
        n, t0, c0 = 0, time.perf_counter(), time.process_time()
        while time.perf_counter() - t0 < budget:
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            n += 1
            if terminated or truncated:
                episodes += 1
                env.reset()
        return n, time.perf_counter() - t0, time.process_time() - c0

    run(min(1.0, seconds / 4))  # warm caches (numba, highway-env's road) outside the timing
    episodes = 0
    steps, wall, cpu = run(seconds)
    env.close()
    return dict(steps=steps, wall_s=round(wall, 3), sps=steps / wall, cpu_s=round(cpu, 3), sps_cpu=steps / cpu,
                episodes=episodes)


def time_vector(name: str, mode: str, num_envs: int, seconds: float, seed: int) -> dict:
    import gymnasium as gym

    makers = [env_maker(name) for _ in range(num_envs)]
    vec = gym.vector.SyncVectorEnv(makers) if mode == "sync" else gym.vector.AsyncVectorEnv(makers)
    vec.action_space.seed(seed)
    vec.reset(seed=seed)

    def run(budget: float) -> tuple[int, float]:
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < budget:
            vec.step(vec.action_space.sample())
            n += num_envs
        return n, time.perf_counter() - t0

    run(min(1.0, seconds / 4))
    steps, wall = run(seconds)
    vec.close()
    return dict(steps=steps, wall_s=round(wall, 3), sps=steps / wall)


def time_sac(seconds: float, seed: int, n_critics: int, fill: int) -> dict:
    import torch

    from leader.rl import esac
    from leader.rl.env import DriveEnv

    torch.set_num_threads(1)
    env = DriveEnv(map="magic")
    model = esac.make_esac(env, n_critics=n_critics, abort_threshold=None, hidden=256, batch_size=256,
                           learning_starts=fill, buffer_size=max(fill, 1000), seed=seed, verbose=0)
    model.learn(total_timesteps=fill)  # random actions only: learning starts after the fill
    model.train(gradient_steps=5, batch_size=256)  # first-call overheads outside the timing
    updates, t0, c0 = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < seconds:
        model.train(gradient_steps=10, batch_size=256)
        updates += 10
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return dict(updates=updates, wall_s=round(wall, 3), updates_per_s=updates / wall, cpu_s=round(cpu, 3),
                updates_per_cpu_s=updates / cpu, batch=256, fill=fill, n_critics=n_critics, torch_threads=1)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=3.0, help="timed seconds per measurement")
    p.add_argument("--maps", default=",".join(MAPS), help="comma-separated project maps (names or scene files)")
    p.add_argument("--peers", default=",".join(HIGHWAY_ENVS),
                   help=f"highway-env ids beside them ({REFERENCE} is always run: the ratios' reference)")
    p.add_argument("--parts", default="env,vector,sac", help="any of env, vector, sac")
    p.add_argument("--reference-seconds", type=float, default=10.0,
                   help=f"timed seconds of {REFERENCE} alone (every ratio's denominator: its episodes are short, "
                        "so a longer timing steadies it)")
    p.add_argument("--fill", type=int, default=300, help="random-action steps in the replay before SAC updates")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    parts = {s.strip() for s in args.parts.split(",") if s.strip()}
    if not parts <= {"env", "vector", "sac"}:
        p.error(f"--parts: unknown {sorted(parts - {'env', 'vector', 'sac'})}")
    maps = [m.strip() for m in args.maps.split(",") if m.strip()]
    peers = [REFERENCE] + [e.strip() for e in args.peers.split(",") if e.strip() and e.strip() != REFERENCE]
    unknown = [e for e in peers if e not in HIGHWAY_ENVS]
    if unknown:
        p.error(f"--peers: only {', '.join(HIGHWAY_ENVS)} are set up, not {', '.join(unknown)}")

    import gymnasium
    import highway_env

    # highway-env's v0 ids are the peers; Gymnasium's note that newer versions exist is noise here
    # (set after the import: Gymnasium's logger sets its own filter on import).
    warnings.filterwarnings("ignore", message=".*is out of date")

    emit(bench="machine", load_average=[round(x, 2) for x in os.getloadavg()], cpus=os.cpu_count(),
         python=platform.python_version(), gymnasium=gymnasium.__version__,
         highway_env=getattr(highway_env, "__version__", "?"))
    reference = time_single(REFERENCE, max(args.seconds, args.reference_seconds), args.seed)
    base, base_cpu = reference["sps"], reference["sps_cpu"]
    names = peers + maps
    for name in names:
        result = reference if name == REFERENCE else None
        if "env" in parts or name == REFERENCE:
            result = result or time_single(name, args.seconds, args.seed)
            emit(bench="env", env=name, mode="single", num_envs=1, **result, vs_intersection=result["sps"] / base,
                 vs_intersection_cpu=result["sps_cpu"] / base_cpu)
    if "vector" in parts:
        for name in names:
            for mode in ("sync", "async"):
                for num_envs in (1, 2):
                    result = time_vector(name, mode, num_envs, args.seconds, args.seed)
                    emit(bench="env", env=name, mode=mode, num_envs=num_envs, **result,
                         vs_intersection=result["sps"] / base)
    if "sac" in parts:
        for n_critics in (2, 5):
            result = time_sac(args.seconds, args.seed, n_critics, args.fill)
            emit(bench="sac", env="magic", **result, vs_intersection=result["updates_per_s"] / base)
    return 0


if __name__ == "__main__":
    sys.exit(main())
