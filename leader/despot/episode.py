"""Episodes: a world, a belief and a planner, one step at a time.

The world's truth is a state row stepped with the model's own ``step`` and
the world's random numbers; the agent sees only the observations, keeps its
belief, and plans from samples of it. Truth and belief share the kernels but
no state.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable

import numpy as np

from leader.despot.model import Model
from leader.despot.search import Planner


@dataclasses.dataclass(frozen=True)
class Problem:
    """A benchmark problem: its model and how an episode starts."""

    name: str
    model: Model
    discount: float
    """The problem's discount; episodes report returns under it."""
    max_steps: int
    """Episodes stop after this many steps if nothing ends them sooner."""
    initial: Callable[[np.random.Generator], tuple[np.ndarray, Any]]
    """rng -> (true start state row, the agent's initial belief)."""


@dataclasses.dataclass(frozen=True)
class EpisodeResult:
    """One episode's return and the planner's work in it."""

    discounted_return: float
    undiscounted_return: float
    steps: int
    terminal: bool
    trials: int
    expansions: int
    nodes: int
    search_time_s: float
    """Total wall-clock time of the episode's searches [s]."""
    max_search_time_s: float
    """The slowest search of the episode [s]."""
    search_cpu_s: float = 0.0
    """Total CPU time of the process during the episode's searches [s]."""


def run_episode(
    problem: Problem,
    planner: Planner,
    world_rng: np.random.Generator,
    plan_rng: np.random.Generator,
    proposal: Callable[[Any], object] | None = None,
) -> EpisodeResult:
    """Play one episode of ``problem`` with ``planner``.

    Args:
        world_rng: the world's generator (start state, step noise).
        plan_rng: the agent's generator (scenario sampling, random tables).
        proposal: belief -> the proposal its ``sample`` takes, or None to
            sample from the belief itself (plain DESPOT).
    """
    model = problem.model
    state, belief = problem.initial(world_rng)
    state = np.array(state, dtype=np.float64)
    num = planner.config.num_scenarios
    total = 0.0
    plain = 0.0
    scale = 1.0
    terminal = False
    trials = expansions = nodes = 0
    search_time = max_time = search_cpu = 0.0
    steps = 0
    for steps in range(1, problem.max_steps + 1):
        q = None if proposal is None else proposal(belief)
        states, weights = belief.sample(num, plan_rng, q)
        cpu0 = time.process_time()
        result = planner.search(states, weights, plan_rng)
        search_cpu += time.process_time() - cpu0
        trials += result.trials
        expansions += result.expansions
        nodes += result.nodes
        search_time += result.time_s
        max_time = max(max_time, result.time_s)
        reward, obs, terminal = model.step(state, result.action, world_rng.random(), model.data)
        total += scale * reward
        plain += reward
        scale *= problem.discount
        if terminal:
            break
        belief = belief.update(result.action, int(obs))
    return EpisodeResult(
        discounted_return=total,
        undiscounted_return=plain,
        steps=steps,
        terminal=bool(terminal),
        trials=trials,
        expansions=expansions,
        nodes=nodes,
        search_time_s=search_time,
        max_search_time_s=max_time,
        search_cpu_s=search_cpu,
    )


def episode_generators(seed: int, num_episodes: int) -> list[tuple[np.random.Generator, np.random.Generator]]:
    """(world, planner) generators per episode, all spawned from one seed."""
    root = np.random.SeedSequence(seed)
    out = []
    for child in root.spawn(num_episodes):
        world, plan = child.spawn(2)
        out.append((np.random.default_rng(world), np.random.default_rng(plan)))
    return out
