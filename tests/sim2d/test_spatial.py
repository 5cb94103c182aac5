"""Neighbour grid and spawn-point grid against brute force."""

import numpy as np

from sim2d import spatial


def test_grid_neighbours_match_all_pairs():
    rng = np.random.default_rng(5)
    xy = rng.uniform(-500, 500, (400, 2))
    xy[:50] = rng.uniform(-5, 5, (50, 2))          # a dense clump as well
    valid = rng.random(400) > 0.1
    for i in range(0, 400, 7):
        np.testing.assert_array_equal(spatial.neighbours(xy, valid, 12.0, i), spatial.neighbours_np(xy, valid, 12.0, i))


def test_ring_sample_stays_in_the_ring_and_covers_it():
    rng = np.random.default_rng(6)
    pts = rng.uniform(0, 400, (20000, 2))
    grid = spatial.build_point_grid(pts, 20.0)
    hits = []
    for u in rng.random(4000):
        k = spatial.ring_sample(*grid, pts, 200.0, 200.0, 30.0, 90.0, u)
        if k >= 0:
            hits.append(k)
    d = np.hypot(*(pts[hits] - 200.0).T)
    assert d.min() >= 30.0 and d.max() <= 90.0
    assert len(hits) > 1500
    # Uniform over the ring's area: as many inside r = sqrt((30^2 + 90^2) / 2) as outside.
    r_mid = np.sqrt((30.0 ** 2 + 90.0 ** 2) / 2)
    assert abs(np.mean(d < r_mid) - 0.5) < 0.05
    assert spatial.ring_sample(*grid, pts, 5000.0, 5000.0, 0.0, 10.0, 0.5) == -1
