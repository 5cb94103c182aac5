"""What the ego observes: itself and the nearest exo-agents, with their candidate paths.

The observation holds everything but the agents' intentions, plus, for tests
and analysis only, the true intention (``true_intent``): a planner must not
read it. Agents are listed nearest first and carry stable ids, so a belief can
follow an agent that moves within, into or out of the list; ``cand_version``
changes whenever an agent's candidate set changes (the belief restarts then).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sim2d import world as world_mod

NUM_OBSERVED = 20
"""Exo-agents in an observation (the paper's 20 nearest)."""


class Observation(NamedTuple):
    """The ego and its K nearest exo-agents (K slots, padded; M candidates of P vertices).

    Attributes:
        ego: (8,) as :attr:`sim2d.world.WorldState.ego`.
        valid: (K,) bool, the slot holds an agent.
        agent_id: (K,) int64 stable id (-1 in empty slots).
        xy: (K, 2) [m]. heading: (K,) [rad]. speed: (K,) [m/s].
        kind: (K,) int64 0 car, 1 bike, 2 pedestrian (-1 empty).
        length, width: (K,) box [m].
        distance: (K,) centre distance to the ego [m] (ascending; inf empty).
        cand_points: (K, M, P, 2) candidate paths (fixed spacing ``ds``; NaN where unused).
        cand_n: (K, M) int64 valid vertices.
        cand_valid: (K, M) bool, the candidate exists.
        cand_kind: (K, M) int64 (:mod:`sim2d.intentions` kinds, -1 none).
        cand_prob: (K, M) natural probabilities (the crowd's own prior; a belief may use it).
        cand_version: (K,) int64 version of each agent's candidate set.
        true_intent: (K,) int64 index of the true candidate (tests and analysis only; -1 empty).
    """

    ego: np.ndarray
    valid: np.ndarray
    agent_id: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    kind: np.ndarray
    length: np.ndarray
    width: np.ndarray
    distance: np.ndarray
    cand_points: np.ndarray
    cand_n: np.ndarray
    cand_valid: np.ndarray
    cand_kind: np.ndarray
    cand_prob: np.ndarray
    cand_version: np.ndarray
    true_intent: np.ndarray


def nearest(state: world_mod.WorldState, num_agents: int = NUM_OBSERVED) -> np.ndarray:
    """Slots of the ``num_agents`` valid agents nearest the ego, nearest first (ties by id)."""
    exo = state.exo
    slots = np.flatnonzero(exo.valid)
    d = np.hypot(exo.xy[slots, 0] - state.ego[world_mod.EGO_X], exo.xy[slots, 1] - state.ego[world_mod.EGO_Y])
    order = np.lexsort((exo.agent_id[slots], d))[:num_agents]
    return slots[order]


def observe(state: world_mod.WorldState, num_agents: int = NUM_OBSERVED) -> Observation:
    """The observation of ``state`` (fresh arrays; the state is not touched).

    Args:
        state: the world state.
        num_agents: K, the number of slots.
    """
    if num_agents < 1:
        raise ValueError("num_agents must be >= 1")
    exo = state.exo
    k = num_agents
    _, m, p, _ = exo.cand_points.shape
    sel = nearest(state, k)
    c = len(sel)

    def pad(a, fill, dtype=None):
        out = np.full((k,) + a.shape[1:], fill, dtype=dtype or a.dtype)
        out[:c] = a[sel]
        return out

    dist = np.full(k, np.inf)
    dist[:c] = np.hypot(exo.xy[sel, 0] - state.ego[world_mod.EGO_X], exo.xy[sel, 1] - state.ego[world_mod.EGO_Y])
    cand_n = pad(exo.cand_n, 0)
    return Observation(
        ego=state.ego.copy(), valid=np.arange(k) < c, agent_id=pad(exo.agent_id, -1), xy=pad(exo.xy, np.nan),
        heading=pad(exo.heading, np.nan), speed=pad(exo.speed, np.nan), kind=pad(exo.kind, -1),
        length=pad(exo.length, np.nan), width=pad(exo.width, np.nan), distance=dist,
        cand_points=pad(exo.cand_points, np.nan), cand_n=cand_n, cand_valid=cand_n >= 2,
        cand_kind=pad(exo.cand_kind, -1), cand_prob=pad(exo.cand_prob, 0.0),
        cand_version=pad(exo.cand_version, -1), true_intent=pad(exo.intent, -1))
