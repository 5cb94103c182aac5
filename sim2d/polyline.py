"""Polylines with an arc-length parametrisation, in lane coordinates (s along, d across)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def arc_lengths(points: np.ndarray) -> np.ndarray:
    """Cumulative arc length of a polyline.

    Args:
        points: (n, 2) vertices [m].

    Returns:
        (n,) distance from the first vertex along the polyline [m], starting at 0.
    """
    seg = np.hypot(*np.diff(points, axis=0).T)
    return np.concatenate(([0.0], np.cumsum(seg)))


def dedupe(points: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Drop vertices closer than ``eps`` [m] to the previous one (zero-length segments)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(points) < 2:
        return points
    keep = np.concatenate(([True], np.hypot(*np.diff(points, axis=0).T) > eps))
    return points[keep]


@dataclass(frozen=True, eq=False)
class Polyline:
    """A path in the plane, parametrised by arc length.

    Attributes:
        points: (n, 2) vertices [m], n >= 2, no zero-length segment.
        s: (n,) cumulative arc length at each vertex [m], s[0] = 0.
    """

    points: np.ndarray
    s: np.ndarray

    @classmethod
    def from_points(cls, points: np.ndarray) -> "Polyline":
        pts = dedupe(points)
        if len(pts) < 2:
            raise ValueError("a polyline needs two distinct points")
        pts.setflags(write=False)
        s = arc_lengths(pts)
        s.setflags(write=False)
        return cls(pts, s)

    @property
    def length(self) -> float:
        """Total length [m]."""
        return float(self.s[-1])

    def _segment(self, s: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2)

    def point_at(self, s) -> np.ndarray:
        """Point(s) at arc length ``s`` [m], clamped to the ends; shape (..., 2)."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        i = self._segment(s)
        t = ((s - self.s[i]) / (self.s[i + 1] - self.s[i]))[..., None]
        return self.points[i] * (1.0 - t) + self.points[i + 1] * t

    def heading_at(self, s) -> np.ndarray:
        """Heading [rad] of the segment at arc length ``s`` [m]."""
        i = self._segment(np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length))
        d = self.points[i + 1] - self.points[i]
        return np.arctan2(d[..., 1], d[..., 0])

    def project(self, xy) -> tuple[float, float, float]:
        """Closest point of the polyline to ``xy``.

        Returns:
            (s, d, dist): arc length of the foot point [m], signed offset [m]
            (positive to the left of the direction of travel), distance [m].
        """
        xy = np.asarray(xy, dtype=np.float64)
        a, b = self.points[:-1], self.points[1:]
        ab = b - a
        seg_len2 = np.einsum("ij,ij->i", ab, ab)
        t = np.clip(np.einsum("ij,ij->i", xy - a, ab) / seg_len2, 0.0, 1.0)
        foot = a + ab * t[:, None]
        dist = np.hypot(*(xy - foot).T)
        i = int(np.argmin(dist))
        cross = ab[i, 0] * (xy[1] - a[i, 1]) - ab[i, 1] * (xy[0] - a[i, 0])
        s = self.s[i] + t[i] * np.sqrt(seg_len2[i])
        return float(s), float(np.copysign(dist[i], cross)), float(dist[i])

    def resample(self, step: float) -> "Polyline":
        """The same path with vertices every ``step`` [m] (and at both ends)."""
        n = max(int(np.ceil(self.length / step)), 1)
        return Polyline.from_points(self.point_at(np.linspace(0.0, self.length, n + 1)))

    def slice(self, s0: float, s1: float) -> "Polyline":
        """The part between arc lengths ``s0`` < ``s1`` [m]."""
        s0, s1 = max(s0, 0.0), min(s1, self.length)
        inner = self.points[(self.s > s0) & (self.s < s1)]
        return Polyline.from_points(np.vstack([self.point_at(s0), inner, self.point_at(s1)]))
