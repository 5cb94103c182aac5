"""The driving task as a Gymnasium environment: ``gymnasium.make("sim2d/Drive-v0", map="magic", route="train-0")``.

It runs the planners' closed loop without a planner: the world, the crowd,
the collision count and the episode's end are :class:`leader.driving.loop.WorldLoop`'s,
the reward is :mod:`leader.driving.reward`'s and the observation encodes
:func:`leader.driving.observe.observe`'s z, so a policy meets exactly
what the planners meet. ``reset(seed=s)`` on a route gives the world that
``Episode(scene, route, attention, drive, seed=s)`` gives.

Speed: the observation is computed in one compiled pass over the world's
arrays (:func:`state_features`, held to the bit by a test against
:func:`features` of z, its NumPy twin), and the environment keeps one
simulator per crowd across episodes (its map arrays take ~35 ms to build), so
a step costs little more than the world's own step (``bench/gym.py``).

Actions (``actions=``):

- ``"continuous"``: ``Box([-3], [3])``, the ego's acceleration [m/s^2]; the
  action cost is paid in proportion, ``ACTION_COST * |a| / ACCEL``
  (:func:`leader.driving.reward.accel_reward`).
- ``"discrete"``: ``Discrete(3)``, the planners' ACC, CUR, DEC (+3, 0, -3
  m/s^2) and their reward, float for float.

The episode ends as the closed loop's does: ``terminated`` when the ego is
within ``goal_tolerance`` of its route's end, ``truncated`` after
``max_steps`` decisions (:class:`leader.driving.loop.DriveConfig`). A
collision does not end it (the planners drive on too); it costs the
paper's collision penalty.

``info`` after a step: ``collisions`` (new ego-exo collisions of the step),
``at_fault_collisions`` (those of them at the ego's fault, :func:`leader.metrics.at_fault`),
``speed`` (after the step [m/s]), ``distance`` (driven in the step [m]),
``ego_xy`` (after the step [m]), ``accel`` [m/s^2] and ``action`` (the
planners' action it equals or is nearest to: ACC for ``a >= ACCEL / 2``, DEC
for ``a <= -ACCEL / 2``, else CUR), so :func:`leader.metrics.episode_metrics`
gives the protocol's metrics from ``reset``'s ``ego_xy`` and the steps'
``info``. ``reset``'s info: ``map``, ``route``, ``seed`` and ``ego_xy``.

Observation: a flat ``Box(-1, 1, (10 + N * (12 + 7 M),), float32)`` (N = 20
agent slots, M = 6 intentions: 1,090 values), in the spirit of highway-env's
Kinematics observation. Positions and velocities are relative to the ego, in
its frame (x ahead, y to its left); every value is divided by its scale and
clipped to [-1, 1]. With ``D = distance_scale`` (50 m), ``V = speed_scale``
(10 m/s), ``S = size_scale`` (5 m), ``R = route_scale`` (200 m) and the
look-ahead distances ``d_1..d_L`` (5, 10, 20 m; L = 3) of :class:`ObsConfig`:

========================  =====  ==========================================================
feature                   scale  what
========================  =====  ==========================================================
ego[0]                    V      ego speed [m/s]
ego[1]                    1      ego steering angle / its limit
ego[2]                    R      route left to drive [m]
ego[3]                    1      decisions taken / ``max_steps``
ego[4 + 2l], ego[5 + 2l]  D      the ego's route ``d_l`` ahead of it, x and y [m]
agent[0]                  1      presence: 1 where the slot holds an agent, else 0 (and the row is 0)
agent[1], agent[2]        D      position x, y [m]
agent[3], agent[4]        V      velocity minus the ego's, x and y [m/s]
agent[5], agent[6]        1      cos and sin of the heading relative to the ego's
agent[7], agent[8]        S      body length and width [m]
agent[9..11]              1      type one-hot: car, bike, pedestrian
path m: [0]               1      the agent's intention m exists (candidate path m is valid)
path m: [1 + 2l], [2 + 2l] D     the point ``d_l`` ahead of the agent on candidate path m, x and y [m]
========================  =====  ==========================================================

Agent rows follow the ego row, nearest agent first (ties by id: the
planners' slots); each agent row ends with its M path blocks of ``1 + 2 L``
values. Paths end where the simulator's do; a look-ahead beyond a path's end
is its last point.

Rendering: ``render_mode="rgb_array"`` gives an (H, W, 3) uint8 top-down
frame around the ego (matplotlib's Agg canvas, no window): lanes grey, the
route blue, agents' candidate paths thin, cars, bikes and pedestrians in
their colours, the ego red.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import gymnasium as gym
import numba
import numpy as np

from leader.driving import reward as reward_mod
from leader.driving.loop import DriveConfig, WorldLoop, crowd_config
from leader.observation import DrivingObs
from sim2d import paths as paths_mod
from sim2d import scene as scene_mod
from sim2d import world as world_mod

ENV_ID = "sim2d/Drive-v0"
"""The environment's Gymnasium id."""

ACTION_TYPES = ("continuous", "discrete")
EGO_FEATURES_BASE = 4
AGENT_FEATURES_BASE = 12


@dataclass(frozen=True)
class ObsConfig:
    """The observation's scales and look-ahead (the table in :mod:`leader.rl.env` says where each is used).

    Attributes:
        lookahead: distances ahead along the ego's route and each candidate path [m], increasing.
        distance_scale: positions are divided by this [m].
        speed_scale: speeds and relative velocities are divided by this [m/s].
        size_scale: body lengths and widths are divided by this [m].
        route_scale: the route left to drive is divided by this [m].
    """

    lookahead: tuple[float, ...] = (5.0, 10.0, 20.0)
    distance_scale: float = 50.0
    speed_scale: float = 10.0
    size_scale: float = 5.0
    route_scale: float = 200.0

    def __post_init__(self):
        look = tuple(float(d) for d in self.lookahead)
        if not look or min(look) < 0 or any(b <= a for a, b in zip(look, look[1:])):
            raise ValueError(f"ObsConfig.lookahead must be non-negative and increasing, not {self.lookahead!r}")
        object.__setattr__(self, "lookahead", look)
        for name in ("distance_scale", "speed_scale", "size_scale", "route_scale"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ObsConfig.{name} must be positive, not {getattr(self, name)!r}")

    def ego_dim(self) -> int:
        return EGO_FEATURES_BASE + 2 * len(self.lookahead)

    def agent_dim(self, num_intentions: int) -> int:
        return AGENT_FEATURES_BASE + num_intentions * (1 + 2 * len(self.lookahead))

    def size(self, num_slots: int, num_intentions: int) -> int:
        """Length of the observation vector."""
        return self.ego_dim() + num_slots * self.agent_dim(num_intentions)


def points_ahead(points: np.ndarray, num_points: np.ndarray, s: np.ndarray, dists: np.ndarray,
                 ds: float) -> np.ndarray:
    """Points ``dists`` ahead of arc length ``s`` along fixed-spacing paths.

    Args:
        points: (..., P, 2) path vertices, ``ds`` apart [m].
        num_points: (...) vertices in use (paths with fewer than 2 give zeros).
        s: (...) arc length to start from [m].
        dists: (L,) distances ahead [m].
        ds: vertex spacing [m].

    Returns:
        (..., L, 2) the points [m]; beyond a path's end its last vertex.
    """
    n = np.asarray(num_points)[..., None]
    last = np.maximum(n - 1, 1)
    f = np.clip((np.asarray(s)[..., None] + dists) / ds, 0.0, last)
    i0 = np.minimum(np.floor(f).astype(np.int64), last - 1)
    w = (f - i0)[..., None]
    p0 = np.take_along_axis(points, i0[..., None].repeat(2, axis=-1), axis=-2)
    p1 = np.take_along_axis(points, (i0 + 1)[..., None].repeat(2, axis=-1), axis=-2)
    return np.where((n >= 2)[..., None], (1.0 - w) * p0 + w * p1, 0.0)


def features(z: DrivingObs, config: ObsConfig, ds: float, v_max_steer: float, route_left: float,
             time_share: float, ego_steer: float) -> np.ndarray:
    """The observation vector of z (the table in :mod:`leader.rl.env`).

    Args:
        z: the planners' observation.
        config: scales and look-ahead.
        ds: vertex spacing of the paths [m].
        v_max_steer: the ego's steering limit [rad].
        route_left: route left to drive [m].
        time_share: decisions taken / the episode's limit.
        ego_steer: the ego's steering angle [rad].

    Returns:
        (config.size(N, M),) float32 in [-1, 1].
    """
    dist, speed, size = config.distance_scale, config.speed_scale, config.size_scale
    look = np.asarray(config.lookahead)
    c, s = math.cos(z.ego_heading), math.sin(z.ego_heading)
    origin = z.ego_xy

    def to_ego(xy):
        d = xy - origin
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)

    route_pts = points_ahead(z.ego_path, np.asarray(len(z.ego_path)), np.asarray(z.ego_s), look, ds)
    ego = np.concatenate([[z.ego_speed / speed, ego_steer / v_max_steer, route_left / config.route_scale,
                           time_share], (to_ego(route_pts) / dist).ravel()])

    valid = z.exo_valid
    n, m = z.path_valid.shape
    rel_xy = to_ego(z.exo_xy) / dist
    vel = z.exo_speed[:, None] * np.column_stack([np.cos(z.exo_heading), np.sin(z.exo_heading)])
    rel_v = vel - z.ego_speed * np.array([c, s])
    rel_v = np.column_stack([c * rel_v[:, 0] + s * rel_v[:, 1], -s * rel_v[:, 0] + c * rel_v[:, 1]]) / speed
    dh = z.exo_heading - z.ego_heading
    one_hot = (z.exo_type[:, None] == np.arange(3)[None, :]).astype(np.float64)
    path_ok = z.path_valid & valid[:, None]
    ahead = points_ahead(z.paths, np.where(path_ok, z.path_num_points, 0), z.path_s, look, ds)
    path_block = np.concatenate([path_ok[..., None].astype(np.float64),
                                 np.where(path_ok[..., None, None], to_ego(ahead) / dist, 0.0).reshape(n, m, -1)],
                                axis=-1).reshape(n, -1)
    agents = np.column_stack([np.ones(n), rel_xy, rel_v, np.cos(dh), np.sin(dh), z.exo_length[:, None] / size,
                              z.exo_width[:, None] / size, one_hot, path_block])
    agents = np.where(valid[:, None], agents, 0.0)
    return np.clip(np.concatenate([ego, agents.ravel()]), -1.0, 1.0).astype(np.float32)


@numba.njit(cache=True, nogil=True)
def _point_ahead(points, n, s, d, ds):
    # One point of points_ahead, in its operations and their order.
    if n < 2:
        return 0.0, 0.0
    last = max(n - 1, 1)
    f = (s + d) / ds
    if f < 0.0:
        f = 0.0
    elif f > last:
        f = float(last)
    i0 = min(int(math.floor(f)), last - 1)
    w = f - i0
    return ((1.0 - w) * points[i0, 0] + w * points[i0 + 1, 0], (1.0 - w) * points[i0, 1] + w * points[i0 + 1, 1])


@numba.njit(cache=True, nogil=True)
def _put(out, i, v):
    # Clipped to [-1, 1] as np.clip (NaN stays NaN), stored as float32.
    if v < -1.0:
        v = -1.0
    elif v > 1.0:
        v = 1.0
    out[i] = v


@numba.njit(cache=True, nogil=True)
def _features(ego, route, route_n, xy, speed, length, width, kind, cand_points, cand_n, sel, cos_h, sin_h, cos_dh,
              sin_dh, c, s, ego_steer, route_left, time_share, num_slots, look, ds, dist, vscale, size, steer_scale,
              route_scale, out):
    ox, oy = ego[world_mod.EGO_X], ego[world_mod.EGO_Y]
    ego_speed = ego[world_mod.EGO_SPEED]
    num_look = look.shape[0]
    m = cand_n.shape[1]
    _put(out, 0, ego_speed / vscale)
    _put(out, 1, ego_steer / steer_scale)
    _put(out, 2, route_left / route_scale)
    _put(out, 3, time_share)
    for l in range(num_look):
        px, py = _point_ahead(route, route_n, ego[world_mod.EGO_PROGRESS], look[l], ds)
        dx, dy = px - ox, py - oy
        _put(out, 4 + 2 * l, (c * dx + s * dy) / dist)
        _put(out, 5 + 2 * l, (-s * dx + c * dy) / dist)
    base = 4 + 2 * num_look
    row = 12 + m * (1 + 2 * num_look)
    out[base:base + num_slots * row] = 0.0
    for j in range(sel.shape[0]):
        a = sel[j]
        usable = False
        for k in range(m):
            usable = usable or cand_n[a, k] >= 2
        if not usable:  # no candidate path: the planners' z leaves the agent out, so does the observation
            continue
        o = base + j * row
        x, y = xy[a, 0], xy[a, 1]
        dx, dy = x - ox, y - oy
        out[o] = 1.0
        _put(out, o + 1, (c * dx + s * dy) / dist)
        _put(out, o + 2, (-s * dx + c * dy) / dist)
        rvx = speed[a] * cos_h[j] - ego_speed * c
        rvy = speed[a] * sin_h[j] - ego_speed * s
        _put(out, o + 3, (c * rvx + s * rvy) / vscale)
        _put(out, o + 4, (-s * rvx + c * rvy) / vscale)
        _put(out, o + 5, cos_dh[j])
        _put(out, o + 6, sin_dh[j])
        _put(out, o + 7, length[a] / size)
        _put(out, o + 8, width[a] / size)
        if 0 <= kind[a] < 3:
            out[o + 9 + kind[a]] = 1.0
        for k in range(m):
            n = cand_n[a, k]
            if n < 2:
                continue
            q = o + 12 + k * (1 + 2 * num_look)
            out[q] = 1.0
            path = cand_points[a, k]
            sk, _ = paths_mod.path_project(path, n, ds, x, y, 0.0, 0.0, (n - 1) * ds)
            for l in range(num_look):
                px, py = _point_ahead(path, n, sk, look[l], ds)
                dx, dy = px - ox, py - oy
                _put(out, q + 1 + 2 * l, (c * dx + s * dy) / dist)
                _put(out, q + 2 + 2 * l, (-s * dx + c * dy) / dist)


@numba.njit(cache=True, nogil=True)
def _nearest(ego_x, ego_y, xy, valid, agent_id, num_slots):
    # sim2d.observe.nearest compiled: nearest first, ties by id (np.lexsort's order: a stable sort by id,
    # then a stable sort by distance), the distances by the same np.hypot.
    slots = np.flatnonzero(valid)
    d = np.hypot(xy[slots, 0] - ego_x, xy[slots, 1] - ego_y)
    by_id = np.argsort(agent_id[slots], kind="mergesort")
    order = by_id[np.argsort(d[by_id], kind="mergesort")]
    return slots[order[:num_slots]]


def state_features(state: world_mod.WorldState, config: ObsConfig, ds: float, v_max_steer: float, route_left: float,
                   time_share: float, num_slots: int) -> np.ndarray:
    """:func:`features` of the z that :func:`leader.driving.observe.observe` makes of ``state``, value for value.

    The same numbers, without building z: the agents' slots are sim2d's
    (:func:`sim2d.observe.nearest`, compiled), the cosines and sines are
    NumPy's as in :func:`features`, and the rest is one compiled pass over the
    world's arrays (a test holds the two to the same float32 bits).

    Args:
        state: the world state.
        config, ds, v_max_steer, route_left, time_share: as :func:`features`.
        num_slots: N, the agent slots.

    Returns:
        (config.size(N, M),) float32 in [-1, 1].
    """
    exo, ego = state.exo, state.ego
    if num_slots < 1:
        raise ValueError(f"state_features: num_slots must be at least 1, not {num_slots!r}")
    sel = _nearest(float(ego[world_mod.EGO_X]), float(ego[world_mod.EGO_Y]), exo.xy, exo.valid, exo.agent_id,
                   int(num_slots))
    heading = exo.heading[sel]
    ego_heading = float(ego[world_mod.EGO_HEADING])
    dh = heading - ego_heading
    m = exo.cand_n.shape[1]
    out = np.empty(config.size(num_slots, m), dtype=np.float32)
    _features(ego, state.route, int(state.route_n), exo.xy, exo.speed, exo.length, exo.width, exo.kind,
              exo.cand_points, exo.cand_n, sel, np.cos(heading), np.sin(heading), np.cos(dh), np.sin(dh),
              math.cos(ego_heading), math.sin(ego_heading), float(ego[world_mod.EGO_STEER]), float(route_left),
              float(time_share), int(num_slots), np.asarray(config.lookahead, dtype=np.float64), float(ds),
              config.distance_scale, config.speed_scale, config.size_scale, float(v_max_steer), config.route_scale,
              out)
    return out


def spaces(drive: DriveConfig, obs: ObsConfig, actions: str) -> tuple[gym.spaces.Box, gym.spaces.Space]:
    """The observation and action spaces of :class:`DriveEnv` with these settings (the module docstring)."""
    size = obs.size(drive.num_slots, drive.sim.max_candidates)
    observation = gym.spaces.Box(-1.0, 1.0, (size,), np.float32)
    if actions == "continuous":
        return observation, gym.spaces.Box(-reward_mod.ACCEL, reward_mod.ACCEL, (1,), np.float32)
    return observation, gym.spaces.Discrete(reward_mod.NUM_ACTIONS)


def nearest_action(accel: float) -> int:
    """The planners' action a continuous acceleration [m/s^2] equals or is nearest to (ACC, CUR or DEC)."""
    if accel >= reward_mod.ACCEL / 2:
        return reward_mod.ACC
    if accel <= -reward_mod.ACCEL / 2:
        return reward_mod.DEC
    return reward_mod.CUR


class DriveEnv(gym.Env):
    """One scene's routes as a Gymnasium environment (the module docstring gives spaces, reward and info).

    Args:
        map: a project map's name or a scene file's path (:func:`sim2d.scene.resolve_scene`), or a
            loaded :class:`sim2d.scene.Scene`.
        route: a route's name, its index within ``split``, or None for a route of ``split`` drawn
            at every reset (from the environment's generator).
        split: the routes ``route`` counts in, or draws from: ``train`` or ``test``.
        actions: ``"continuous"`` or ``"discrete"``.
        drive: the closed loop's settings (episode length, agent slots, the simulator).
        obs: the observation's scales and look-ahead.
        crowd: crowd settings merged onto each route's own (``CrowdConfig`` fields), or None for the
            route's own.
        render_mode: None or ``"rgb_array"``.
        render_size: the frame's width and height [px].
        render_window: the width of the frame's view [m].
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 3}

    def __init__(self, map: str | os.PathLike | scene_mod.Scene = "magic", route: str | int | None = None,
                 split: str = "train", actions: str = "continuous", drive: DriveConfig = DriveConfig(),
                 obs: ObsConfig = ObsConfig(), crowd: dict | None = None, render_mode: str | None = None,
                 render_size: int = 400, render_window: float = 80.0):
        if actions not in ACTION_TYPES:
            raise ValueError(f"actions must be one of {ACTION_TYPES}, not {actions!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', not {render_mode!r}")
        if not isinstance(drive, DriveConfig) or not isinstance(obs, ObsConfig):
            raise TypeError("drive must be a DriveConfig and obs an ObsConfig")
        self.scene = map if isinstance(map, scene_mod.Scene) else scene_mod.resolve_scene(map)
        self.split = split
        self.routes = self.scene.routes_for(split)
        if not self.routes:
            raise ValueError(f"scene {self.scene.name!r} has no {split!r} routes")
        self.fixed_route = None if route is None else self._route(route)
        self.actions, self.drive, self.obs_config, self.crowd = actions, drive, obs, crowd
        self.render_mode, self.render_size, self.render_window = render_mode, int(render_size), float(render_window)
        self.observation_space, self.action_space = spaces(drive, obs, actions)
        self.loop: WorldLoop | None = None
        self._lanes = None
        self._sims: dict = {}  # one simulator per crowd, reused by every episode (WorldLoop's ``sim``)

    def _route(self, key):
        if isinstance(key, (int, np.integer)) or (isinstance(key, str) and key.isdigit()):
            return self.scene.route(int(key), self.split)
        return self.scene.route(str(key))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new episode.

        Args:
            seed: the episode's seed, as ``Episode``'s (also reseeds the environment's generator);
                None: drawn from the generator.
            options: ``{"route": name or index}`` drives that route this episode.
        """
        super().reset(seed=seed)
        options = options or {}
        if "route" in options:
            route = self._route(options["route"])
        elif self.fixed_route is not None:
            route = self.fixed_route
        else:
            route = self.routes[int(self.np_random.integers(len(self.routes)))]
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        table = {**self.scene.crowd_for(route), **self.crowd} if self.crowd else None
        crowd = crowd_config(table or self.scene.crowd_for(route))
        sim = self._sims.get(crowd)
        self.loop = WorldLoop(self.scene, route, self.drive, seed=episode_seed, crowd=table, sim=sim)
        self._sims[crowd] = self.loop.sim
        info = dict(map=self.scene.name, route=route.name, seed=episode_seed, ego_xy=self.loop.ego_xy)
        return self._observe(), info

    def step(self, action):
        loop = self.loop
        if loop is None or loop.done:
            raise RuntimeError("call reset() first: the episode is over" if loop else "call reset() first")
        if self.actions == "discrete":
            planner_action = int(action)
            if not 0 <= planner_action < reward_mod.NUM_ACTIONS:
                raise ValueError(f"a discrete action is 0, 1 or 2 (ACC, CUR, DEC), not {action!r}")
            accel = reward_mod.acceleration(planner_action)
        else:
            accel = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0],
                                  -reward_mod.ACCEL, reward_mod.ACCEL))
            if not math.isfinite(accel):
                raise ValueError(f"a continuous action is a finite acceleration, not {action!r}")
            planner_action = nearest_action(accel)
        before = loop.ego_xy
        collisions, speed = loop.advance(accel)
        v_max = self.drive.sim.ego_v_max
        if self.actions == "discrete":
            r = reward_mod.reward(speed, v_max, planner_action, collisions > 0)
        else:
            r = reward_mod.accel_reward(speed, v_max, accel, collisions > 0)
        after = loop.ego_xy
        info = dict(collisions=collisions, at_fault_collisions=loop.at_fault_collisions, speed=speed,
                    distance=float(np.hypot(*(after - before))), ego_xy=after,
                    accel=accel, action=planner_action)
        terminated = loop.done and loop.at_goal
        truncated = loop.done and not terminated
        return self._observe(), float(r), bool(terminated), bool(truncated), info

    def _observe(self) -> np.ndarray:
        loop = self.loop
        route_left = loop.route_length - float(loop.state.ego[world_mod.EGO_PROGRESS])
        return state_features(loop.state, self.obs_config, self.drive.sim.ds, self.drive.sim.ego_max_steer,
                              route_left, loop.num_steps / self.drive.max_steps, self.drive.num_slots)

    def observation_z(self) -> DrivingObs:
        """The planners' observation z of the current state (what the observation vector encodes)."""
        if self.loop is None:
            raise RuntimeError("call reset() first")
        return self.loop.observe()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self.loop is None:
            raise RuntimeError("call reset() before render()")
        if self._lanes is None:
            self._lanes = _lane_lines(self.scene.lane_graph())
        return _frame(self.loop.state, self.observation_z(), self._lanes, self.render_size, self.render_window)


def _lane_lines(graph) -> tuple[list[np.ndarray], np.ndarray]:
    a = graph.arrays
    lines = [a.points[a.lane_start[i]:a.lane_start[i + 1]] for i in range(a.num_lanes)]
    return lines, np.asarray(a.width, dtype=np.float64)


# Colours of the frame: cars, bikes, pedestrians; the ego.
_TYPE_COLOURS = ("#4c72b0", "#55a868", "#dd8452")
_EGO_COLOUR = "#c44e52"


def _boxes(xy: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """(K, 4, 2) corners of oriented boxes [m]."""
    c, s = np.cos(heading), np.sin(heading)
    corners = np.array([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]])
    lx = corners[None, :, 0] * length[:, None]
    wy = corners[None, :, 1] * width[:, None]
    return np.stack([xy[:, None, 0] + c[:, None] * lx - s[:, None] * wy,
                     xy[:, None, 1] + s[:, None] * lx + c[:, None] * wy], axis=-1)


def _frame(state: world_mod.WorldState, z: DrivingObs, lanes, size: int, window: float) -> np.ndarray:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection, PolyCollection
    from matplotlib.figure import Figure

    dpi = 100
    fig = Figure(figsize=(size / dpi, size / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    fig.patch.set_facecolor("#e9eae0")
    ax.set_axis_off()
    ego = state.ego
    cx, cy = float(ego[world_mod.EGO_X]), float(ego[world_mod.EGO_Y])
    half = window / 2
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(cy - half, cy + half)
    points_per_m = size / window * 72.0 / dpi
    lines, widths = lanes
    ax.add_collection(LineCollection(lines, colors="#b9bbb6", linewidths=widths * points_per_m, capstyle="butt",
                                    zorder=0))
    ax.plot(*state.route[: state.route_n].T, color="#8da0cb", lw=1.5, zorder=1)
    ok = z.path_valid & z.exo_valid[:, None]
    drawn = [z.paths[i, k, : z.path_num_points[i, k]] for i, k in zip(*np.nonzero(ok))]
    ax.add_collection(LineCollection(drawn, colors="#777777", linewidths=0.5, alpha=0.6, zorder=1))
    exo = state.exo
    on = np.flatnonzero(exo.valid)
    boxes = _boxes(exo.xy[on], exo.heading[on], exo.length[on], exo.width[on])
    colours = [_TYPE_COLOURS[int(k) % 3] for k in exo.kind[on]]
    ax.add_collection(PolyCollection(boxes, facecolors=colours, edgecolors="black", linewidths=0.3, zorder=2))
    ego_box = _boxes(np.array([[cx, cy]]), np.array([ego[world_mod.EGO_HEADING]]),
                     np.array([ego[world_mod.EGO_LENGTH]]), np.array([ego[world_mod.EGO_WIDTH]]))
    ax.add_collection(PolyCollection(ego_box, facecolors=_EGO_COLOUR, edgecolors="black", linewidths=0.5, zorder=3))
    canvas.draw()
    frame = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    return frame


def register() -> None:
    """Register :data:`ENV_ID` with Gymnasium (once)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="leader.rl.env:DriveEnv")

