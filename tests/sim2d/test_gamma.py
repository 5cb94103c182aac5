"""GAMMA / ORCA velocity choice: avoidance behaviour and the kernel against its NumPy twin."""

import math

import numpy as np
import pytest

from sim2d import collision, gamma

# ORCA alone: no cones, everyone within 10 m counts.
HOLONOMIC = gamma.GammaConfig(cone_deg=(180.0, 180.0, 180.0), r_front=(10.0,) * 3, r_rear=(10.0,) * 3,
                              max_neighbours=(10, 10, 10))


def _run_peds(start, goal, steps, config=HOLONOMIC, speed=1.2, dt=1 / 3, jitter=0.0):
    """Pedestrians (0.5 m boxes) moved holonomically by the chosen velocities; returns the trajectory.

    ``jitter`` [m/s] perturbs the preferred velocities (seeded), as the world's
    noise does: a perfectly symmetric ring is ORCA's one deadlock.
    """
    rng = np.random.default_rng(7)
    xy = np.array(start, dtype=float)
    n = len(xy)
    vel = np.zeros((n, 2))
    heading = np.arctan2(*(np.array(goal) - xy)[:, ::-1].T)
    traj = [np.column_stack([xy, heading])]
    for _ in range(steps):
        to_goal = np.array(goal) - xy
        d = np.hypot(*to_goal.T)
        pref = to_goal / np.maximum(d, 1e-9)[:, None] * np.minimum(speed, d / dt)[:, None]
        pref = pref + jitter * rng.standard_normal(pref.shape) * (d > 0.5)[:, None]
        vel = gamma.choose_velocities(xy, vel, heading, 2, 0.5, 0.5, pref, config=config, dt=dt)
        xy = xy + vel * dt
        moving = np.hypot(*vel.T) > 0.05
        heading = np.where(moving, np.arctan2(vel[:, 1], vel[:, 0]), heading)
        traj.append(np.column_stack([xy, heading]))
    return np.array(traj)   # (steps + 1, n, 3): x, y, heading


def _min_box_separation(traj):
    worst = math.inf
    for frame in traj:
        for i in range(len(frame)):
            for j in range(i + 1, len(frame)):
                worst = min(worst, collision.box_separation(*frame[i], 0.5, 0.5, *frame[j], 0.5, 0.5))
    return worst


@pytest.mark.parametrize("offset", [0.0, 0.2])
def test_head_on_agents_avoid_each_other(offset):
    traj = _run_peds([[0, 0], [12, offset]], [[12, offset], [0, 0]], 60, jitter=0.02)
    assert _min_box_separation(traj) > 0.2         # the boxes stay apart, by most of the margin
    np.testing.assert_allclose(traj[-1, :, :2], [[12, offset], [0, 0]], atol=0.2)


def test_ring_swap_without_collisions():
    n, r = 16, 8.0
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    start = np.column_stack([r * np.cos(ang), r * np.sin(ang)])
    traj = _run_peds(start, -start, 150, jitter=0.02)
    assert _min_box_separation(traj) > 0.0
    assert np.hypot(*(traj[-1, :, :2] + start).T).max() < 0.3


def test_cars_keep_to_their_cone():
    # A car asked to go sideways only turns as far as its kinematic cone allows.
    v = gamma.choose_velocities([[0.0, 0.0]], [[4.0, 0.0]], [0.0], 0, 4.5, 1.8, [[0.0, 4.0]])
    assert math.degrees(math.atan2(v[0, 1], v[0, 0])) == pytest.approx(45.0, abs=1e-6)


def test_agents_yield_to_the_ego_unless_inattentive():
    args = ([[-10.0, 0.0]], [[4.0, 0.0]], [0.0], 0, 4.5, 1.8, [[4.0, 0.0]])
    ego = (0.0, 0.0, 0.0, 0.0, 0.0, 4.5, 1.8)       # parked 10 m ahead in the same lane
    seeing = gamma.choose_velocities(*args, ego=ego)[0]
    blind = gamma.choose_velocities(*args, ego=ego, sees_ego=[False])
    np.testing.assert_allclose(blind, [[4.0, 0.0]])
    # Held for the car's time horizon, the chosen velocity does not reach the ego.
    h = math.atan2(seeing[1], seeing[0])
    for t in np.linspace(0.0, 4.0, 41):
        x, y = -10.0 + seeing[0] * t, seeing[1] * t
        assert collision.box_separation(x, y, h, 4.5, 1.8, 0.0, 0.0, 0.0, 4.5, 1.8) > 0.0


def test_kernel_matches_numpy_twin():
    rng = np.random.default_rng(3)
    cfg = gamma.GammaConfig(cone_deg=(180.0, 180.0, 180.0), r_front=(30.0, 30.0, 30.0), r_rear=(30.0, 30.0, 30.0))
    checked = 0
    for _ in range(150):
        k = int(rng.integers(1, 5))
        xy = np.vstack([[0.0, 0.0], rng.uniform(-6, 6, (k, 2))])
        kind = rng.integers(0, 3, k + 1)
        length = np.array([4.5, 1.8, 0.5])[kind]
        width = np.array([1.8, 0.6, 0.5])[kind]
        heading = rng.uniform(-math.pi, math.pi, k + 1)
        vel = rng.uniform(-2, 2, (k + 1, 2))
        pref = rng.uniform(-3, 3, (k + 1, 2))
        c = [collision.box_separation(*xy[0], heading[0], length[0], width[0], *xy[j], heading[j], length[j], width[j])
             for j in range(1, k + 1)]
        if min(c) < 0.5:
            continue   # overlapping starts take the collision branch; keep the twin simple
        got = gamma.choose_velocities(xy, vel, heading, kind, length, width, pref, config=cfg)[0]
        radius, share = [], []
        for j in range(1, k + 1):
            u = (xy[j] - xy[0]) / np.hypot(*(xy[j] - xy[0]))
            radius.append(gamma.combined_radius(length[0] / 2, width[0] / 2, math.cos(heading[0]), math.sin(heading[0]),
                                                length[j] / 2, width[j] / 2, math.cos(heading[j]), math.sin(heading[j]),
                                                *u) + cfg.margin)
            share.append(cfg.resp()[kind[0], kind[j]])
        others = np.column_stack([xy[1:], vel[1:]])
        pts, dirs = gamma.orca_lines_np(xy[0], vel[0], others, np.array(radius), cfg.time_horizon[kind[0]], 1 / 3,
                                        np.array(share))
        best, step = gamma.best_velocity_np(pts, dirs, pref[0], cfg.max_speed[kind[0]])
        if best is None:
            continue
        viol = dirs[:, 0] * (pts[:, 1] - got[1]) - dirs[:, 1] * (pts[:, 0] - got[0])
        assert viol.max() <= 1e-6                                   # feasible for every twin half-plane
        assert np.hypot(*(got - pref[0])) <= np.hypot(*(best - pref[0])) + 1e-9   # and optimal
        checked += 1
    assert checked > 50


def test_grid_and_all_pairs_agree():
    rng = np.random.default_rng(4)
    n = 300
    xy = rng.uniform(0, 150, (n, 2))
    kind = rng.integers(0, 3, n)
    length = np.array([4.5, 1.8, 0.5])[kind]
    width = np.array([1.8, 0.6, 0.5])[kind]
    heading = rng.uniform(-math.pi, math.pi, n)
    vel = np.column_stack([np.cos(heading), np.sin(heading)]) * rng.uniform(0, 4, n)[:, None]
    ego = (75.0, 75.0, 3.0, 0.0, 0.0, 4.5, 1.8)
    a = gamma.choose_velocities(xy, vel, heading, kind, length, width, vel * 1.2, ego=ego, use_grid=True)
    b = gamma.choose_velocities(xy, vel, heading, kind, length, width, vel * 1.2, ego=ego, use_grid=False)
    np.testing.assert_array_equal(a, b)


def test_config_checks():
    with pytest.raises(ValueError):
        gamma.GammaConfig(responsibility=((0.9, 0.5, 0.5), (0.5, 0.5, 0.5), (0.5, 0.5, 0.5)))
    with pytest.raises(ValueError):
        gamma.GammaConfig(max_neighbours=(20, 5, 5))
