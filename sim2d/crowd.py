"""The crowd: who the exo-agents are, where they spawn, which intention they pick, when they go.

The crowd is deliberately not uniform, because the point of the project is
rare, critical behaviour. Agents pick an intention from a *natural
distribution* over their candidate paths (:mod:`sim2d.intentions`): most keep
their lane and go straight, some turn (``p_turn``), change lanes
(``p_lane_change``), cut in onto the ego's route (``p_cut_in``) or, on foot,
cross the road (``p_cross``). A share of agents does not see the ego at all
(``p_inattentive``) or takes only a small share of the avoidance towards it
(``p_nonyielding``). All rates are scene settings (:class:`CrowdConfig`, built
from a scene's ``[crowd]`` table), so an evaluation can raise them.

The crowd manager keeps ``num_cars``, ``num_bikes``, ``num_pedestrians``
agents within ``spawn_radius`` of the ego: it spawns agents on lanes (and
pedestrians on sidewalks) with clearance, re-plans an agent near the end of its
path from where it is (its candidate set and version change), and removes
agents that leave the area, reach the end of a path that cannot go on, or stay
under ``stuck_speed`` (or farther than ``off_path`` from their path) for
``stuck_time``. It all runs in one kernel,
``maintain``, that the world step calls; random numbers come in as an array of
uniforms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numba
import numpy as np

from sim2d import collision, intentions, paths, spatial
from sim2d.gamma import PEDESTRIAN
from sim2d.layout import C_NEXT_ID, EGO_HEADING, EGO_LENGTH, EGO_WIDTH, EGO_X, EGO_Y

# Columns of the per-type table (rows: car, bike, pedestrian).
(TT_LENGTH, TT_WIDTH, TT_WHEELBASE, TT_MAX_STEER, TT_MAX_ACCEL, TT_MAX_DECEL, TT_V_MAX, TT_PREF_SPEED,
 TT_LOOKAHEAD, TT_SIGMA0, TT_SIGMA1, TT_HOLONOMIC, TT_TARGET) = range(13)
NUM_TT = 13

# Entries of the crowd parameter vector.
(CP_SPAWN_RADIUS, CP_INNER_RADIUS, CP_REMOVE_RADIUS, CP_CLEARANCE, CP_EGO_CLEARANCE, CP_P_TURN, CP_P_LANE_CHANGE,
 CP_P_CUT_IN, CP_P_CROSS, CP_P_INATTENTIVE, CP_P_NONYIELDING, CP_NONYIELDING_SHARE, CP_STUCK_SPEED, CP_STUCK_TIME,
 CP_SPREAD, CP_REPLAN, CP_PATH_LENGTH, CP_CHANGE_LENGTH, CP_MAX_CROSS, CP_DS, CP_DT, CP_MIN_PATH, CP_OFF_PATH) = range(23)
NUM_CP = 23

UNIFORMS_PER_SPAWN = 8


@dataclass(frozen=True)
class CrowdConfig:
    """Crowd composition and behaviour rates of a scene (from its ``[crowd]`` table)."""

    num_cars: int = 75
    """Target number of cars around the ego."""
    num_bikes: int = 25
    """Target number of bikes (bicycles and motorbikes)."""
    num_pedestrians: int = 10
    """Target number of pedestrians."""
    spawn_radius: float = 100.0
    """Agents live within this distance of the ego [m]."""
    spawn_inner_radius: float = 40.0
    """After the start, new agents appear at least this far from the ego [m]."""
    remove_radius: float = 120.0
    """Agents farther than this from the ego are removed [m]."""
    clearance: float = 1.0
    """Free gap around a new vehicle's box towards every other agent [m] (below the 1.4 m
    between cars in adjacent 3.2 m lanes, so a car beside another does not block a spawn)."""
    ego_clearance: float = 8.0
    """Free gap around the ego when agents are placed at the start [m]."""
    p_turn: float = 0.2
    """Share of lane-keeping choices that take a turning branch where there is one."""
    p_lane_change: float = 0.1
    """Probability of choosing a lane change (away from the ego's route) where one exists."""
    p_cut_in: float = 0.05
    """Probability of choosing a lane change onto a lane of the ego's route where one exists."""
    p_cross: float = 0.1
    """Probability that a pedestrian crosses the road where it can."""
    p_inattentive: float = 0.05
    """Share of agents that do not see the ego (no avoidance of it at all)."""
    p_nonyielding: float = 0.1
    """Share of agents that yield little to the ego (see ``nonyielding_share``)."""
    nonyielding_share: float = 0.2
    """Share of the avoidance a non-yielding agent takes towards the ego (attentive ones take 1)."""
    pref_speed_car: float = 4.0
    """Mean preferred speed of cars [m/s] (SUMMIT's)."""
    pref_speed_bike: float = 2.0
    """Mean preferred speed of bikes [m/s]."""
    pref_speed_pedestrian: float = 1.0
    """Mean preferred speed of pedestrians [m/s]."""
    pref_speed_spread: float = 0.5
    """Preferred speeds are uniform within +- this of the mean [m/s]."""
    stuck_speed: float = 0.2
    """An agent slower than this [m/s] ...."""
    stuck_time: float = 5.0
    """... for this long [s] is removed."""
    off_path: float = 4.0
    """An agent shoved farther than this from its path [m] counts as stuck too (a jam
    that pushes it onto the verge)."""

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type == "int":
                if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                    raise ValueError(f"CrowdConfig.{f.name} must be a non-negative integer, not {v!r}")
            elif isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
                raise ValueError(f"CrowdConfig.{f.name} must be a finite number, not {v!r}")
        for name in ("p_turn", "p_lane_change", "p_cut_in", "p_cross", "p_inattentive", "p_nonyielding",
                     "nonyielding_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"CrowdConfig.{name} must be in [0, 1], not {getattr(self, name)!r}")
        if self.p_lane_change + self.p_cut_in >= 1.0:
            raise ValueError("CrowdConfig: p_lane_change + p_cut_in must be < 1")
        if self.p_turn >= 1.0:
            raise ValueError("CrowdConfig.p_turn must be < 1 (someone has to go straight)")
        if not 0.0 <= self.spawn_inner_radius < self.spawn_radius <= self.remove_radius:
            raise ValueError("CrowdConfig needs 0 <= spawn_inner_radius < spawn_radius <= remove_radius")
        for name in ("clearance", "ego_clearance", "stuck_speed", "stuck_time", "pref_speed_spread", "off_path"):
            if getattr(self, name) < 0:
                raise ValueError(f"CrowdConfig.{name} must be >= 0")
        for name in ("pref_speed_car", "pref_speed_bike", "pref_speed_pedestrian"):
            if getattr(self, name) - self.pref_speed_spread <= 0:
                raise ValueError(f"CrowdConfig.{name} minus pref_speed_spread must be > 0")

    @classmethod
    def from_table(cls, table) -> "CrowdConfig":
        """From a scene's crowd table (``scene.crowd_for(route)``); unknown keys are an error."""
        known = {f.name for f in fields(cls)}
        for key in table:
            if key not in known:
                raise ValueError(f"unknown crowd setting {key!r}; known: {', '.join(sorted(known))}")
        return cls(**dict(table))

    @property
    def targets(self) -> tuple[int, int, int]:
        """Target numbers of cars, bikes, pedestrians."""
        return self.num_cars, self.num_bikes, self.num_pedestrians

    @property
    def num_agents(self) -> int:
        """Agent slots the crowd needs (the sum of the targets)."""
        return sum(self.targets)


PAPER_CROWD = CrowdConfig()
"""The paper's crowd: 75 cars, 25 bikes, 10 pedestrians."""

STRESS_OVERRIDES = {"p_inattentive": 0.3, "p_cut_in": 0.3, "p_nonyielding": 0.3, "p_cross": 0.3}
"""The rare-event stress set's settings, merged onto each route's crowd: more inattentive,
cutting-in, non-yielding and crossing agents (the evaluation's ``--stress``)."""


CONTESTED_OVERRIDES = {"p_inattentive": 0.5, "p_cut_in": 0.4, "p_nonyielding": 0.5, "p_cross": 0.5, "p_turn": 0.4}
"""The contested set's settings (the evaluation's ``--contested``): a crowd in which the hidden state
is worth knowing and the danger can be avoided. Half the agents are blind to the ego and, drawn apart
from that, half would take only a small share of the avoidance towards it; both count at the conflicts
(cut-ins, crossings, turns at junctions: car-following is the same for all), and there are more turns
and crossings than in the stress set, so that intentions near junctions are ambiguous.
Chosen on the training routes, against the stress values: with 100 paired runs each, the ceiling
(Oracle+) removed 89 % of DESPOT-Uniform's at-fault collisions here (4.5 to 0.5 per 1000 steps, paired
-4.0 +- 1.7) and 81 % with the stress values (2.0 to 0.38, -1.6 +- 1.0); ``docs/results.md``, "The
contested set's search", gives the table and commands."""


def parse_overrides(text: str, option: str = "crowd") -> dict:
    """Crowd settings written ``NAME=VALUE,...`` (``stress``: :data:`STRESS_OVERRIDES`; empty: none).

    Args:
        text: the settings as typed.
        option: the option's name, for the error messages.

    Returns:
        {name: value}, to merge onto a route's crowd table.

    Raises:
        ValueError: naming the item and why (no ``=``, not a number, not a
            :class:`CrowdConfig` field, or a value the crowd rejects).
    """
    text = text.strip()
    if text == "stress":
        return dict(STRESS_OVERRIDES)
    if text == "contested":
        return dict(CONTESTED_OVERRIDES)
    out = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"{option}: {item!r} is not NAME=VALUE")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise ValueError(f"{option}: {item!r}: {value.strip()!r} is not a number") from None
    kinds = {f.name: f.type for f in fields(CrowdConfig)}
    for name, value in out.items():
        if name not in kinds:
            raise ValueError(f"{option}: unknown crowd setting {name!r}; known: {', '.join(sorted(kinds))}")
        if kinds[name] == "int" and value.is_integer():
            out[name] = int(value)
    try:
        CrowdConfig(**out)  # the values on their own (the route's table is merged under them later)
    except ValueError as exc:
        raise ValueError(f"{option}: {exc}") from None
    return out


class SpawnGrid(NamedTuple):
    """Fixed spawn spots of one kind (lanes or sidewalks) in a point grid (:mod:`sim2d.spatial`).

    Attributes:
        origin, cell, shape, start, items: the grid.
        points: (m, 2) spot positions [m].
        where: (m,) int64 lane (or sidewalk) of each spot.
        s: (m,) arc length on it [m].
        heading: (m,) direction of travel there [rad] (of increasing arc length).
    """

    origin: np.ndarray
    cell: float
    shape: np.ndarray
    start: np.ndarray
    items: np.ndarray
    points: np.ndarray
    where: np.ndarray
    s: np.ndarray
    heading: np.ndarray


def spawn_grid(points, where, s, heading, cell: float = 20.0) -> SpawnGrid:
    """Spawn spots (m, 2) [m] with their lane (or sidewalk), arc length [m] and heading [rad], in a point grid of ``cell`` [m]."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    origin, cell, shape, start, items = spatial.build_point_grid(points, cell)
    return SpawnGrid(origin, float(cell), shape, start, items, points,
                     np.asarray(where, dtype=np.int64), np.asarray(s, dtype=np.float64),
                     np.asarray(heading, dtype=np.float64))


def lane_spawn_grid(graph, spacing: float = 4.0) -> SpawnGrid:
    """Spawn spots every ``spacing`` [m] along the non-junction lanes."""
    pts, where, ss, hh = [], [], [], []
    for lane in range(graph.num_lanes):
        if graph.graph.nodes[lane]["is_junction"]:
            continue
        poly = graph.polyline(lane)
        if poly.length < 4.0:
            continue
        s = np.arange(1.0, poly.length - 2.0, spacing)
        pts.append(poly.point_at(s))
        where.append(np.full(len(s), lane))
        ss.append(s)
        hh.append(poly.heading_at(s))
    if not pts:
        return spawn_grid(np.zeros((0, 2)), [], [], [])
    return spawn_grid(*(np.concatenate(v) for v in (pts, where, ss, hh)))


def sidewalk_spawn_grid(sidewalks: intentions.Sidewalks, spacing: float = 2.0) -> SpawnGrid:
    """Spawn spots every ``spacing`` [m] along the sidewalks."""
    pts, where, ss, hh = [], [], [], []
    step = max(int(round(spacing / sidewalks.ds)), 1)
    p = sidewalks.points
    for w in range(sidewalks.num_sidewalks):
        a, b = sidewalks.start[w], sidewalks.start[w + 1]
        k = np.arange(1, b - a - 2, step)
        pts.append(p[a + k])
        where.append(np.full(len(k), w))
        ss.append(k * sidewalks.ds)
        d = p[a + k + 1] - p[a + k]
        hh.append(np.arctan2(d[:, 1], d[:, 0]))
    if not pts:
        return spawn_grid(np.zeros((0, 2)), [], [], [])
    return spawn_grid(*(np.concatenate(v) for v in (pts, where, ss, hh)))


# ---------------------------------------------------------------- kernels
@numba.njit(cache=True, nogil=True)
def natural_probs(kinds, m, p_turn, p_lane_change, p_cut_in, p_cross, out):
    """Natural probabilities of m candidates of the given kinds into ``out`` (unused rows 0)."""
    n_turn = n_lc = n_cut = n_walk = n_cross = n_straight = 0
    for k in range(m):
        c = kinds[k]
        if c == intentions.TURN:
            n_turn += 1
        elif c == intentions.LANE_CHANGE:
            n_lc += 1
        elif c == intentions.CUT_IN:
            n_cut += 1
        elif c == intentions.WALK:
            n_walk += 1
        elif c == intentions.CROSS:
            n_cross += 1
        else:
            n_straight += 1
    mass_lc = p_lane_change if n_lc > 0 else 0.0
    mass_cut = p_cut_in if n_cut > 0 else 0.0
    keep = 1.0 - mass_lc - mass_cut
    mass_turn = keep * p_turn if n_turn > 0 else 0.0
    if n_straight == 0:
        mass_turn = keep
    mass_cross = p_cross if n_cross > 0 else 0.0
    if n_walk == 0:
        mass_cross = 1.0 if n_cross > 0 else 0.0
    total = 0.0
    for k in range(out.shape[0]):
        p = 0.0
        if k < m:
            c = kinds[k]
            if c == intentions.TURN:
                p = mass_turn / n_turn
            elif c == intentions.LANE_CHANGE:
                p = mass_lc / n_lc
            elif c == intentions.CUT_IN:
                p = mass_cut / n_cut
            elif c == intentions.WALK:
                p = (1.0 - mass_cross) / n_walk
            elif c == intentions.CROSS:
                p = mass_cross / n_cross
            else:
                p = (keep - mass_turn) / n_straight
        out[k] = p
        total += p
    if total > 0.0:
        for k in range(m):
            out[k] /= total


@numba.njit(cache=True, nogil=True)
def sample_index(probs, m, u):
    """The index drawn from ``probs[:m]`` with one uniform ``u``."""
    acc = 0.0
    for k in range(m):
        acc += probs[k]
        if u < acc:
            return k
    return m - 1


@numba.njit(cache=True, nogil=True)
def _candidates(kind_i, where, s, direction, net, cp, scratch, out_points, out_n, out_kind, out_lane, out_arc,
                out_s, out_dir):
    if kind_i == PEDESTRIAN:
        return intentions.pedestrian_candidates(where, s, direction, net.sw_points, net.sw_start, net.sw_cross_t,
                                                net.sw_cross_w, net.sw_cross_v, cp[CP_PATH_LENGTH], cp[CP_DS], scratch,
                                                out_points, out_n, out_kind, out_lane, out_arc, out_s, out_dir)
    return intentions.vehicle_candidates(where, s, net.points, net.arc, net.lane_start, net.length, net.is_junction,
                                         net.succ_start, net.succ, net.left, net.right, net.on_route,
                                         cp[CP_PATH_LENGTH], cp[CP_CHANGE_LENGTH], cp[CP_DS], scratch,
                                         out_points, out_n, out_kind, out_lane, out_arc, out_s, out_dir)


@numba.njit(cache=True, nogil=True)
def _commit(i, exo, wk, m, u_intent, cp):
    # Install the candidates in the work buffers as agent i's, and pick its intention.
    natural_probs(wk.cand_kind, m, cp[CP_P_TURN], cp[CP_P_LANE_CHANGE], cp[CP_P_CUT_IN], cp[CP_P_CROSS],
                  exo.cand_prob[i])
    k = sample_index(exo.cand_prob[i], m, u_intent)
    exo.cand_points[i] = wk.cand_points
    exo.cand_n[i] = wk.cand_n
    exo.cand_kind[i] = wk.cand_kind
    exo.piece_lane[i] = wk.piece_lane[k]
    exo.piece_arc[i] = wk.piece_arc[k]
    exo.piece_s[i] = wk.piece_s[k]
    exo.piece_dir[i] = wk.piece_dir[k]
    exo.intent[i] = k
    exo.is_final[i] = False
    return k


@numba.njit(cache=True, nogil=True)
def _clear_of_others(exo, x, y, h, l, w, gap, skip):
    for j in range(exo.valid.shape[0]):
        if not exo.valid[j] or j == skip:
            continue
        reach = 0.5 * (math.hypot(l, w) + math.hypot(exo.length[j], exo.width[j])) + gap
        dx, dy = exo.xy[j, 0] - x, exo.xy[j, 1] - y
        if dx * dx + dy * dy >= reach * reach:
            continue
        if collision.box_separation(x, y, h, l, w, exo.xy[j, 0], exo.xy[j, 1], exo.heading[j],
                                    exo.length[j], exo.width[j]) < gap:
            return False
    return True


@numba.njit(cache=True, nogil=True)
def try_spawn(slot, kind_i, ego, exo, counters, net, types, cp, r_in, r_out, u, wk):
    """Try to place a new agent of ``kind_i`` in ``slot`` with uniforms ``u`` (8,); True if placed."""
    ex, ey = ego[EGO_X], ego[EGO_Y]
    if kind_i == PEDESTRIAN:
        g = net.ped_spawn
    else:
        g = net.veh_spawn
    idx = spatial.ring_sample(g.origin, g.cell, g.shape, g.start, g.items, g.points, ex, ey, r_in, r_out, u[0])
    if idx < 0:
        return False
    where, s = g.where[idx], g.s[idx]
    x, y, h = g.points[idx, 0], g.points[idx, 1], g.heading[idx]
    direction = 1.0
    if kind_i == PEDESTRIAN and u[1] < 0.5:
        direction = -1.0
        h = h + math.pi if h < 0.0 else h - math.pi
    # Cheap tests first: room around the spot, then the paths from it.
    l, w = types[kind_i, TT_LENGTH], types[kind_i, TT_WIDTH]
    gap = cp[CP_CLEARANCE] if kind_i != PEDESTRIAN else 0.3
    ego_gap = collision.box_separation(x, y, h, l, w, ex, ey, ego[EGO_HEADING], ego[EGO_LENGTH], ego[EGO_WIDTH])
    if ego_gap < max(gap, cp[CP_EGO_CLEARANCE]):
        return False
    if not _clear_of_others(exo, x, y, h, l, w, gap, -1):
        return False
    m = _candidates(kind_i, where, s, direction, net, cp, wk.scratch, wk.cand_points, wk.cand_n, wk.cand_kind,
                    wk.piece_lane, wk.piece_arc, wk.piece_s, wk.piece_dir)
    if m == 0 or (wk.cand_n[0] - 1) * cp[CP_DS] < cp[CP_MIN_PATH]:
        return False
    _commit(slot, exo, wk, m, u[2], cp)
    exo.valid[slot] = True
    exo.agent_id[slot] = counters[C_NEXT_ID]
    counters[C_NEXT_ID] += 1
    exo.kind[slot] = kind_i
    exo.xy[slot, 0], exo.xy[slot, 1] = x, y
    exo.heading[slot] = h
    spread = cp[CP_SPREAD]
    exo.pref_speed[slot] = types[kind_i, TT_PREF_SPEED] + spread * (2.0 * u[3] - 1.0)
    exo.speed[slot] = exo.pref_speed[slot] * u[4]
    exo.length[slot], exo.width[slot] = l, w
    exo.progress[slot] = 0.0
    exo.stuck_time[slot] = 0.0
    exo.sees_ego[slot] = u[5] >= cp[CP_P_INATTENTIVE]
    exo.ego_resp[slot] = cp[CP_NONYIELDING_SHARE] if u[6] < cp[CP_P_NONYIELDING] else 1.0
    exo.cand_version[slot] = 0
    exo.collided[slot] = False
    return True


@numba.njit(cache=True, nogil=True)
def _replan(i, exo, net, cp, u, wk):
    # Candidates from where agent i now is on its path; False if it cannot go on.
    p = exo.progress[i]
    k = -1
    for j in range(exo.piece_lane.shape[1]):
        if exo.piece_lane[i, j] == -2 or exo.piece_arc[i, j] > p:
            break
        k = j
    if k < 0 or exo.piece_lane[i, k] < 0:
        return True  # in a lead-in or on a crossing: try again later
    where = exo.piece_lane[i, k]
    direction = exo.piece_dir[i, k]
    s = exo.piece_s[i, k] + direction * (p - exo.piece_arc[i, k])
    kind_i = exo.kind[i]
    if kind_i == PEDESTRIAN:
        top = (net.sw_start[where + 1] - net.sw_start[where] - 1) * cp[CP_DS]
    else:
        top = net.length[where]
    s = min(max(s, 0.0), top - 1e-6)
    m = _candidates(kind_i, where, s, direction, net, cp, wk.scratch, wk.cand_points, wk.cand_n, wk.cand_kind,
                    wk.piece_lane, wk.piece_arc, wk.piece_s, wk.piece_dir)
    remaining = (exo.cand_n[i, exo.intent[i]] - 1) * cp[CP_DS] - p
    longest = 0
    for j in range(m):
        longest = max(longest, wk.cand_n[j])
    if m == 0 or (longest - 1) * cp[CP_DS] <= remaining + 1.0:
        return False
    # Draw among the candidates that go on; a dead end that is no longer than
    # what is left would only shorten the trip.
    k = _commit(i, exo, wk, m, u, cp)
    if (exo.cand_n[i, k] - 1) * cp[CP_DS] <= remaining + 1.0:
        exo.is_final[i] = True
    sx, sd = paths.path_project(exo.cand_points[i, k], exo.cand_n[i, k], cp[CP_DS], exo.xy[i, 0], exo.xy[i, 1],
                                0.0, 0.0, 3.0)
    exo.progress[i] = sx
    exo.cand_version[i] += 1
    return True


@numba.njit(cache=True, nogil=True)
def maintain(ego, exo, counters, net, types, cp, uniforms, num_spawn_tries, r_in, wk):
    """One crowd-manager pass after motion: stuck timers, removal, re-planning, spawning.

    ``uniforms``: (n + num_spawn_tries * UNIFORMS_PER_SPAWN,) in [0, 1).
    """
    n = exo.valid.shape[0]
    ex, ey = ego[EGO_X], ego[EGO_Y]
    dt = cp[CP_DT]
    ds = cp[CP_DS]
    r_remove2 = cp[CP_REMOVE_RADIUS] ** 2
    for i in range(n):
        if not exo.valid[i]:
            continue
        x, y = exo.xy[i, 0], exo.xy[i, 1]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(exo.heading[i]) and math.isfinite(exo.speed[i])):
            exo.valid[i] = False
            continue
        if exo.speed[i] < cp[CP_STUCK_SPEED] or abs(wk.path_off[i]) > cp[CP_OFF_PATH]:
            exo.stuck_time[i] += dt
        else:
            exo.stuck_time[i] = 0.0
        if exo.stuck_time[i] >= cp[CP_STUCK_TIME] - 1e-9 or (x - ex) ** 2 + (y - ey) ** 2 > r_remove2:
            exo.valid[i] = False
            continue
        remaining = (exo.cand_n[i, exo.intent[i]] - 1) * ds - exo.progress[i]
        if remaining < cp[CP_REPLAN] and not exo.is_final[i]:
            if not _replan(i, exo, net, cp, uniforms[i], wk):
                exo.is_final[i] = True
        remaining = (exo.cand_n[i, exo.intent[i]] - 1) * ds - exo.progress[i]
        if exo.is_final[i] and remaining < 0.5:
            exo.valid[i] = False
    count = np.zeros(3, dtype=np.int64)
    for i in range(n):
        if exo.valid[i]:
            count[exo.kind[i]] += 1
    base = n
    slot = 0
    for t in range(num_spawn_tries):
        # The type is drawn in proportion to what is missing, so one type that
        # cannot be placed (no sidewalks) does not starve the others.
        total = 0
        for c in range(3):
            total += max(int(types[c, TT_TARGET]) - count[c], 0)
        if total == 0:
            break
        while slot < n and exo.valid[slot]:
            slot += 1
        if slot >= n:
            break
        u = uniforms[base + t * UNIFORMS_PER_SPAWN: base + (t + 1) * UNIFORMS_PER_SPAWN]
        pick = u[7] * total
        best = 2
        for c in range(3):
            pick -= max(int(types[c, TT_TARGET]) - count[c], 0)
            if pick < 0.0:
                best = c
                break
        if try_spawn(slot, best, ego, exo, counters, net, types, cp, r_in, cp[CP_SPAWN_RADIUS], u, wk):
            count[best] += 1
