"""Neighbour search: a hashed uniform grid for agents, a static grid for spawn points.

*Agent grid* (rebuilt every step, O(n)): square cells of side ``cell`` [m]
hashed into ``B`` buckets (a power of two, >= 2 n), so it needs no map bounds
and costs nothing per empty cell. A bucket may hold agents of several cells
(hash collisions); a query checks real distances anyway and visits each bucket
once.

- ``grid_build(xy, valid, cell, bucket_start, items) -> None``: counting sort
  of the valid rows of ``xy`` (n, 2) into ``bucket_start`` (B + 1,) and
  ``items`` (n,) (agent indices, bucket after bucket).
- ``grid_buckets(x, y, cell, num_buckets, out9) -> int``: the distinct buckets
  of the 3 x 3 cells around ``(x, y)`` into ``out9`` (9,) int64; returns the
  count. Everything within ``cell`` of the point is in them.

*Point grid* (built once per map, NumPy): a bounded grid of fixed points (lane
and sidewalk spawn spots) for drawing a uniform point inside a ring.

- ``ring_sample(origin, cell, shape, start, items, points, cx, cy, r_in,
  r_out, u) -> int``: with one uniform ``u`` in [0, 1), a point drawn
  uniformly from the cells that overlap the ring's bounding box, or -1 if it
  falls outside the ring or there is none (callers retry with fresh numbers).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _bucket(cx, cy, mask):
    return ((cx * 73856093) ^ (cy * 19349663)) & mask


@numba.njit(cache=True, nogil=True)
def grid_build(xy, valid, cell, bucket_start, items):
    num_buckets = bucket_start.shape[0] - 1
    mask = num_buckets - 1
    bucket_start[:] = 0
    n = xy.shape[0]
    keys = np.empty(n, dtype=np.int64)
    for i in range(n):
        if valid[i]:
            k = _bucket(int(math.floor(xy[i, 0] / cell)), int(math.floor(xy[i, 1] / cell)), mask)
            keys[i] = k
            bucket_start[k + 1] += 1
        else:
            keys[i] = -1
    for b in range(num_buckets):
        bucket_start[b + 1] += bucket_start[b]
    fill = bucket_start[:-1].copy()
    for i in range(n):
        k = keys[i]
        if k >= 0:
            items[fill[k]] = i
            fill[k] += 1


@numba.njit(cache=True, nogil=True)
def grid_buckets(x, y, cell, num_buckets, out9):
    mask = num_buckets - 1
    cx, cy = int(math.floor(x / cell)), int(math.floor(y / cell))
    count = 0
    for ix in range(cx - 1, cx + 2):
        for iy in range(cy - 1, cy + 2):
            b = _bucket(ix, iy, mask)
            seen = False
            for k in range(count):
                if out9[k] == b:
                    seen = True
                    break
            if not seen:
                out9[count] = b
                count += 1
    return count


def num_buckets_for(capacity: int) -> int:
    """The bucket count for ``capacity`` agents: a power of two, at least 2 x capacity, at least 64."""
    return 1 << max(6, int(math.ceil(math.log2(max(2 * capacity, 2)))))


def neighbours(xy, valid, cell: float, i: int) -> np.ndarray:
    """Agents within ``cell`` [m] of agent ``i`` through the grid (checked wrapper, for tests)."""
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    valid = np.ascontiguousarray(valid, dtype=np.bool_)
    if xy.ndim != 2 or xy.shape[1] != 2 or valid.shape != (len(xy),):
        raise ValueError("xy must be (n, 2) and valid (n,)")
    if not cell > 0:
        raise ValueError("cell must be positive")
    nb = num_buckets_for(len(xy))
    start = np.zeros(nb + 1, dtype=np.int64)
    items = np.zeros(len(xy), dtype=np.int64)
    grid_build(xy, valid, float(cell), start, items)
    out9 = np.zeros(9, dtype=np.int64)
    found = []
    for k in range(grid_buckets(xy[i, 0], xy[i, 1], float(cell), nb, out9)):
        b = out9[k]
        for j in items[start[b]:start[b + 1]]:
            if j != i and np.hypot(*(xy[j] - xy[i])) <= cell:
                found.append(int(j))
    return np.array(sorted(found), dtype=np.int64)


def neighbours_np(xy, valid, cell: float, i: int) -> np.ndarray:
    """NumPy twin of :func:`neighbours`: all pairs."""
    d = np.hypot(*(np.asarray(xy) - np.asarray(xy)[i]).T)
    hit = (d <= cell) & np.asarray(valid)
    hit[i] = False
    return np.flatnonzero(hit)


# ---------------------------------------------------------------- point grid
def build_point_grid(points: np.ndarray, cell: float):
    """A static grid over fixed points.

    Args:
        points: (m, 2) [m].
        cell: cell side [m].

    Returns:
        (origin (2,), cell, shape (2,) int64 cells in x and y, start (cells + 1,),
        items (m,)): the points of cell ``ix * shape[1] + iy`` are
        ``items[start[c]:start[c + 1]]``.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(points) == 0:
        return np.zeros(2), float(cell), np.ones(2, dtype=np.int64), np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64)
    origin = points.min(axis=0) - 1e-6
    ij = np.floor((points - origin) / cell).astype(np.int64)
    shape = ij.max(axis=0) + 1
    c = ij[:, 0] * shape[1] + ij[:, 1]
    order = np.argsort(c, kind="stable")
    start = np.zeros(int(shape[0] * shape[1]) + 1, dtype=np.int64)
    np.add.at(start, c + 1, 1)
    return origin, float(cell), shape.astype(np.int64), np.cumsum(start), order.astype(np.int64)


@numba.njit(cache=True, nogil=True)
def ring_sample(origin, cell, shape, start, items, points, cx, cy, r_in, r_out, u):
    if items.shape[0] == 0:
        return -1
    i0 = max(int(math.floor((cx - r_out - origin[0]) / cell)), 0)
    i1 = min(int(math.floor((cx + r_out - origin[0]) / cell)), shape[0] - 1)
    j0 = max(int(math.floor((cy - r_out - origin[1]) / cell)), 0)
    j1 = min(int(math.floor((cy + r_out - origin[1]) / cell)), shape[1] - 1)
    if i0 > i1 or j0 > j1:
        return -1
    total = 0
    for i in range(i0, i1 + 1):
        c = i * shape[1]
        total += start[c + j1 + 1] - start[c + j0]
    if total == 0:
        return -1
    pick = int(u * total)
    if pick >= total:
        pick = total - 1
    for i in range(i0, i1 + 1):
        c = i * shape[1]
        here = start[c + j1 + 1] - start[c + j0]
        if pick < here:
            k = items[start[c + j0] + pick]
            d2 = (points[k, 0] - cx) ** 2 + (points[k, 1] - cy) ** 2
            if r_in * r_in <= d2 <= r_out * r_out:
                return k
            return -1
        pick -= here
    return -1
