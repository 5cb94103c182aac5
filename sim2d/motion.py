"""One step of motion for the ego and a set of agents: the part of the world step the planner shares.

The world (:mod:`sim2d.world`) and the planner's driving model
(``leader.driving.model``) both call these kernels, in this order, so that a
model step with the true intentions and no noise is a world step:

1. :func:`choose_controls`: every agent's preferred velocity by pursuit on the
   path of its intention, the GAMMA velocity against its neighbours and the
   ego (keeping to a band around its path when ``sp[SP_KEEP_TO_PATHS]``), and
   the controls that track it, with the caller's noise;
2. :func:`advance`: ``num_substeps`` substeps of the ego (pure pursuit on its
   route, the caller's acceleration) and the agents (bicycles, or holonomic
   pedestrians), with exact box collisions after each;
3. :func:`update_progress`: every agent's arc length along its path.

Arrays (n agents, M candidates, P path vertices): ``xy`` (n, 2) [m],
``heading``, ``speed`` (n,) [rad], [m/s], ``kind`` (n,) int64, ``length``,
``width``, ``pref_speed``, ``ego_resp``, ``progress`` (n,), ``valid``,
``sees_ego`` (n,) bool, ``cand_points`` (n, M, P, 2), ``cand_n`` (n, M) int64,
``intent`` (n,) int64 (which candidate each agent follows), ``noise`` (n, 2)
standard normals. ``ego`` is an ego vector (:mod:`sim2d.layout`): the kernels
read and write its first ``EGO_MOTION_DIM`` slots (x, y, heading, speed,
progress, steer) and no others.
``types``, ``gp``, ``resp``, ``sp`` are the simulator's parameter tables.
Neighbours come from the grid in ``bucket_start`` / ``items``; pass empty
arrays (shape (0,)) to test all pairs (the planner's 20 agents).
"""

from __future__ import annotations

import math

import numba

from sim2d import collision, gamma, kinematics, paths
from sim2d import crowd as crowd_mod
from sim2d.layout import EGO_HEADING, EGO_PROGRESS, EGO_SPEED, EGO_STEER, EGO_X, EGO_Y

# Entries of the simulator's motion parameter vector ``sp``.
(SP_DT, SP_SUBSTEPS, SP_V_MAX, SP_WHEELBASE, SP_MAX_STEER, SP_LOOK_MIN, SP_LOOK_GAIN, SP_MARGIN, SP_CELL, SP_PURSUIT,
 SP_EGO_MARGIN, SP_KEEP_TO_PATHS) = range(12)
NUM_SP = 12


@numba.njit(cache=True, nogil=True)
def choose_controls(xy, heading, speed, kind, length, width, valid, sees_ego, ego_resp, pref_speed, cand_points,
                    cand_n, intent, progress, ego, ego_length, ego_width, route, route_n, types, gp, resp, sp, ds,
                    noise, bucket_start, items, vel, pref, path_dir, path_off, vstar, ctrl):
    """Controls ``ctrl`` (n, 2) of every valid agent for the coming step.

    Who yields to whom (``gamma.gamma_velocities_on_paths``): a vehicle follows whoever is ahead of
    it on its own path and in its lane (the ego included, whatever its attention), taking the whole
    avoidance, and a leader takes none towards its follower (the ego's leaders are those ahead on its
    ``route`` (R, 2), ``route_n`` vertices); at conflicts (crossings, merges, cut-ins before they are
    in the lane) the crowd's attention and shares apply.

    ``vel``, ``pref``, ``path_dir``, ``vstar`` (n, 2) and ``path_off`` (n,) are
    scratch buffers.
    """
    n = valid.shape[0]
    dt = sp[SP_DT]
    for i in range(n):
        if not valid[i]:
            continue
        k = intent[i]
        c, s = math.cos(heading[i]), math.sin(heading[i])
        vel[i, 0], vel[i, 1] = speed[i] * c, speed[i] * s
        pts, num = cand_points[i, k], cand_n[i, k]
        pref[i, 0], pref[i, 1] = paths.pursuit_velocity(
            pts, num, ds, progress[i], xy[i, 0], xy[i, 1], types[kind[i], crowd_mod.TT_LOOKAHEAD], pref_speed[i])
        s_here, path_off[i] = paths.path_project(pts, num, ds, xy[i, 0], xy[i, 1], progress[i], 1.0, 1.0)
        _, _, ph = paths.path_point(pts, num, ds, s_here)
        path_dir[i, 0], path_dir[i, 1] = math.cos(ph), math.sin(ph)
    ev = ego[EGO_SPEED]
    eh = ego[EGO_HEADING]
    band_dir = path_dir if sp[SP_KEEP_TO_PATHS] > 0.5 else path_dir[:0]
    gamma.gamma_velocities_on_paths(
        xy, vel, heading, kind, length, width, pref, valid, sees_ego, ego_resp, ego[EGO_X], ego[EGO_Y],
        ev * math.cos(eh), ev * math.sin(eh), eh, ego_length, ego_width, gp, resp, sp[SP_MARGIN], sp[SP_EGO_MARGIN],
        dt, bucket_start, items, sp[SP_CELL], band_dir, path_off, cand_points, cand_n, intent,
        progress, ds, route, route_n, ego[EGO_PROGRESS], vstar)
    for i in range(n):
        if not valid[i]:
            continue
        t = kind[i]
        ctrl[i, 0], ctrl[i, 1] = kinematics.agent_controls(
            heading[i], speed[i], vstar[i, 0], vstar[i, 1], types[t, crowd_mod.TT_HOLONOMIC] > 0.5,
            types[t, crowd_mod.TT_WHEELBASE], types[t, crowd_mod.TT_MAX_STEER], types[t, crowd_mod.TT_MAX_ACCEL],
            types[t, crowd_mod.TT_MAX_DECEL], sp[SP_PURSUIT], noise[i, 0], noise[i, 1],
            types[t, crowd_mod.TT_SIGMA0], types[t, crowd_mod.TT_SIGMA1], dt)


@numba.njit(cache=True, nogil=True)
def advance(ego, ego_length, ego_width, accel, route, route_n, xy, heading, speed, kind, length, width, valid, ctrl,
            types, sp, ds, collided, front_margin):
    """Move the ego and the agents through one step's substeps.

    ``collided`` (n,) bool is set for every agent that overlaps the ego after
    any substep (never cleared here). The ego's box for this test reaches
    ``front_margin`` [m] beyond its front (the world: 0; the planner's model:
    its safety margin ahead). Returns the number of (substep, agent) contacts.
    """
    shift = 0.5 * front_margin
    n = valid.shape[0]
    num_sub = int(sp[SP_SUBSTEPS])
    h = sp[SP_DT] / num_sub
    hits = 0
    for _ in range(num_sub):
        (ego[EGO_X], ego[EGO_Y], ego[EGO_HEADING], ego[EGO_SPEED], ego[EGO_PROGRESS],
         ego[EGO_STEER]) = kinematics.ego_step(ego[EGO_X], ego[EGO_Y], ego[EGO_HEADING], ego[EGO_SPEED],
                                               ego[EGO_PROGRESS], accel, route, route_n, ds, sp[SP_WHEELBASE],
                                               sp[SP_V_MAX], sp[SP_MAX_STEER], sp[SP_LOOK_MIN], sp[SP_LOOK_GAIN], h)
        for i in range(n):
            if not valid[i]:
                continue
            t = kind[i]
            xy[i, 0], xy[i, 1], heading[i], speed[i] = kinematics.agent_advance(
                xy[i, 0], xy[i, 1], heading[i], speed[i], ctrl[i, 0], ctrl[i, 1],
                types[t, crowd_mod.TT_HOLONOMIC] > 0.5, types[t, crowd_mod.TT_WHEELBASE],
                types[t, crowd_mod.TT_V_MAX], h)
        eh = ego[EGO_HEADING]
        hits += collision.ego_hits(ego[EGO_X] + shift * math.cos(eh), ego[EGO_Y] + shift * math.sin(eh), eh,
                                   ego_length + front_margin, ego_width, xy, heading, length, width, valid, collided)
    return hits


@numba.njit(cache=True, nogil=True)
def update_progress(xy, speed, valid, cand_points, cand_n, intent, progress, sp, ds):
    """Every valid agent's arc length along the path of its intention, after the step."""
    dt = sp[SP_DT]
    for i in range(valid.shape[0]):
        if valid[i]:
            k = intent[i]
            progress[i], _ = paths.path_project(cand_points[i, k], cand_n[i, k], ds, xy[i, 0], xy[i, 1],
                                                progress[i], 2.0, speed[i] * dt + 3.0)
