"""The exact velocity obstacle of two boxes (the crowd's constraint towards the ego) against brute force."""

import math

import numpy as np
import pytest

from sim2d import collision, gamma


def corners(hl, hw, c, s):
    return np.array([[a * hl * c - b * hw * s, a * hl * s + b * hw * c] for a in (-1, 1) for b in (-1, 1)])


def test_box_sum_hull_is_the_convex_hull_of_the_corner_sums():
    """The twin: a convex counter-clockwise polygon whose vertices are corner sums and which holds every
    corner sum is their convex hull."""
    rng = np.random.default_rng(0)
    hull = np.empty((8, 2))
    for _ in range(50):
        h1, h2 = rng.uniform(-np.pi, np.pi, 2)
        hl1, hw1, hl2, hw2 = rng.uniform(0.2, 2.5, 4)
        n = gamma.box_sum_hull(hl1, hw1, math.cos(h1), math.sin(h1), hl2, hw2, math.cos(h2), math.sin(h2), hull)
        sums = (corners(hl1, hw1, math.cos(h1), math.sin(h1))[:, None] +
                corners(hl2, hw2, math.cos(h2), math.sin(h2))[None]).reshape(-1, 2)
        got = hull[:n]
        assert 4 <= n <= 8
        edges = np.roll(got, -1, axis=0) - got
        turn = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
        assert np.all(turn > 0)                                           # convex, counter-clockwise
        for p in got:                                                     # vertices are corner sums
            assert np.min(np.hypot(*(sums - p).T)) < 1e-9
        for p in sums:                                                    # and hold every corner sum
            rel = p - got
            assert np.all(edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0] >= -1e-9)


def separations(d, box_a, box_b):
    """SAT separations of box a at the origin and box b at each relative position d (k, 2), vectorised."""
    (hl1, hw1, h1), (hl2, hw2, h2) = box_a, box_b
    c1, s1, c2, s2 = math.cos(h1), math.sin(h1), math.cos(h2), math.sin(h2)
    cc, cs = abs(c1 * c2 + s1 * s2), abs(c1 * s2 - s1 * c2)
    dx, dy = d[:, 0], d[:, 1]
    return np.max([np.abs(dx * c1 + dy * s1) - (hl1 + hl2 * cc + hw2 * cs),
                   np.abs(-dx * s1 + dy * c1) - (hw1 + hl2 * cs + hw2 * cc),
                   np.abs(dx * c2 + dy * s2) - (hl2 + hl1 * cc + hw1 * cs),
                   np.abs(-dx * s2 + dy * c2) - (hw2 + hl1 * cs + hw1 * cc)], axis=0)


def in_obstacle(rv, r, box_a, box_b, tau, samples=4000):
    """Brute force: boxes a (at 0) and b (at r) overlap at some t in (0, tau] when a moves at rv relative to b."""
    t = np.linspace(tau / samples, tau, samples)[:, None]
    return bool(np.any(separations(r[None] - t * np.asarray(rv)[None], box_a, box_b) < 0.0))


def test_nearest_boundary_point_and_normal_against_brute_force():
    rng = np.random.default_rng(3)
    hull = np.empty((8, 2))
    tau, checked, inside_seen = 2.0, 0, 0
    while checked < 40:
        h1, h2 = rng.uniform(-np.pi, np.pi, 2)
        box_a = (rng.uniform(0.3, 2.3), rng.uniform(0.3, 0.9), h1)
        box_b = (2.25, 0.9, h2)
        r = rng.uniform(-6, 6, 2)
        if collision.box_separation(0, 0, h1, 2 * box_a[0], 2 * box_a[1], *r, h2, 4.5, 1.8) < 0.2:
            continue
        rv = rng.uniform(-4, 4, 2)
        n = gamma.box_sum_hull(box_a[0], box_a[1], math.cos(h1), math.sin(h1), 2.25, 0.9, math.cos(h2),
                               math.sin(h2), hull)
        wx, wy, nx, ny, inside = gamma.box_velocity_obstacle_point(*r, *rv, hull, n, 1.0 / tau)
        assert inside == in_obstacle(rv, r, box_a, box_b, tau)
        w, nrm = np.array([wx, wy]), np.array([nx, ny])
        assert np.hypot(*nrm) == pytest.approx(1.0)
        # w is on the boundary, the normal points out of the obstacle
        assert in_obstacle(w - 0.02 * nrm, r, box_a, box_b, tau)
        assert not in_obstacle(w + 0.02 * nrm, r, box_a, box_b, tau)
        # and no point of the other side is nearer to rv than w (a ring of samples at |rv - w| - 0.02)
        dist = np.hypot(*(w - rv))
        if dist > 0.05:
            for a in np.linspace(0, 2 * np.pi, 48, endpoint=False):
                p = rv + (dist - 0.02) * np.array([math.cos(a), math.sin(a)])
                assert in_obstacle(p, r, box_a, box_b, tau) == inside
        inside_seen += inside
        checked += 1
    assert 5 <= inside_seen <= 35


def test_an_agent_beside_the_ego_does_not_close_in_sideways():
    """The case the disc missed: a bike at the ego's right rear quarter, 0.3 m from its side, steering
    back towards its path across the ego; the ego drives on at 4 m/s. The bike's new velocity keeps it
    off the ego's box over the time horizon."""
    from sim2d.gamma import GammaConfig

    cfg = GammaConfig()
    ego = (0.0, 0.0, 4.0, 0.0, 0.0, 4.5, 1.8)            # x, y, vx, vy, heading, length, width
    xy = np.array([[-1.0, -(0.9 + 0.3 + 0.3)]])       # bike centre: 0.3 m right of the ego's side
    heading = np.array([0.35])                          # heading back to the left, across the ego
    vel = 2.5 * np.array([[math.cos(0.35), math.sin(0.35)]])
    out = gamma.choose_velocities(xy, vel, heading, np.array([gamma.BIKE]), np.array([1.8]), np.array([0.6]),
                                  vel.copy(), config=cfg, ego=ego)
    v = out[0]
    rel = v - np.array([4.0, 0.0])
    tau = cfg.time_horizon[gamma.BIKE]
    t = np.linspace(0.05, tau, 60)[:, None]
    assert np.all(separations(xy[0][None] + t * rel[None], (2.25, 0.9, 0.0), (0.9, 0.3, 0.35)) > -1e-6)


@pytest.mark.parametrize("h1", [0.0, math.pi / 2, -math.pi, 0.3])
@pytest.mark.parametrize("dh", [0.0, 1e-14, 1e-9, 0.5])
def test_box_sum_hull_of_parallel_and_nearly_parallel_boxes(h1, dh):
    """Boxes whose edges are parallel (or within rounding of it) sum to their corner sums' hull too:
    a rectangle where the edges merge, never a polygon that misses a corner sum."""
    rng = np.random.default_rng(int(1e6 * (h1 + 4)) + int(dh > 0))
    hull = np.empty((8, 2))
    for _ in range(20):
        hl1, hw1, hl2, hw2 = rng.uniform(0.2, 2.5, 4)
        h2 = h1 + dh
        n = gamma.box_sum_hull(hl1, hw1, math.cos(h1), math.sin(h1), hl2, hw2, math.cos(h2), math.sin(h2), hull)
        sums = (corners(hl1, hw1, math.cos(h1), math.sin(h1))[:, None] +
                corners(hl2, hw2, math.cos(h2), math.sin(h2))[None]).reshape(-1, 2)
        got = hull[:n]
        edges = np.roll(got, -1, axis=0) - got
        if dh <= 1e-14:
            assert n == 4
        for p in sums:
            rel = p - got
            assert np.all(edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0] >= -1e-9)
        # the area is the sum's: (2 hl1 + 2 hl2)(2 hw1 + 2 hw2) when parallel
        area = 0.5 * np.sum(got[:, 0] * np.roll(got[:, 1], -1) - np.roll(got[:, 0], -1) * got[:, 1])
        if dh <= 1e-9:
            assert area == pytest.approx(4 * (hl1 + hl2) * (hw1 + hw2), rel=1e-6)
