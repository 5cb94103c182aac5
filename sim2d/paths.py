"""Fixed-spacing paths: the one path format of the simulator's kernels.

A *path* is a polyline resampled so that vertex ``k`` lies at arc length
``k * ds`` [m] from its start, stored in a fixed-size buffer:

- ``points``: (P, 2) float64 [m]; only the first ``n`` rows are valid, n >= 2;
- ``n``: number of valid vertices, so the path is ``(n - 1) * ds`` long;
- ``ds``: the spacing [m] (1 m for agents' intentions, the same for the ego).

The arc length of vertex ``k`` is implicit (``k * ds``), so every lookup is
O(1) and projection only searches a window around a guess. The spacing is
measured along the source polyline, so on a curve a chord is a little shorter
than ``ds``; the difference is under 0.1 % at urban curvatures.

Kernels (``numba.njit``, callable from other njit code; ``s`` in metres):

- ``path_point(points, n, ds, s) -> (x, y, heading)``: pose at arc length
  ``s`` (clamped to the ends), heading of the segment there [rad].
- ``path_project(points, n, ds, x, y, s_guess, back, ahead) -> (s, d)``: foot
  point of ``(x, y)`` on the segments within ``[s_guess - back,
  s_guess + ahead]``: its arc length and signed offset (positive to the left).
- ``pursuit_velocity(points, n, ds, s, x, y, lookahead, speed) -> (vx, vy)``:
  velocity of size ``speed`` towards the point ``lookahead`` ahead of ``s``.
- ``resample_into(src, num_src, s0, ds, max_length, out) -> n``: vertices of the
  polyline ``src[:num_src]`` from its arc length ``s0`` every ``ds`` into
  ``out`` (at most ``len(out)`` points, at most ``max_length`` long); returns
  the count (0 if shorter than one segment). Only whole segments: the path
  ends at the last multiple of ``ds``.

:func:`resample` is the validating Python wrapper of the family; the NumPy
twins (``*_np``) are the reference the tests hold the kernels to.
"""

from __future__ import annotations

import math

import numba
import numpy as np

DS = 1.0
"""Default vertex spacing of paths [m]."""

P_MAX = 64
"""Default path buffer length (vertices): 63 m at ``DS`` = 1 m."""


@numba.njit(cache=True, nogil=True)
def path_point(points, n, ds, s):
    """Pose (x, y [m], heading [rad]) at arc length ``s`` [m] (clamped to the ends) of the path
    ``points`` (P, 2) with ``n`` vertices ``ds`` [m] apart."""
    k_f = s / ds
    if k_f <= 0.0:
        k, t = 0, 0.0
    elif k_f >= n - 1:
        k, t = n - 2, 1.0
    else:
        k = int(k_f)
        if k > n - 2:
            k = n - 2
        t = k_f - k
    ax, ay = points[k, 0], points[k, 1]
    bx, by = points[k + 1, 0], points[k + 1, 1]
    return ax + (bx - ax) * t, ay + (by - ay) * t, math.atan2(by - ay, bx - ax)


@numba.njit(cache=True, nogil=True)
def path_project(points, n, ds, x, y, s_guess, back, ahead):
    """Foot point of (x, y) [m] on the segments of the path ``points`` (P, 2), ``n`` vertices ``ds`` [m]
    apart, within [s_guess - back, s_guess + ahead] [m].

    Returns:
        (s [m], d [m]): its arc length and signed offset (positive to the left).
    """
    k0 = int(math.floor((s_guess - back) / ds))
    k1 = int(math.floor((s_guess + ahead) / ds))
    if k0 < 0:
        k0 = 0
    if k1 > n - 2:
        k1 = n - 2
    if k0 > k1:
        k0 = k1
    best = 1e300
    best_s = 0.0
    best_d = 0.0
    for k in range(k0, k1 + 1):
        ax, ay = points[k, 0], points[k, 1]
        ex, ey = points[k + 1, 0] - ax, points[k + 1, 1] - ay
        len2 = ex * ex + ey * ey
        t = 0.0
        if len2 > 0.0:
            t = ((x - ax) * ex + (y - ay) * ey) / len2
            if t < 0.0:
                t = 0.0
            elif t > 1.0:
                t = 1.0
        fx, fy = ax + ex * t, ay + ey * t
        d2 = (x - fx) ** 2 + (y - fy) ** 2
        if d2 < best:
            best = d2
            best_s = (k + t) * ds
            cross = ex * (y - ay) - ey * (x - ax)
            best_d = math.sqrt(d2) if cross >= 0.0 else -math.sqrt(d2)
    return best_s, best_d


@numba.njit(cache=True, nogil=True)
def ahead_on_path(points, n, ds, s_self, x, y, heading, reach, lane_half, cos_tol):
    """Whether a body at (x, y) [m] heading ``heading`` [rad] is ahead on the path, in its lane.

    The path ``points`` (P, 2), ``n`` vertices ``ds`` [m] apart, is the follower's own (its
    intention, or the ego's route), and ``s_self`` [m] the follower's arc length on it. The body is
    ahead when its foot point lies past ``s_self`` and within ``reach`` [m] of it, its centre within
    ``lane_half`` [m] of the path, and its heading within the angle of cosine ``cos_tol`` of the
    path's direction at the foot point. Car-following is defined by this: a leader is whoever is
    ahead on the follower's path, whatever way it came there (a cut-in once it is in the lane).
    """
    if n < 2 or lane_half <= 0.0:
        return False
    s, d = path_project(points, n, ds, x, y, s_self, 0.0, reach)
    if s <= s_self + 1e-9 or s > s_self + reach or abs(d) > lane_half:
        return False
    _, _, ph = path_point(points, n, ds, s)
    return math.cos(heading - ph) >= cos_tol


@numba.njit(cache=True, nogil=True)
def pursuit_velocity(points, n, ds, s, x, y, lookahead, speed):
    """Velocity (vx, vy) [m/s] of size ``speed`` from (x, y) [m] towards the path point ``lookahead`` [m]
    ahead of arc length ``s`` [m] (along the path's heading when already there)."""
    tx, ty, h = path_point(points, n, ds, s + lookahead)
    dx, dy = tx - x, ty - y
    d = math.hypot(dx, dy)
    if d < 1e-6:
        return speed * math.cos(h), speed * math.sin(h)
    return speed * dx / d, speed * dy / d


@numba.njit(cache=True, nogil=True)
def resample_into(src, num_src, s0, ds, max_length, out):
    """Vertices every ``ds`` [m] of the polyline ``src[:num_src]`` (m, 2) from its arc length ``s0`` [m], at
    most ``max_length`` [m], into ``out`` (P, 2); returns the count (0 if under two)."""
    cap = out.shape[0]
    # Walk the source once; emit a vertex at every multiple of ds past s0.
    target = s0
    seg_start = 0.0
    n = 0
    limit = s0 + max_length + 1e-9
    for k in range(num_src - 1):
        ax, ay = src[k, 0], src[k, 1]
        ex, ey = src[k + 1, 0] - ax, src[k + 1, 1] - ay
        seg = math.sqrt(ex * ex + ey * ey)
        seg_end = seg_start + seg
        while target <= seg_end + 1e-9 and n < cap and target <= limit:
            t = 0.0 if seg <= 0.0 else (target - seg_start) / seg
            if t > 1.0:
                t = 1.0
            if t < 0.0:
                t = 0.0
            out[n, 0] = ax + ex * t
            out[n, 1] = ay + ey * t
            n += 1
            target = s0 + n * ds
        if n >= cap or target > limit:
            break
        seg_start = seg_end
    return n if n >= 2 else 0


def path_length(n: int, ds: float) -> float:
    """Length [m] of a path of ``n`` vertices ``ds`` [m] apart, measured along it as its arc lengths are."""
    return (n - 1) * ds


def resample(points, ds: float = DS, num_points: int = P_MAX, s0: float = 0.0,
              max_length: float = math.inf) -> tuple[np.ndarray, int]:
    """A polyline as a fixed-spacing path buffer.

    Args:
        points: (m, 2) polyline vertices [m].
        ds: spacing [m], > 0.
        num_points: buffer length P.
        s0: start at this arc length of the polyline [m].
        max_length: cut after this length [m].

    Returns:
        (buffer (P, 2) float64 with unused rows NaN, n valid rows; 0 if the
        polyline is shorter than ``ds``).
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must be (m, 2), not {pts.shape}")
    if not ds > 0.0:
        raise ValueError(f"ds must be positive, not {ds}")
    if num_points < 2:
        raise ValueError("a path buffer needs at least 2 points")
    out = np.full((num_points, 2), np.nan)
    n = resample_into(pts, len(pts), float(s0), float(ds), float(max_length), out)
    out[n:] = np.nan
    return out, int(n)


# ---------------------------------------------------------------- NumPy twins
def resample_np(points, ds, num_points, s0=0.0, max_length=math.inf):
    """NumPy twin of :func:`resample_into` (through arc-length interpolation)."""
    pts = np.asarray(points, dtype=np.float64)
    arc = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))))
    end = min(arc[-1], s0 + max_length)
    count = min(int(np.floor((end - s0) / ds + 1e-9)) + 1, num_points)
    if count < 2:
        return np.empty((0, 2)), 0
    s = s0 + ds * np.arange(count)
    return np.column_stack([np.interp(s, arc, pts[:, 0]), np.interp(s, arc, pts[:, 1])]), count


def path_point_np(points, n, ds, s):
    """NumPy twin of :func:`path_point`, vectorised over ``s``."""
    s = np.clip(np.asarray(s, dtype=np.float64), 0.0, (n - 1) * ds)
    k = np.minimum((s / ds).astype(np.int64), n - 2)
    t = s / ds - k
    a, b = points[k], points[k + 1]
    xy = a + (b - a) * t[..., None]
    return xy[..., 0], xy[..., 1], np.arctan2(b[..., 1] - a[..., 1], b[..., 0] - a[..., 0])


def path_project_np(points, n, ds, x, y):
    """NumPy twin of :func:`path_project` over the whole path: (s, d)."""
    a, b = points[: n - 1], points[1:n]
    e = b - a
    len2 = np.einsum("ij,ij->i", e, e)
    t = np.clip(((x - a[:, 0]) * e[:, 0] + (y - a[:, 1]) * e[:, 1]) / len2, 0.0, 1.0)
    f = a + e * t[:, None]
    d = np.hypot(x - f[:, 0], y - f[:, 1])
    k = int(np.argmin(d))
    cross = e[k, 0] * (y - a[k, 1]) - e[k, 1] * (x - a[k, 0])
    return (k + t[k]) * ds, float(np.copysign(d[k], cross))


def ahead_on_path_np(points, n, ds, s_self, x, y, heading, reach, lane_half, cos_tol):
    """NumPy twin of :func:`ahead_on_path`: the foot point searched over the window's segments with
    array operations."""
    if n < 2 or lane_half <= 0.0:
        return False
    k0 = max(int(np.floor(s_self / ds)), 0)
    k1 = min(int(np.floor((s_self + reach) / ds)), n - 2)
    k0 = min(k0, k1)
    a, b = points[k0:k1 + 1], points[k0 + 1:k1 + 2]
    e = b - a
    len2 = np.einsum("ij,ij->i", e, e)
    t = np.clip(np.where(len2 > 0, ((x - a[:, 0]) * e[:, 0] + (y - a[:, 1]) * e[:, 1]) / np.where(len2 > 0, len2, 1.0),
                         0.0), 0.0, 1.0)
    f = a + e * t[:, None]
    dist = np.hypot(x - f[:, 0], y - f[:, 1])
    k = int(np.argmin(dist))
    s = (k0 + k + t[k]) * ds
    if s <= s_self + 1e-9 or s > s_self + reach or dist[k] > lane_half:
        return False
    tangent = np.arctan2(e[k, 1], e[k, 0]) if t[k] < 1.0 or k0 + k + 1 >= n - 1 else None
    if tangent is None:  # the foot point is a vertex: the next segment's direction, as path_point
        nxt = points[k0 + k + 2] - points[k0 + k + 1]
        tangent = np.arctan2(nxt[1], nxt[0])
    return bool(np.cos(heading - tangent) >= cos_tol)

