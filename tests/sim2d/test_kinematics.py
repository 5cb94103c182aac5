"""Bicycle model, pure pursuit and velocity tracking: closed forms and the NumPy twin."""

import math

import numpy as np
import pytest

from sim2d import kinematics, paths


def test_straight_line_closed_form():
    traj = kinematics.simulate_bicycle(1.0, 2.0, 0.5, 2.0, 0.0, 1.0, wheelbase=2.7, v_max=10.0, dt=0.1, num_steps=30)
    t = 3.0
    dist = 2.0 * t + 0.5 * t * t
    assert traj[-1, 0] == pytest.approx(1.0 + dist * math.cos(0.5), abs=1e-9)
    assert traj[-1, 1] == pytest.approx(2.0 + dist * math.sin(0.5), abs=1e-9)
    assert traj[-1, 3] == pytest.approx(5.0)


def test_speed_clamped_both_ways():
    up = kinematics.simulate_bicycle(0, 0, 0, 5.0, 0.0, 3.0, wheelbase=2.7, v_max=6.0, dt=1 / 3, num_steps=10)
    assert up[:, 3].max() == pytest.approx(6.0)
    # Exact distance: ramp to 6 m/s in 1/3 s, then 6 m/s.
    assert up[1, 0] == pytest.approx(5.0 / 3 + 0.5 * 3.0 / 9, abs=1e-12)
    down = kinematics.simulate_bicycle(0, 0, 0, 1.0, 0.0, -3.0, wheelbase=2.7, v_max=6.0, dt=1.0, num_steps=3)
    assert down[:, 3].min() == 0.0
    assert down[-1, 0] == pytest.approx(1.0 / 6.0)  # stops after 1/3 s: v^2 / 2a


def test_constant_turn_is_a_circle():
    wb, steer, v = 2.7, 0.3, 4.0
    beta = math.atan(0.5 * math.tan(steer))
    radius = 0.5 * wb / math.sin(beta)
    period = 2 * math.pi * radius / v
    n = 400
    traj = kinematics.simulate_bicycle(0, 0, 0, v, steer, 0.0, wheelbase=wb, v_max=10.0, dt=period / n, num_steps=n)
    centre = np.array([-radius * math.sin(beta), radius * math.cos(beta)])
    r = np.hypot(*(traj[:, :2] - centre).T)
    np.testing.assert_allclose(r, radius, atol=1e-9)
    np.testing.assert_allclose(traj[-1, :2], traj[0, :2], atol=1e-9)


def test_bicycle_matches_twin():
    rng = np.random.default_rng(1)
    for _ in range(20):
        x, y, h = rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-3, 3)
        v, steer, a = rng.uniform(0, 8), rng.uniform(-0.6, 0.6), rng.uniform(-4, 4)
        got = kinematics.bicycle_step(x, y, h, v, steer, a, 2.7, 10.0, 1 / 3)
        ref = kinematics.bicycle_step_np(x, y, h, v, steer, a, 2.7, 10.0, 1 / 3)
        assert got == pytest.approx(tuple(float(r) for r in ref), abs=2e-3)


def test_pure_pursuit_converges_to_path():
    pts = np.column_stack([np.linspace(0, 200, 201), 8.0 * np.sin(np.linspace(0, 200, 201) / 25.0)])
    buf, n = paths.resample(pts, 1.0, 300)
    x, y, h, v, s = 0.0, 3.0, 0.4, 5.0, 0.0   # start 3 m off, pointing away
    offsets = []
    for _ in range(120):
        for _ in range(3):
            x, y, h, v, s, _ = kinematics.ego_step(x, y, h, v, s, 0.0, buf, n, 1.0, 2.7, 6.0, 0.6, 4.0, 0.8, 1 / 9)
        offsets.append(abs(paths.path_project(buf, n, 1.0, x, y, s, 3.0, 3.0)[1]))
    assert offsets[0] > 1.0
    assert max(offsets[60:]) < 0.3
    assert s > 150.0


def test_agent_controls_track_a_velocity():
    # A car at 2 m/s asked for 4 m/s 20 deg to the left speeds up and turns left.
    a, steer = kinematics.agent_controls(0.0, 2.0, 4 * math.cos(0.35), 4 * math.sin(0.35), False, 2.7, 0.6, 3.0,
                                         6.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1 / 3)
    assert a == pytest.approx(3.0) and 0 < steer <= 0.6
    # A pedestrian reaches the new velocity within its acceleration limit.
    vx, vy = kinematics.agent_controls(0.0, 1.0, 0.0, 1.0, True, 0.5, 1.5, 1.5, 3.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1 / 3)
    assert math.hypot(vx - 1.0, vy) == pytest.approx(0.5)
