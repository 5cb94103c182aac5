"""The driving POMDP of the paper's appendix C, as a model for the IS-DESPOT search.

State row (float64), ``state_dim(N) = EXO_START + N * EXO_DIM``:

- ego: the motion slots of :mod:`sim2d.layout` (``EGO_X`` .. ``EGO_STEER``:
  x, y [m], heading [rad], speed [m/s], progress along the reference path [m],
  steering [rad]), the same layout as the world's ego (whose box is here data);
- per exo slot ``i`` at ``EXO_START + i * EXO_DIM``: x, y, heading, speed,
  progress along its intention path [m], the intention (the index of the
  candidate path it follows) and the behaviour towards the ego (``BEHAVIOURS``:
  as the inputs say, by default attending and yielding fully; not attending;
  attending but yielding only ``Params.nonyield_share``) (``A_*``). The
  intention and the behaviour are the hidden part of the state.

Data (:class:`Data`, what the search passes to every call): ``inputs``
(:class:`Inputs`, read only) holds the reference path, each slot's candidate
paths, the agents' bodies and types, the crowd's and GAMMA's parameter
tables and the model's scalars (:class:`Params`); ``scratch``
(:class:`Scratch`) the buffers a step writes, whose contents mean nothing
between calls. The inputs change every planning step; their dtypes and
dimensions never do.

Transition: the simulator's own motion kernels (:mod:`sim2d.motion`, which
:mod:`sim2d.world` steps with) on the hypothesised intentions: preferred
velocities by pursuit on each agent's path, GAMMA velocities against each
other and the ego (all pairs: at most 20 agents), controls with noise,
``num_substeps`` substeps of the ego's pure pursuit and the agents' bicycles,
exact box collisions after each. Who yields to whom is the world's rule
(:func:`sim2d.motion.choose_controls`): an agent follows the ego when the ego
is ahead of it in its lane, whatever its behaviour; an agent ahead of the ego
on the ego's route takes none of the avoidance towards it; at conflicts the
hypothesised behaviour (``A_BEHAVIOUR``) decides. An optional cautious
difference (``yield_cone_deg``, off by default) lets agents yield at conflicts
only while the ego lies ahead of them. The transition noise is drawn
from the scenario's random number (a splitmix64 stream seeded by its bits),
so a step is deterministic given it.

Actions and reward: those of :mod:`leader.driving.reward` (paper, appendix
C): ``-20 (v^2 + 0.5)`` on collision, and the scenario ends; ``-0.1`` for ACC
or DEC; ``(v - v_max) / v_max`` every step. The one difference to the world's
reward, in the planner's model only: a collision also charges the value of
standing still for ever, ``1 / (1 - gamma)`` (``Params.terminal``). A terminal
state drops the speed term of all later steps, so without it nudging a
stopped car at walking pace (-20 (0.5^2 + 0.5) = -15) beats waiting behind
it (about -1 per step, -20 discounted). The world's reward, which the metrics
sum, is the paper's.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from leader.driving import reward as reward_mod
from leader.driving.reward import ACC, CUR, DEC, NUM_ACTIONS  # noqa: F401  (the model's actions)
from sim2d import gamma, layout, motion
from sim2d import crowd as crowd_mod

EXO_START = layout.EGO_MOTION_DIM
"""Slot of the first agent's entries in a state row (the ego's come first)."""
A_X, A_Y, A_H, A_V, A_S, A_INTENT, A_BEHAVIOUR = range(7)
EXO_DIM = 7

YIELDS, INATTENTIVE, NONYIELDING = range(3)
"""An agent's behaviour towards the ego (a state's ``A_BEHAVIOUR``): ``YIELDS`` as the inputs say
(``Inputs.sees_ego``, ``Inputs.ego_resp``: by default it attends and yields fully); ``INATTENTIVE``
does not see the ego (the crowd's ``p_inattentive``); ``NONYIELDING`` sees it and takes only
``Params.nonyield_share`` of the avoidance (the crowd's ``p_nonyielding``)."""
BEHAVIOURS = ("yields", "inattentive", "nonyielding")
NUM_BEHAVIOURS = 3


class Params(NamedTuple):
    """The model's scalars for one decision (:func:`model_params`)."""

    route_n: int
    """Vertices of the reference path."""
    ds: float
    """Vertex spacing of all paths [m]."""
    v_max: float
    """The ego's speed limit [m/s]."""
    noise: bool
    """Draw the transition noise."""
    obs_res: float
    """Grid of the discretised observation [m]."""
    headway: float
    """The default policy's look-ahead [s]."""
    standoff: float
    """The default policy's gap ahead of the ego [m]."""
    corridor: float
    """Half width of the ego's corridor in the default policy [m]."""
    yield_cos: float
    """Agents yield to the ego only when it lies within the angle of this cosine of their heading (< -1: always)."""
    terminal: float
    """The planner's own charge on a collision on top of the reward's: 1 / (1 - discount)."""
    nonyield_share: float
    """Share of the avoidance towards the ego that a ``NONYIELDING`` agent takes (the crowd's)."""
    front_margin: float
    """The model's collision test reaches this far beyond the ego's front [m]: a gap ahead under it
    counts as a collision, so the planner keeps it (its safety margin, as driving planners keep one;
    the world's test has none)."""
    light_rollouts: bool
    """Default-policy rollouts step a lighter crowd: each agent avoids the ego but no other agent
    (:func:`rollout`); the tree's own steps are always the full model."""


class Inputs(NamedTuple):
    """What the model reads (N slots, M candidates, P path vertices, R route vertices); never written."""

    route: np.ndarray
    """(R, 2) the ego's reference path (fixed spacing ``params.ds``) [m]."""
    cand_points: np.ndarray
    """(N, M, P, 2) each slot's candidate paths [m]."""
    cand_n: np.ndarray
    """(N, M) int64 valid vertices (0: no candidate)."""
    kind: np.ndarray
    """(N,) int64 agent type (0 car, 1 bike, 2 pedestrian)."""
    valid: np.ndarray
    """(N,) bool, the slot holds an agent with a candidate path."""
    sees_ego: np.ndarray
    """(N,) bool, the agent attends to the ego."""
    ego_resp: np.ndarray
    """(N,) share of the avoidance towards the ego."""
    length: np.ndarray
    """(N,) box length [m]."""
    width: np.ndarray
    """(N,) box width [m]."""
    pref_speed: np.ndarray
    """(N,) preferred speed [m/s]."""
    types: np.ndarray
    """(3, crowd.NUM_TT) the simulator's per-type table."""
    gp: np.ndarray
    """(3, gamma.NUM_PARAMS) GAMMA's per-type parameters."""
    resp: np.ndarray
    """(3, 3) GAMMA's responsibility shares."""
    sp: np.ndarray
    """(motion.NUM_SP,) the simulator's motion parameters."""
    ego_length: float
    """[m]"""
    ego_width: float
    """[m]"""
    params: Params


class Scratch(NamedTuple):
    """Buffers a step writes (N slots); their contents mean nothing between calls."""

    xy: np.ndarray
    """(N, 2)"""
    vel: np.ndarray
    """(N, 2)"""
    heading: np.ndarray
    """(N,)"""
    pref_vel: np.ndarray
    """(N, 2)"""
    vstar: np.ndarray
    """(N, 2)"""
    ctrl: np.ndarray
    """(N, 2)"""
    collided: np.ndarray
    """(N,) bool"""
    no_grid: np.ndarray
    """(0,) int64: no neighbour grid, the motion kernels test all pairs."""
    empty_grid: np.ndarray
    """(2,) int64 zeros: a neighbour grid of one empty bucket, in which no agent finds another
    (the light rollouts' crowd)."""
    sees_now: np.ndarray
    """(N,) bool"""
    resp_now: np.ndarray
    """(N,) each agent's share of the avoidance towards the ego under its behaviour"""
    speed: np.ndarray
    """(N,)"""
    progress: np.ndarray
    """(N,)"""
    intent: np.ndarray
    """(N,) int64"""
    noise: np.ndarray
    """(N, 2)"""
    path_dir: np.ndarray
    """(N, 2)"""
    path_off: np.ndarray
    """(N,)"""


class Data(NamedTuple):
    """The model's data: what it reads, and its scratch buffers."""

    inputs: Inputs
    scratch: Scratch


def state_dim(num_slots: int) -> int:
    """Length of a state row with ``num_slots`` exo slots [floats]."""
    return EXO_START + num_slots * EXO_DIM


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
    """One step of the driving POMDP (the search's ``step``; see :mod:`leader.despot.model`).

    Args:
        state: (state_dim(N),) float64 row, advanced in place.
        action: ACC, CUR or DEC (:mod:`leader.driving.reward`).
        rand: uniform in [0, 1): seeds the step's transition noise.
        data: :class:`Data` (its ``scratch`` is overwritten).

    Returns:
        (reward, observation key (int64), collided): the model's reward of
        :mod:`leader.driving.reward` plus ``params.terminal`` on a collision,
        which ends the scenario.
    """
    return _transition(state, action, rand, data, False)


@numba.njit(cache=True, nogil=True)
def rollout(state, depth, rand, prand, data, discount, rollout_depth):
    """The default policy's discounted return over at most ``rollout_depth`` steps (the search's
    ``rollout``; see :mod:`leader.despot.model`), and the steps it took.

    Without ``params.light_rollouts`` this is the search's own loop (``default_action``, then
    ``step``) bit for bit. With it each step's agents avoid the ego but not each other (GAMMA with
    no other agent as a neighbour: O(N) instead of O(N^2) per step); everything else (the ego, the
    paths, the noise, the bodies and the exact collision test) is the full model's. The return is
    then an estimate of the full model's, not equal to it.

    Args:
        state: (state_dim(N),) float64 row, overwritten.
        depth: the index of the rollout's first step from the root.
        rand, prand: the scenario's rows of the search's random tables (column ``depth + t``
            drives step t: its transition, its policy).
        data: :class:`Data`.
        discount: the search's per-step discount.
        rollout_depth: the most steps [steps].

    Returns:
        (discounted return [reward units], steps taken).
    """
    alone = data.inputs.params.light_rollouts
    value = 0.0
    scale = 1.0
    for t in range(rollout_depth):
        col = depth + t
        action = default_action(state, col, prand[col], data)
        reward, _, terminal = _transition(state, action, rand[col], data, alone)
        value += scale * reward
        scale *= discount
        if terminal:
            return value, t + 1
    return value, rollout_depth


def rollout_reuse(data: Data) -> bool:
    """Whether :func:`rollout` on ``data`` is the search's own loop bit for bit (without
    ``params.light_rollouts``), so that the search may carry rollouts on from parent to child
    (:attr:`leader.despot.model.Model.rollout_reuse`)."""
    return not data.inputs.params.light_rollouts


@numba.njit(cache=True, nogil=True)
def _transition(state, action, rand, data, alone):
    """One step (:func:`step`'s arguments and returns); with ``alone`` each agent avoids the ego
    but no other agent (an empty neighbour grid), as :func:`rollout`'s light crowd."""
    inp, tmp = data.inputs, data.scratch
    prm = inp.params
    valid = inp.valid
    xy, heading, speed, progress, intent = tmp.xy, tmp.heading, tmp.speed, tmp.progress, tmp.intent
    sees_now, resp_now, noise = tmp.sees_now, tmp.resp_now, tmp.noise
    n = valid.shape[0]
    accel = reward_mod.acceleration(action)
    seed = np.uint64(int(rand * 9007199254740992.0))
    for i in range(n):
        b = EXO_START + i * EXO_DIM
        xy[i, 0], xy[i, 1], heading[i], speed[i] = state[b + A_X], state[b + A_Y], state[b + A_H], state[b + A_V]
        progress[i], intent[i] = state[b + A_S], int(state[b + A_INTENT])
        tmp.collided[i] = False
        n0 = 0.0
        n1 = 0.0
        if prm.noise and valid[i]:
            seed, n0, n1 = _normal_pair(seed)
        noise[i, 0], noise[i, 1] = n0, n1
        # An agent yields to the ego when it sees it and the ego lies ahead of
        # it, within the yield cone; crossing and merging agents keep to their
        # intention (cos <= -1: every agent that sees the ego yields, as in sim2d).
        behaviour = int(state[b + A_BEHAVIOUR])
        sees_now[i] = inp.sees_ego[i] and behaviour != INATTENTIVE
        resp_now[i] = prm.nonyield_share if behaviour == NONYIELDING else inp.ego_resp[i]
        if sees_now[i] and prm.yield_cos > -1.0:
            dx, dy = state[layout.EGO_X] - xy[i, 0], state[layout.EGO_Y] - xy[i, 1]
            d = math.hypot(dx, dy)
            if d > 1e-9 and (dx * math.cos(heading[i]) + dy * math.sin(heading[i])) < prm.yield_cos * d:
                sees_now[i] = False
    ego = state[:EXO_START]
    grid = tmp.empty_grid if alone else tmp.no_grid
    motion.choose_controls(xy, heading, speed, inp.kind, inp.length, inp.width, valid, sees_now, resp_now,
                           inp.pref_speed, inp.cand_points, inp.cand_n, intent, progress, ego, inp.ego_length,
                           inp.ego_width, inp.route, prm.route_n, inp.types, inp.gp, inp.resp, inp.sp, prm.ds, noise, grid, tmp.no_grid,
                           tmp.vel, tmp.pref_vel, tmp.path_dir, tmp.path_off, tmp.vstar, tmp.ctrl)
    hits = motion.advance(ego, inp.ego_length, inp.ego_width, accel, inp.route, prm.route_n, xy, heading, speed,
                          inp.kind, inp.length, inp.width, valid, tmp.ctrl, inp.types, inp.sp, prm.ds, tmp.collided,
                          prm.front_margin)
    motion.update_progress(xy, speed, valid, inp.cand_points, inp.cand_n, intent, progress, inp.sp, prm.ds)
    for i in range(n):
        if valid[i]:
            b = EXO_START + i * EXO_DIM
            state[b + A_X], state[b + A_Y], state[b + A_H], state[b + A_V] = xy[i, 0], xy[i, 1], heading[i], speed[i]
            state[b + A_S] = progress[i]
    v = state[layout.EGO_SPEED]
    reward = reward_mod.driving_reward(v, prm.v_max, action)
    collided = hits > 0
    if collided:
        # The paper's collision charge, plus the planner's own terminal value.
        reward -= reward_mod.collision_penalty(v) + prm.terminal
    return reward, _obs_key(state, valid, prm.obs_res), collided


@numba.njit(cache=True, nogil=True)
def _obs_key(state, valid, res):
    # What the ego sees, discretised: its own speed and progress, and every
    # agent's position. Equal keys share an observation branch in the tree.
    key = np.uint64(1469598103934665603)
    prime = np.uint64(1099511628211)
    key = (key ^ np.uint64(int(state[layout.EGO_SPEED] * 4.0) & 0xFFFF)) * prime
    key = (key ^ np.uint64(int(state[layout.EGO_PROGRESS] / res) & 0xFFFFF)) * prime
    for i in range(valid.shape[0]):
        if valid[i]:
            b = EXO_START + i * EXO_DIM
            key = (key ^ np.uint64(int(math.floor(state[b + A_X] / res)) & 0xFFFFF)) * prime
            key = (key ^ np.uint64(int(math.floor(state[b + A_Y] / res)) & 0xFFFFF)) * prime
    return np.int64(key & np.uint64(0x7FFFFFFFFFFFFFFF))


@numba.njit(cache=True, nogil=True)
def default_action(state, depth, rand, data):
    """Keep to the speed limit; brake for an agent that is, or will soon be, in the way.

    Extrapolates the ego and every agent at constant velocity over the next
    ``params.headway`` seconds; an agent inside the ego's corridor ahead at any
    of those times means DEC. Acts only on what the ego observes (positions,
    headings, speeds), never on the intentions, so its rollouts are lower bounds.

    Args:
        state: (state_dim(N),) float64 row (read only).
        depth: the step's index from the root (unused).
        rand: uniform in [0, 1) (unused: the policy is deterministic).
        data: :class:`Data`.

    Returns:
        ACC, CUR or DEC.
    """
    inp = data.inputs
    valid, prm = inp.valid, inp.params
    x, y, hd, v = state[layout.EGO_X], state[layout.EGO_Y], state[layout.EGO_HEADING], state[layout.EGO_SPEED]
    c, s = math.cos(hd), math.sin(hd)
    reach = 0.5 * inp.ego_length + prm.standoff
    half = prm.corridor
    horizon = prm.headway
    blocked = False
    for i in range(valid.shape[0]):
        if not valid[i]:
            continue
        b = EXO_START + i * EXO_DIM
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
            if -0.5 * inp.ego_length < ahead < reach + v * 0.5 and abs(side) < half:
                blocked = True
                break
            tau += 0.5
        if blocked:
            break
    if blocked:
        return DEC if v > 0.05 else CUR
    if v < prm.v_max - 1e-6:
        return ACC
    return CUR


@numba.njit(cache=True, nogil=True)
def upper_bound(state, depth, discount, data):
    """Drive at the speed limit as soon as possible, never collide, never pay for an action.

    Args:
        state: (state_dim(N),) float64 row (read only).
        depth: the state's depth from the root (unused).
        discount: the search's per-step discount, in (0, 1].
        data: :class:`Data`.

    Returns:
        The bound on the discounted return from ``state`` on [reward units].
    """
    inp = data.inputs
    v_max = inp.params.v_max
    gain = reward_mod.ACCEL * inp.sp[motion.SP_DT]
    v = state[layout.EGO_SPEED]
    total = 0.0
    g = 1.0
    while v < v_max - 1e-9:
        v = min(v + gain, v_max)
        total += g * (v - v_max) / v_max
        g *= discount
    return total


# ---------------------------------------------------------------- data
def model_params(route_n: int, ds: float, v_max: float, *, noise: bool = True, obs_res: float = 1.0,
                 headway: float = 3.0, standoff: float = 3.0, corridor: float = 2.0,
                 yield_cone_deg: float | None = None, discount: float = 0.95,
                 nonyield_share: float = 0.2, light_rollouts: bool = False, front_margin: float = 0.0) -> Params:
    """The model's scalars for one decision.

    Args:
        route_n: vertices of the reference path.
        ds: vertex spacing of all paths [m].
        v_max: the ego's speed limit [m/s].
        noise: draw the transition noise.
        obs_res: grid of the discretised observation [m].
        headway, standoff, corridor: the default policy's look-ahead [s], gap [m]
            and half width of the ego's corridor [m].
        yield_cone_deg: agents yield to the ego only when it lies within this
            angle of their heading [deg]; None: always (as in sim2d).
        discount: the planner's discount (sets the terminal value of a collision).
        nonyield_share: share of the avoidance towards the ego a ``NONYIELDING`` agent takes
            (the crowd's ``nonyielding_share``).
        light_rollouts: the default policy's rollouts step agents that avoid only the ego
            (:func:`rollout`).
        front_margin: the model's collision test reaches this far beyond the ego's front [m].
    """
    if not 0.0 <= front_margin <= 5.0:
        raise ValueError(f"model_params: front_margin must lie in [0, 5] m, not {front_margin!r}")
    if not 0.0 <= discount < 1.0:
        raise ValueError(f"model_params: discount must lie in [0, 1) for a finite terminal value, not {discount!r}")
    cone = -2.0 if yield_cone_deg is None else math.cos(math.radians(yield_cone_deg))
    return Params(route_n=int(route_n), ds=float(ds), v_max=float(v_max), noise=bool(noise), obs_res=float(obs_res),
                  headway=float(headway), standoff=float(standoff), corridor=float(corridor), yield_cos=float(cone),
                  terminal=1.0 / (1.0 - float(discount)), nonyield_share=float(nonyield_share),
                  light_rollouts=bool(light_rollouts), front_margin=float(front_margin))


def empty_data(num_slots: int, num_intentions: int, path_points: int, route_points: int) -> Data:
    """Data of the right dtypes and dimensions, zero-filled (every agent sees the ego, with full share)."""
    n, m, p = num_slots, num_intentions, path_points
    inputs = Inputs(
        route=np.zeros((route_points, 2)), cand_points=np.zeros((n, m, p, 2)), cand_n=np.zeros((n, m), np.int64),
        kind=np.zeros(n, np.int64), valid=np.zeros(n, np.bool_), sees_ego=np.ones(n, np.bool_),
        ego_resp=np.ones(n), length=np.ones(n), width=np.ones(n), pref_speed=np.zeros(n),
        types=np.zeros((3, crowd_mod.NUM_TT)), gp=np.zeros((3, gamma.NUM_PARAMS)), resp=np.zeros((3, 3)),
        sp=np.zeros(motion.NUM_SP), ego_length=0.0, ego_width=0.0, params=model_params(2, 1.0, 1.0))
    scratch = Scratch(
        xy=np.zeros((n, 2)), vel=np.zeros((n, 2)), heading=np.zeros(n), pref_vel=np.zeros((n, 2)),
        vstar=np.zeros((n, 2)), ctrl=np.zeros((n, 2)), collided=np.zeros(n, np.bool_),
        no_grid=np.zeros(0, np.int64), empty_grid=np.zeros(2, np.int64), sees_now=np.zeros(n, np.bool_),
        resp_now=np.ones(n), speed=np.zeros(n),
        progress=np.zeros(n),
        intent=np.zeros(n, np.int64), noise=np.zeros((n, 2)), path_dir=np.zeros((n, 2)), path_off=np.zeros(n))
    return Data(inputs, scratch)
