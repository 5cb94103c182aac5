"""Oriented-box collisions: SAT against shapely and the NumPy twin."""

import math

import numpy as np
import pytest
from shapely.geometry import Polygon

from sim2d import collision


def _poly(box):
    return Polygon(collision.box_corners_np(*box))


def test_sat_agrees_with_shapely_and_twin():
    rng = np.random.default_rng(2)
    hits = 0
    for _ in range(2000):
        b1 = (0.0, 0.0, rng.uniform(-math.pi, math.pi), rng.uniform(0.4, 5), rng.uniform(0.4, 2.5))
        b2 = (rng.uniform(-6, 6), rng.uniform(-6, 6), rng.uniform(-math.pi, math.pi), rng.uniform(0.4, 5),
              rng.uniform(0.4, 2.5))
        sep = collision.box_separation(*b1, *b2)
        assert sep == pytest.approx(collision.box_separation_np(b1, b2), abs=1e-9)
        p1, p2 = _poly(b1), _poly(b2)
        if abs(sep) > 1e-7:
            assert (sep < 0) == (p1.intersection(p2).area > 1e-9)
        if sep > 0:
            assert p1.distance(p2) >= sep - 1e-9   # a lower bound on the distance
        hits += sep < 0
    assert 200 < hits < 1800


def test_touching_is_not_a_collision():
    assert not collision.overlap((0, 0, 0, 4, 2), (4, 0, 0, 4, 2))
    assert collision.overlap((0, 0, 0, 4, 2), (3.99, 0, 0, 4, 2))
    # A corner into a side, rotated 45 deg: just in, just out.
    d = 1.0 + math.sqrt(2)
    assert collision.overlap((0, 0, 0, 2, 2), (d - 1e-3, 0, math.pi / 4, 2, 2))
    assert not collision.overlap((0, 0, 0, 2, 2), (d + 1e-3, 0, math.pi / 4, 2, 2))
    with pytest.raises(ValueError):
        collision.overlap((0, 0, 0, 0, 2), (1, 0, 0, 1, 1))


def test_ego_hits_marks_overlapping_valid_boxes():
    xy = np.array([[3.0, 0.0], [0.0, 1.9], [0.0, 1.7], [0.0, 0.0]])
    heading = np.zeros(4)
    length, width = np.full(4, 4.5), np.full(4, 1.8)
    valid = np.array([True, True, True, False])
    out = np.zeros(4, dtype=bool)
    assert collision.ego_hits(0.0, 0.0, 0.0, 4.5, 1.8, xy, heading, length, width, valid, out) == 2
    assert out.tolist() == [True, False, True, False]
