"""Fixed-size vectors for the belief b and the observation z, shared by both networks.

All geometry is expressed in the ego's frame (x ahead, y to the left) and
scaled to order one. With N agent slots and M intentions per agent:

belief block, ``2 * N * M`` numbers (then ``N * B`` where the networks attend over behaviours):
    b[i, m]                      probability of intention m of agent i (0 if invalid)
    valid[i, m]                  1 if that intention exists
    b_behaviour[i, k]            probability of behaviour k of agent i (0 for an empty slot)
ego block, ``EGO_FEATURES`` = 7 numbers:
    speed / SPEED_SCALE
    reference path at PATH_PROBES metres ahead of the ego: (x, y) / POS_SCALE each (6)
agent block, ``AGENT_FEATURES`` = 11 numbers per slot:
    valid, (dx, dy) / POS_SCALE, cos and sin of the relative heading,
    speed / SPEED_SCALE, length / SIZE_SCALE, width / SIZE_SCALE,
    one-hot type (car, bike, pedestrian)
intention block, ``INTENTION_FEATURES`` = 7 numbers per slot and intention:
    valid, then the path at PATH_PROBES metres ahead of the agent: (x, y) / POS_SCALE
"""

from __future__ import annotations

import numpy as np

from leader.observation import DrivingObs

POS_SCALE = 20.0  # [m]
SPEED_SCALE = 10.0  # [m/s]
SIZE_SCALE = 5.0  # [m]
PATH_PROBES = (5.0, 15.0, 30.0)  # [m] ahead along a path
EGO_FEATURES = 1 + 2 * len(PATH_PROBES)
AGENT_FEATURES = 11
INTENTION_FEATURES = 1 + 2 * len(PATH_PROBES)


def belief_dim(num_slots: int, num_intentions: int) -> int:
    return 2 * num_slots * num_intentions


def obs_dim(num_slots: int, num_intentions: int) -> int:
    return EGO_FEATURES + num_slots * AGENT_FEATURES + num_slots * num_intentions * INTENTION_FEATURES


def _to_ego(xy: np.ndarray, origin: np.ndarray, heading: float) -> np.ndarray:
    c, s = np.cos(heading), np.sin(heading)
    d = xy - origin
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def _probe(points: np.ndarray, num_points: np.ndarray, s0: np.ndarray, offsets) -> np.ndarray:
    """Points at arc length s0 + offset along paths; (..., len(offsets), 2)."""
    from leader.attention import positions_along

    # positions_along moves at a speed over times; speed 1 m/s for offset seconds = offset metres
    return positions_along(points, num_points, s0, np.ones_like(s0), np.asarray(offsets, dtype=np.float64))


def encode_belief(belief: np.ndarray, obs: DrivingObs, behaviour: np.ndarray | None = None) -> np.ndarray:
    """(2 N M,) float32: the belief block; with ``behaviour`` (N, B), the behaviour belief, (2 N M + N B,)."""
    valid = (obs.path_valid & obs.exo_valid[:, None]).astype(np.float32)
    parts = [(np.asarray(belief, dtype=np.float32) * valid).ravel(), valid.ravel()]
    if behaviour is not None:
        parts.append((np.asarray(behaviour, dtype=np.float32) * obs.exo_valid[:, None]).ravel())
    return np.concatenate(parts)


def encode_obs(obs: DrivingObs) -> np.ndarray:
    """(obs_dim,) float32: the ego, agent and intention blocks."""
    n, m = obs.path_valid.shape
    o, h = obs.ego_xy, obs.ego_heading
    ego_probe = _probe(obs.ego_path[None], np.array([len(obs.ego_path)]), np.array([obs.ego_s]), PATH_PROBES)[0]
    ego = np.concatenate([[obs.ego_speed / SPEED_SCALE], (_to_ego(ego_probe, o, h) / POS_SCALE).ravel()])

    valid = obs.exo_valid.astype(np.float64)
    rel = _to_ego(obs.exo_xy, o, h) / POS_SCALE
    dh = obs.exo_heading - h
    onehot = np.eye(3)[np.clip(obs.exo_type, 0, 2)]
    agents = np.column_stack([valid, rel, np.cos(dh), np.sin(dh), obs.exo_speed / SPEED_SCALE,
                              obs.exo_length / SIZE_SCALE, obs.exo_width / SIZE_SCALE, onehot])
    agents *= valid[:, None]

    pvalid = (obs.path_valid & obs.exo_valid[:, None]).astype(np.float64)
    probes = _probe(obs.paths, obs.path_num_points, obs.path_s, PATH_PROBES)  # (n, m, k, 2)
    inten = np.concatenate([pvalid[..., None], (_to_ego(probes, o, h) / POS_SCALE).reshape(n, m, -1)], axis=-1)
    inten *= pvalid[..., None]
    return np.concatenate([ego, agents.ravel(), inten.ravel()]).astype(np.float32)


def intention_mask(obs: DrivingObs, num_behaviours: int = 0) -> np.ndarray:
    """(N, M) bool: the intentions the generator may put mass on; with ``num_behaviours`` B,
    (N, M + B): then every behaviour of each observed agent."""
    mask = obs.path_valid & obs.exo_valid[:, None]
    if not num_behaviours:
        return mask
    return np.concatenate([mask, np.repeat(obs.exo_valid[:, None], num_behaviours, axis=1)], axis=1)
