"""What the planner observes at one step: the ego, its path, and the N nearest exo-agents.

:class:`DrivingObs` is the one observation type of ``leader``: the belief,
every attention, the driving model and the learner read it. It holds the
observable state only; an agent's true intention stays in the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Agent types, as in sim2d.
CAR, BIKE, PEDESTRIAN = 0, 1, 2


@dataclass(frozen=True, eq=False)
class DrivingObs:
    """The observation z. N agent slots, M intentions per agent, P points per path.

    Attributes:
        ego_xy: (2,) ego position [m].
        ego_heading: [rad].
        ego_speed: [m/s].
        ego_length, ego_width: ego body [m].
        ego_path: (R, 2) the ego's reference path, resampled [m].
        ego_s: the ego's progress along ``ego_path`` [m].
        exo_valid: (N,) bool, which slots hold an agent (nearest first).
        exo_id: (N,) stable agent ids (-1 in empty slots).
        exo_xy: (N, 2) positions [m].
        exo_heading: (N,) [rad].
        exo_speed: (N,) [m/s].
        exo_length, exo_width: (N,) body size [m].
        exo_type: (N,) CAR, BIKE or PEDESTRIAN.
        paths: (N, M, P, 2) each agent's candidate paths (its possible
            intentions), from about its position onwards [m]; unused points
            repeat the last one.
        path_num_points: (N, M) points in use per path.
        path_valid: (N, M) bool, which intentions exist.
        path_s: (N, M) the agent's arc length along each path [m].
        path_version: (N,) changes whenever an agent's candidate set changes.
        path_prior: (N, M) the crowd's natural distribution over each agent's
            candidates (zero on invalid ones), or None. It follows from the
            map and the scene's base rates of turning, changing lanes,
            cutting in and crossing (:func:`sim2d.crowd.natural_probs`): the
            statistics of the traffic, which a car on the road learns from
            experience, not any one agent's intention.
    """

    ego_xy: np.ndarray
    ego_heading: float
    ego_speed: float
    ego_length: float
    ego_width: float
    ego_path: np.ndarray
    ego_s: float
    exo_valid: np.ndarray
    exo_id: np.ndarray
    exo_xy: np.ndarray
    exo_heading: np.ndarray
    exo_speed: np.ndarray
    exo_length: np.ndarray
    exo_width: np.ndarray
    exo_type: np.ndarray
    paths: np.ndarray
    path_num_points: np.ndarray
    path_valid: np.ndarray
    path_s: np.ndarray
    path_version: np.ndarray
    path_prior: np.ndarray | None = None

    @property
    def num_slots(self) -> int:
        return len(self.exo_valid)

    @property
    def num_intentions(self) -> int:
        return self.path_valid.shape[1]

    def exo_pose(self) -> np.ndarray:
        """(N, 3) x, y, heading of every slot."""
        return np.column_stack([self.exo_xy, self.exo_heading])
