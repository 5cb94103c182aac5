"""Benchmark episodes of the planner on the classic problems.

This is the code behind ``leader bench despot`` and ``bench/despot.py``: it
plays episodes with a progress bar and returns one dict (one JSON line) of
mean discounted reward, its standard error, and the search's throughput.
"""

from __future__ import annotations

import dataclasses
import re
import time

import numpy as np
from tqdm import tqdm

from leader.despot.config import DESPOT_BENCHMARK, PlannerConfig
from leader.despot.episode import Problem, episode_generators, run_episode
from leader.despot.problems import rocksample, tag, tiger
from leader.despot.search import Planner

PROBLEM_NAMES = ("tiger", "tag", "rocksample-N-K")
"""Names :func:`make_problem` knows; N and K are RockSample's size and rocks."""

PUBLISHED = {
    "tag": (-6.26, 0.28),
    "rocksample-15-15": (18.57, 0.30),
}
"""Published DESPOT discounted rewards (mean, standard error) at about 1 s per
move (Ye et al., JAIR 2017), for comparison."""


def make_problem(name: str, max_steps: int | None = None) -> Problem:
    """The problem called ``name`` (see :data:`PROBLEM_NAMES`)."""
    kwargs = {} if max_steps is None else {"max_steps": max_steps}
    if name == "tiger":
        return tiger.make_problem(**kwargs)
    if name == "tag":
        return tag.make_problem(**kwargs)
    match = re.fullmatch(r"rocksample-(\d+)-(\d+)", name)
    if match:
        return rocksample.make_problem(int(match[1]), int(match[2]), **kwargs)
    raise ValueError(f"unknown problem {name!r}; known: {', '.join(PROBLEM_NAMES)}")


def run(
    problem_name: str,
    episodes: int,
    time_per_move: float | None = 1.0,
    max_trials: int | None = None,
    seed: int = 0,
    config: PlannerConfig = DESPOT_BENCHMARK,
    max_steps: int | None = None,
    progress: bool = True,
) -> dict:
    """Play ``episodes`` episodes and summarise them.

    Args:
        time_per_move: seconds per search, or None for the trial budget alone.
        max_trials: trials per search, or None for the time budget alone.
        config: the planner's other settings (its budgets are replaced).

    Returns:
        problem, time_per_move, max_trials, episodes, reward (mean discounted
        return), reward_se, trials_per_s, nodes_per_s (node expansions per
        second of search), tree_nodes_per_s (belief nodes created per
        second), steps (mean per episode), max_move_s (slowest search),
        compile_s, cpu_share (CPU time over wall time while the episodes ran:
        under 1 where other processes took the cores a time budget counts
        on), seed, and the published figure where there is one.
    """
    problem = make_problem(problem_name, max_steps)
    config = dataclasses.replace(
        config, time_per_move=time_per_move, max_trials=max_trials, discount=problem.discount
    )
    t0 = time.perf_counter()
    planner = Planner(problem.model, config)
    compile_s = time.perf_counter() - t0
    returns = []
    trials = expansions = nodes = steps = 0
    search_time = max_move = 0.0
    generators = episode_generators(seed, episodes)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    bar = tqdm(generators, desc=problem_name, unit="episode", disable=not progress, leave=False)
    for world_rng, plan_rng in bar:
        result = run_episode(problem, planner, world_rng, plan_rng)
        returns.append(result.discounted_return)
        trials += result.trials
        expansions += result.expansions
        nodes += result.nodes
        steps += result.steps
        search_time += result.search_time_s
        max_move = max(max_move, result.max_search_time_s)
        bar.set_postfix(reward=f"{np.mean(returns):.2f}")
    cpu_share = (time.process_time() - cpu0) / (time.perf_counter() - wall0)
    returns = np.array(returns)
    se = float(returns.std(ddof=1) / np.sqrt(len(returns))) if len(returns) > 1 else float("nan")
    out = {
        "problem": problem_name,
        "time_per_move": time_per_move,
        "max_trials": max_trials,
        "episodes": episodes,
        "reward": round(float(returns.mean()), 3),
        "reward_se": round(se, 3),
        "trials_per_s": round(trials / search_time, 1),
        "nodes_per_s": round(expansions / search_time, 1),
        "tree_nodes_per_s": round(nodes / search_time, 1),
        "steps": round(steps / episodes, 2),
        "max_move_s": round(max_move, 4),
        "num_scenarios": config.num_scenarios,
        "depth": config.depth,
        "compile_s": round(compile_s, 2),
        "cpu_share": round(cpu_share, 2),
        "seed": seed,
    }
    if problem_name in PUBLISHED:
        out["published_reward"], out["published_se"] = PUBLISHED[problem_name]
    return out
