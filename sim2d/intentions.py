"""Intentions: an agent's candidate paths, generated from flat map arrays inside kernels.

Vehicles (cars, bikes) get the branches of the lane graph ahead of their
position, then a change to the left and to the right lane, in the order and
with the geometry of :meth:`sim2d.lane_graph.LaneGraph.candidate_paths`
(which is this module's twin). Pedestrians walk along a sidewalk (the road's
outline pushed out, :meth:`LaneGraph.sidewalks`), in the direction they face,
or cross the road: straight across to the first sidewalk on the other side,
then along it.

Every candidate is a fixed-spacing path (:mod:`sim2d.paths`) and carries a
*kind*, which sets its natural probability (see :mod:`sim2d.crowd`):
``STRAIGHT`` (the lane-keeping branch that turns least), ``TURN`` (other
branches), ``LANE_CHANGE``, ``CUT_IN`` (a lane change onto a lane of the ego's
route), ``WALK``, ``CROSS``.

Each candidate also records the pieces it is made of, so that an agent that
reaches the end of its path can be re-planned from where it is without a map
search: for piece ``k`` (at most ``K_MAX``), the lane (or sidewalk; -1 for a
road crossing), the path arc length at which it starts, the lane's own arc
length there, and the walking direction on it (+1 or -1).

Kernels (``numba.njit``)::

    vehicle_candidates(lane, s, net..., on_route, length, change_length, ds,
                       scratch, out_points, out_n, out_kind,
                       out_lane, out_arc, out_s, out_dir) -> m
    pedestrian_candidates(walk, s, direction, sw_points, sw_start, cross_t,
                          cross_w, cross_v, length, ds, scratch, out_points,
                          out_n, out_kind, out_lane, out_arc, out_s, out_dir) -> m

``sw_*`` and ``cross_*`` are the :class:`Sidewalks` fields; ``net...`` are the :class:`sim2d.lane_graph.LaneArrays` fields ``points, arc,
lane_start, length, is_junction, succ_start, succ, left, right``; ``out_points``
(M, P, 2), ``out_n`` / ``out_kind`` (M,), ``out_lane`` ... (M, K_MAX);
``scratch`` (Q, 2) is a work buffer (:func:`work_buffer`). Returns the number of candidates written (<= M).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from sim2d import paths

STRAIGHT, TURN, LANE_CHANGE, CUT_IN, WALK, CROSS = range(6)
KIND_NAMES = ("straight", "turn", "lane_change", "cut_in", "walk", "cross")
K_MAX = 16
_SCRATCH = 4096
_STACK = 256


def work_buffer() -> np.ndarray:
    """A fresh scratch buffer (Q, 2) for the kernels."""
    return np.zeros((_SCRATCH, 2))


@dataclass(frozen=True, eq=False)
class Sidewalks:
    """Sidewalks as flat arrays, W polylines resampled at a fixed spacing.

    Attributes:
        points: (Q, 2) vertices of all sidewalks, one after the other [m];
            vertex k of sidewalk w at arc ``k * ds``.
        start: (W + 1,) sidewalk w owns points[start[w]:start[w + 1]].
        side: (W,) +1 if the road lies to the left of the direction of
            increasing arc length, -1 if to the right.
        ds: the spacing [m].
        cross_t: (Q,) length of the straight crossing of the road from each
            vertex [m] (inf: none within ``max_cross``).
        cross_w: (Q,) sidewalk it reaches (-1: none).
        cross_v: (Q,) where on that sidewalk, in vertices (arc / ds).
    """

    points: np.ndarray
    start: np.ndarray
    side: np.ndarray
    ds: float
    cross_t: np.ndarray
    cross_w: np.ndarray
    cross_v: np.ndarray

    @property
    def num_sidewalks(self) -> int:
        return len(self.side)


def compile_sidewalks(graph, ds: float = paths.DS, offset: float = 1.5, min_length: float = 20.0,
                      max_cross: float = 30.0) -> Sidewalks:
    """The lane graph's sidewalks as :class:`Sidewalks`, crossings included (setup time: uses shapely)."""
    from shapely import contains_xy

    road = graph.road_polygon
    pts, start, side = [], [0], []
    for poly in graph.sidewalks(offset=offset, min_length=min_length):
        num = int(math.floor(poly.length / ds)) + 1
        buf, n = paths.resample(poly.points, ds, num)
        if n < 2:
            continue
        buf = buf[:n]
        seg = np.diff(buf, axis=0)
        seg /= np.maximum(np.hypot(*seg.T), 1e-9)[:, None]
        left = buf[:-1] + 0.5 * seg + np.column_stack([-seg[:, 1], seg[:, 0]]) * (offset + 0.5)
        right = buf[:-1] + 0.5 * seg - np.column_stack([-seg[:, 1], seg[:, 0]]) * (offset + 0.5)
        votes = int(np.sum(contains_xy(road, left[:, 0], left[:, 1]))) - int(np.sum(contains_xy(road, right[:, 0], right[:, 1])))
        pts.append(buf)
        start.append(start[-1] + n)
        side.append(1.0 if votes >= 0 else -1.0)
    points = np.concatenate(pts) if pts else np.zeros((0, 2))
    start = np.asarray(start, dtype=np.int64)
    side = np.asarray(side, dtype=np.float64)
    cross_t, cross_w, cross_v = np.full(len(points), np.inf), np.full(len(points), -1, dtype=np.int64), np.zeros(len(points))
    all_crossings(points, start, side, 2.0, float(max_cross), cross_t, cross_w, cross_v)
    return Sidewalks(points, start, side, float(ds), cross_t, cross_w, cross_v)


@numba.njit(cache=True, nogil=True)
def all_crossings(sw_points, sw_start, sw_side, t_min, t_max, out_t, out_w, out_v):
    """For every sidewalk vertex, the straight crossing of the road (see :class:`Sidewalks`)."""
    for w in range(sw_start.shape[0] - 1):
        a, b = sw_start[w], sw_start[w + 1]
        for v in range(a, b):
            k = min(v, b - 2)
            tx, ty = sw_points[k + 1, 0] - sw_points[k, 0], sw_points[k + 1, 1] - sw_points[k, 1]
            tn = math.hypot(tx, ty)
            if tn < 1e-9:
                continue
            nx, ny = -ty / tn * sw_side[w], tx / tn * sw_side[w]
            out_t[v], out_w[v], out_v[v] = crossing_hit(sw_points[v, 0], sw_points[v, 1], nx, ny, sw_points,
                                                        sw_start, t_min, t_max)


# ---------------------------------------------------------------- vehicles
@numba.njit(cache=True, nogil=True)
def _lane_point(points, arc, a, b, s):
    # Point at arc length s of the lane owning points[a:b] (clamped).
    if s <= 0.0:
        return points[a, 0], points[a, 1]
    for v in range(a, b - 1):
        if arc[v + 1] >= s:
            seg = arc[v + 1] - arc[v]
            t = 0.0 if seg <= 0.0 else (s - arc[v]) / seg
            return points[v, 0] + (points[v + 1, 0] - points[v, 0]) * t, points[v, 1] + (points[v + 1, 1] - points[v, 1]) * t
    return points[b - 1, 0], points[b - 1, 1]


@numba.njit(cache=True, nogil=True)
def _push(scratch, q, acc, x, y):
    if q > 0:
        d = math.hypot(x - scratch[q - 1, 0], y - scratch[q - 1, 1])
        if d <= 1e-6:
            return q, acc
        acc += d
    if q < scratch.shape[0]:
        scratch[q, 0] = x
        scratch[q, 1] = y
        q += 1
    return q, acc


@numba.njit(cache=True, nogil=True)
def _gather_lanes(chain, num_chain, s0, lead_x, lead_y, points, arc, lane_start, max_len, scratch,
                  row_lane, row_arc, row_s, row_dir):
    # Concatenate the chain's centrelines from s0 on the first lane (after an
    # optional lead-in point), recording where each lane starts.
    q, acc = 0, 0.0
    if not math.isnan(lead_x):
        q, acc = _push(scratch, q, acc, lead_x, lead_y)
    pieces = 0
    for k in range(num_chain):
        lane = chain[k]
        a, b = lane_start[lane], lane_start[lane + 1]
        s_here = s0 if k == 0 else 0.0
        x, y = _lane_point(points, arc, a, b, s_here)
        q, acc = _push(scratch, q, acc, x, y)
        if pieces < row_lane.shape[0]:
            row_lane[pieces] = lane
            row_arc[pieces] = acc
            row_s[pieces] = s_here
            row_dir[pieces] = 1.0
            pieces += 1
        for v in range(a, b):
            if arc[v] > s_here + 1e-9:
                q, acc = _push(scratch, q, acc, points[v, 0], points[v, 1])
        if acc >= max_len:
            break
    return q


@numba.njit(cache=True, nogil=True)
def _branches(lane, s, length, max_paths, lane_len, succ_start, succ, done, done_len):
    # Depth-first over next edges, as LaneGraph._branches: a branch ends when
    # long enough, at a dead end, where it would loop, or at K_MAX lanes.
    kmax = done.shape[1]
    stack = np.empty((_STACK, kmax), dtype=np.int64)
    lens = np.empty(_STACK, dtype=np.int64)
    reach = np.empty(_STACK)
    cur = np.empty(kmax, dtype=np.int64)
    stack[0, 0] = lane
    lens[0] = 1
    reach[0] = lane_len[lane] - s
    sp = 1
    num_done = 0
    while sp > 0 and num_done < max_paths:
        sp -= 1
        m = lens[sp]
        r = reach[sp]
        for k in range(m):
            cur[k] = stack[sp, k]
        last = cur[m - 1]
        num_free = 0
        for e in range(succ_start[last], succ_start[last + 1]):
            if not _in(cur, m, succ[e]):
                num_free += 1
        if r >= length or num_free == 0 or m >= kmax:
            for k in range(m):
                done[num_done, k] = cur[k]
            done_len[num_done] = m
            num_done += 1
            continue
        # Push in reverse successor order so the first successor pops first.
        for e in range(succ_start[last + 1] - 1, succ_start[last] - 1, -1):
            j = succ[e]
            if _in(cur, m, j) or sp >= _STACK:
                continue
            for k in range(m):
                stack[sp, k] = cur[k]
            stack[sp, m] = j
            lens[sp] = m + 1
            reach[sp] = r + lane_len[j]
            sp += 1
    return num_done


@numba.njit(cache=True, nogil=True)
def _in(arr, m, v):
    for k in range(m):
        if arr[k] == v:
            return True
    return False


@numba.njit(cache=True, nogil=True)
def _clear_pieces(out_lane, out_arc, out_s, out_dir):
    # Unused pieces read the same whatever the buffers held before: runs stay bit-identical.
    out_lane[:] = -2
    out_arc[:] = 0.0
    out_s[:] = 0.0
    out_dir[:] = 1.0


@numba.njit(cache=True, nogil=True)
def _clear_rows(m, max_paths, out_points, out_n, out_kind, out_lane, out_arc, out_s, out_dir):
    """Empty candidate rows ``m..max_paths-1`` (no path, kind -1) and NaN every row's points past its length."""
    cap = out_points.shape[1]
    for k in range(m, max_paths):
        out_n[k] = 0
        out_kind[k] = -1
        out_lane[k] = -2
        out_arc[k] = 0.0
        out_s[k] = 0.0
        out_dir[k] = 1.0
    for k in range(max_paths):
        for j in range(out_n[k], cap):
            out_points[k, j, 0] = math.nan
            out_points[k, j, 1] = math.nan


@numba.njit(cache=True, nogil=True)
def _turn(points, n):
    h0 = math.atan2(points[1, 1] - points[0, 1], points[1, 0] - points[0, 0])
    h1 = math.atan2(points[n - 1, 1] - points[n - 2, 1], points[n - 1, 0] - points[n - 2, 0])
    return abs((h1 - h0 + math.pi) % (2.0 * math.pi) - math.pi)


@numba.njit(cache=True, nogil=True)
def vehicle_candidates(lane, s, points, arc, lane_start, lane_len, is_junction, succ_start, succ, left, right,
                       on_route, length, change_length, ds, scratch, out_points, out_n, out_kind,
                       out_lane, out_arc, out_s, out_dir):
    max_paths = out_points.shape[0]
    done = np.zeros((max_paths, K_MAX), dtype=np.int64)
    done_len = np.zeros(max_paths, dtype=np.int64)
    _clear_pieces(out_lane, out_arc, out_s, out_dir)
    m = 0
    num_keep = _branches(lane, s, length, max_paths, lane_len, succ_start, succ, done, done_len)
    for b in range(num_keep):
        q = _gather_lanes(done[b], done_len[b], s, math.nan, math.nan, points, arc, lane_start, length + ds,
                          scratch, out_lane[m], out_arc[m], out_s[m], out_dir[m])
        n = paths.resample_into(scratch, q, 0.0, ds, length, out_points[m])
        if n >= 2:
            out_n[m] = n
            out_kind[m] = STRAIGHT
            m += 1
    if m >= 2:
        best, best_turn = 0, 1e9
        for b in range(m):
            t = _turn(out_points[b], out_n[b])
            out_kind[b] = TURN
            if t < best_turn:
                best, best_turn = b, t
        out_kind[best] = STRAIGHT
    if not is_junction[lane]:
        a, b = lane_start[lane], lane_start[lane + 1]
        hx, hy = _lane_point(points, arc, a, b, s)
        for side in range(2):
            nb = left[lane] if side == 0 else right[lane]
            if nb < 0 or m >= max_paths:
                continue
            s_nb = s * lane_len[nb] / max(lane_len[lane], 1e-6) + change_length
            if s_nb >= lane_len[nb]:
                continue
            got = _branches(nb, s_nb, length - change_length, 1, lane_len, succ_start, succ, done, done_len)
            if got == 0:
                continue
            q = _gather_lanes(done[0], done_len[0], s_nb, hx, hy, points, arc, lane_start, length + ds,
                              scratch, out_lane[m], out_arc[m], out_s[m], out_dir[m])
            n = paths.resample_into(scratch, q, 0.0, ds, length, out_points[m])
            if n >= 2:
                out_n[m] = n
                out_kind[m] = CUT_IN if on_route[nb] else LANE_CHANGE
                m += 1
    _clear_rows(m, max_paths, out_points, out_n, out_kind, out_lane, out_arc, out_s, out_dir)
    return m


# ---------------------------------------------------------------- pedestrians
@numba.njit(cache=True, nogil=True)
def _gather_walk(w, s, direction, sw_points, sw_start, ds, max_len, scratch, q, acc, row_lane, row_arc, row_s,
                 row_dir, piece):
    a, b = sw_start[w], sw_start[w + 1]
    num = b - a
    k_f = s / ds
    k = min(max(int(k_f), 0), num - 2)
    t = min(max(k_f - k, 0.0), 1.0)
    x = sw_points[a + k, 0] + (sw_points[a + k + 1, 0] - sw_points[a + k, 0]) * t
    y = sw_points[a + k, 1] + (sw_points[a + k + 1, 1] - sw_points[a + k, 1]) * t
    q, acc = _push(scratch, q, acc, x, y)
    if piece < row_lane.shape[0]:
        row_lane[piece] = w
        row_arc[piece] = acc
        row_s[piece] = s
        row_dir[piece] = direction
        piece += 1
    if direction > 0:
        v = k + 1
        while v < num and acc < max_len:
            q, acc = _push(scratch, q, acc, sw_points[a + v, 0], sw_points[a + v, 1])
            v += 1
    else:
        v = k if t > 0.0 else k - 1
        while v >= 0 and acc < max_len:
            q, acc = _push(scratch, q, acc, sw_points[a + v, 0], sw_points[a + v, 1])
            v -= 1
    return q, acc, piece


@numba.njit(cache=True, nogil=True)
def crossing_hit(px, py, nx, ny, sw_points, sw_start, t_min, t_max):
    # First sidewalk segment the ray p + t n meets for t in [t_min, t_max]:
    # (t, sidewalk, position on it in vertices), or (inf, -1, 0).
    best_t, best_w, best_v = math.inf, -1, 0.0
    for w in range(sw_start.shape[0] - 1):
        a, b = sw_start[w], sw_start[w + 1]
        for v in range(a, b - 1):
            ax, ay = sw_points[v, 0], sw_points[v, 1]
            ex, ey = sw_points[v + 1, 0] - ax, sw_points[v + 1, 1] - ay
            den = nx * ey - ny * ex
            if abs(den) < 1e-12:
                continue
            wx, wy = ax - px, ay - py
            t = (wx * ey - wy * ex) / den
            u = (wx * ny - wy * nx) / den
            if t_min <= t <= t_max and 0.0 <= u <= 1.0 and t < best_t:
                best_t, best_w, best_v = t, w, (v - a) + u
    return best_t, best_w, best_v


@numba.njit(cache=True, nogil=True)
def pedestrian_candidates(w, s, direction, sw_points, sw_start, cross_t, cross_w, cross_v, length, ds, scratch,
                          out_points, out_n, out_kind, out_lane, out_arc, out_s, out_dir):
    max_paths = out_points.shape[0]
    _clear_pieces(out_lane, out_arc, out_s, out_dir)
    m = 0
    q, acc, _ = _gather_walk(w, s, direction, sw_points, sw_start, ds, length + ds, scratch, 0, 0.0,
                             out_lane[0], out_arc[0], out_s[0], out_dir[0], 0)
    n = paths.resample_into(scratch, q, 0.0, ds, length, out_points[0])
    if n >= 2:
        out_n[0] = n
        out_kind[0] = WALK
        m = 1
    a, b = sw_start[w], sw_start[w + 1]
    v0 = a + min(max(int(round(s / ds)), 0), b - a - 1)
    w2 = cross_w[v0]
    if m < max_paths and w2 >= 0 and cross_t[v0] + 2.0 * ds < length:
        # From the nearest vertex straight across, then on along the far
        # sidewalk in the direction we were walking.
        row = m
        q, acc = _push(scratch, 0, 0.0, sw_points[v0, 0], sw_points[v0, 1])
        out_lane[row, 0] = -1
        out_arc[row, 0] = 0.0
        out_s[row, 0] = 0.0
        out_dir[row, 0] = 1.0
        k = min(v0, b - 2)
        tx, ty = sw_points[k + 1, 0] - sw_points[k, 0], sw_points[k + 1, 1] - sw_points[k, 1]
        a2 = sw_start[w2]
        v_hit = cross_v[v0]
        kv = min(int(v_hit), sw_start[w2 + 1] - a2 - 2)
        ex = sw_points[a2 + kv + 1, 0] - sw_points[a2 + kv, 0]
        ey = sw_points[a2 + kv + 1, 1] - sw_points[a2 + kv, 1]
        dir2 = 1.0 if (ex * tx + ey * ty) * direction >= 0.0 else -1.0
        q, acc, _ = _gather_walk(w2, v_hit * ds, dir2, sw_points, sw_start, ds, length + ds, scratch, q, acc,
                                 out_lane[row], out_arc[row], out_s[row], out_dir[row], 1)
        n = paths.resample_into(scratch, q, 0.0, ds, length, out_points[row])
        if n >= 2:
            out_n[row] = n
            out_kind[row] = CROSS
            m += 1
    _clear_rows(m, max_paths, out_points, out_n, out_kind, out_lane, out_arc, out_s, out_dir)
    return m
