"""IS-DESPOT on Tag and RockSample beside the C++ DESPOT: reward and search throughput.

One JSON line per (problem, time per move, planner), from the same code as
``leader bench despot`` (:func:`leader.despot.benchmark.run`). Where the
environment variable ``DESPOT_CXX_DIR`` names a CMake build of the C++ DESPOT
(AdaCompNUS/despot, built outside this checkout), the same invocation runs
its examples at the same K, depth, discount, xi and time per move, and adds a
line for them and one with the ratios ours / C++.

    python bench/despot.py                                  # everything, 100 episodes
    python bench/despot.py --problems tag --times 0.1 --episodes 20
    DESPOT_CXX_DIR=/path/to/despot-build python bench/despot.py --times 0.1 --episodes 10
    python bench/despot.py --profile --problems tag        # where a search's time goes

Bounds. Both use the same ones: on RockSample the east-moving default
policy and the known-rocks MDP upper bound; on Tag the shortest-path upper
bound and MODE-MDP as default policy (at each rollout step a node's
scenarios take the MDP action at their most likely state, and part on what
the robot sees). Regularisation is off on both (the C++ Tag example sets
0.01 unless ``-p`` says otherwise, so it is passed ``-p 0``). The C++ keeps a
particle belief between moves (on Tag from 841 particles over both cells:
its robot starts not knowing its own), ours an exact one (its ``-b EXACT``
stops at its first move: its particle weights sum to 0); its rollouts stop
at the search depth (90 steps from the root), ours run 90 steps from each
new node; its RockSample(15, 15) draws its own rock layout.

Throughput is per CPU-second of the whole process over the episodes (for
the C++, ``getrusage(RUSAGE_CHILDREN)`` of its process; for ours
``time.process_time``), so a loaded machine counts the same for both; the C++
also reports its own CPU time inside the searches (``search_cpu_s``), which
leaves out its particle belief's updates (a third of its time on RockSample(7,
8), two thirds on (15, 15)), and the ratio line compares ours with that too
(``trials_per_cpu_s_vs_cxx_search``). Both
stop a search on their own clock: the C++ on CPU time, ours on wall-clock
time.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from leader.despot import benchmark
from leader.despot.config import DESPOT_BENCHMARK, PlannerConfig

PROBLEMS = ("tag", "rocksample-7-8", "rocksample-11-11", "rocksample-15-15")
TIMES = (1.0, 0.1)
CXX_ENV = "DESPOT_CXX_DIR"

# Per search, in the C++ DESPOT's log at verbosity 3 (src/core/solver.cpp).
_TRIALS = re.compile(r"Trials: no\. / max length = (\d+) / (\d+)")
_NODES = re.compile(r"# nodes: expanded / total / policy = (\d+) / (\d+) / (\d+)")
_SEARCH_CPU = re.compile(r"Time \(CPU s\): path / expansion / backup / total = \S+ / \S+ / \S+ / (\S+)")
_REWARD = re.compile(r"Average total discounted reward \(stderr\) = (\S+) \((\S+)\)")
_RUNS = re.compile(r"Completed (\d+) run\(s\)")


def cxx_binary(build: Path, problem: str) -> tuple[Path, list[str]]:
    """The C++ example that plays ``problem`` and its problem arguments."""
    if problem == "tag":
        return build / "examples/cpp_models/tag/despot_tag", []
    match = re.fullmatch(r"rocksample-(\d+)-(\d+)", problem)
    if match:
        return (build / "examples/cpp_models/rock_sample/despot_rock_sample",
                ["--size", match[1], "--number", match[2]])
    raise ValueError(f"no C++ DESPOT example for problem {problem!r}")


def parse_cxx(text: str) -> dict:
    """Totals over the episodes of one C++ run's log (verbosity 3)."""
    trials = [int(m[0]) for m in _TRIALS.findall(text)]
    nodes = [int(m[0]) for m in _NODES.findall(text)]
    search_cpu = sum(float(v) for v in _SEARCH_CPU.findall(text))
    reward = _REWARD.search(text)
    runs = _RUNS.search(text)
    if reward is None or runs is None or not trials:
        raise RuntimeError("the C++ DESPOT's output lacks its per-search statistics or its summary")
    return {"episodes": int(runs[1]), "reward": float(reward[1]), "reward_se": float(reward[2]),
            "trials": sum(trials), "expansions": sum(nodes), "searches": len(trials),
            "search_cpu_s": search_cpu}


def run_cxx(build: Path, problem: str, episodes: int, seconds: float, config: PlannerConfig,
            seed: int, max_steps: int = 90) -> dict:
    """Play ``episodes`` episodes with the C++ DESPOT; one dict like ours."""
    binary, args = cxx_binary(build, problem)
    if not binary.is_file():
        raise FileNotFoundError(f"{binary} is missing: build the C++ DESPOT's examples in {build}")
    cmd = [str(binary), *args, "--runs", str(episodes), "-t", str(seconds),
           "-n", str(config.num_scenarios), "-d", str(config.depth), "-g", str(config.discount),
           "--xi", str(config.xi), "-p", str(config.regularization), "-s", str(max_steps),
           "--max-policy-simlen", str(config.rollout_depth), "-r", str(seed + 1), "-v", "3"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - wall0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    stats = parse_cxx(done.stdout + done.stderr)
    return {
        "problem": problem,
        "planner": "despot-c++",
        "time_per_move": seconds,
        "episodes": stats["episodes"],
        "reward": round(stats["reward"], 3),
        "reward_se": round(stats["reward_se"], 3),
        "trials_per_cpu_s": round(stats["trials"] / cpu, 1),
        "nodes_per_cpu_s": round(stats["expansions"] / cpu, 1),
        "trials_per_search_cpu_s": round(stats["trials"] / stats["search_cpu_s"], 1),
        "trials": stats["trials"],
        "expansions": stats["expansions"],
        "cpu_s": round(cpu, 2),
        "search_cpu_s": round(stats["search_cpu_s"], 2),
        "cpu_share": round(cpu / wall, 2),
        "steps": round(stats["searches"] / stats["episodes"], 2),
        "num_scenarios": config.num_scenarios,
        "depth": config.depth,
        "seed": seed + 1,
    }


def ratios(ours: dict, cxx: dict) -> dict:
    """Ours over the C++ on throughput, and the reward gap in standard errors."""
    se = float(np.hypot(ours["reward_se"], cxx["reward_se"]))
    gap = (ours["reward"] - cxx["reward"]) / se if se > 0 else float("nan")
    return {
        "problem": ours["problem"],
        "time_per_move": ours["time_per_move"],
        "ratio": "ours/c++",
        "trials_per_cpu_s": round(ours["trials_per_cpu_s"] / cxx["trials_per_cpu_s"], 3),
        "nodes_per_cpu_s": round(ours["nodes_per_cpu_s"] / cxx["nodes_per_cpu_s"], 3),
        "trials_per_cpu_s_vs_cxx_search": round(ours["trials_per_cpu_s"]
                                                / cxx["trials_per_search_cpu_s"], 3),
        "reward_gap_se": round(gap, 2),
    }


def cxx_build() -> Path | None:
    """The C++ build ``DESPOT_CXX_DIR`` names, or None (with a message) where there is none."""
    value = os.environ.get(CXX_ENV)
    if not value:
        print(f"C++ DESPOT skipped: set {CXX_ENV} to its CMake build folder to run it alongside",
              file=sys.stderr)
        return None
    if not (Path(value) / "examples").is_dir():
        print(f"C++ DESPOT skipped: {CXX_ENV}={value} holds no built examples", file=sys.stderr)
        return None
    return Path(value)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default=",".join(PROBLEMS),
                        help=f"comma-separated (default {','.join(PROBLEMS)})")
    parser.add_argument("--times", default=",".join(map(str, TIMES)),
                        help="comma-separated seconds per move (default 1,0.1)")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per line")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenarios", type=int, default=DESPOT_BENCHMARK.num_scenarios)
    parser.add_argument("--profile", action="store_true",
                        help="instead of episodes: where a fixed-trial search's time goes, per phase")
    parser.add_argument("--profile-trials", type=int, default=200, help="trials per profiled search")
    parser.add_argument("--particles", type=int, default=0,
                        help="ours keeps a particle belief of this many particles instead of the exact one "
                             "(0, the default: exact)")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    config = dataclasses.replace(DESPOT_BENCHMARK, num_scenarios=args.scenarios)
    if args.profile:
        for problem in args.problems.split(","):
            print(json.dumps(benchmark.profile(problem, args.profile_trials, args.seed, config)),
                  flush=True)
        return 0
    build = cxx_build()
    for problem in args.problems.split(","):
        for seconds in (float(t) for t in args.times.split(",")):
            line = benchmark.run(problem, episodes=args.episodes, time_per_move=seconds,
                                 seed=args.seed, config=config,
                                 progress=not args.no_progress, particles=args.particles)
            print(json.dumps({"planner": "ours", **line}), flush=True)
            if build is not None and problem != "tiger":  # the C++'s Tiger is another model
                peer = run_cxx(build, problem, args.episodes, seconds,
                               dataclasses.replace(config, discount=line["discount"]), args.seed)
                print(json.dumps(peer), flush=True)
                print(json.dumps(ratios(line, peer)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
