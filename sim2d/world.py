"""The world: the ego and the crowd on a map, stepped by a pure function.

State is a tree of ``NamedTuple``s of arrays (:class:`WorldState`, with the
crowd in :class:`ExoState`): fixed capacity, a ``valid`` mask, no per-agent
objects. NamedTuples rather than frozen dataclasses because numba takes them
as they are, so one kernel call steps everything with no packing.

    sim = Simulator(graph, SimConfig(), CrowdConfig.from_table(scene.crowd_for(route)))
    rng = make_streams(route.seed)
    state = sim.reset(scene.route_path(route), rng)
    state = sim.step(state, ego_accel=3.0, rng=rng)      # pure: a new state
    sim.step_inplace(state, 0.0, rng)                      # fast path: updates state's arrays

A step lasts ``dt`` = 1/3 s: every agent picks a velocity (:mod:`sim2d.gamma`,
against its neighbours and the ego), turns it into controls with noise
(:mod:`sim2d.kinematics`), and all move in ``num_substeps`` substeps, the ego
by pure pursuit on its route with the caller's acceleration; ego-exo
collisions are tested exactly after every substep (:mod:`sim2d.collision`);
then the crowd manager (:mod:`sim2d.crowd`) removes, re-plans and spawns.
The motion part is :mod:`sim2d.motion`, which the planner's model shares.

Randomness: :func:`make_streams` spawns three generators from one
``numpy.random.SeedSequence``: ``world`` (the crowd at reset), ``crowd``
(spawning and intention choices while running), ``noise`` (transition noise).
Each step draws a fixed number of values from each, so one seed gives
bit-identical runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numba
import numpy as np

from sim2d import crowd as crowd_mod, gamma, intentions, motion, paths, spatial
from sim2d.crowd import CrowdConfig
# Entries of the motion parameter vector, defined with the kernels that read it.
from sim2d.motion import (SP_CELL, SP_DT, SP_EGO_MARGIN, SP_KEEP_TO_PATHS, SP_LOOK_GAIN,  # noqa: F401
                          SP_LOOK_MIN, SP_MARGIN, SP_MAX_STEER, SP_PURSUIT, SP_SUBSTEPS, SP_V_MAX, SP_WHEELBASE)

# Slots of the ego vector and the counters, defined once for the world, the kernels and the planner.
from sim2d.layout import (C_COLLISIONS, C_HITS_NOW, C_NEXT_ID, C_STEP, EGO_DIM, EGO_HEADING,  # noqa: F401
                          EGO_LENGTH, EGO_MOTION_DIM, EGO_PROGRESS, EGO_SPEED, EGO_STEER, EGO_WIDTH, EGO_X, EGO_Y,
                          NUM_COUNTERS)


@dataclass(frozen=True)
class SimConfig:
    """Simulator settings: time, paths, the ego, agent bodies and noise, GAMMA."""

    dt: float = 1.0 / 3.0
    """Step [s]."""
    num_substeps: int = 3
    """Integration substeps per step (collisions are tested after each)."""
    ds: float = paths.DS
    """Vertex spacing of all paths [m]."""
    path_points: int = paths.P_MAX
    """Vertices per candidate path (P): paths reach (P - 1) * ds."""
    max_candidates: int = 6
    """Candidate paths (intentions) per agent (M)."""
    replan_distance: float = 25.0
    """Re-plan an agent when less than this is left of its path [m]."""
    change_length: float = 12.0
    """Length of a lane change [m]."""
    max_cross: float = 30.0
    """Widest road a pedestrian crosses [m]."""
    min_path: float = 10.0
    """Agents are only spawned where their first path is at least this long [m]."""
    ego_v_max: float = 6.0
    """Ego speed limit [m/s]."""
    ego_length: float = 4.5
    """[m]"""
    ego_width: float = 1.8
    """[m]"""
    ego_wheelbase: float = 2.7
    """[m]"""
    ego_max_steer: float = 0.6
    """[rad]"""
    ego_lookahead_min: float = 4.0
    """Pure-pursuit look-ahead at low speed [m] ..."""
    ego_lookahead_gain: float = 0.8
    """... and per m/s of speed [s]."""
    agent_length: tuple[float, float, float] = (4.5, 1.8, 0.5)
    """Box length of a car, a bike, a pedestrian [m]."""
    agent_width: tuple[float, float, float] = (1.8, 0.6, 0.5)
    """Box width [m]."""
    agent_wheelbase: tuple[float, float, float] = (2.7, 1.1, 0.5)
    """[m] (pedestrians are holonomic; unused)."""
    agent_max_steer: tuple[float, float, float] = (0.6, 0.7, 1.5)
    """[rad]"""
    agent_max_accel: tuple[float, float, float] = (3.0, 2.0, 1.5)
    """[m/s^2]"""
    agent_max_decel: tuple[float, float, float] = (6.0, 4.0, 3.0)
    """[m/s^2]"""
    agent_lookahead: tuple[float, float, float] = (5.0, 3.0, 1.5)
    """The preferred velocity points at the path this far ahead [m]."""
    pursuit_time: float = 1.0
    """Vehicles steer towards the point this long ahead along their chosen velocity [s]."""
    sigma_accel: tuple[float, float, float] = (0.3, 0.3, 0.05)
    """Noise on acceleration [m/s^2] (pedestrians: on each velocity component [m/s])."""
    sigma_steer: tuple[float, float, float] = (0.02, 0.03, 0.0)
    """Noise on steering [rad]."""
    max_spawn_per_step: int = 16
    """Spawn attempts per step."""
    keep_to_paths: bool = True
    """Agents keep to a band around their path (``gamma.gamma_velocities_on_paths``); without
    it, jams shove cars metres off the road (measured in the soak test)."""
    gamma: gamma.GammaConfig = field(default_factory=gamma.GammaConfig)
    """ORCA / GAMMA parameters."""

    def __post_init__(self):
        for name in ("dt", "ds", "replan_distance", "change_length", "max_cross", "ego_v_max", "ego_length",
                     "ego_width", "ego_wheelbase", "ego_max_steer", "ego_lookahead_min", "pursuit_time"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SimConfig.{name} must be positive, not {getattr(self, name)!r}")
        if self.num_substeps < 1 or self.max_candidates < 1 or self.max_spawn_per_step < 0:
            raise ValueError("SimConfig: num_substeps and max_candidates must be >= 1, max_spawn_per_step >= 0, not "
                             f"{self.num_substeps!r}, {self.max_candidates!r}, {self.max_spawn_per_step!r}")
        if self.path_points < 8:
            raise ValueError("SimConfig.path_points must be >= 8")
        if self.replan_distance >= self.path_length:
            raise ValueError("SimConfig.replan_distance must be shorter than the path length")
        for name in ("agent_length", "agent_width", "agent_wheelbase", "agent_max_steer", "agent_max_accel",
                     "agent_max_decel", "agent_lookahead", "sigma_accel", "sigma_steer"):
            v = getattr(self, name)
            if len(v) != 3 or min(v) < 0:
                raise ValueError(f"SimConfig.{name} must be three non-negative numbers")

    @property
    def path_length(self) -> float:
        """Length of a full candidate path [m]."""
        return paths.path_length(self.path_points, self.ds)


class ExoState(NamedTuple):
    """The crowd: N agent slots (capacity), M candidates, P path vertices, K path pieces.

    Attributes:
        valid: (N,) bool, the slot holds an agent.
        agent_id: (N,) int64, stable id of the agent in the slot (never reused).
        kind: (N,) int64, 0 car, 1 bike, 2 pedestrian.
        xy: (N, 2) box centre [m].
        heading: (N,) [rad].
        speed: (N,) [m/s].
        length, width: (N,) box [m].
        pref_speed: (N,) [m/s].
        progress: (N,) arc length along the true path [m].
        intent: (N,) int64, index of the true path among the candidates.
        cand_points: (N, M, P, 2) candidate paths (:mod:`sim2d.paths`; unused rows NaN).
        cand_n: (N, M) int64 valid vertices (0: no candidate).
        cand_kind: (N, M) int64 kind (:mod:`sim2d.intentions`; -1 none).
        cand_prob: (N, M) natural probability of each candidate.
        cand_version: (N,) int64, +1 whenever the agent's candidate set changes.
        piece_lane, piece_arc, piece_s, piece_dir: (N, K) pieces of the true path.
        stuck_time: (N,) time spent under the stuck speed, or off the path [s].
        is_final: (N,) bool, the true path cannot be extended.
        sees_ego: (N,) bool, attends to the ego.
        ego_resp: (N,) share of the avoidance towards the ego.
        collided: (N,) bool, overlapped the ego during the last step.
    """

    valid: np.ndarray
    agent_id: np.ndarray
    kind: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    length: np.ndarray
    width: np.ndarray
    pref_speed: np.ndarray
    progress: np.ndarray
    intent: np.ndarray
    cand_points: np.ndarray
    cand_n: np.ndarray
    cand_kind: np.ndarray
    cand_prob: np.ndarray
    cand_version: np.ndarray
    piece_lane: np.ndarray
    piece_arc: np.ndarray
    piece_s: np.ndarray
    piece_dir: np.ndarray
    stuck_time: np.ndarray
    is_final: np.ndarray
    sees_ego: np.ndarray
    ego_resp: np.ndarray
    collided: np.ndarray


class WorldState(NamedTuple):
    """Everything that changes, plus the episode's route.

    Attributes:
        ego: (EGO_DIM,) x, y [m], heading [rad], speed [m/s], progress along the route [m],
            steering [rad], length, width [m] (``EGO_*`` slots of :mod:`sim2d.layout`).
        route: (R, 2) the ego's reference path (fixed spacing ``ds``).
        route_n: valid vertices of ``route``.
        on_route: (L,) bool, lanes of the route (what counts as a cut-in).
        exo: the crowd.
        counters: (NUM_COUNTERS,) int64: steps done, next agent id, ego-exo collisions so far
            (agent-steps in contact), agents in contact in the last step (``C_*`` of :mod:`sim2d.layout`).
    """

    ego: np.ndarray
    route: np.ndarray
    route_n: int
    on_route: np.ndarray
    exo: ExoState
    counters: np.ndarray

    @property
    def ego_collided(self) -> bool:
        """The ego overlapped an agent during the last step."""
        return bool(self.counters[C_HITS_NOW] > 0)

    @property
    def collision_ids(self) -> np.ndarray:
        """Ids of the agents that overlapped the ego during the last step."""
        return self.exo.agent_id[self.exo.valid & self.exo.collided]


class MapArrays(NamedTuple):
    """A map compiled for the kernels: lanes, sidewalks, spawn spots."""

    points: np.ndarray
    arc: np.ndarray
    lane_start: np.ndarray
    length: np.ndarray
    is_junction: np.ndarray
    succ_start: np.ndarray
    succ: np.ndarray
    left: np.ndarray
    right: np.ndarray
    on_route: np.ndarray
    sw_points: np.ndarray
    sw_start: np.ndarray
    sw_side: np.ndarray
    sw_cross_t: np.ndarray
    sw_cross_w: np.ndarray
    sw_cross_v: np.ndarray
    veh_spawn: crowd_mod.SpawnGrid
    ped_spawn: crowd_mod.SpawnGrid


class Work(NamedTuple):
    """Scratch buffers of one simulator (not state: contents are meaningless between calls)."""

    bucket_start: np.ndarray
    items: np.ndarray
    vel: np.ndarray
    pref: np.ndarray
    vstar: np.ndarray
    ctrl: np.ndarray
    path_dir: np.ndarray
    path_off: np.ndarray
    scratch: np.ndarray
    cand_points: np.ndarray
    cand_n: np.ndarray
    cand_kind: np.ndarray
    piece_lane: np.ndarray
    piece_arc: np.ndarray
    piece_s: np.ndarray
    piece_dir: np.ndarray


@dataclass(frozen=True)
class Streams:
    """The world's random streams (numpy Generators), spawned from one seed."""

    world: np.random.Generator
    crowd: np.random.Generator
    noise: np.random.Generator


def make_streams(seed: int | np.random.SeedSequence) -> Streams:
    """Three independent generators from one root ``SeedSequence``."""
    root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return Streams(*(np.random.default_rng(s) for s in root.spawn(3)))


def compile_map(graph, config: "SimConfig | None" = None) -> MapArrays:
    """A lane graph as kernel arrays, with sidewalks and spawn spots (setup time, shapely)."""
    config = SimConfig() if config is None else config
    a = graph.arrays
    sw = intentions.compile_sidewalks(graph, ds=config.ds, max_cross=config.max_cross)
    return MapArrays(a.points, a.arc, a.lane_start, a.length, a.is_junction, a.succ_start, a.succ, a.left, a.right,
                     np.zeros(graph.num_lanes, dtype=np.bool_), sw.points, sw.start, sw.side, sw.cross_t,
                     sw.cross_w, sw.cross_v, crowd_mod.lane_spawn_grid(graph), crowd_mod.sidewalk_spawn_grid(sw))


# ---------------------------------------------------------------- the step kernel
@numba.njit(cache=True, nogil=True)
def _step(ego, accel, route, route_n, exo, counters, net, types, gp, resp, sp, cp, noise, uniforms, num_tries, wk):
    ds = cp[crowd_mod.CP_DS]
    for i in range(exo.valid.shape[0]):
        exo.collided[i] = False
    spatial.grid_build(exo.xy, exo.valid, sp[SP_CELL], wk.bucket_start, wk.items)
    motion.choose_controls(exo.xy, exo.heading, exo.speed, exo.kind, exo.length, exo.width, exo.valid, exo.sees_ego,
                           exo.ego_resp, exo.pref_speed, exo.cand_points, exo.cand_n, exo.intent, exo.progress, ego,
                           ego[EGO_LENGTH], ego[EGO_WIDTH], route, route_n, types, gp, resp, sp, ds, noise, wk.bucket_start, wk.items,
                           wk.vel, wk.pref, wk.path_dir, wk.path_off, wk.vstar, wk.ctrl)
    motion.advance(ego, ego[EGO_LENGTH], ego[EGO_WIDTH], accel, route, route_n, exo.xy, exo.heading, exo.speed,
                   exo.kind, exo.length, exo.width, exo.valid, wk.ctrl, types, sp, ds, exo.collided, 0.0)
    motion.update_progress(exo.xy, exo.speed, exo.valid, exo.cand_points, exo.cand_n, exo.intent, exo.progress, sp, ds)
    num_hit = 0
    for i in range(exo.valid.shape[0]):
        if exo.valid[i] and exo.collided[i]:
            num_hit += 1
    counters[C_STEP] += 1
    counters[C_HITS_NOW] = num_hit
    counters[C_COLLISIONS] += num_hit
    crowd_mod.maintain(ego, exo, counters, net, types, cp, uniforms, num_tries, cp[crowd_mod.CP_INNER_RADIUS], wk)


# ---------------------------------------------------------------- the simulator
class Simulator:
    """The static part of a world (map, settings); states are passed in and out.

    Args:
        graph: the :class:`sim2d.lane_graph.LaneGraph`.
        config: simulator settings.
        crowd: crowd settings (a :class:`CrowdConfig` or a scene's crowd table).
    """

    def __init__(self, graph, config: SimConfig = SimConfig(), crowd: CrowdConfig | dict = CrowdConfig()):
        if not isinstance(crowd, CrowdConfig):
            crowd = CrowdConfig.from_table(crowd)
        self.graph = graph
        self.config = config
        self.crowd = crowd
        self.net = compile_map(graph, config)
        self.capacity = max(crowd.num_agents, 1)
        c = config
        self.types = np.zeros((3, crowd_mod.NUM_TT))
        t = self.types
        t[:, crowd_mod.TT_LENGTH] = c.agent_length
        t[:, crowd_mod.TT_WIDTH] = c.agent_width
        t[:, crowd_mod.TT_WHEELBASE] = c.agent_wheelbase
        t[:, crowd_mod.TT_MAX_STEER] = c.agent_max_steer
        t[:, crowd_mod.TT_MAX_ACCEL] = c.agent_max_accel
        t[:, crowd_mod.TT_MAX_DECEL] = c.agent_max_decel
        t[:, crowd_mod.TT_V_MAX] = c.gamma.max_speed
        t[:, crowd_mod.TT_PREF_SPEED] = (crowd.pref_speed_car, crowd.pref_speed_bike, crowd.pref_speed_pedestrian)
        t[:, crowd_mod.TT_LOOKAHEAD] = c.agent_lookahead
        t[:, crowd_mod.TT_SIGMA0] = c.sigma_accel
        t[:, crowd_mod.TT_SIGMA1] = c.sigma_steer
        t[:, crowd_mod.TT_HOLONOMIC] = (0.0, 0.0, 1.0)
        t[:, crowd_mod.TT_TARGET] = crowd.targets
        self.gp = c.gamma.type_params()
        self.resp = c.gamma.resp()
        self.sp = np.zeros(motion.NUM_SP)
        self.sp[[SP_DT, SP_SUBSTEPS, SP_V_MAX, SP_WHEELBASE, SP_MAX_STEER, SP_LOOK_MIN, SP_LOOK_GAIN, SP_MARGIN,
                 SP_CELL, SP_PURSUIT, SP_EGO_MARGIN, SP_KEEP_TO_PATHS]] = (
            c.dt, c.num_substeps, c.ego_v_max, c.ego_wheelbase, c.ego_max_steer, c.ego_lookahead_min,
            c.ego_lookahead_gain, c.gamma.margin, c.gamma.reach, c.pursuit_time, c.gamma.ego_margin,
            float(c.keep_to_paths))
        k = crowd
        self.cp = np.zeros(crowd_mod.NUM_CP)
        cp = self.cp
        cp[crowd_mod.CP_SPAWN_RADIUS] = k.spawn_radius
        cp[crowd_mod.CP_INNER_RADIUS] = k.spawn_inner_radius
        cp[crowd_mod.CP_REMOVE_RADIUS] = k.remove_radius
        cp[crowd_mod.CP_CLEARANCE] = k.clearance
        cp[crowd_mod.CP_EGO_CLEARANCE] = k.ego_clearance
        cp[crowd_mod.CP_P_TURN] = k.p_turn
        cp[crowd_mod.CP_P_LANE_CHANGE] = k.p_lane_change
        cp[crowd_mod.CP_P_CUT_IN] = k.p_cut_in
        cp[crowd_mod.CP_P_CROSS] = k.p_cross
        cp[crowd_mod.CP_P_INATTENTIVE] = k.p_inattentive
        cp[crowd_mod.CP_P_NONYIELDING] = k.p_nonyielding
        cp[crowd_mod.CP_NONYIELDING_SHARE] = k.nonyielding_share
        cp[crowd_mod.CP_STUCK_SPEED] = k.stuck_speed
        cp[crowd_mod.CP_STUCK_TIME] = k.stuck_time
        cp[crowd_mod.CP_SPREAD] = k.pref_speed_spread
        cp[crowd_mod.CP_REPLAN] = c.replan_distance
        cp[crowd_mod.CP_PATH_LENGTH] = c.path_length
        cp[crowd_mod.CP_CHANGE_LENGTH] = c.change_length
        cp[crowd_mod.CP_MAX_CROSS] = c.max_cross
        cp[crowd_mod.CP_DS] = c.ds
        cp[crowd_mod.CP_DT] = c.dt
        cp[crowd_mod.CP_MIN_PATH] = c.min_path
        cp[crowd_mod.CP_OFF_PATH] = k.off_path
        for a in (self.types, self.gp, self.resp, self.sp, self.cp):
            a.setflags(write=False)
        n, m, p = self.capacity, c.max_candidates, c.path_points
        kk = intentions.K_MAX
        self.work = Work(np.zeros(spatial.num_buckets_for(n) + 1, dtype=np.int64), np.zeros(n, dtype=np.int64),
                         np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2)),
                         np.zeros((n, 2)), np.zeros(n), intentions.work_buffer(), np.zeros((m, p, 2)), np.zeros(m, dtype=np.int64),
                         np.zeros(m, dtype=np.int64), np.zeros((m, kk), dtype=np.int64), np.zeros((m, kk)),
                         np.zeros((m, kk)), np.zeros((m, kk)))

    # -------------------------------------------------------------- episodes
    def route_buffer(self, route) -> tuple[np.ndarray, int]:
        """A route (a LanePath, a Polyline or (m, 2) points) as a fixed-spacing path."""
        pts = getattr(getattr(route, "polyline", route), "points", route)
        pts = np.asarray(pts, dtype=np.float64)
        length = float(np.hypot(*np.diff(pts, axis=0).T).sum())
        buf, n = paths.resample(pts, self.config.ds, int(length / self.config.ds) + 2)
        if n < 2:
            raise ValueError(f"the route is too short ({length:.1f} m)")
        return buf[:n].copy(), n

    def route_length(self, state: WorldState) -> float:
        """Length of the ego's route [m], in the units of its progress (:func:`sim2d.paths.path_length`)."""
        return paths.path_length(state.route_n, self.config.ds)

    def ego_remaining(self, state: WorldState) -> float:
        """Route left ahead of the ego [m]; past the end the ego drives straight on, off its route."""
        return self.route_length(state) - float(state.ego[EGO_PROGRESS])

    def reset(self, route, rng: Streams, *, ego_speed: float = 0.0) -> WorldState:
        """A new episode: the ego at the start of ``route``, the crowd placed around it.

        Args:
            route: the ego's reference path (a LanePath, e.g. ``scene.route_path(r)``,
                a Polyline, or (m, 2) points [m]).
            rng: the streams; reset draws from ``rng.world``.
            ego_speed: initial speed [m/s].
        """
        c = self.config
        buf, rn = self.route_buffer(route)
        x, y, h = paths.path_point(buf, rn, c.ds, 0.0)
        ego = np.zeros(EGO_DIM)
        ego[EGO_X], ego[EGO_Y], ego[EGO_HEADING] = x, y, h
        ego[EGO_SPEED] = min(max(ego_speed, 0.0), c.ego_v_max)
        ego[EGO_LENGTH], ego[EGO_WIDTH] = c.ego_length, c.ego_width
        on_route = np.zeros(self.graph.num_lanes, dtype=np.bool_)
        lanes = getattr(route, "lanes", ())
        on_route[list(lanes)] = True
        n, m, p, kk = self.capacity, c.max_candidates, c.path_points, intentions.K_MAX
        exo = ExoState(
            valid=np.zeros(n, dtype=np.bool_), agent_id=np.full(n, -1, dtype=np.int64),
            kind=np.zeros(n, dtype=np.int64), xy=np.zeros((n, 2)), heading=np.zeros(n), speed=np.zeros(n),
            length=np.ones(n), width=np.ones(n), pref_speed=np.zeros(n), progress=np.zeros(n),
            intent=np.zeros(n, dtype=np.int64), cand_points=np.full((n, m, p, 2), np.nan),
            cand_n=np.zeros((n, m), dtype=np.int64), cand_kind=np.full((n, m), -1, dtype=np.int64),
            cand_prob=np.zeros((n, m)), cand_version=np.zeros(n, dtype=np.int64),
            piece_lane=np.full((n, kk), -2, dtype=np.int64), piece_arc=np.zeros((n, kk)), piece_s=np.zeros((n, kk)),
            piece_dir=np.ones((n, kk)), stuck_time=np.zeros(n), is_final=np.zeros(n, dtype=np.bool_),
            sees_ego=np.ones(n, dtype=np.bool_), ego_resp=np.ones(n), collided=np.zeros(n, dtype=np.bool_))
        counters = np.zeros(NUM_COUNTERS, dtype=np.int64)
        state = WorldState(ego, buf, rn, on_route, exo, counters)
        tries = 40 * n
        uniforms = rng.world.random(n + tries * crowd_mod.UNIFORMS_PER_SPAWN)
        crowd_mod.maintain(ego, exo, counters, self.net._replace(on_route=on_route), self.types, self.cp, uniforms,
                           tries, 0.0, self.work)
        return state

    def step(self, state: WorldState, ego_accel: float, rng: Streams) -> WorldState:
        """One step of ``dt``: a new state (the old one is left as it was).

        Args:
            state: the current state.
            ego_accel: the ego's acceleration [m/s^2] (ACC +3, CUR 0, DEC -3, or any value).
            rng: the streams; a step draws from ``rng.crowd`` and ``rng.noise``.
        """
        new = copy_state(state)
        self.step_inplace(new, ego_accel, rng)
        return new

    def step_inplace(self, state: WorldState, ego_accel: float, rng: Streams) -> None:
        """The fast path of :meth:`step`: updates the arrays of ``state``."""
        n = self.capacity
        noise = rng.noise.standard_normal((n, 2))
        tries = self.config.max_spawn_per_step
        uniforms = rng.crowd.random(n + tries * crowd_mod.UNIFORMS_PER_SPAWN)
        accel = float(ego_accel)
        if not math.isfinite(accel):
            raise ValueError(f"ego_accel must be finite, not {ego_accel!r}")
        _step(state.ego, accel, state.route, state.route_n, state.exo, state.counters,
              self.net._replace(on_route=state.on_route), self.types, self.gp, self.resp, self.sp, self.cp, noise,
              uniforms, tries, self.work)


def copy_state(state: WorldState) -> WorldState:
    """A deep copy of what a step changes (the route is shared: it never changes)."""
    return state._replace(ego=state.ego.copy(), exo=ExoState(*(a.copy() for a in state.exo)),
                          counters=state.counters.copy())

