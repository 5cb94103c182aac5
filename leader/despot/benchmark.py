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

from leader.despot import tree as tree_mod
from leader.despot.belief import ParticleBelief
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


def make_problem(name: str, max_steps: int | None = None, rocks=None) -> Problem:
    """The problem called ``name`` (see :data:`PROBLEM_NAMES`); ``rocks``, for
    RockSample only, its layout ((K, 2) cells (x, y)) instead of the default."""
    kwargs = {} if max_steps is None else {"max_steps": max_steps}
    if rocks is not None and not name.startswith("rocksample-"):
        raise ValueError(f"rocks: only RockSample takes a rock layout, not {name!r}")
    if name == "tiger":
        return tiger.make_problem(**kwargs)
    if name == "tag":
        return tag.make_problem(**kwargs)
    match = re.fullmatch(r"rocksample-(\d+)-(\d+)", name)
    if match:
        return rocksample.make_problem(int(match[1]), int(match[2]), rocks=rocks, **kwargs)
    raise ValueError(f"unknown problem {name!r}; known: {', '.join(PROBLEM_NAMES)}")


def with_particle_belief(problem: Problem, particles: int) -> Problem:
    """``problem`` whose agent keeps a particle belief: ``particles`` draws from its exact
    initial belief, updated by simulation and rejection."""

    def initial(rng: np.random.Generator):
        state, exact = problem.initial(rng)
        filter_rng = np.random.default_rng(rng.integers(2**63))
        start, _ = exact.sample(particles, filter_rng)
        return state, ParticleBelief(problem.model, start, filter_rng)

    return dataclasses.replace(problem, initial=initial)


def run(
    problem_name: str,
    episodes: int,
    time_per_move: float | None = 1.0,
    max_trials: int | None = None,
    seed: int = 0,
    config: PlannerConfig = DESPOT_BENCHMARK,
    max_steps: int | None = None,
    progress: bool = True,
    particles: int = 0,
    rocks=None,
) -> dict:
    """Play ``episodes`` episodes and summarise them.

    Args:
        time_per_move: seconds per search, or None for the trial budget alone.
        max_trials: trials per search, or None for the time budget alone.
        config: the planner's other settings (its budgets are replaced).
        particles: 0 for the problem's own (exact) belief; else the agent
            keeps a :class:`leader.despot.belief.ParticleBelief` of this many
            particles drawn from it at the start (its own stream, spawned
            from the world's generator).
        rocks: RockSample's layout ((K, 2) cells (x, y)), or None for the
            default (:func:`leader.despot.problems.rocksample.layout`).

    Returns:
        problem, time_per_move, max_trials, episodes, reward (mean discounted
        return), reward_se, trials_per_s, nodes_per_s (node expansions per
        second of search), tree_nodes_per_s (belief nodes created per
        second), trials_per_cpu_s and nodes_per_cpu_s (the same per second
        of the process's CPU time over the episodes, belief updates and
        sampling included), trials_per_search_cpu_s (per CPU-second inside
        the searches alone), trials, expansions, cpu_s, search_cpu_s,
        startup_cpu_s (building the problem and the planner, numba's cache
        loads or compiles included: what comes before the first episode),
        steps (mean per episode), max_move_s (slowest search),
        compile_s (the planner's construction, wall-clock), cpu_share (CPU
        time over wall time while the episodes ran:
        under 1 where other processes took the cores a time budget counts
        on), seed, and the published figure where there is one.
    """
    startup0 = time.process_time()
    problem = make_problem(problem_name, max_steps, rocks)
    if particles < 0:
        raise ValueError(f"particles must be 0 (the exact belief) or positive, got {particles}")
    if particles:
        problem = with_particle_belief(problem, particles)
    config = dataclasses.replace(
        config, time_per_move=time_per_move, max_trials=max_trials, discount=problem.discount
    )
    t0 = time.perf_counter()
    planner = Planner(problem.model, config)
    compile_s = time.perf_counter() - t0
    startup_cpu_s = time.process_time() - startup0
    returns = []
    trials = expansions = nodes = steps = 0
    search_time = search_cpu = max_move = 0.0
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
        search_cpu += result.search_cpu_s
        max_move = max(max_move, result.max_search_time_s)
        bar.set_postfix(reward=f"{np.mean(returns):.2f}")
    cpu_s = time.process_time() - cpu0
    cpu_share = cpu_s / (time.perf_counter() - wall0)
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
        "trials_per_cpu_s": round(trials / cpu_s, 1),
        "nodes_per_cpu_s": round(expansions / cpu_s, 1),
        "trials_per_search_cpu_s": round(trials / search_cpu, 1) if search_cpu > 0 else float("nan"),
        "trials": trials,
        "expansions": expansions,
        "cpu_s": round(cpu_s, 2),
        "search_cpu_s": round(search_cpu, 2),
        "startup_cpu_s": round(startup_cpu_s, 2),
        "tree_nodes_per_s": round(nodes / search_time, 1),
        "steps": round(steps / episodes, 2),
        "max_move_s": round(max_move, 4),
        "num_scenarios": config.num_scenarios,
        "depth": config.depth,
        "discount": config.discount,
        "compile_s": round(compile_s, 2),
        "cpu_share": round(cpu_share, 2),
        "seed": seed,
        "belief": f"{particles} particles" if particles else "exact",
    }
    if rocks is not None:
        out["rocks"] = np.asarray(rocks).tolist()
    if problem_name in PUBLISHED:
        out["published_reward"], out["published_se"] = PUBLISHED[problem_name]
    return out


def profile(problem_name: str, trials: int = 200, seed: int = 0,
            config: PlannerConfig = DESPOT_BENCHMARK, repeat: int = 3) -> dict:
    """:func:`profile_search` of a fixed-trial search from the problem's initial belief."""
    problem = make_problem(problem_name)
    config = dataclasses.replace(config, time_per_move=None, max_trials=trials,
                                 discount=problem.discount)
    planner = Planner(problem.model, config)
    rng = np.random.default_rng(seed)
    _, belief = problem.initial(rng)
    states, weights = belief.sample(config.num_scenarios, rng)
    return {"problem": problem_name, **profile_search(planner, states, weights, rng, repeat=repeat)}


def profile_search(planner: Planner, states: np.ndarray, weights: np.ndarray,
                   rng: np.random.Generator, data: tuple | None = None, repeat: int = 3) -> dict:
    """Where a search's time goes, phase by phase (give the planner a trial budget).

    numba kernels cannot be profiled from Python, so the search counts its
    work by phase (model steps replaying a node's scenarios from the root,
    the expansion's own steps, default-policy steps, upper-bound calls), and
    the unit costs are timed apart on the same start states (the model's
    step and default action, the model's own rollout where it has one, per
    step, and upper bounds; for a set policy, whose cost follows the sets it
    rolls out, the rollouts of the tree's expanded nodes, run again from
    their kept states with the search's own random tables). Phase time = count x unit cost; ``tree_s`` is what the trial
    kernel spent besides (descent, WEU, backups, grouping scenarios by
    observation, copies, allocation), ``root_s`` the root's set-up, timed
    apart, and ``python_s`` the rest of the search's time. The fastest of
    ``repeat`` searches from the same generator state (the same tree).

    Returns:
        trials, expansions, nodes, time_s, trials_per_s, the counts, the unit
        costs [us], each phase's seconds and, under ``share``, its share of
        the search's wall-clock time.
    """
    config = planner.config
    data = planner.model.data if data is None else data
    state = rng.bit_generator.state
    best = None
    for _ in range(repeat + 1):  # the first one warms the caches
        rng.bit_generator.state = state
        result = planner.search(states, weights, rng, data)
        if best is None or result.time_s < best.time_s:
            best = result
    counts = planner.tree.counts.copy()
    k = planner.kernels
    columns = config.depth + config.rollout_depth
    rand, prand = rng.random((states.shape[0], columns)), rng.random((states.shape[0], columns))
    root_counts = np.zeros_like(counts)
    scratch = tree_mod.Tree(1 + states.shape[0], planner.model.num_actions, states.shape[0])
    t0 = time.perf_counter()
    k._init_root(scratch.b_int, scratch.b_float, scratch.scen, scratch.src, root_counts,
                 states, weights, rand, prand, data, config.discount, config.regularization,
                 config.rollout_depth, scratch.roll, False)
    init_s = time.perf_counter() - t0
    reps = max(1, 20_000 // (states.shape[0] * max(1, config.rollout_depth)))

    def per_step(stepped: bool) -> float:
        unit = np.zeros_like(counts)
        args = (states, 1, rand, prand, data, config.discount, config.rollout_depth)
        k._unit_work(*args, 1, stepped, unit)
        unit[:] = 0
        t0 = time.perf_counter()
        k._unit_work(*args, reps, stepped, unit)
        return (time.perf_counter() - t0) / max(1, int(unit[tree_mod.C_ROLLOUT_STEPS]))

    step_s = per_step(True)
    own = planner.model.rollout is not None or planner.model.rollout_group is not None
    if not planner.model.set_policy:
        rollout_step_s = per_step(False) if own else step_s
    else:  # a set policy's cost follows its sets: time the tree's own
        again = np.random.Generator(type(rng.bit_generator)())
        again.bit_generator.state = state
        search_rand, search_prand = again.random((states.shape[0], columns)), again.random((states.shape[0], columns))
        tree = planner.tree
        unit = np.zeros_like(counts)
        unit[tree_mod.C_BELIEF] = counts[tree_mod.C_BELIEF]
        args = (tree.b_int, tree.scen, tree.states, weights, search_rand, search_prand, data, config.discount,
                config.rollout_depth)
        k._unit_tree_rollouts(*args, unit)
        unit[tree_mod.C_ROLLOUT_STEPS] = 0
        t0 = time.perf_counter()
        k._unit_tree_rollouts(*args, unit)
        rollout_step_s = (time.perf_counter() - t0) / max(1, int(unit[tree_mod.C_ROLLOUT_STEPS]))
    k._unit_bounds(states, 1, data, config.discount, 1)
    t0 = time.perf_counter()
    k._unit_bounds(states, 1, data, config.discount, 20 * reps)
    bound_s = (time.perf_counter() - t0) / (20 * reps * states.shape[0])

    n = {name: int(counts[index]) for name, index in (
        ("replay_steps", tree_mod.C_REPLAY_STEPS), ("expand_steps", tree_mod.C_EXPAND_STEPS),
        ("rollout_steps", tree_mod.C_ROLLOUT_STEPS), ("bounds", tree_mod.C_BOUNDS))}
    phases = {
        "replay_s": n["replay_steps"] * step_s,
        "expand_step_s": n["expand_steps"] * step_s,
        "rollout_s": ((n["rollout_steps"] - int(root_counts[tree_mod.C_ROLLOUT_STEPS]))
                      * rollout_step_s),
        "bound_s": (n["bounds"] - int(root_counts[tree_mod.C_BOUNDS])) * bound_s,
    }
    phases["tree_s"] = max(0.0, best.kernel_s - sum(phases.values()))
    phases["root_s"] = init_s
    phases["python_s"] = max(0.0, best.time_s - best.kernel_s - init_s)
    total = best.time_s
    return {
        "profile": "fixed trials",
        "trials": best.trials,
        "expansions": best.expansions,
        "nodes": best.nodes,
        "time_s": round(total, 4),
        "trials_per_s": round(best.trials / total, 1),
        **n,
        "shifted_rollouts": int(counts[tree_mod.C_SHIFTED]),
        "twin_rollouts": int(counts[tree_mod.C_TWINS]),
        "memo_hits": int(counts[tree_mod.C_MEMO]),
        "step_us": round(step_s * 1e6, 3),
        "rollout_step_us": round(rollout_step_s * 1e6, 3),
        "bound_us": round(bound_s * 1e6, 3),
        **{name: round(value, 4) for name, value in phases.items()},
        "share": {name[:-2]: round(value / total, 3) for name, value in phases.items()},
    }
