"""From the simulator's state to the planner's observation: the ego and its 20 nearest agents.

Only what the ego can observe crosses over: poses, speeds, bodies, types,
each agent's candidate paths (from the map) and the crowd's natural
distribution over them (the traffic's base rates), never the true intention, the
preferred speed or attentiveness. Slots are sim2d's: nearest first, ties by
agent id, so the same world gives the same slots.
"""

from __future__ import annotations

import numba
import numpy as np

from leader.observation import DrivingObs
from sim2d import observe as sim_observe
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


def observe(state: world_mod.WorldState, ds: float, num_slots: int = 20) -> DrivingObs:
    """The observation z of ``state`` with ``num_slots`` agent slots.

    Takes sim2d's observation of the nearest agents (:func:`sim2d.observe.observe`)
    and leaves its ``true_intent`` behind.
    """
    o = sim_observe.observe(state, num_slots)
    p = o.cand_points.shape[2]
    valid_path = o.cand_valid & o.valid[:, None]
    cand_n = np.where(valid_path, o.cand_n, 0).astype(np.int64)
    # Unused vertices repeat the last valid one (the simulator leaves NaN there).
    last = np.clip(cand_n - 1, 0, p - 1)
    tail = np.arange(p)[None, None, :] > last[..., None]
    end = np.take_along_axis(o.cand_points, last[..., None, None].repeat(2, axis=-1), axis=2)
    cand = np.where(tail[..., None], end, o.cand_points)
    cand = np.where(valid_path[..., None, None], cand, 0.0)
    xy = np.where(o.valid[:, None], o.xy, 0.0)
    path_s = np.zeros(valid_path.shape)
    _progress_on(cand, cand_n, xy, ds, path_s)
    ego = o.ego
    return DrivingObs(
        ego_xy=ego[[world_mod.EGO_X, world_mod.EGO_Y]].copy(),
        ego_heading=float(ego[world_mod.EGO_HEADING]),
        ego_speed=float(ego[world_mod.EGO_SPEED]),
        ego_length=float(ego[world_mod.EGO_LENGTH]),
        ego_width=float(ego[world_mod.EGO_WIDTH]),
        ego_path=state.route[: state.route_n].copy(),
        ego_s=float(ego[world_mod.EGO_PROGRESS]),
        exo_valid=o.valid & valid_path.any(axis=1),
        exo_id=o.agent_id.astype(np.int64),
        exo_xy=xy,
        exo_heading=np.where(o.valid, o.heading, 0.0),
        exo_speed=np.where(o.valid, o.speed, 0.0),
        exo_length=np.where(o.valid, o.length, 1.0),
        exo_width=np.where(o.valid, o.width, 1.0),
        exo_type=np.where(o.valid, o.kind, 0).astype(np.int64),
        paths=cand,
        path_num_points=cand_n,
        path_valid=valid_path,
        path_s=path_s,
        path_version=o.cand_version.astype(np.int64),
        path_prior=np.where(valid_path, o.cand_prob, 0.0),
    )
