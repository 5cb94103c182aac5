"""IS-DESPOT on Tag and RockSample beside the C++ DESPOT: reward and search throughput.

One JSON line per (problem, time per move, planner), from the same code as
``leader bench despot`` (:func:`leader.despot.benchmark.run`). Where the
environment variable ``DESPOT_CXX_DIR`` names a CMake build of the C++ DESPOT
(AdaCompNUS/despot, built outside this checkout), the same invocation runs
its examples at the same K, depth, discount, xi and time per move, and adds a
line for them and one with the ratios ours / C++.

    python bench/despot.py                                  # everything, 100 episodes
    python bench/despot.py --problems tag --times 0.1 --episodes 20
    DESPOT_CXX_DIR=/path/to/despot-build python bench/despot.py --times 0.1 --episodes 10 --repeats 2
    python bench/despot.py --profile --problems tag        # where a search's time goes

Build the C++ optimised (``cmake -DCMAKE_BUILD_TYPE=Release``: CMake's
default build type adds no ``-O``, the C++'s own Makefile uses ``-O3``); the
bench runs its ``despot_tag`` and ``despot_rock_sample``.

Bounds. Both use the same ones: on RockSample the east-moving default
policy and the known-rocks MDP upper bound; on Tag the shortest-path upper
bound and MODE-MDP as default policy (at each rollout step a node's
scenarios take the MDP action at their most likely state, and part on what
the robot sees). Regularisation is off on both (the C++ Tag example sets
0.01 unless ``-p`` says otherwise, so it is passed ``-p 0``). Its rollouts
stop at the search depth (90 steps from the root), ours run 90 steps from
each new node.

Start beliefs (``start_belief`` in the lines, :data:`START_BELIEF`). The
true start state is drawn alike on both sides. On Tag they differ: the C++
starts from its 841 (robot, opponent) cell pairs, uniform, as 3,364
particles, so its robot does not know its own cell before its first
observation; ours from the exact belief, the robot's own cell known and the
opponent uniform over the 29 cells. On RockSample both start uniform over
the rocks' qualities with the rover's cell known, the C++ as 2**K particles
(copied up to at least 2,500). The C++ then keeps a particle belief, ours
the exact one (the C++'s ``-b EXACT`` stops at its first move: its particle
weights sum to 0).

Rock layouts: the same on both sides. (7, 8) and (11, 11) are fixed, and
ours are the C++'s. On other sizes, (15, 15) among them, the C++ draws its
layout from its seed (``-r``): the bench reads it from the C++'s first
printed state and plays ours on it (``rocks`` in the lines, ``same_rocks``
in the ratio line), running the C++ first where that layout is not yet
known.

Throughput is per CPU-second (for the C++ ``getrusage(RUSAGE_CHILDREN)`` of
its process, for ours ``time.process_time``), so a loaded machine counts the
same for both, three ways (:data:`RATIO_LEGEND`, ``legend`` in the ratio
line): over the whole run, after start-up, and inside the searches alone.
The C++'s start-up (``startup_cpu_s``) is its process's CPU time when it
prints its first episode's header; on RockSample it is mostly the value
iteration of its MDP upper bound (``value_iteration_cpu_s``, by its own
clock) over all n**2 2**K states, 38-40 s of CPU on (15, 15) here, which
ours does not pay (its bound is a table over the rocks alone). Ours'
start-up is building the problem and the planner, numba's cache loads
included (a cold cache compiles: run once before timing). The C++'s own
search CPU (``search_cpu_s``) leaves out the rest of each move, which its
wall-clock timers split (``move_wall_s``, ``move_wall_share``, shares of
their sum): on Tag and RockSample(7, 8) and (11, 11) the rest is mostly
freeing the search tree's particles and deleting the tree (5 % of a move on
Tag, 15-17 % on RockSample), its particle belief's update 1.3-3.5 %; on (15,
15), whose belief holds 2**15 particles, the update is over a third. Both
stop a search on their own clock: the C++ on CPU time, ours on wall-clock
time. Each line records ``os.getloadavg()`` at its start and end (``load``,
``load_end``).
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
from leader.despot.problems import rocksample

PROBLEMS = ("tag", "rocksample-7-8", "rocksample-11-11", "rocksample-15-15")
TIMES = (1.0, 0.1)
CXX_ENV = "DESPOT_CXX_DIR"

# Per search, in the C++ DESPOT's log at verbosity 3 (src/core/solver.cpp).
_TRIALS = re.compile(r"Trials: no\. / max length = (\d+) / (\d+)")
_NODES = re.compile(r"# nodes: expanded / total / policy = (\d+) / (\d+) / (\d+)")
_SEARCH_CPU = re.compile(r"Time \(CPU s\): path / expansion / backup / total = \S+ / \S+ / \S+ / (\S+)")
_REWARD = re.compile(r"Average total discounted reward \(stderr\) = (\S+) \((\S+)\)")
_RUNS = re.compile(r"Completed (\d+) run\(s\)")
# The first line of the first episode: everything before it is start-up (src/evaluator.cpp).
_ROUND0 = re.compile(r"#+ Round 0 #+")
# RockSample's value iteration for its MDP upper bound, CPU seconds by clock().
_VALUE_ITERATION = re.compile(r"Computing optimal MDP policy\.\.\.Done \[(\d+) iters, tol = \S+, (\S+)s\]")
# Its own wall-clock timers per move (src/solver/despot.cpp, src/planner.cpp), at verbosity 3.
_MOVE_WALL = {
    "sample_scenarios": re.compile(r"\[DESPOT::Search\] Time for sampling \d+ particles: (\S+)s"),
    "build_tree": re.compile(r"\[DESPOT::Search\] Time for tree construction: (\S+)s"),
    "free_tree_particles": re.compile(r"\[DESPOT::Search\] Time for freeing particles in search tree: (\S+)s"),
    "delete_tree": re.compile(r"\[DESPOT::Search\] Time for deleting tree: (\S+)s"),
    "world_step": re.compile(r"\[RunStep\] Time spent in ExecuteAction\(\): (\S+)"),
    "belief_update": re.compile(r"\[RunStep\] Time spent in Update\(\): (\S+)"),
}

# What each side starts an episode from (the true start state is drawn alike on both).
START_BELIEF = {
    "tag": {
        "ours": "exact: the robot knows its own cell; the opponent uniform over the 29 cells",
        "c++": "particles: the 841 (robot, opponent) cell pairs, uniform, as 3364 particles "
               "(the robot does not know its own cell until its first observation)",
    },
    "rocksample": {
        "ours": "exact: each rock good with probability 1/2, independently; the rover's cell known",
        "c++": "particles: one per rock combination (2**K), equal weights, copied up to at least "
               "2500; the rover's cell known",
    },
}

RATIO_LEGEND = {
    "trials_per_cpu_s_whole_run": "trials per CPU-second of the whole run: ours from building the "
                                  "problem and planner to the last episode, the C++'s whole process",
    "trials_per_cpu_s_after_startup": "the same without start-up: ours over its episodes, the C++'s "
                                      "process after its start-up (everything before its first "
                                      "episode: for RockSample the value iteration of its MDP bound)",
    "trials_per_search_cpu_s": "per CPU-second inside the searches alone: ours the process's CPU "
                               "time around each search call, the C++'s own clock() total per search",
    "nodes_per_cpu_s_after_startup": "node expansions, as trials_per_cpu_s_after_startup",
}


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
    vi = _VALUE_ITERATION.search(text)
    return {"episodes": int(runs[1]), "reward": float(reward[1]), "reward_se": float(reward[2]),
            "trials": sum(trials), "expansions": sum(nodes), "searches": len(trials),
            "search_cpu_s": search_cpu,
            "value_iteration_cpu_s": float(vi[2]) if vi else 0.0,
            "move_wall_s": {name: sum(float(v) for v in pattern.findall(text))
                            for name, pattern in _MOVE_WALL.items()}}  # a move: their sum


def parse_cxx_layout(text: str, size: int, num_rocks: int) -> np.ndarray:
    """(num_rocks, 2) rock cells (x, y) from the first ``Initial state:`` grid of a
    C++ RockSample log: rows from y = size - 1 down, each cell ``R``, ``.`` or the
    rock's index and ``$``/``X``; a rock missing there lies under the rover."""
    lines = text.splitlines()
    at = next(i for i, line in enumerate(lines) if line.startswith("Initial state:"))
    rows = [line for line in lines[at + 1:] if line.startswith("#")][1:size + 1]
    rocks = np.full((num_rocks, 2), -1, np.int64)
    rover = None
    for row, line in enumerate(rows):
        y = size - 1 - row
        cells = re.findall(r"(R)|(\.)|(\d+)[$X]", line[1:].rstrip("#"))
        if len(cells) != size:
            raise RuntimeError(f"cannot read the C++'s RockSample grid row {line!r}")
        for x, (robot, _, rock) in enumerate(cells):
            if robot:
                rover = (x, y)
            elif rock:
                rocks[int(rock)] = (x, y)
    missing = np.flatnonzero(rocks[:, 0] < 0)
    if len(missing) > 1 or (len(missing) == 1 and rover is None):
        raise RuntimeError("the C++'s RockSample grid lacks some rocks")
    if len(missing) == 1:
        rocks[missing[0]] = rover
    return rocks


def _cpu_s(pid: int) -> float:
    """CPU seconds (user and system) a running process has used, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_cxx(build: Path, problem: str, episodes: int, seconds: float, config: PlannerConfig,
            seed: int, max_steps: int = 90) -> dict:
    """Play ``episodes`` episodes with the C++ DESPOT; one dict like ours.

    Its start-up (``startup_cpu_s``) is the CPU time the process had used when
    it printed its first episode's header, read from /proc at that line.
    """
    binary, args = cxx_binary(build, problem)
    if not binary.is_file():
        raise FileNotFoundError(f"{binary} is missing: build the C++ DESPOT's examples in {build}")
    cmd = [str(binary), *args, "--runs", str(episodes), "-t", str(seconds),
           "-n", str(config.num_scenarios), "-d", str(config.depth), "-g", str(config.discount),
           "--xi", str(config.xi), "-p", str(config.regularization), "-s", str(max_steps),
           "--max-policy-simlen", str(config.rollout_depth), "-r", str(seed + 1), "-v", "3"]
    load = os.getloadavg()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall0 = time.perf_counter()
    startup_cpu = startup_wall = None
    lines = []
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) as proc:
        for line in proc.stdout:
            if startup_cpu is None and _ROUND0.search(line):
                startup_cpu, startup_wall = _cpu_s(proc.pid), time.perf_counter() - wall0
            lines.append(line)
    wall = time.perf_counter() - wall0
    if proc.returncode != 0:
        raise subprocess.CalledProcessError(proc.returncode, cmd, "".join(lines[-20:]))
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    text = "".join(lines)
    stats = parse_cxx(text)
    run_cpu = cpu - (startup_cpu or 0.0)
    move_wall = stats["move_wall_s"]
    out = {
        "problem": problem,
        "planner": "despot-c++",
        "time_per_move": seconds,
        "episodes": stats["episodes"],
        "reward": round(stats["reward"], 3),
        "reward_se": round(stats["reward_se"], 3),
        "trials_per_cpu_s_whole_run": round(stats["trials"] / cpu, 1),
        "trials_per_cpu_s_after_startup": round(stats["trials"] / run_cpu, 1),
        "trials_per_search_cpu_s": round(stats["trials"] / stats["search_cpu_s"], 1),
        "nodes_per_cpu_s_after_startup": round(stats["expansions"] / run_cpu, 1),
        "trials": stats["trials"],
        "expansions": stats["expansions"],
        "cpu_s": round(cpu, 2),
        "startup_cpu_s": round(startup_cpu or 0.0, 2),
        "startup_wall_s": round(startup_wall or 0.0, 2),
        "value_iteration_cpu_s": round(stats["value_iteration_cpu_s"], 2),
        "search_cpu_s": round(stats["search_cpu_s"], 2),
        # Its own wall-clock timers, summed over the moves, and their shares of their sum.
        "move_wall_s": {name: round(value, 3) for name, value in move_wall.items()},
        "move_wall_share": {name: round(value / max(sum(move_wall.values()), 1e-9), 3)
                            for name, value in move_wall.items()},
        "cpu_share": round(cpu / wall, 2),
        "steps": round(stats["searches"] / stats["episodes"], 2),
        "num_scenarios": config.num_scenarios,
        "depth": config.depth,
        "seed": seed + 1,
        "load": [round(v, 2) for v in load],
        "load_end": [round(v, 2) for v in os.getloadavg()],
    }
    match = re.fullmatch(r"rocksample-(\d+)-(\d+)", problem)
    if match:
        out["rocks"] = parse_cxx_layout(text, int(match[1]), int(match[2])).tolist()
    return out


def ratios(ours: dict, cxx: dict) -> dict:
    """Ours over the C++ on throughput (see :data:`RATIO_LEGEND`), and the reward gap in
    standard errors."""
    se = float(np.hypot(ours["reward_se"], cxx["reward_se"]))
    gap = (ours["reward"] - cxx["reward"]) / se if se > 0 else float("nan")
    whole = ours["trials"] / (ours["cpu_s"] + ours["startup_cpu_s"])
    out = {
        "problem": ours["problem"],
        "time_per_move": ours["time_per_move"],
        "ratio": "ours/c++",
        "trials_per_cpu_s_whole_run": round(whole / cxx["trials_per_cpu_s_whole_run"], 3),
        "trials_per_cpu_s_after_startup": round(ours["trials_per_cpu_s"]
                                                / cxx["trials_per_cpu_s_after_startup"], 3),
        "trials_per_search_cpu_s": round(ours["trials_per_search_cpu_s"]
                                         / cxx["trials_per_search_cpu_s"], 3),
        "nodes_per_cpu_s_after_startup": round(ours["nodes_per_cpu_s"]
                                               / cxx["nodes_per_cpu_s_after_startup"], 3),
        "reward_gap_se": round(gap, 2),
        "startup_cpu_s": {"ours": ours["startup_cpu_s"], "c++": cxx["startup_cpu_s"]},
        "legend": RATIO_LEGEND,
    }
    if "rocks" in cxx:
        out["same_rocks"] = ours.get("rocks", ours.get("default_rocks")) == cxx["rocks"]
    return out


def start_belief(problem: str) -> dict | None:
    """Each side's start belief on ``problem``, or None where the C++ has no peer."""
    return START_BELIEF.get("rocksample" if problem.startswith("rocksample-") else problem)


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
    parser.add_argument("--repeats", type=int, default=1,
                        help="play the table this many times; beside the C++ the side that goes "
                             "first alternates from one time to the next")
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
    cxx_rocks: dict[str, list] = {}  # the C++'s drawn layouts, once seen
    for repeat in range(args.repeats):
        for problem in args.problems.split(","):
            for seconds in (float(t) for t in args.times.split(",")):
                peer = None
                ours_first = build is None or (repeat % 2 == 1 and (
                    not problem.startswith("rocksample-") or problem in cxx_rocks))
                if build is not None and problem != "tiger" and not ours_first:
                    peer = run_cxx(build, problem, args.episodes, seconds,
                                   dataclasses.replace(config, discount=benchmark.make_problem(problem).discount),
                                   args.seed)
                    if "rocks" in peer:
                        cxx_rocks[problem] = peer["rocks"]
                line = play_ours(problem, args, seconds, config, cxx_rocks.get(problem))
                print(json.dumps(line), flush=True)
                if build is not None and problem != "tiger":  # the C++'s Tiger is another model
                    if peer is None:
                        peer = run_cxx(build, problem, args.episodes, seconds,
                                       dataclasses.replace(config, discount=line["discount"]), args.seed)
                    beliefs = start_belief(problem)
                    if beliefs:
                        peer["start_belief"] = beliefs["c++"]
                    print(json.dumps(peer), flush=True)
                    print(json.dumps(ratios(line, peer)), flush=True)
    return 0


def play_ours(problem: str, args, seconds: float, config: PlannerConfig, rocks) -> dict:
    """One JSON line of ours, with the load, the start belief and the rock layout played."""
    load = os.getloadavg()
    match = re.fullmatch(r"rocksample-(\d+)-(\d+)", problem)
    default_rocks = rocksample.layout(int(match[1]), int(match[2])).tolist() if match else None
    if rocks == default_rocks:
        rocks = None  # the C++'s layout is ours already
    line = benchmark.run(problem, episodes=args.episodes, time_per_move=seconds,
                         seed=args.seed, config=config, progress=not args.no_progress,
                         particles=args.particles, rocks=rocks)
    out = {"planner": "ours", **line, "load": [round(v, 2) for v in load],
           "load_end": [round(v, 2) for v in os.getloadavg()]}
    if default_rocks is not None and rocks is None:
        out["default_rocks"] = default_rocks
    beliefs = start_belief(problem)
    if beliefs and not args.particles:
        out["start_belief"] = beliefs["ours"]
    return out


if __name__ == "__main__":
    sys.exit(main())
