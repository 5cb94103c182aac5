"""GAMMA-like velocity choice: ORCA half-planes with attention, responsibility and kinematic cones.

Each agent picks the velocity closest to its preferred one subject to one ORCA
half-plane per neighbour (van den Berg et al. 2011: the reciprocal velocity
obstacle truncated at the time horizon) and, for cars and bikes, the two
half-planes of its kinematic cone (velocity within +-``cone`` of its heading,
kept hard). The 2D linear program runs over the constraints in order; where
they cannot all hold, the 3D program finds the velocity that violates the
soft ones least (RVO2's ``linearProgram1/2/3``). GAMMA's additions (Luo et al.
2019):

- *shape*: the combined radius towards a neighbour is exactly how far apart
  the two oriented boxes' centres must be along the line between them to touch
  (the ray distance to the boundary of their Minkowski sum, ``combined_radius``),
  plus a margin: a disc that is tight in the direction that matters and
  follows both headings (GAMMA's fixed 2.5 m car disc would make cars in
  adjacent 3.2 m lanes overlap);
- *the ego's box*: towards the ego, whose contacts are what the evaluation
  counts, the disc is replaced by the exact velocity obstacle of the two
  boxes: their Minkowski sum (a convex polygon of up to 8 vertices,
  :func:`box_sum_hull`, padded by the ego margin), truncated at the time
  horizon (:func:`box_velocity_obstacle_point`). A disc exact along the
  centre line is too small in every other direction, most of all beside a
  long box, where a small sideways step closes a gap the disc says is wide.
  Inside the padded contact, the push (RVO2's collision branch) goes along
  the separating axis of least overlap rather than the centre line;
- *attention*: a neighbour counts if the gap (centre distance minus combined
  radius) is within ``r_front`` when it is ahead of the agent, ``r_rear``
  behind; at most ``max_neighbours``, nearest first;
- *responsibility*: agent ``i`` of type ``a`` takes the share ``resp[a, b]`` of
  the avoidance of a neighbour of type ``b`` (``resp[a, b] + resp[b, a] = 1``);
  against the ego it takes ``ego_resp[i]`` (normally 1: the ego never reacts
  to the crowd through this model, only through its planner);
- the ego counts only for agents with ``sees_ego[i]`` (the inattentive do not).

Types: 0 car, 1 bike, 2 pedestrian. ``type_params`` (3, NUM_PARAMS) rows per
type with columns ``TIME_HORIZON`` [s], ``MAX_SPEED`` [m/s], ``CONE`` [rad]
(>= pi: none), ``R_FRONT``, ``R_REAR`` [m], ``MAX_NEIGHBOURS``.

Kernel (``numba.njit``, callable from other njit code)::

    gamma_velocities(xy, vel, heading, kind, length, width, pref_vel, valid,
                     sees_ego, ego_resp, ego_x, ego_y, ego_vx, ego_vy,
                     ego_heading, ego_length, ego_width, type_params, resp,
                     margin, ego_margin, dt, bucket_start, items, cell, out) -> None

and the same with each agent held to a band around its path (``CORRIDOR``,
``CORRIDOR_TIME``; two extra half-planes after the neighbours', dropped first
when they cannot all hold)::

    gamma_velocities_on_paths(..., bucket_start, items, cell, path_dir,
                              path_offset, out) -> None

with ``path_dir`` (n, 2) the unit tangent of each agent's path at its foot
point and ``path_offset`` (n,) its signed offset from the path [m] (positive
to the left; :func:`sim2d.paths.path_project`). A ``path_dir`` with no rows
turns the band off.

``xy``, ``vel``, ``pref_vel``, ``out``: (n, 2) [m], [m/s]; ``heading``,
``length``, ``width``, ``ego_resp``: (n,) float64; ``kind``: (n,) int64;
``valid``, ``sees_ego``: (n,) bool; ``dt``: the step the velocity is held for
[s]. Neighbours come from the agent grid of :mod:`sim2d.spatial` (built with
``cell`` >= the largest attention radius plus the largest combined radius);
pass an empty ``bucket_start`` (shape (0,)) to loop over all n instead (the
planner's <= 21 agents). Invalid rows of ``out`` are set to zero. The kernel
draws no random numbers: noise belongs to the tracking step.

:func:`choose_velocities` is the checked wrapper; :func:`orca_lines_np` and
:func:`best_velocity_np` are the NumPy twins (half-planes, and a brute-force
search over a dense velocity grid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from sim2d import paths, spatial

CAR, BIKE, PEDESTRIAN = 0, 1, 2
TYPE_NAMES = ("car", "bike", "pedestrian")

(TIME_HORIZON, MAX_SPEED, CONE, R_FRONT, R_REAR, MAX_NEIGHBOURS, CORRIDOR, CORRIDOR_TIME, FOLLOW_HALF,
 FOLLOW_COS) = range(10)
NUM_PARAMS = 10
MAX_LINES = 18
# Up to this many agents without the grid, each pair's gap is computed once per step.
MEMO_AGENTS = 64
_EPS = 1e-5


@dataclass(frozen=True)
class GammaConfig:
    """GAMMA's per-type parameters, as (car, bike, pedestrian) triples.

    Defaults are the GAMMA code's, except the shape (boxes instead of discs).
    """

    time_horizon: tuple[float, float, float] = (4.0, 5.0, 3.0)
    """ORCA time horizon [s]."""
    max_speed: tuple[float, float, float] = (10.0, 5.0, 5.0)
    """Largest speed the velocity choice may return [m/s]."""
    cone_deg: tuple[float, float, float] = (45.0, 45.0, 90.0)
    """Kinematic cone: velocity within +- this of the heading [deg]; >= 180 for none."""
    r_front: tuple[float, float, float] = (8.0, 8.0, 6.0)
    """Attention ahead: largest gap to a neighbour in front that counts [m]."""
    r_rear: tuple[float, float, float] = (4.0, 3.0, 2.0)
    """Attention behind [m]."""
    max_neighbours: tuple[int, int, int] = (5, 5, 5)
    """At most this many neighbours per agent (nearest first), <= 12."""
    responsibility: tuple[tuple[float, float, float], ...] = (
        (0.5, 0.4, 0.3),
        (0.6, 0.5, 0.4),
        (0.7, 0.6, 0.5),
    )
    """[a][b]: share of the avoidance an agent of type a takes against type b;
    [a][b] + [b][a] = 1. The nimbler type yields more."""
    corridor: tuple[float, float, float] = (1.2, 1.5, 1.5)
    """Half-width of the band around its path an agent keeps to [m] (``gamma_velocities_on_paths``):
    the road's edges as obstacles, in GAMMA's words; without it dense traffic shoves cars
    metres off the road."""
    corridor_time: float = 1.0
    """Time to come back into the band from outside it [s]."""
    follow_half: tuple[float, float, float] = (1.6, 1.6, 0.0)
    """Car-following (``gamma_velocities_on_paths`` with the agents' paths): a neighbour whose centre
    lies within this of an agent's own path [m], ahead of it and heading its way (within
    ``follow_deg``), is its leader: the agent takes the whole avoidance towards it, and the leader
    none towards the agent (half a 3.2 m lane; 0: the type follows no one, pedestrians)."""
    follow_deg: float = 45.0
    """A leader's heading lies within this of the follower's path at the leader's foot point [deg]."""
    margin: float = 0.4
    """Added to the combined radius between two agents [m]."""
    ego_margin: float = 0.8
    """Added to the combined radius towards the ego [m]: a disc cannot see a
    turning car's corners sweep, and the ego is the one contact that counts
    (measured: a parked ego in Meskel Square was touched by 50 attentive agents
    in 500 s at 0.3 m, by 2 at 0.8 m)."""

    def __post_init__(self):
        for name in ("time_horizon", "max_speed", "cone_deg", "r_front", "r_rear", "max_neighbours"):
            v = getattr(self, name)
            if len(v) != 3 or min(v) <= 0:
                raise ValueError(f"GammaConfig.{name} must be three positive numbers, not {v!r}")
        if max(self.max_neighbours) > MAX_LINES - 5:
            raise ValueError(f"GammaConfig.max_neighbours must be <= {MAX_LINES - 5}")
        r = np.asarray(self.responsibility, dtype=np.float64)
        if r.shape != (3, 3) or np.any(r < 0) or np.any(r > 1) or not np.allclose(r + r.T, 1.0):
            raise ValueError("GammaConfig.responsibility must be 3 x 3 in [0, 1] with r + r.T = 1")
        if len(self.corridor) != 3 or min(self.corridor) <= 0 or not self.corridor_time > 0:
            raise ValueError("GammaConfig.corridor must be three positive widths and corridor_time > 0")
        if len(self.follow_half) != 3 or min(self.follow_half) < 0 or not 0 < self.follow_deg < 90:
            raise ValueError("GammaConfig.follow_half must be three widths >= 0 and follow_deg in (0, 90)")
        if self.margin < 0 or self.ego_margin < 0:
            raise ValueError("GammaConfig.margin and ego_margin must be >= 0")

    def type_params(self) -> np.ndarray:
        """The (3, NUM_PARAMS) table the kernel reads."""
        t = np.zeros((3, NUM_PARAMS))
        t[:, TIME_HORIZON] = self.time_horizon
        t[:, MAX_SPEED] = self.max_speed
        t[:, CONE] = np.radians(self.cone_deg)
        t[:, R_FRONT] = self.r_front
        t[:, R_REAR] = self.r_rear
        t[:, MAX_NEIGHBOURS] = self.max_neighbours
        t[:, CORRIDOR] = self.corridor
        t[:, CORRIDOR_TIME] = self.corridor_time
        t[:, FOLLOW_HALF] = self.follow_half
        t[:, FOLLOW_COS] = math.cos(math.radians(self.follow_deg))
        return t

    def resp(self) -> np.ndarray:
        """The (3, 3) responsibility table the kernel reads (rows: the agent's type, columns: the neighbour's)."""
        return np.asarray(self.responsibility, dtype=np.float64)

    @property
    def reach(self) -> float:
        """Farthest centre distance at which a neighbour can count [m] (cars' 4.5 x 1.8 m box)."""
        return max(self.r_front + self.r_rear) + 2 * math.hypot(2.25, 0.9) + max(self.margin, self.ego_margin)


# ---------------------------------------------------------------- linear programs
@numba.njit(cache=True, nogil=True)
def _det(ax, ay, bx, by):
    return ax * by - ay * bx


@numba.njit(cache=True, nogil=True)
def _lp1(lp, ld, line_no, radius, opt_x, opt_y, direction_opt, res):
    px, py = lp[line_no, 0], lp[line_no, 1]
    dx, dy = ld[line_no, 0], ld[line_no, 1]
    dot = px * dx + py * dy
    disc = dot * dot + radius * radius - (px * px + py * py)
    if disc < 0.0:
        return False
    sq = math.sqrt(disc)
    t_left = -dot - sq
    t_right = -dot + sq
    for i in range(line_no):
        denom = _det(dx, dy, ld[i, 0], ld[i, 1])
        numer = _det(ld[i, 0], ld[i, 1], px - lp[i, 0], py - lp[i, 1])
        if abs(denom) <= _EPS:
            if numer < 0.0:
                return False
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return False
    if direction_opt:
        t = t_right if opt_x * dx + opt_y * dy > 0.0 else t_left
    else:
        t = dx * (opt_x - px) + dy * (opt_y - py)
        if t < t_left:
            t = t_left
        elif t > t_right:
            t = t_right
    res[0] = px + t * dx
    res[1] = py + t * dy
    return True


@numba.njit(cache=True, nogil=True)
def _lp2(lp, ld, num_lines, radius, opt_x, opt_y, direction_opt, res):
    if direction_opt:
        res[0], res[1] = opt_x * radius, opt_y * radius
    elif opt_x * opt_x + opt_y * opt_y > radius * radius:
        norm = math.hypot(opt_x, opt_y)
        res[0], res[1] = opt_x / norm * radius, opt_y / norm * radius
    else:
        res[0], res[1] = opt_x, opt_y
    for i in range(num_lines):
        if _det(ld[i, 0], ld[i, 1], lp[i, 0] - res[0], lp[i, 1] - res[1]) > 0.0:
            tx, ty = res[0], res[1]
            if not _lp1(lp, ld, i, radius, opt_x, opt_y, direction_opt, res):
                res[0], res[1] = tx, ty
                return i
    return num_lines


@numba.njit(cache=True, nogil=True)
def _lp3(lp, ld, num_lines, num_hard, begin, radius, res, pp, pd):
    distance = 0.0
    for i in range(begin, num_lines):
        if _det(ld[i, 0], ld[i, 1], lp[i, 0] - res[0], lp[i, 1] - res[1]) > distance:
            m = 0
            for j in range(num_hard):
                pp[m, 0], pp[m, 1] = lp[j, 0], lp[j, 1]
                pd[m, 0], pd[m, 1] = ld[j, 0], ld[j, 1]
                m += 1
            for j in range(num_hard, i):
                det = _det(ld[i, 0], ld[i, 1], ld[j, 0], ld[j, 1])
                if abs(det) <= _EPS:
                    if ld[i, 0] * ld[j, 0] + ld[i, 1] * ld[j, 1] > 0.0:
                        continue
                    pp[m, 0] = 0.5 * (lp[i, 0] + lp[j, 0])
                    pp[m, 1] = 0.5 * (lp[i, 1] + lp[j, 1])
                else:
                    t = _det(ld[j, 0], ld[j, 1], lp[i, 0] - lp[j, 0], lp[i, 1] - lp[j, 1]) / det
                    pp[m, 0] = lp[i, 0] + t * ld[i, 0]
                    pp[m, 1] = lp[i, 1] + t * ld[i, 1]
                ex, ey = ld[j, 0] - ld[i, 0], ld[j, 1] - ld[i, 1]
                en = math.hypot(ex, ey)
                pd[m, 0], pd[m, 1] = ex / en, ey / en
                m += 1
            tx, ty = res[0], res[1]
            if _lp2(pp, pd, m, radius, -ld[i, 1], ld[i, 0], True, res) < m:
                res[0], res[1] = tx, ty
            distance = _det(ld[i, 0], ld[i, 1], lp[i, 0] - res[0], lp[i, 1] - res[1])


# ---------------------------------------------------------------- GAMMA
@numba.njit(cache=True, nogil=True)
def combined_radius(hl1, hw1, c1, s1, hl2, hw2, c2, s2, ux, uy):
    """How far apart two boxes' centres must be along the unit vector u to touch [m].

    The ray distance to the boundary of their Minkowski sum, whose edge normals
    are the four box axes (the separating-axis test along the centre line).
    Boxes: half length, half width, cos and sin of the heading.
    """
    cc = abs(c1 * c2 + s1 * s2)
    cs = abs(c1 * s2 - s1 * c2)
    r = 1e300
    p = abs(ux * c1 + uy * s1)
    if p > 1e-9:
        r = min(r, (hl1 + hl2 * cc + hw2 * cs) / p)
    p = abs(-ux * s1 + uy * c1)
    if p > 1e-9:
        r = min(r, (hw1 + hl2 * cs + hw2 * cc) / p)
    p = abs(ux * c2 + uy * s2)
    if p > 1e-9:
        r = min(r, (hl2 + hl1 * cc + hw1 * cs) / p)
    p = abs(-ux * s2 + uy * c2)
    if p > 1e-9:
        r = min(r, (hw2 + hl1 * cs + hw1 * cc) / p)
    return r


@numba.njit(cache=True, nogil=True)
def _orca_line(px, py, vx, vy, ox, oy, ovx, ovy, radius, inv_tau, dt, share, lp, ld, k):
    # RVO2's Agent::computeNewVelocity, one neighbour; `share` = responsibility.
    rx, ry = ox - px, oy - py
    rvx, rvy = vx - ovx, vy - ovy
    dist2 = rx * rx + ry * ry
    r2 = radius * radius
    if dist2 > r2:
        wx, wy = rvx - inv_tau * rx, rvy - inv_tau * ry
        w2 = wx * wx + wy * wy
        dot1 = wx * rx + wy * ry
        if dot1 < 0.0 and dot1 * dot1 > r2 * w2:
            wl = math.sqrt(w2)
            uwx, uwy = wx / wl, wy / wl
            dx, dy = uwy, -uwx
            ux, uy = (radius * inv_tau - wl) * uwx, (radius * inv_tau - wl) * uwy
        else:
            leg = math.sqrt(dist2 - r2)
            if _det(rx, ry, wx, wy) > 0.0:
                dx = (rx * leg - ry * radius) / dist2
                dy = (rx * radius + ry * leg) / dist2
            else:
                dx = -(rx * leg + ry * radius) / dist2
                dy = -(-rx * radius + ry * leg) / dist2
            dot2 = rvx * dx + rvy * dy
            ux, uy = dot2 * dx - rvx, dot2 * dy - rvy
    else:
        inv_dt = 1.0 / dt
        wx, wy = rvx - inv_dt * rx, rvy - inv_dt * ry
        wl = math.hypot(wx, wy)
        if wl < 1e-9:
            # Coincident centres at equal velocity: push apart along any fixed axis.
            wx, wy, wl = 1.0, 0.0, 1.0
        uwx, uwy = wx / wl, wy / wl
        dx, dy = uwy, -uwx
        ux, uy = (radius * inv_dt - wl) * uwx, (radius * inv_dt - wl) * uwy
    lp[k, 0] = vx + share * ux
    lp[k, 1] = vy + share * uy
    ld[k, 0] = dx
    ld[k, 1] = dy


# A box's corners counter-clockwise: (-,-), (+,-), (+,+), (-,+) in (length, width) half-extents; edge k
# runs from corner k to corner k + 1 and points at the heading plus k quarter turns.
_CORNER_A = (-1.0, 1.0, 1.0, -1.0)
_CORNER_B = (-1.0, -1.0, 1.0, 1.0)
_QUARTER = 0.5 * math.pi


@numba.njit(cache=True, nogil=True, inline="always")
def _first_edge(c, s):
    # The box's edge whose direction angle lies in [0, pi/2), and that angle.
    h = math.atan2(s, c)
    m = math.floor(h / _QUARTER)
    return int(-m) % 4, h - m * _QUARTER


@numba.njit(cache=True, nogil=True)
def box_sum_hull(hl1, hw1, c1, s1, hl2, hw2, c2, s2, hull):
    """The Minkowski sum of two boxes centred at the origin, as a convex polygon.

    Boxes: half length, half width, cos and sin of the heading. ``hull``
    (>= 8, 2) receives the vertices counter-clockwise, each the sum of a
    corner of each box; returns their number (4 where the boxes' edges are
    parallel, else 8). The sum's edges are the two boxes' edges merged by
    direction angle, so no sorting is needed.
    """
    k1, r1 = _first_edge(c1, s1)
    k2, r2 = _first_edge(c2, s2)
    i = 0
    j = 0
    m = 0
    while i < 4 or j < 4:
        p = (k1 + i) % 4
        q = (k2 + j) % 4
        a, b, e, f = _CORNER_A[p], _CORNER_B[p], _CORNER_A[q], _CORNER_B[q]
        x1 = a * hl1 * c1 - b * hw1 * s1
        y1 = a * hl1 * s1 + b * hw1 * c1
        hull[m, 0] = x1 + e * hl2 * c2 - f * hw2 * s2
        hull[m, 1] = y1 + e * hl2 * s2 + f * hw2 * c2
        m += 1
        t1 = r1 + i * _QUARTER if i < 4 else 1e300
        t2 = r2 + j * _QUARTER if j < 4 else 1e300
        if abs(t1 - t2) <= 1e-12:  # parallel edges: one edge of the sum
            i += 1
            j += 1
        elif t1 < t2:
            i += 1
        else:
            j += 1
    return m


@numba.njit(cache=True, nogil=True)
def box_velocity_obstacle_point(rx, ry, rvx, rvy, hull, nv, inv_tau):
    """The point of the truncated velocity obstacle's boundary nearest the relative velocity.

    The obstacle: the relative velocities rv for which the polygon ``hull``
    (``nv`` vertices counter-clockwise, centred at the relative position
    ``r``, not containing the origin) is reached within the time horizon:
    {rv : t rv in r + hull for some t in (0, tau]}, a convex cone cut off by
    (r + hull) / tau. Its boundary is the cut-off polygon's edges that face the
    origin and the two tangent rays. Returns (wx, wy, nx, ny, inside): the
    nearest boundary point, the obstacle's outward unit normal there, and
    whether rv lies inside.
    """
    cx, cy = rx * inv_tau, ry * inv_tau
    # The tangent vertices: the polygon lies in a half-plane through the origin, so the sign of a
    # cross product orders its vertices by angle.
    lx, ly = cx + hull[0, 0] * inv_tau, cy + hull[0, 1] * inv_tau
    qx, qy = lx, ly
    for k in range(1, nv):
        vx_, vy_ = cx + hull[k, 0] * inv_tau, cy + hull[k, 1] * inv_tau
        if _det(lx, ly, vx_, vy_) > 0.0:
            lx, ly = vx_, vy_
        if _det(qx, qy, vx_, vy_) < 0.0:
            qx, qy = vx_, vy_
    inside = _det(qx, qy, rvx, rvy) >= 0.0 and _det(rvx, rvy, lx, ly) >= 0.0
    best = 1e300
    wx = wy = nx = ny = 0.0
    for k in range(nv):
        k2 = k + 1 if k + 1 < nv else 0
        ax, ay = cx + hull[k, 0] * inv_tau, cy + hull[k, 1] * inv_tau
        bx, by = cx + hull[k2, 0] * inv_tau, cy + hull[k2, 1] * inv_tau
        ex, ey = bx - ax, by - ay
        e2 = ex * ex + ey * ey
        if e2 < 1e-24:
            continue
        # (ey, -ex) is the polygon's outward normal (counter-clockwise), unnormalised.
        if ey * ax - ex * ay >= 0.0:
            continue  # faces away from the origin: not on the obstacle's boundary
        if ey * (rvx - ax) - ex * (rvy - ay) > 0.0:
            inside = False
        s = ((rvx - ax) * ex + (rvy - ay) * ey) / (math.hypot(ex, ey) ** 2)
        s = min(max(s, 0.0), 1.0)
        px_, py_ = ax + s * ex, ay + s * ey
        d = math.hypot(rvx - px_, rvy - py_)
        if d < best:
            el = math.hypot(ex, ey)
            best, wx, wy, nx, ny = d, px_, py_, ey / el, -ex / el
    for side in range(2):
        tx, ty = (lx, ly) if side == 0 else (qx, qy)
        tl = math.hypot(tx, ty)
        dx, dy = tx / tl, ty / tl
        s = max((rvx - tx) * dx + (rvy - ty) * dy, 0.0)
        px_, py_ = tx + s * dx, ty + s * dy
        d = math.hypot(rvx - px_, rvy - py_)
        if d < best:
            best, wx, wy = d, px_, py_
            nx, ny = (-dy, dx) if side == 0 else (dy, -dx)
    ux, uy = wx - rvx, wy - rvy
    ul = math.hypot(ux, uy)
    if ul > 1e-9:
        nx, ny = (ux / ul, uy / ul) if inside else (-ux / ul, -uy / ul)
    return wx, wy, nx, ny, inside


@numba.njit(cache=True, nogil=True)
def _orca_line_boxes(px, py, vx, vy, hl, hw, hx, hy, ox, oy, ovx, ovy, ohl, ohw, oc, os_, pad, inv_tau, dt,
                     share, hull, lp, ld, k):
    # ORCA against an oriented box with the exact velocity obstacle of the two boxes (padded by `pad`
    # on every side of the agent's): the half-plane through v + share * u, u from the relative velocity
    # to the obstacle's nearest boundary point, facing away from the obstacle.
    rx, ry = ox - px, oy - py
    hl_p, hw_p = hl + pad, hw + pad
    cc = abs(hx * oc + hy * os_)
    cs = abs(hx * os_ - hy * oc)
    gap = max(max(abs(rx * hx + ry * hy) - (hl_p + ohl * cc + ohw * cs),
                  abs(-rx * hy + ry * hx) - (hw_p + ohl * cs + ohw * cc)),
              max(abs(rx * oc + ry * os_) - (ohl + hl_p * cc + hw_p * cs),
                  abs(-rx * os_ + ry * oc) - (ohw + hl_p * cs + hw_p * cc)))
    rvx, rvy = vx - ovx, vy - ovy
    if gap <= 1e-9:
        # Inside the padded boxes' contact already: RVO2's collision branch, along the separating axis of
        # least overlap instead of the centre line: the gap along it must open to zero within dt.
        best = -1e300
        nx = ny = 0.0
        for ax_, ay_, half in ((hx, hy, hl_p + ohl * cc + ohw * cs), (-hy, hx, hw_p + ohl * cs + ohw * cc),
                               (oc, os_, ohl + hl_p * cc + hw_p * cs), (-os_, oc, ohw + hl_p * cs + hw_p * cc)):
            proj = rx * ax_ + ry * ay_
            g = abs(proj) - half
            if g > best:
                sgn = -1.0 if proj >= 0.0 else 1.0  # from the obstacle towards the agent
                best, nx, ny = g, sgn * ax_, sgn * ay_
        need = -best / dt - (rvx * nx + rvy * ny)
        lp[k, 0] = vx + share * need * nx
        lp[k, 1] = vy + share * need * ny
        ld[k, 0] = ny
        ld[k, 1] = -nx
        return
    nv = box_sum_hull(hl_p, hw_p, hx, hy, ohl, ohw, oc, os_, hull)
    wx, wy, nx, ny, inside = box_velocity_obstacle_point(rx, ry, rvx, rvy, hull, nv, inv_tau)
    lp[k, 0] = vx + share * (wx - rvx)
    lp[k, 1] = vy + share * (wy - rvy)
    ld[k, 0] = ny
    ld[k, 1] = -nx


@numba.njit(cache=True, nogil=True)
def _consider(j, gap, nb_idx, nb_gap, count, cap):
    # Keep the `cap` smallest gaps, sorted (insertion); j = -1 stands for the ego.
    if count == cap and gap >= nb_gap[count - 1]:
        return count
    k = count if count < cap else cap - 1
    while k > 0 and nb_gap[k - 1] > gap:
        nb_gap[k] = nb_gap[k - 1]
        nb_idx[k] = nb_idx[k - 1]
        k -= 1
    nb_gap[k] = gap
    nb_idx[k] = j
    return count + 1 if count < cap else cap


@numba.njit(cache=True, nogil=True)
def gamma_velocities(xy, vel, heading, kind, length, width, pref_vel, valid, sees_ego, ego_resp,
                     ego_x, ego_y, ego_vx, ego_vy, ego_heading, ego_length, ego_width, type_params, resp,
                     margin, ego_margin, dt, bucket_start, items, cell, out):
    """GAMMA velocities ``out`` (n, 2) [m/s] of every valid agent (the module's docstring gives the
    arguments' shapes and units); no band around the agents' paths."""
    _gamma(xy, vel, heading, kind, length, width, pref_vel, valid, sees_ego, ego_resp, ego_x, ego_y, ego_vx,
           ego_vy, ego_heading, ego_length, ego_width, type_params, resp, margin, ego_margin, dt, bucket_start,
           items, cell, _NO_PATHS, _NO_OFFSETS, _NO_CANDS, _NO_CAND_N, _NO_INTENT, _NO_OFFSETS, 1.0, _NO_PATHS, 0,
           0.0, out)


@numba.njit(cache=True, nogil=True)
def gamma_velocities_on_paths(xy, vel, heading, kind, length, width, pref_vel, valid, sees_ego, ego_resp,
                              ego_x, ego_y, ego_vx, ego_vy, ego_heading, ego_length, ego_width, type_params, resp,
                              margin, ego_margin, dt, bucket_start, items, cell, path_dir, path_offset, cand_points,
                              cand_n, intent, progress, ds, route, route_n, ego_s, out):
    """GAMMA velocities ``out`` (n, 2) [m/s], each agent held to a band around its path
    (``path_dir`` (n, 2) unit tangents, ``path_offset`` (n,) [m]; no rows: no band), with
    car-following on the agents' paths (``cand_points`` (n, M, P, 2), ``cand_n`` (n, M), ``intent``,
    ``progress`` (n,), spacing ``ds`` [m]; no rows: none) and the ego's route (``route`` (R, 2),
    ``route_n`` vertices, the ego's arc length ``ego_s`` [m])."""
    _gamma(xy, vel, heading, kind, length, width, pref_vel, valid, sees_ego, ego_resp, ego_x, ego_y, ego_vx,
           ego_vy, ego_heading, ego_length, ego_width, type_params, resp, margin, ego_margin, dt, bucket_start,
           items, cell, path_dir, path_offset, cand_points, cand_n, intent, progress, ds, route, route_n, ego_s, out)


_NO_PATHS = np.zeros((0, 2))
_NO_OFFSETS = np.zeros(0)
_NO_CANDS = np.zeros((0, 1, 2, 2))
_NO_CAND_N = np.zeros((0, 1), dtype=np.int64)
_NO_INTENT = np.zeros(0, dtype=np.int64)


@numba.njit(cache=True, nogil=True, inline="always")
def _follows(i, x, y, h, reach, kind, type_params, cand_points, cand_n, intent, progress, ds):
    # Whether agent i follows a body at (x, y) heading h: it is ahead on i's own path, in its lane.
    k = intent[i]
    a = kind[i]
    return paths.ahead_on_path(cand_points[i, k], cand_n[i, k], ds, progress[i], x, y, h, reach,
                               type_params[a, FOLLOW_HALF], type_params[a, FOLLOW_COS])


@numba.njit(cache=True, nogil=True)
def _gamma(xy, vel, heading, kind, length, width, pref_vel, valid, sees_ego, ego_resp, ego_x, ego_y, ego_vx, ego_vy,
           ego_heading, ego_length, ego_width, type_params, resp, margin, ego_margin, dt, bucket_start, items, cell,
           path_dir, path_offset, cand_points, cand_n, intent, progress, ds, route, route_n, ego_s, out):
    n = xy.shape[0]
    on_paths = path_dir.shape[0] == n
    following = cand_points.shape[0] == n
    ego_c, ego_s_ = math.cos(ego_heading), math.sin(ego_heading)
    # The ego's own lane half width for its leaders (a car's).
    ego_half = type_params[CAR, FOLLOW_HALF]
    ego_cos = type_params[CAR, FOLLOW_COS]
    use_grid = bucket_start.shape[0] > 0
    num_buckets = bucket_start.shape[0] - 1
    # Without the grid (the planner's few agents) every pair's gap is kept: it is the same both ways
    # (bit for bit), so each pair's is computed once.
    memo_n = n if not use_grid and n <= MEMO_AGENTS else 0
    # Scratch in two allocations, not thirteen (this runs once per model step).
    fbuf = np.empty(4 * 2 * MAX_LINES + 2 + 2 * 8 + MAX_LINES + 3 * n + memo_n * memo_n)
    ibuf = np.empty(MAX_LINES + 9, dtype=np.int64)
    lp = fbuf[:2 * MAX_LINES].reshape((MAX_LINES, 2))
    ld = fbuf[2 * MAX_LINES:4 * MAX_LINES].reshape((MAX_LINES, 2))
    pp = fbuf[4 * MAX_LINES:6 * MAX_LINES].reshape((MAX_LINES, 2))
    pd = fbuf[6 * MAX_LINES:8 * MAX_LINES].reshape((MAX_LINES, 2))
    o = 8 * MAX_LINES
    res = fbuf[o:o + 2]
    hull8 = fbuf[o + 2:o + 18].reshape((8, 2))
    o += 18
    nb_gap = fbuf[o:o + MAX_LINES]
    o += MAX_LINES
    cos_h = fbuf[o:o + n]
    sin_h = fbuf[o + n:o + 2 * n]
    half_diag = fbuf[o + 2 * n:o + 3 * n]
    memo = fbuf[o + 3 * n:].reshape((memo_n, memo_n))
    memo[:, :] = np.nan
    nb_idx = ibuf[:MAX_LINES]
    buckets = ibuf[MAX_LINES:]
    max_half_diag = 0.0
    for i in range(n):
        cos_h[i] = math.cos(heading[i])
        sin_h[i] = math.sin(heading[i])
        half_diag[i] = 0.5 * math.hypot(length[i], width[i])
        if valid[i] and half_diag[i] > max_half_diag:
            max_half_diag = half_diag[i]
    for i in range(n):
        if not valid[i]:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
            continue
        a = kind[i]
        px, py = xy[i, 0], xy[i, 1]
        hx, hy = cos_h[i], sin_h[i]
        hl, hw = 0.5 * length[i], 0.5 * width[i]
        r_front = type_params[a, R_FRONT]
        r_rear = type_params[a, R_REAR]
        # No neighbour farther than this (centre to centre) can count.
        far = max(r_front, r_rear) + half_diag[i] + max_half_diag + margin
        far2 = far * far
        cap = int(type_params[a, MAX_NEIGHBOURS])
        count = 0
        # Candidates: the grid's 3 x 3 cells, or everyone.
        num_b = spatial.grid_buckets(px, py, cell, num_buckets, buckets) if use_grid else 1
        for bk in range(num_b):
            lo, hi = (bucket_start[buckets[bk]], bucket_start[buckets[bk] + 1]) if use_grid else (0, n)
            for q in range(lo, hi):
                j = items[q] if use_grid else q
                if j == i or not valid[j]:
                    continue
                rx, ry = xy[j, 0] - px, xy[j, 1] - py
                d2 = rx * rx + ry * ry
                if d2 > far2:
                    continue
                d = math.sqrt(d2)
                # A lower bound on the gap (circumscribed discs) prunes most candidates
                # without changing the result: they could not make the list anyway.
                gap_lb = d - half_diag[i] - half_diag[j] - margin
                if count == cap and gap_lb >= nb_gap[cap - 1]:
                    continue
                gap = memo[i, j] if memo_n > 0 else np.nan
                if gap != gap:
                    if d < 1e-9:
                        gap = -1.0
                    else:
                        ux, uy = rx / d, ry / d
                        gap = d - combined_radius(hl, hw, hx, hy, 0.5 * length[j], 0.5 * width[j], cos_h[j],
                                                  sin_h[j], ux, uy) - margin
                    if memo_n > 0:
                        memo[j, i] = gap
                if gap > (r_front if rx * hx + ry * hy >= 0.0 else r_rear):
                    continue
                # A leader takes none of the avoidance towards its follower: i is ahead of j on j's path.
                if following and rx * cos_h[j] + ry * sin_h[j] < 0.0 and _follows(
                        j, px, py, heading[i], d + 1.0, kind, type_params, cand_points, cand_n, intent, progress, ds):
                    continue
                count = _consider(j, gap, nb_idx, nb_gap, count, cap)
        ego_in = False
        ego_share = ego_resp[i]
        ego_counts = sees_ego[i]
        if following:
            rx, ry = ego_x - px, ego_y - py
            d = math.hypot(rx, ry)
            if rx * hx + ry * hy > 0.0 and _follows(i, ego_x, ego_y, ego_heading, d + 1.0, kind, type_params,
                                                    cand_points, cand_n, intent, progress, ds):
                # The ego ahead in its lane: followed whatever the agent's attention, with the whole share.
                ego_counts, ego_share = True, 1.0
            elif rx * ego_c + ry * ego_s_ < 0.0 and paths.ahead_on_path(route, route_n, ds, ego_s, px, py, heading[i],
                                                                          d + 1.0, ego_half, ego_cos):
                # The agent is the ego's leader: it does not make room for the ego behind it.
                ego_counts = False
        if ego_counts:
            rx, ry = ego_x - px, ego_y - py
            d = math.hypot(rx, ry)
            gap = -1.0
            if d >= 1e-9:
                ux, uy = rx / d, ry / d
                gap = d - combined_radius(hl, hw, hx, hy, 0.5 * ego_length, 0.5 * ego_width, math.cos(ego_heading),
                                          math.sin(ego_heading), ux, uy) - ego_margin
            # The ego comes on top of the max_neighbours others.
            ego_in = gap <= (r_front if rx * hx + ry * hy >= 0.0 else r_rear)
        if ego_in:
            nb_idx[count] = -1
            count += 1
        # Hard lines first: the kinematic cone.
        num_hard = 0
        cone = type_params[a, CONE]
        if cone < math.pi / 2 - 1e-9:
            c_l, c_r = heading[i] + cone, heading[i] - cone
            lp[0, 0], lp[0, 1], ld[0, 0], ld[0, 1] = 0.0, 0.0, -math.cos(c_l), -math.sin(c_l)
            lp[1, 0], lp[1, 1], ld[1, 0], ld[1, 1] = 0.0, 0.0, math.cos(c_r), math.sin(c_r)
            num_hard = 2
        elif cone < math.pi - 1e-9:
            lp[0, 0], lp[0, 1], ld[0, 0], ld[0, 1] = 0.0, 0.0, hy, -hx
            num_hard = 1
        inv_tau = 1.0 / type_params[a, TIME_HORIZON]
        vx, vy = vel[i, 0], vel[i, 1]
        num_lines = num_hard
        for k in range(count):
            j = nb_idx[k]
            if j < 0:
                ox, oy, ovx, ovy = ego_x, ego_y, ego_vx, ego_vy
                oc, os_, ol, ow = math.cos(ego_heading), math.sin(ego_heading), ego_length, ego_width
                share = ego_share
                pad = ego_margin
            else:
                ox, oy, ovx, ovy = xy[j, 0], xy[j, 1], vel[j, 0], vel[j, 1]
                oc, os_, ol, ow = cos_h[j], sin_h[j], length[j], width[j]
                share = resp[a, kind[j]]
                rx, ry = ox - px, oy - py
                if following and rx * hx + ry * hy > 0.0 and _follows(
                        i, ox, oy, heading[j], math.hypot(rx, ry) + 1.0, kind, type_params, cand_points, cand_n,
                        intent, progress, ds):
                    share = 1.0  # a follower takes the whole avoidance towards its leader
                pad = margin
            if j < 0:
                _orca_line_boxes(px, py, vx, vy, hl, hw, hx, hy, ox, oy, ovx, ovy, 0.5 * ol, 0.5 * ow, oc, os_,
                                 pad, inv_tau, dt, share, hull8, lp, ld, num_lines)
                num_lines += 1
                continue
            rx, ry = ox - px, oy - py
            d = math.hypot(rx, ry)
            if d < 1e-9:
                ux, uy = 1.0, 0.0
            else:
                ux, uy = rx / d, ry / d
            radius = combined_radius(hl, hw, hx, hy, 0.5 * ol, 0.5 * ow, oc, os_, ux, uy) + pad
            _orca_line(px, py, vx, vy, ox, oy, ovx, ovy, radius, inv_tau, dt, share, lp, ld, num_lines)
            num_lines += 1
        num_safety = num_lines
        if on_paths:
            # The band around the path, as two lines after the neighbours': velocity
            # across the path at most (room left) / corridor time. Collisions come
            # first: if the band cannot be kept, the program stops before its lines.
            tx, ty = path_dir[i, 0], path_dir[i, 1]
            nx, ny = -ty, tx
            half = type_params[a, CORRIDOR]
            rate = 1.0 / type_params[a, CORRIDOR_TIME]
            d = path_offset[i]
            room_left = (half - d) * rate
            lp[num_lines, 0], lp[num_lines, 1] = nx * room_left, ny * room_left
            ld[num_lines, 0], ld[num_lines, 1] = -tx, -ty
            room_right = (half + d) * rate
            lp[num_lines + 1, 0], lp[num_lines + 1, 1] = -nx * room_right, -ny * room_right
            ld[num_lines + 1, 0], ld[num_lines + 1, 1] = tx, ty
            num_lines += 2
        max_speed = type_params[a, MAX_SPEED]
        fail = _lp2(lp, ld, num_lines, max_speed, pref_vel[i, 0], pref_vel[i, 1], False, res)
        if fail < num_safety:
            _lp3(lp, ld, num_safety, num_hard, fail, max_speed, res, pp, pd)
        out[i, 0] = res[0]
        out[i, 1] = res[1]


def choose_velocities(xy, vel, heading, kind, length, width, pref_vel, *, valid=None, config: GammaConfig = GammaConfig(),
                      dt: float = 1.0 / 3.0, ego=None, sees_ego=None, ego_resp=None, use_grid: bool = True,
                      paths=None, route=None, ds: float = 1.0) -> np.ndarray:
    """GAMMA velocity choice for n agents (the checked wrapper of :func:`gamma_velocities`).

    Args:
        xy, vel, pref_vel: (n, 2) positions [m], velocities and preferred velocities [m/s].
        heading, length, width: (n,) [rad], [m], [m].
        kind: (n,) 0 car, 1 bike, 2 pedestrian.
        valid: (n,) bool, default all.
        config: the GAMMA parameters.
        dt: how long the chosen velocity is held [s].
        ego: optional (x, y, vx, vy, heading, length, width) of the ego, or None.
        sees_ego, ego_resp: (n,) whether each agent attends to the ego and its share
            of the avoidance (default: all, 1.0).
        use_grid: find neighbours through the hashed grid (else all pairs).
        paths: optional (points (n, P, 2), num (n,), progress (n,)): each agent's own path
            (``ds`` [m] spacing) and its arc length on it [m], for car-following; None: none.
        route: optional (points (R, 2), ego_s): the ego's route and its arc length on it [m]
            (with ``paths``; default: a route of no vertices, so the ego leads no one).

    Returns:
        (n, 2) chosen velocities [m/s].
    """
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    n = len(xy)
    arrays = dict(vel=vel, pref_vel=pref_vel)
    arrays = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in arrays.items()}
    for k, v in arrays.items():
        if v.shape != (n, 2):
            raise ValueError(f"{k} must be ({n}, 2), not {v.shape}")
    flat = {k: np.ascontiguousarray(np.broadcast_to(v, (n,)), dtype=np.float64)
            for k, v in dict(heading=heading, length=length, width=width).items()}
    kind = np.ascontiguousarray(np.broadcast_to(kind, (n,)), dtype=np.int64)
    if np.any((kind < 0) | (kind > 2)):
        raise ValueError("kind must be 0 (car), 1 (bike) or 2 (pedestrian)")
    valid = np.ones(n, dtype=np.bool_) if valid is None else np.ascontiguousarray(valid, dtype=np.bool_)
    if ego is None:
        ego = (1e9, 1e9, 0.0, 0.0, 0.0, 1.0, 1.0)
        sees_ego = np.zeros(n, dtype=np.bool_)
    sees_ego = np.ones(n, dtype=np.bool_) if sees_ego is None else np.ascontiguousarray(sees_ego, dtype=np.bool_)
    ego_resp = np.ones(n) if ego_resp is None else np.ascontiguousarray(np.broadcast_to(ego_resp, (n,)), dtype=np.float64)
    cell = config.reach
    if use_grid:
        bucket_start = np.zeros(spatial.num_buckets_for(n) + 1, dtype=np.int64)
        items = np.zeros(n, dtype=np.int64)
        spatial.grid_build(xy, valid, cell, bucket_start, items)
    else:
        bucket_start = np.zeros(0, dtype=np.int64)
        items = np.zeros(0, dtype=np.int64)
    out = np.zeros((n, 2))
    common = (xy, arrays["vel"], flat["heading"], kind, flat["length"], flat["width"], arrays["pref_vel"], valid,
              sees_ego, ego_resp, *(float(v) for v in ego), config.type_params(), config.resp(), float(config.margin),
              float(config.ego_margin), float(dt), bucket_start, items, float(cell))
    if paths is None:
        gamma_velocities(*common, out)
        return out
    pts, num, progress = paths
    pts = np.ascontiguousarray(pts, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[0] != n or pts.shape[2] != 2:
        raise ValueError(f"paths: the points must be ({n}, P, 2), not {pts.shape}")
    num = np.ascontiguousarray(np.broadcast_to(num, (n,)), dtype=np.int64).reshape(n, 1)
    progress = np.ascontiguousarray(np.broadcast_to(progress, (n,)), dtype=np.float64)
    r_pts, ego_s = (np.zeros((0, 2)), 0.0) if route is None else route
    r_pts = np.ascontiguousarray(r_pts, dtype=np.float64).reshape(-1, 2)
    gamma_velocities_on_paths(*common, np.zeros((0, 2)), np.zeros(0), pts[:, None], num, np.zeros(n, np.int64),
                              progress, float(ds), r_pts, len(r_pts), float(ego_s), out)
    return out


# ---------------------------------------------------------------- NumPy twins
def orca_lines_np(p, v, others, radius, tau, dt, share):
    """NumPy twin of the ORCA half-planes of one agent.

    Args:
        p, v: (2,) the agent's position and velocity.
        others: (k, 4) neighbours' (x, y, vx, vy).
        radius: (k,) combined radii. tau: time horizon. dt: step. share: (k,) responsibilities.

    Returns:
        (points (k, 2), directions (k, 2)): velocity u is allowed by line j iff
        ``cross(direction_j, point_j - u) <= 0``.
    """
    pts, dirs = [], []
    for (ox, oy, ovx, ovy), r, sh in zip(np.atleast_2d(others), np.atleast_1d(radius), np.atleast_1d(share)):
        rel_p = np.array([ox, oy]) - p
        rel_v = v - np.array([ovx, ovy])
        dist2 = rel_p @ rel_p
        if dist2 > r * r:
            w = rel_v - rel_p / tau
            dot1 = w @ rel_p
            if dot1 < 0 and dot1 ** 2 > r * r * (w @ w):
                uw = w / np.linalg.norm(w)
                d = np.array([uw[1], -uw[0]])
                u = (r / tau - np.linalg.norm(w)) * uw
            else:
                leg = np.sqrt(dist2 - r * r)
                if rel_p[0] * w[1] - rel_p[1] * w[0] > 0:
                    d = np.array([rel_p[0] * leg - rel_p[1] * r, rel_p[0] * r + rel_p[1] * leg]) / dist2
                else:
                    d = -np.array([rel_p[0] * leg + rel_p[1] * r, -rel_p[0] * r + rel_p[1] * leg]) / dist2
                u = (rel_v @ d) * d - rel_v
        else:
            w = rel_v - rel_p / dt
            uw = w / np.linalg.norm(w)
            d = np.array([uw[1], -uw[0]])
            u = (r / dt - np.linalg.norm(w)) * uw
        pts.append(v + sh * u)
        dirs.append(d)
    return np.array(pts).reshape(-1, 2), np.array(dirs).reshape(-1, 2)


def best_velocity_np(points, dirs, pref, max_speed, resolution=401):
    """NumPy twin of the 2D program: the feasible grid velocity closest to ``pref``.

    Returns:
        (velocity (2,) or None if no grid point is feasible, grid step).
    """
    g = np.linspace(-max_speed, max_speed, resolution)
    u = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    ok = np.einsum("ij,ij->i", u, u) <= max_speed ** 2
    for p, d in zip(points, dirs):
        ok &= d[0] * (p[1] - u[:, 1]) - d[1] * (p[0] - u[:, 0]) <= 1e-9
    if not ok.any():
        return None, g[1] - g[0]
    cand = u[ok]
    return cand[np.argmin(np.hypot(*(cand - pref).T))], g[1] - g[0]
