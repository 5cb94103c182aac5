"""The agents' true intentions, for evaluation only.

No planner, attention or belief may read an agent's true intention: the ego
cannot observe it. The simulator keeps it (``exo.intent``, and the
``true_intent`` of :func:`sim2d.observe.observe`) and the planner's
observation :class:`leader.observation.DrivingObs` leaves it behind.
Diagnostics that score the belief against the truth, and a true-intention
ceiling that plans with ``b = q =`` the truth, read it here and nowhere else
(``tests/leader/test_belief_check.py`` scans ``leader/`` for other readers).
"""

from __future__ import annotations

import numpy as np

from sim2d import observe as sim_observe


def true_intentions(episode) -> np.ndarray:
    """(N, M) one-hot true intention of every agent the episode's next decision observes.  EVALUATION ONLY.

    Call it just before ``episode.step()``: it reads the world state that step
    observes, through the same slot selection, so row ``i`` is slot ``i`` of
    that step's ``record.obs`` (the same agent id) and column ``k`` is that
    agent's candidate path ``k``, as in ``record.belief``. After the step the
    world has moved on and the rows belong to the next observation.

    Args:
        episode: a :class:`leader.driving.loop.Episode` (its ``state`` and
            ``config.num_slots``).

    Returns:
        (N, M) float64: 1 at each observed agent's true intention, 0
        elsewhere; rows of empty slots, and of agents whose true path is not
        one of their valid candidates, are all zero.
    """
    o = sim_observe.observe(episode.state, episode.config.num_slots)
    valid = o.cand_valid & o.valid[:, None]
    out = np.zeros(valid.shape)
    rows = np.flatnonzero(o.valid & (o.true_intent >= 0))
    cols = o.true_intent[rows]
    known = valid[rows, cols]
    out[rows[known], cols[known]] = 1.0
    return out


def true_yielding(episode) -> tuple[np.ndarray, np.ndarray]:
    """(sees_ego (N,) bool, ego_resp (N,)) of every agent the next decision observes.  EVALUATION ONLY.

    Whether each observed agent attends to the ego at all (the crowd's
    ``p_inattentive``) and its share of the avoidance towards it (below 1 for
    the crowd's non-yielding agents), slot by slot as :func:`true_intentions`
    and called at the same moment. The planner's model otherwise assumes every
    agent attends and yields fully; empty slots read (True, 1.0).
    """
    sel = sim_observe.nearest(episode.state, episode.config.num_slots)
    n = episode.config.num_slots
    sees = np.ones(n, dtype=np.bool_)
    resp = np.ones(n)
    sees[:len(sel)] = episode.state.exo.sees_ego[sel]
    resp[:len(sel)] = episode.state.exo.ego_resp[sel]
    return sees, resp
