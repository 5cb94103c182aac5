"""Oriented-box collisions, exact, by the separating axis theorem.

Two rectangles are disjoint iff their projections on one of the four edge
normals are. A box is (centre x, y [m], heading [rad], length, width [m]),
length along the heading.

Kernels (``numba.njit``, callable from other njit code):

- ``box_separation(x1, y1, h1, l1, w1, x2, y2, h2, l2, w2) -> float``: the
  largest gap between the boxes' projections over the four axes [m]. Positive:
  disjoint (and the value is a lower bound on their distance, exact when the
  closest features are an edge and a parallel edge or a corner); zero or less:
  overlapping or touching (minus the penetration depth).
- ``boxes_overlap(...) -> bool``: ``box_separation(...) < 0``, strictly
  overlapping (touching is not a collision).
- ``ego_hits(ego_x, ego_y, ego_h, ego_l, ego_w, xy, heading, length, width,
  valid, out) -> int``: marks in ``out`` (bool, (n,)) the valid boxes that
  overlap the ego's; returns how many.

:func:`overlap` is the family's checked wrapper.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def box_separation(x1, y1, h1, l1, w1, x2, y2, h2, l2, w2):
    """The largest gap [m] between the projections of two boxes (centre x, y [m], heading [rad], length,
    width [m]) over their four edge normals: > 0 disjoint, <= 0 touching or overlapping."""
    dx, dy = x2 - x1, y2 - y1
    c1, s1 = math.cos(h1), math.sin(h1)
    c2, s2 = math.cos(h2), math.sin(h2)
    a1, b1 = 0.5 * l1, 0.5 * w1
    a2, b2 = 0.5 * l2, 0.5 * w2
    # Relative rotation terms, shared by all four axes.
    cc = abs(c1 * c2 + s1 * s2)
    cs = abs(c1 * s2 - s1 * c2)
    # Axes of box 1: its heading and its normal.
    g0 = abs(dx * c1 + dy * s1) - (a1 + a2 * cc + b2 * cs)
    g1 = abs(-dx * s1 + dy * c1) - (b1 + a2 * cs + b2 * cc)
    # Axes of box 2.
    g2 = abs(dx * c2 + dy * s2) - (a2 + a1 * cc + b1 * cs)
    g3 = abs(-dx * s2 + dy * c2) - (b2 + a1 * cs + b1 * cc)
    return max(max(g0, g1), max(g2, g3))


@numba.njit(cache=True, nogil=True)
def boxes_overlap(x1, y1, h1, l1, w1, x2, y2, h2, l2, w2):
    """Whether two boxes (as in :func:`box_separation`) strictly overlap."""
    return box_separation(x1, y1, h1, l1, w1, x2, y2, h2, l2, w2) < 0.0


@numba.njit(cache=True, nogil=True)
def ego_hits(ego_x, ego_y, ego_h, ego_l, ego_w, xy, heading, length, width, valid, out):
    """Mark in ``out`` (n,) bool every valid box that overlaps the ego's; return how many.

    The ego: centre ego_x, ego_y [m], heading ego_h [rad], ego_l x ego_w [m].
    The agents: ``xy`` (n, 2) [m], ``heading`` (n,) [rad], ``length``,
    ``width`` (n,) [m], ``valid`` (n,) bool. ``out`` is only ever set, never cleared.
    """
    r_ego = 0.5 * math.hypot(ego_l, ego_w)
    count = 0
    for i in range(xy.shape[0]):
        if not valid[i]:
            continue
        reach = r_ego + 0.5 * math.hypot(length[i], width[i])
        dx, dy = xy[i, 0] - ego_x, xy[i, 1] - ego_y
        if dx * dx + dy * dy >= reach * reach:
            continue
        if boxes_overlap(ego_x, ego_y, ego_h, ego_l, ego_w, xy[i, 0], xy[i, 1], heading[i], length[i], width[i]):
            out[i] = True
            count += 1
    return count


def overlap(box1, box2) -> bool:
    """Whether two boxes ``(x, y, heading, length, width)`` strictly overlap."""
    b1, b2 = (tuple(float(v) for v in b) for b in (box1, box2))
    if len(b1) != 5 or len(b2) != 5:
        raise ValueError("a box is (x, y, heading, length, width)")
    if min(b1[3], b1[4], b2[3], b2[4]) <= 0.0:
        raise ValueError("box sides must be positive")
    return bool(boxes_overlap(*b1, *b2))


# ---------------------------------------------------------------- NumPy twin
def box_corners_np(x, y, h, l, w) -> np.ndarray:
    """(4, 2) corners of a box."""
    c, s = np.cos(h), np.sin(h)
    u, v = np.array([c, s]) * l / 2, np.array([-s, c]) * w / 2
    centre = np.array([x, y])
    return np.array([centre + u + v, centre - u + v, centre - u - v, centre + u - v])


def box_separation_np(box1, box2) -> float:
    """NumPy twin of :func:`box_separation`: projections of the corners on each axis."""
    p, q = box_corners_np(*box1), box_corners_np(*box2)
    gaps = []
    for h in (box1[2], box2[2]):
        for ax in (np.array([np.cos(h), np.sin(h)]), np.array([-np.sin(h), np.cos(h)])):
            a, b = p @ ax, q @ ax
            gaps.append(max(b.min() - a.max(), a.min() - b.max()))
    return float(max(gaps))
