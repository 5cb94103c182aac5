"""Attention: the importance distribution q over each exo-agent's intentions.

One interface, ``q = attention(b, z)``: given the belief ``b`` (N, M) and the
observation ``z`` (a :class:`leader.observation.DrivingObs`), return ``q``
(N, M), zero on invalid intentions and summing to one over each agent's valid
ones. The IS-DESPOT planner samples start states from ``q`` and corrects with
``p / q`` weights.

- :class:`UniformAttention` (DESPOT-Uniform): q uniform over valid intentions.
- :class:`TTCAttention` (DESPOT-TTC): q proportional to 1 / t_c, t_c the time
  to collision with the ego if the agent keeps its speed on that path and the
  ego keeps its own on its reference path; floored so no intention gets zero.
- :class:`BeliefAttention`: q = b, plain DESPOT sampling from the belief.
- The learned generator (``leader.learning``) implements the same interface.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class Attention(Protocol):
    """What every attention implements."""

    name: str

    def reset(self) -> None:
        """Forget what was carried between the steps of an episode."""

    def __call__(self, belief: np.ndarray, obs) -> np.ndarray:
        """(N, M) importance distribution from the belief (N, M) and the observation."""


def normalise(weights: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Rows of ``weights`` normalised over the ``valid`` entries; empty rows stay zero."""
    w = np.where(valid, np.maximum(weights, 0.0), 0.0)
    total = w.sum(axis=-1, keepdims=True)
    return np.where(total > 0.0, w / np.where(total > 0.0, total, 1.0), 0.0)


class UniformAttention:
    """DESPOT-Uniform: every valid intention equally likely."""

    name = "uniform"

    def reset(self) -> None:
        pass

    def __call__(self, belief: np.ndarray, obs) -> np.ndarray:
        valid = obs.path_valid & obs.exo_valid[:, None]
        return normalise(valid.astype(np.float64), valid)


class BeliefAttention:
    """Sampling from the belief itself (q = b)."""

    name = "belief"

    def reset(self) -> None:
        pass

    def __call__(self, belief: np.ndarray, obs) -> np.ndarray:
        valid = obs.path_valid & obs.exo_valid[:, None]
        return normalise(np.asarray(belief, dtype=np.float64), valid)


def positions_along(points: np.ndarray, lengths: np.ndarray, s0: np.ndarray, speed: np.ndarray,
                    times: np.ndarray) -> np.ndarray:
    """Positions of agents moving at constant speed along polylines.

    Args:
        points: (..., P, 2) path vertices [m] (a path of fewer vertices repeats its last one).
        lengths: (...,) number of vertices in use per path.
        s0: (...,) arc length the agent is at now [m].
        speed: (...,) speed [m/s].
        times: (T,) times ahead [s].

    Returns:
        (..., T, 2) positions; an agent stops at the end of its path.
    """
    seg = np.hypot(*np.moveaxis(np.diff(points, axis=-2), -1, 0))
    p = points.shape[-2]
    in_use = np.arange(p - 1) < (np.asarray(lengths)[..., None] - 1)
    seg = np.where(in_use, seg, 0.0)
    arc = np.concatenate([np.zeros(seg.shape[:-1] + (1,)), np.cumsum(seg, axis=-1)], axis=-1)  # (..., P)
    s = np.asarray(s0)[..., None] + np.asarray(speed)[..., None] * times  # (..., T)
    s = np.minimum(s, arc[..., -1:])
    flat_arc = arc.reshape(-1, p)
    flat_pts = points.reshape(-1, p, 2)
    flat_s = s.reshape(-1, len(times))
    out = np.empty(flat_s.shape + (2,))
    for k in range(len(flat_arc)):
        a = flat_arc[k]
        # strictly increasing arc for np.interp: drop repeated tail vertices
        n_use = max(int(np.searchsorted(a, a[-1], side="left")) + 1, 1)
        if n_use < 2:
            out[k] = flat_pts[k, 0]
            continue
        out[k, :, 0] = np.interp(flat_s[k], a[:n_use], flat_pts[k, :n_use, 0])
        out[k, :, 1] = np.interp(flat_s[k], a[:n_use], flat_pts[k, :n_use, 1])
    return out.reshape(s.shape + (2,))


def time_to_collision(ego_future: np.ndarray, exo_future: np.ndarray, clearance: np.ndarray,
                      times: np.ndarray) -> np.ndarray:
    """First time the ego and an agent come closer than their clearance.

    Args:
        ego_future: (T, 2) ego positions at ``times`` [m].
        exo_future: (..., T, 2) agent positions at ``times`` [m].
        clearance: (...,) or scalar, centre distance that counts as a collision [m].
        times: (T,) [s].

    Returns:
        (...,) time to collision [s], ``inf`` where none happens within ``times``.
    """
    d = np.hypot(*np.moveaxis(exo_future - ego_future, -1, 0))  # (..., T)
    hit = d < np.asarray(clearance)[..., None]
    first = np.argmax(hit, axis=-1)
    return np.where(hit.any(axis=-1), times[first], np.inf)


@dataclass(frozen=True)
class TTCConfig:
    """DESPOT-TTC's criticality score.

    Attributes:
        horizon: how far ahead collisions are looked for [s].
        dt: time step of the look-ahead [s].
        min_ttc: t_c below this counts as this (keeps 1/t_c finite) [s].
        max_ttc: an intention that never meets the ego within the horizon
            counts as meeting it after this long; this floors the weights [s].
        clearance_scale: centre distance that counts as a collision, as a
            multiple of the sum of the two bodies' half diagonals (unitless).
    """

    horizon: float = 6.0
    dt: float = 1.0 / 3.0
    min_ttc: float = 0.1
    max_ttc: float = 30.0
    clearance_scale: float = 1.0

    def __post_init__(self):
        if not (self.horizon > 0 and self.dt > 0 and self.min_ttc > 0):
            raise ValueError("horizon, dt and min_ttc must be positive")
        if not self.max_ttc >= self.horizon:
            raise ValueError("max_ttc must be at least the horizon")


class TTCAttention:
    """DESPOT-TTC: attention proportional to the inverse time to collision."""

    name = "ttc"

    def __init__(self, config: TTCConfig | None = None):
        self.config = config or TTCConfig()

    def reset(self) -> None:
        pass

    def scores(self, obs) -> np.ndarray:
        """(N, M) unnormalised weights 1 / clip(t_c, min_ttc, max_ttc) [1/s]."""
        c = self.config
        times = np.arange(1, int(round(c.horizon / c.dt)) + 1) * c.dt
        ego_future = positions_along(obs.ego_path[None], np.array([len(obs.ego_path)]),
                                     np.array([obs.ego_s]), np.array([obs.ego_speed]), times)[0]
        n, m = obs.path_valid.shape
        speed = np.broadcast_to(obs.exo_speed[:, None], (n, m))
        exo_future = positions_along(obs.paths, obs.path_num_points, obs.path_s, speed, times)
        half_diag = 0.5 * np.hypot(obs.exo_length, obs.exo_width)
        ego_half = 0.5 * float(np.hypot(obs.ego_length, obs.ego_width))
        clearance = c.clearance_scale * (half_diag[:, None] + ego_half)
        ttc = time_to_collision(ego_future, exo_future, np.broadcast_to(clearance, (n, m)), times)
        return 1.0 / np.clip(ttc, c.min_ttc, c.max_ttc)

    def __call__(self, belief: np.ndarray, obs) -> np.ndarray:
        valid = obs.path_valid & obs.exo_valid[:, None]
        return normalise(self.scores(obs), valid)
