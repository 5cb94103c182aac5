"""Planner settings: one frozen dataclass, checked on construction, with presets."""

from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """Settings of one IS-DESPOT planner.

    A search stops at the first of: the trial budget, the time budget, a root
    gap under ``target_gap``, or a tree that reached ``max_belief_nodes``.
    At least one of ``time_per_move`` and ``max_trials`` must be set.
    """

    num_scenarios: int = 500
    """K: scenarios (start state plus a row of random numbers) per search."""

    depth: int = 90
    """D: the deepest belief node [steps]; nodes at depth D are leaves for good."""

    rollout_depth: int = 90
    """Default-policy steps from each new node for its lower bound [steps]."""

    discount: float = 0.95
    """gamma: per-step discount of rewards, in (0, 1]."""

    xi: float = 0.95
    """Share of the root gap a node must exceed to be explored (weighted excess
    uncertainty), in [0, 1]."""

    regularization: float = 0.0
    """lambda: penalty per policy-tree node (action node) [reward units]; 0 turns
    pruning off."""

    time_per_move: float | None = 1.0
    """Wall-clock budget of one search [s], or None for no time limit."""

    max_trials: int | None = None
    """Trial budget of one search, or None; a fixed budget makes searches
    reproducible."""

    target_gap: float = 1e-6
    """Stop when the root's upper minus lower bound falls under this [reward units]."""

    belief_capacity: int = 1 << 14
    """Belief nodes preallocated; the tree doubles it when full."""

    max_belief_nodes: int = 1 << 21
    """Hard cap on belief nodes; at the cap the search stops and answers."""

    state_memory_mb: float = 64.0
    """Memory for the states of expanded nodes' scenarios [MiB]: a node whose
    parent's states fit starts one step on from them, the others replay their
    scenarios from the root (the same states, slower); touched only as it
    fills. 0 replays every node."""

    rollout_memory_mb: float = 64.0
    """Memory for the leaves' default-policy rollouts [MiB], for a model whose
    rollouts may be carried on (:attr:`leader.despot.model.Model.rollout_reuse`):
    a child reached by the action its parent's rollout took first continues
    that rollout one step on (the same values, one model step instead of
    ``rollout_depth``), and a scenario's state reached again at the same depth
    takes the steps and rollouts already run from it; rollouts past the
    memory are run afresh. Touched only as it fills; 0 runs every rollout and
    step afresh."""

    searches: int = 1
    """Independent searches per decision, run side by side in threads (root
    parallelisation): each grows its own tree on its own scenarios and random
    tables for the whole budget, and the answer averages their root actions'
    bounds. Worth it only with a free core per search and a clock budget; with a
    trial budget each search runs ``max_trials``. 1: one search, as the C++ DESPOT."""

    def __post_init__(self) -> None:
        checks = (
            (self.searches >= 1, "searches must be at least 1"),
            (self.num_scenarios >= 1, "num_scenarios must be at least 1"),
            (self.depth >= 1, "depth must be at least 1"),
            (self.rollout_depth >= 0, "rollout_depth must be non-negative"),
            (0.0 < self.discount <= 1.0, "discount must lie in (0, 1]"),
            (0.0 <= self.xi <= 1.0, "xi must lie in [0, 1]"),
            (self.regularization >= 0.0, "regularization must be non-negative"),
            (
                self.time_per_move is not None or self.max_trials is not None,
                "set time_per_move, max_trials, or both",
            ),
            (
                self.time_per_move is None
                or (math.isfinite(self.time_per_move) and self.time_per_move > 0.0),
                "time_per_move must be positive and finite",
            ),
            (self.max_trials is None or self.max_trials >= 1, "max_trials must be at least 1"),
            (self.target_gap >= 0.0, "target_gap must be non-negative"),
            (self.belief_capacity >= 1, "belief_capacity must be at least 1"),
            (math.isfinite(self.state_memory_mb) and self.state_memory_mb >= 0.0,
             "state_memory_mb must be finite and non-negative"),
            (math.isfinite(self.rollout_memory_mb) and self.rollout_memory_mb >= 0.0,
             "rollout_memory_mb must be finite and non-negative"),
            (
                self.max_belief_nodes >= self.belief_capacity,
                "max_belief_nodes must be at least belief_capacity",
            ),
        )
        for ok, message in checks:
            if not ok:
                raise ValueError(f"PlannerConfig: {message}")


DESPOT_BENCHMARK = PlannerConfig()
"""The C++ DESPOT defaults for its benchmark problems: K = 500, depth 90,
discount 0.95, xi 0.95, lambda 0, 1 s per move. (The driving planner's
preset is ``leader.driving.planner.LEADER_PLANNER``.)"""
