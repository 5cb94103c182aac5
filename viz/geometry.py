"""Plain-array geometry for the scene: segments from polylines, lane strips, agent bodies.

Everything here is NumPy in, NumPy out; nothing knows about viser. The world
is the x-y plane [m] with z up.
"""

from __future__ import annotations

import numpy as np

# Heights of the bodies by kind: car, bike, pedestrian [m].
KIND_HEIGHT = np.array([1.5, 1.3, 1.7])
EGO_HEIGHT = 1.6


def polyline_segments(points: np.ndarray, z: float = 0.0) -> np.ndarray:
    """(n - 1, 2, 3) segments joining consecutive vertices of an (n, 2) polyline."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 2:
        return np.zeros((0, 2, 3))
    seg = np.empty((len(pts) - 1, 2, 3))
    seg[:, 0, :2], seg[:, 1, :2] = pts[:-1], pts[1:]
    seg[:, :, 2] = z
    return seg


def dotted_segments(points: np.ndarray, z: float = 0.0, dash: float = 0.8, gap: float = 0.8) -> np.ndarray:
    """(k, 2, 3) dashes of length ``dash`` every ``dash + gap`` metres along an (n, 2) polyline."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 2:
        return np.zeros((0, 2, 3))
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    if s[-1] <= 0.0:
        return np.zeros((0, 2, 3))
    starts = np.arange(0.0, s[-1], dash + gap)
    ends = np.minimum(starts + dash, s[-1])
    seg = np.empty((len(starts), 2, 3))
    seg[:, 0, 0], seg[:, 0, 1] = np.interp(starts, s, pts[:, 0]), np.interp(starts, s, pts[:, 1])
    seg[:, 1, 0], seg[:, 1, 1] = np.interp(ends, s, pts[:, 0]), np.interp(ends, s, pts[:, 1])
    seg[:, :, 2] = z
    return seg


def _normals(points: np.ndarray) -> np.ndarray:
    """(n, 2) unit left normals at the vertices of an (n, 2) polyline (averaged at inner vertices)."""
    d = np.diff(points, axis=0)
    d /= np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)[:, None]
    t = np.empty_like(points)
    t[0], t[-1] = d[0], d[-1]
    t[1:-1] = d[:-1] + d[1:]
    t /= np.maximum(np.hypot(t[:, 0], t[:, 1]), 1e-12)[:, None]
    return np.column_stack([-t[:, 1], t[:, 0]])


def lane_edges(points: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Left and right edges, each (n, 2), of a lane of ``width`` [m] around its (n, 2) centreline."""
    n = _normals(np.asarray(points, dtype=np.float64))
    half = 0.5 * width
    return points + half * n, points - half * n


def strip_mesh(points: np.ndarray, width: float, z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Triangles covering a lane: vertices (2n, 3) and faces (2 (n - 1), 3), facing up."""
    left, right = lane_edges(points, width)
    n = len(points)
    verts = np.empty((2 * n, 3))
    verts[0::2, :2], verts[1::2, :2] = left, right
    verts[:, 2] = z
    i = np.arange(n - 1)
    a, b, c, d = 2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3
    # Counter-clockwise seen from above for a path going forwards: right, next-left, left.
    faces = np.concatenate([np.column_stack([b, c, a]), np.column_stack([b, d, c])])
    return verts, faces.astype(np.uint32)


def body_mesh() -> tuple[np.ndarray, np.ndarray]:
    """A unit body (1 x 1 x 1, centred on the ground point) whose top slopes down at the front.

    Scaled per axis to an agent's length, width and height, the slope shows
    which way it faces.
    """
    x0, x1, y0, y1 = -0.5, 0.5, -0.5, 0.5
    verts = np.array([
        [x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0],       # bottom 0-3
        [x0, y0, 1.0], [0.2, y0, 1.0], [0.2, y1, 1.0], [x0, y1, 1.0],     # top 4-7
        [x1, y0, 0.55], [x1, y1, 0.55],                                   # front top 8-9
    ])
    faces = np.array([
        [0, 2, 1], [0, 3, 2],            # bottom
        [4, 5, 6], [4, 6, 7],            # top
        [5, 8, 9], [5, 9, 6],            # slope
        [0, 1, 8], [0, 8, 5], [0, 5, 4],  # right side
        [3, 7, 6], [3, 6, 9], [3, 9, 2],  # left side
        [1, 2, 9], [1, 9, 8],            # front
        [0, 4, 7], [0, 7, 3],            # back
    ], dtype=np.uint32)
    return verts, faces


def yaw_quaternions(heading: np.ndarray) -> np.ndarray:
    """(n, 4) wxyz quaternions of rotations by ``heading`` (n,) [rad] about z."""
    h = 0.5 * np.asarray(heading, dtype=np.float64)
    q = np.zeros((len(h), 4))
    q[:, 0], q[:, 3] = np.cos(h), np.sin(h)
    return q

