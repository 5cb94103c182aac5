"""The driving POMDP of the paper's appendix C, as a model for the IS-DESPOT search.

State row (float64), ``STATE_DIM = EGO_DIM + NUM_SLOTS * EXO_DIM``:

- ego: x, y [m], heading [rad], speed [m/s], progress along the reference
  path [m], steering [rad], the collided flag, the step count (``E_*``);
- per exo slot ``i`` at ``EGO_DIM + i * EXO_DIM``: x, y, heading, speed,
  progress along its intention path [m], and the intention (the index of the
  candidate path it follows: the hidden part of the state) (``A_*``).

Data (``model_data``): the reference path, each slot's candidate paths, the
agents' bodies and types, the crowd's and GAMMA's parameter tables, the
model's own parameters, and scratch buffers. The data change every planning
step; their dtypes and dimensions never do.

Transition: the simulator's own motion kernels (:mod:`sim2d.motion`, which
:mod:`sim2d.world` steps with) on the hypothesised intentions: preferred
velocities by pursuit on each agent's path, GAMMA velocities against each
other and the ego (all pairs: at most 20 agents), controls with noise,
``num_substeps`` substeps of the ego's pure pursuit and the agents' bicycles,
exact box collisions after each. One cautious difference: an agent yields to
the ego only while the ego lies ahead of it (within the yield cone, 30 deg by
default), so an agent that crosses or merges keeps to its intention, and
which intention it has decides a collision. The transition noise is drawn
from the scenario's random number (a splitmix64 stream seeded by its bits),
so a step is deterministic given it.

Reward (paper, appendix C): ``-20 (v^2 + 0.5)`` on collision, and the
scenario ends; ``-0.1`` for ACC or DEC; ``(v - v_max) / v_max`` every step.
One addition in the planner's model only: a collision also charges the value
of standing still for ever, ``1 / (1 - gamma)`` (``MP_TERMINAL``). A terminal
state drops the speed term of all later steps, so without it nudging a
stopped car at walking pace (-20 (0.5^2 + 0.5) = -15) beats waiting behind
it (about -1 per step, -20 discounted). The world's reward, which the metrics
sum, is the paper's.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sim2d import gamma, motion
from sim2d import crowd as crowd_mod

ACC, CUR, DEC = 0, 1, 2
NUM_ACTIONS = 3

E_X, E_Y, E_H, E_V, E_S, E_STEER, E_DONE, E_T = range(8)
EGO_DIM = 8
A_X, A_Y, A_H, A_V, A_S, A_INTENT = range(6)
EXO_DIM = 6

# Model parameters (the last data array).
(MP_ROUTE_N, MP_DS, MP_V_MAX, MP_ACCEL, MP_COLLISION, MP_COLLISION_BASE, MP_ACTION_COST, MP_NOISE,
 MP_OBS_RES, MP_HEADWAY, MP_STANDOFF, MP_CORRIDOR, MP_NUM_SLOTS, MP_YIELD_COS, MP_TERMINAL) = range(15)
NUM_MP = 15

# Data tuple positions.
(D_ROUTE, D_CAND, D_CAND_N, D_KIND, D_VALID, D_SEES_EGO, D_EGO_RESP, D_LENGTH, D_WIDTH, D_PREF, D_TYPES, D_GP,
 D_RESP, D_SP, D_EGO_SIZE, D_MP, D_XY, D_VEL, D_HEAD, D_PREFV, D_OUT, D_CTRL, D_HIT, D_EMPTY, D_SEES_NOW, D_SPEED,
 D_PROGRESS, D_INTENT, D_NOISE, D_PATH_DIR, D_PATH_OFF) = range(31)


def state_dim(num_slots: int) -> int:
    return EGO_DIM + num_slots * EXO_DIM


# ---------------------------------------------------------------- noise from one number
@numba.njit(cache=True, nogil=True)
def _splitmix(x):
    x = (x + np.uint64(0x9E3779B97F4A7C15)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    z = x
    z = ((z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    z = ((z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    return x, z ^ (z >> np.uint64(31))


@numba.njit(cache=True, nogil=True)
def _normal_pair(seed):
    """Two standard normals (Box-Muller) and the next seed."""
    seed, a = _splitmix(seed)
    seed, b = _splitmix(seed)
    u1 = (float(a >> np.uint64(11)) + 1.0) / 9007199254740993.0
    u2 = float(b >> np.uint64(11)) / 9007199254740992.0
    r = math.sqrt(-2.0 * math.log(u1))
    return seed, r * math.cos(2.0 * math.pi * u2), r * math.sin(2.0 * math.pi * u2)


# ---------------------------------------------------------------- the model functions
@numba.njit(cache=True, nogil=True)
def step(state, action, rand, data):
    route, cand, cand_n = data[D_ROUTE], data[D_CAND], data[D_CAND_N]
    kind, valid, sees_ego, ego_resp = data[D_KIND], data[D_VALID], data[D_SEES_EGO], data[D_EGO_RESP]
    length, width, pref_speed = data[D_LENGTH], data[D_WIDTH], data[D_PREF]
    types, gp, resp, sp, ego_size, mp = data[D_TYPES], data[D_GP], data[D_RESP], data[D_SP], data[D_EGO_SIZE], data[D_MP]
    xy, vel, head, prefv, out, ctrl, hit, empty = (data[D_XY], data[D_VEL], data[D_HEAD], data[D_PREFV],
                                                    data[D_OUT], data[D_CTRL], data[D_HIT], data[D_EMPTY])
    sees_now, speed, progress, intent = data[D_SEES_NOW], data[D_SPEED], data[D_PROGRESS], data[D_INTENT]
    noise, path_dir, path_off = data[D_NOISE], data[D_PATH_DIR], data[D_PATH_OFF]
    n = valid.shape[0]
    ds = mp[MP_DS]
    accel = mp[MP_ACCEL] if action == ACC else (-mp[MP_ACCEL] if action == DEC else 0.0)
    seed = np.uint64(int(rand * 9007199254740992.0))
    noise_on = mp[MP_NOISE] > 0.0
    yield_cone = mp[MP_YIELD_COS]
    for i in range(n):
        b = EGO_DIM + i * EXO_DIM
        xy[i, 0], xy[i, 1], head[i], speed[i] = state[b + A_X], state[b + A_Y], state[b + A_H], state[b + A_V]
        progress[i], intent[i] = state[b + A_S], int(state[b + A_INTENT])
        hit[i] = False
        n0 = 0.0
        n1 = 0.0
        if noise_on and valid[i]:
            seed, n0, n1 = _normal_pair(seed)
        noise[i, 0], noise[i, 1] = n0, n1
        # An agent yields to the ego when it sees it and the ego lies ahead of
        # it, within the yield cone; crossing and merging agents keep to their
        # intention (cos <= -1: every agent that sees the ego yields, as in sim2d).
        sees_now[i] = sees_ego[i]
        if sees_ego[i] and yield_cone > -1.0:
            dx, dy = state[E_X] - xy[i, 0], state[E_Y] - xy[i, 1]
            d = math.hypot(dx, dy)
            if d > 1e-9 and (dx * math.cos(head[i]) + dy * math.sin(head[i])) < yield_cone * d:
                sees_now[i] = False
    ego = state[:EGO_DIM]
    motion.choose_controls(xy, head, speed, kind, length, width, valid, sees_now, ego_resp, pref_speed, cand, cand_n,
                           intent, progress, ego, ego_size[0], ego_size[1], types, gp, resp, sp, ds, noise, empty,
                           empty, vel, prefv, path_dir, path_off, out, ctrl)
    hits = motion.advance(ego, ego_size[0], ego_size[1], accel, route, int(mp[MP_ROUTE_N]), xy, head, speed, kind,
                          length, width, valid, ctrl, types, sp, ds, hit)
    motion.update_progress(xy, speed, valid, cand, cand_n, intent, progress, sp, ds)
    for i in range(n):
        if valid[i]:
            b = EGO_DIM + i * EXO_DIM
            state[b + A_X], state[b + A_Y], state[b + A_H], state[b + A_V] = xy[i, 0], xy[i, 1], head[i], speed[i]
            state[b + A_S] = progress[i]
    state[E_T] += 1.0
    v = state[E_V]
    v_max = mp[MP_V_MAX]
    reward = (v - v_max) / v_max
    if action != CUR:
        reward -= mp[MP_ACTION_COST]
    collided = hits > 0
    if collided:
        state[E_DONE] = 1.0
        reward -= mp[MP_COLLISION] * (v * v + mp[MP_COLLISION_BASE]) + mp[MP_TERMINAL]
    return reward, _obs_key(state, valid, mp[MP_OBS_RES]), collided


@numba.njit(cache=True, nogil=True)
def _obs_key(state, valid, res):
    # What the ego sees, discretised: its own speed and progress, and every
    # agent's position. Equal keys share an observation branch in the tree.
    key = np.uint64(1469598103934665603)
    prime = np.uint64(1099511628211)
    key = (key ^ np.uint64(int(state[E_V] * 4.0) & 0xFFFF)) * prime
    key = (key ^ np.uint64(int(state[E_S] / res) & 0xFFFFF)) * prime
    for i in range(valid.shape[0]):
        if valid[i]:
            b = EGO_DIM + i * EXO_DIM
            key = (key ^ np.uint64(int(math.floor(state[b + A_X] / res)) & 0xFFFFF)) * prime
            key = (key ^ np.uint64(int(math.floor(state[b + A_Y] / res)) & 0xFFFFF)) * prime
    return np.int64(key & np.uint64(0x7FFFFFFFFFFFFFFF))


@numba.njit(cache=True, nogil=True)
def default_action(state, depth, rand, data):
    """Keep to the speed limit; brake for an agent that is, or will soon be, in the way.

    Extrapolates the ego and every agent at constant velocity over the next
    ``MP_HEADWAY`` seconds; an agent inside the ego's corridor ahead at any of
    those times means DEC. Acts only on what the ego observes (positions,
    headings, speeds), never on the intentions, so its rollouts are lower bounds.
    """
    valid, mp, ego_size = data[D_VALID], data[D_MP], data[D_EGO_SIZE]
    x, y, hd, v = state[E_X], state[E_Y], state[E_H], state[E_V]
    c, s = math.cos(hd), math.sin(hd)
    reach = 0.5 * ego_size[0] + mp[MP_STANDOFF]
    half = mp[MP_CORRIDOR]
    horizon = mp[MP_HEADWAY]
    blocked = False
    for i in range(valid.shape[0]):
        if not valid[i]:
            continue
        b = EGO_DIM + i * EXO_DIM
        dx, dy = state[b + A_X] - x, state[b + A_Y] - y
        if dx * dx + dy * dy > 2500.0:
            continue
        av = state[b + A_V]
        rvx = av * math.cos(state[b + A_H]) - v * c
        rvy = av * math.sin(state[b + A_H]) - v * s
        tau = 0.0
        while tau <= horizon + 1e-9:
            px, py = dx + rvx * tau, dy + rvy * tau
            ahead = c * px + s * py
            side = -s * px + c * py
            if -0.5 * ego_size[0] < ahead < reach + v * 0.5 and abs(side) < half:
                blocked = True
                break
            tau += 0.5
        if blocked:
            break
    if blocked:
        return DEC if v > 0.05 else CUR
    if v < mp[MP_V_MAX] - 1e-6:
        return ACC
    return CUR


@numba.njit(cache=True, nogil=True)
def upper_bound(state, depth, discount, data):
    """Drive at the speed limit as soon as possible, never collide, never pay for an action."""
    mp, sp = data[D_MP], data[D_SP]
    v_max = mp[MP_V_MAX]
    gain = mp[MP_ACCEL] * sp[motion.SP_DT]
    v = state[E_V]
    total = 0.0
    g = 1.0
    while v < v_max - 1e-9:
        v = min(v + gain, v_max)
        total += g * (v - v_max) / v_max
        g *= discount
    return total


# ---------------------------------------------------------------- data
# The reward's collision charge, COLLISION * (v^2 + COLLISION_BASE) (paper, appendix C).
COLLISION = 20.0
COLLISION_BASE = 0.5


def model_params(route_n: int, ds: float, v_max: float, *, accel: float = 3.0, collision: float = COLLISION,
                 collision_base: float = COLLISION_BASE, action_cost: float = 0.1, noise: bool = True, obs_res: float = 1.0,
                 headway: float = 3.0, standoff: float = 3.0, corridor: float = 2.0, num_slots: int = 20,
                 yield_cone_deg: float | None = 30.0, discount: float = 0.95) -> np.ndarray:
    """The model's parameters.

    Args:
        route_n: vertices of the reference path.
        ds: vertex spacing of all paths [m].
        v_max: the ego's speed limit [m/s].
        accel: size of ACC and DEC [m/s^2].
        collision, collision_base: the collision penalty is ``collision * (v^2 + collision_base)``.
        action_cost: the cost of ACC or DEC.
        noise: draw the transition noise.
        obs_res: grid of the discretised observation [m].
        headway, standoff, corridor: the default policy's look-ahead [s], gap [m]
            and half width of the ego's corridor [m].
        num_slots: exo slots N.
        yield_cone_deg: agents yield to the ego only when it lies within this
            angle of their heading [deg]; None: always (as in sim2d).
        discount: the planner's discount (sets the terminal value of a collision).
    """
    mp = np.zeros(NUM_MP)
    cone = -2.0 if yield_cone_deg is None else math.cos(math.radians(yield_cone_deg))
    mp[[MP_ROUTE_N, MP_DS, MP_V_MAX, MP_ACCEL, MP_COLLISION, MP_COLLISION_BASE, MP_ACTION_COST, MP_NOISE, MP_OBS_RES,
        MP_HEADWAY, MP_STANDOFF, MP_CORRIDOR, MP_NUM_SLOTS, MP_YIELD_COS]] = (
        route_n, ds, v_max, accel, collision, collision_base, action_cost, 1.0 if noise else 0.0, obs_res,
        headway, standoff, corridor, num_slots, cone)
    mp[MP_TERMINAL] = 1.0 / (1.0 - discount)
    return mp


def empty_data(num_slots: int, num_intentions: int, path_points: int, route_points: int) -> list:
    """A data list of the right dtypes and dimensions, zero-filled."""
    n, m, p = num_slots, num_intentions, path_points
    return [
        np.zeros((route_points, 2)),                   # D_ROUTE
        np.zeros((n, m, p, 2)),                        # D_CAND
        np.zeros((n, m), np.int64),                    # D_CAND_N
        np.zeros(n, np.int64),                         # D_KIND
        np.zeros(n, np.bool_),                         # D_VALID
        np.ones(n, np.bool_),                          # D_SEES_EGO
        np.ones(n),                                    # D_EGO_RESP
        np.ones(n),                                    # D_LENGTH
        np.ones(n),                                    # D_WIDTH
        np.zeros(n),                                   # D_PREF
        np.zeros((3, crowd_mod.NUM_TT)),               # D_TYPES
        np.zeros((3, gamma.NUM_PARAMS)),               # D_GP
        np.zeros((3, 3)),                              # D_RESP
        np.zeros(motion.NUM_SP),                       # D_SP
        np.zeros(2),                                   # D_EGO_SIZE
        np.zeros(NUM_MP),                              # D_MP
        np.zeros((n, 2)),                              # D_XY (scratch)
        np.zeros((n, 2)),                              # D_VEL
        np.zeros(n),                                   # D_HEAD
        np.zeros((n, 2)),                              # D_PREFV
        np.zeros((n, 2)),                              # D_OUT
        np.zeros((n, 2)),                              # D_CTRL
        np.zeros(n, np.bool_),                         # D_HIT
        np.zeros(0, np.int64),                         # D_EMPTY
        np.zeros(n, np.bool_),                         # D_SEES_NOW (scratch)
        np.zeros(n),                                   # D_SPEED
        np.zeros(n),                                   # D_PROGRESS
        np.zeros(n, np.int64),                         # D_INTENT
        np.zeros((n, 2)),                              # D_NOISE
        np.zeros((n, 2)),                              # D_PATH_DIR
        np.zeros(n),                                   # D_PATH_OFF
    ]
