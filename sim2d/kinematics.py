"""Vehicle and pedestrian motion: a kinematic bicycle, pure pursuit, velocity tracking.

The bicycle is referenced at the box centre with the axles ``wheelbase / 2``
either side of it: slip angle ``beta = atan(tan(steer) / 2)``, velocity along
``heading + beta``, yaw rate ``speed * sin(beta) / (wheelbase / 2)``. A step is
integrated exactly for constant steering (the centre moves on a circular arc)
with the speed ramped by the acceleration and clamped to ``[0, v_max]``
(the distance covered is the exact integral of the clamped speed).

Kernels (``numba.njit``, callable from other njit code; SI units, angles in rad):

- ``bicycle_step(x, y, heading, speed, steer, accel, wheelbase, v_max, dt)
  -> (x, y, heading, speed)``.
- ``pure_pursuit_steer(x, y, heading, speed, points, n, ds, s, lookahead_min,
  lookahead_gain, wheelbase, max_steer) -> steer``: steering towards the path
  point ``max(lookahead_min, lookahead_gain * speed)`` ahead of arc length ``s``
  of a fixed-spacing path (see :mod:`sim2d.paths`).
- ``ego_step(x, y, heading, speed, progress, accel, points, n, ds, wheelbase,
  v_max, max_steer, lookahead_min, lookahead_gain, dt)
  -> (x, y, heading, speed, progress, steer)``: one (sub)step of the ego on its
  reference path with the caller's acceleration [m/s^2] (the planner's ACC +3,
  CUR 0, DEC -3, or any value), progress re-projected onto the path.
- ``agent_controls(heading, speed, vx, vy, holonomic, wheelbase, max_steer,
  max_accel, max_decel, pursuit_time, noise0, noise1, sigma0, sigma1, dt)
  -> (c0, c1)``: turns a chosen velocity ``(vx, vy)`` [m/s] (from
  :mod:`sim2d.gamma`) into controls held over a step. Vehicles: ``(accel,
  steer)`` by pure pursuit on the point ``pursuit_time`` seconds ahead along
  the chosen velocity, plus noise ``sigma0 * noise0`` [m/s^2] and
  ``sigma1 * noise1`` [rad]. Pedestrians (``holonomic``): the new velocity
  ``(vx, vy)`` reached under the acceleration limit, plus noise ``sigma0 *
  (noise0, noise1)`` [m/s]. ``noise*`` are standard normals from the caller.
- ``agent_advance(x, y, heading, speed, c0, c1, holonomic, wheelbase, v_max, dt)
  -> (x, y, heading, speed)``: one substep under those controls.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sim2d import paths


@numba.njit(cache=True, nogil=True)
def wrap_angle(a):
    """The angle ``a`` [rad] wrapped into [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(cache=True, nogil=True)
def bicycle_step(x, y, heading, speed, steer, accel, wheelbase, v_max, dt):
    """One step of the kinematic bicycle under constant steering and acceleration.

    Args: pose x, y [m], heading [rad], speed [m/s]; ``steer`` [rad]; ``accel``
    [m/s^2]; ``wheelbase`` [m]; ``v_max`` [m/s]; ``dt`` [s].

    Returns:
        (x, y, heading, speed) after ``dt``; speed clamped to [0, v_max].
    """
    # Distance travelled: exact integral of the speed ramp clamped to [0, v_max].
    v_end = speed + accel * dt
    if accel > 0.0 and v_end > v_max:
        t1 = max((v_max - speed) / accel, 0.0)
        dist = speed * t1 + 0.5 * accel * t1 * t1 + v_max * (dt - t1)
        v_end = v_max
    elif accel < 0.0 and v_end < 0.0:
        t1 = speed / -accel
        dist = 0.5 * speed * t1
        v_end = 0.0
    else:
        dist = 0.5 * (speed + v_end) * dt
    if v_end > v_max:
        v_end = v_max
    if dist < 0.0:
        dist = 0.0
    beta = math.atan(0.5 * math.tan(steer))
    dh = dist * math.sin(beta) / (0.5 * wheelbase)
    phi = heading + beta
    if abs(dh) < 1e-9:
        x += dist * math.cos(phi)
        y += dist * math.sin(phi)
    else:
        r = dist / dh
        x += r * (math.sin(phi + dh) - math.sin(phi))
        y += r * (math.cos(phi) - math.cos(phi + dh))
    return x, y, wrap_angle(heading + dh), v_end


@numba.njit(cache=True, nogil=True)
def pure_pursuit_steer(x, y, heading, speed, points, n, ds, s, lookahead_min, lookahead_gain,
                       wheelbase, max_steer):
    """Pure-pursuit steering [rad] towards the point ``max(lookahead_min, lookahead_gain * speed)`` [m]
    ahead of arc length ``s`` [m] on the path ``points`` (P, 2) with ``n`` vertices ``ds`` [m] apart; clamped to
    ``+-max_steer`` [rad]. Pose x, y [m], heading [rad], speed [m/s]; ``wheelbase`` [m]; ``lookahead_gain`` [s]."""
    look = max(lookahead_min, lookahead_gain * speed)
    tx, ty, th = paths.path_point(points, n, ds, s + look)
    dx, dy = tx - x, ty - y
    ld = math.hypot(dx, dy)
    if ld < 0.5:
        # At the path's end: aim along its last heading.
        dx, dy, ld = math.cos(th) * look, math.sin(th) * look, look
    alpha = wrap_angle(math.atan2(dy, dx) - heading)
    steer = math.atan(2.0 * wheelbase * math.sin(alpha) / ld)
    return min(max(steer, -max_steer), max_steer)


@numba.njit(cache=True, nogil=True)
def ego_step(x, y, heading, speed, progress, accel, points, n, ds, wheelbase, v_max, max_steer,
             lookahead_min, lookahead_gain, dt):
    """One (sub)step of ``dt`` [s] of the ego on its reference path ``points`` (P, 2), ``n`` vertices ``ds`` [m]
    apart, at acceleration ``accel`` [m/s^2]: pure pursuit, then the bicycle.

    Returns:
        (x, y [m], heading [rad], speed [m/s], progress [m], steer [rad]): the new
        pose, the arc length re-projected onto the path, the steering used.
    """
    steer = pure_pursuit_steer(x, y, heading, speed, points, n, ds, progress, lookahead_min,
                               lookahead_gain, wheelbase, max_steer)
    x, y, heading, speed = bicycle_step(x, y, heading, speed, steer, accel, wheelbase, v_max, dt)
    progress, _ = paths.path_project(points, n, ds, x, y, progress, 1.0, 2.0 + v_max * dt)
    return x, y, heading, speed, progress, steer


@numba.njit(cache=True, nogil=True)
def agent_controls(heading, speed, vx, vy, holonomic, wheelbase, max_steer, max_accel, max_decel,
                   pursuit_time, noise0, noise1, sigma0, sigma1, dt):
    """The controls (c0, c1) that track the chosen velocity (vx, vy) [m/s] over a step of ``dt`` [s].

    Vehicles: (acceleration [m/s^2], steering [rad]) by pure pursuit on the point
    ``pursuit_time`` [s] ahead along (vx, vy), limited by ``max_accel``,
    ``max_decel`` [m/s^2] and ``max_steer`` [rad], with noise ``sigma0 * noise0``
    and ``sigma1 * noise1``. Pedestrians (``holonomic``): the velocity
    (vx, vy) [m/s] reached under ``max_accel``, with noise ``sigma0 * (noise0,
    noise1)``. ``noise0``, ``noise1``: standard normals from the caller.
    """
    if holonomic:
        cvx, cvy = speed * math.cos(heading), speed * math.sin(heading)
        ex, ey = vx - cvx, vy - cvy
        e = math.hypot(ex, ey)
        lim = max_accel * dt
        if e > lim:
            ex, ey = ex * lim / e, ey * lim / e
        return cvx + ex + sigma0 * noise0, cvy + ey + sigma0 * noise1
    target = math.hypot(vx, vy)
    accel = (target - speed) / dt
    accel = min(max(accel, -max_decel), max_accel) + sigma0 * noise0
    steer = 0.0
    if target > 1e-3:
        ld = max(target * pursuit_time, 2.0)
        alpha = wrap_angle(math.atan2(vy, vx) - heading)
        steer = math.atan(2.0 * wheelbase * math.sin(alpha) / ld)
    steer = min(max(steer + sigma1 * noise1, -max_steer), max_steer)
    return accel, steer


@numba.njit(cache=True, nogil=True)
def agent_advance(x, y, heading, speed, c0, c1, holonomic, wheelbase, v_max, dt):
    """One substep of ``dt`` [s] of an agent under its controls (c0, c1) (see :func:`agent_controls`).

    Returns:
        (x, y [m], heading [rad], speed [m/s]); speed at most ``v_max`` [m/s].
    """
    if holonomic:
        v = math.hypot(c0, c1)
        if v > v_max:
            c0, c1, v = c0 * v_max / v, c1 * v_max / v, v_max
        if v > 0.05:
            heading = math.atan2(c1, c0)
        return x + c0 * dt, y + c1 * dt, heading, v
    return bicycle_step(x, y, heading, speed, c1, c0, wheelbase, v_max, dt)


def simulate_bicycle(x, y, heading, speed, steer, accel, *, wheelbase: float, v_max: float,
                     dt: float, num_steps: int) -> np.ndarray:
    """Roll the bicycle forward under constant controls (the family's checked wrapper).

    Args:
        x, y, heading, speed: start pose [m, m, rad, m/s].
        steer: steering angle [rad], |steer| < pi/2.
        accel: acceleration [m/s^2].
        wheelbase: [m], > 0. v_max: speed limit [m/s], >= 0. dt: step [s], > 0.

    Returns:
        (num_steps + 1, 4) states (x, y, heading, speed), the start first.
    """
    if not (wheelbase > 0 and v_max >= 0 and dt > 0 and abs(steer) < math.pi / 2):
        raise ValueError("need wheelbase > 0, v_max >= 0, dt > 0 and |steer| < pi/2")
    out = np.empty((num_steps + 1, 4))
    out[0] = x, y, heading, speed
    for k in range(num_steps):
        out[k + 1] = bicycle_step(*out[k], float(steer), float(accel), float(wheelbase), float(v_max), float(dt))
    return out


# ---------------------------------------------------------------- NumPy twins
def bicycle_step_np(x, y, heading, speed, steer, accel, wheelbase, v_max, dt):
    """NumPy twin of :func:`bicycle_step`, vectorised, by fine Euler integration."""
    x, y, h, v = (np.array(a, dtype=np.float64) for a in (x, y, heading, speed))
    beta = np.arctan(0.5 * np.tan(steer))
    sub = 2000
    h_dt = dt / sub
    for _ in range(sub):
        v_next = np.clip(v + accel * h_dt, 0.0, v_max)
        vm = 0.5 * (v + v_next)
        x = x + vm * np.cos(h + beta) * h_dt
        y = y + vm * np.sin(h + beta) * h_dt
        h = h + vm * np.sin(beta) / (0.5 * wheelbase) * h_dt
        v = v_next
    return x, y, (h + np.pi) % (2 * np.pi) - np.pi, v
