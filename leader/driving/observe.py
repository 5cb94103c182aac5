"""From the simulator's state to the planner's observation: the ego and its 20 nearest agents.

Only what the ego can observe crosses over: poses, speeds, bodies, types and
each agent's candidate paths (from the map), never the true intention, the
preferred speed or attentiveness. Slots are filled nearest first (ties by
agent id), so the same world gives the same slots.
"""

from __future__ import annotations

import numba
import numpy as np

from leader.observation import DrivingObs
from sim2d import paths
from sim2d import world as world_mod


@numba.njit(cache=True, nogil=True)
def _progress_on(cand, cand_n, xy, ds, out):
    # Arc length of each agent on each of its candidate paths (a full search:
    # the paths are short).
    for i in range(cand.shape[0]):
        for k in range(cand.shape[1]):
            n = cand_n[i, k]
            if n >= 2:
                out[i, k], _ = paths.path_project(cand[i, k], n, ds, xy[i, 0], xy[i, 1], 0.0, 0.0, (n - 1) * ds)
            else:
                out[i, k] = 0.0


def nearest_slots(state: world_mod.WorldState, num_slots: int) -> np.ndarray:
    """Indices of the ``num_slots`` nearest valid agents, nearest first (-1 pads)."""
    exo = state.exo
    idx = np.flatnonzero(exo.valid)
    d = np.hypot(exo.xy[idx, 0] - state.ego[world_mod.EGO_X], exo.xy[idx, 1] - state.ego[world_mod.EGO_Y])
    order = idx[np.lexsort((exo.agent_id[idx], d))][:num_slots]
    out = np.full(num_slots, -1, dtype=np.int64)
    out[: len(order)] = order
    return out


def observe(state: world_mod.WorldState, ds: float, num_slots: int = 20) -> DrivingObs:
    """The observation z of ``state`` with ``num_slots`` agent slots."""
    exo = state.exo
    slots = nearest_slots(state, num_slots)
    used = slots >= 0
    take = np.where(used, slots, 0)
    m, p = exo.cand_points.shape[1], exo.cand_points.shape[2]
    cand = exo.cand_points[take].copy()
    cand_n = np.where(used[:, None], exo.cand_n[take], 0)
    valid_path = cand_n >= 2
    # Unused vertices repeat the last valid one (the simulator leaves NaN there).
    last = np.clip(cand_n - 1, 0, p - 1)
    tail = np.arange(p)[None, None, :] > last[..., None]
    end = np.take_along_axis(cand, last[..., None, None].repeat(2, axis=-1), axis=2)
    cand = np.where(tail[..., None], end, cand)
    cand = np.where(valid_path[..., None, None], cand, 0.0)
    xy = np.where(used[:, None], exo.xy[take], 0.0)
    path_s = np.zeros((num_slots, m))
    _progress_on(cand, cand_n.astype(np.int64), xy, ds, path_s)
    ego = state.ego
    return DrivingObs(
        ego_xy=ego[[world_mod.EGO_X, world_mod.EGO_Y]].copy(),
        ego_heading=float(ego[world_mod.EGO_HEADING]),
        ego_speed=float(ego[world_mod.EGO_SPEED]),
        ego_length=float(ego[world_mod.EGO_LENGTH]),
        ego_width=float(ego[world_mod.EGO_WIDTH]),
        ego_path=state.route[: state.route_n].copy(),
        ego_s=float(ego[world_mod.EGO_PROGRESS]),
        exo_valid=used & valid_path.any(axis=1),
        exo_id=np.where(used, exo.agent_id[take], -1),
        exo_xy=xy,
        exo_heading=np.where(used, exo.heading[take], 0.0),
        exo_speed=np.where(used, exo.speed[take], 0.0),
        exo_length=np.where(used, exo.length[take], 1.0),
        exo_width=np.where(used, exo.width[take], 1.0),
        exo_type=np.where(used, exo.kind[take], 0).astype(np.int64),
        paths=cand,
        path_num_points=cand_n.astype(np.int64),
        path_valid=valid_path,
        path_s=path_s,
        path_version=np.where(used, exo.cand_version[take], -1).astype(np.int64),
    )
