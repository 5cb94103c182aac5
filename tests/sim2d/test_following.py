"""Who yields to whom: car-following on the agents' own paths, the ego included.

A vehicle takes the whole avoidance towards whoever is ahead of it on its own path and in its lane,
the ego too, whatever its attention; a leader takes none towards its follower; at conflicts the
crowd's attention and shares apply.
"""

import math

import numpy as np
import pytest

from conftest import place_blind_car
from sim2d import collision, gamma, paths, world
from sim2d.errors import MapError
from sim2d.scene import project_scene


# ---------------------------------------------------------------- "ahead" on a path, against its twin
def _curved_path(rng, num=40):
    turn = rng.uniform(-0.08, 0.08)
    h = rng.uniform(-math.pi, math.pi) + np.cumsum(np.full(num, turn))
    pts = np.cumsum(np.column_stack([np.cos(h), np.sin(h)]), axis=0)
    return np.ascontiguousarray(pts)


def test_ahead_on_path_matches_its_numpy_twin():
    rng = np.random.default_rng(7)
    agree = ahead = 0
    for _ in range(600):
        pts = _curved_path(rng)
        s_self = rng.uniform(0.0, 30.0)
        x, y = pts[int(rng.integers(0, 40))] + rng.normal(0.0, 1.5, 2)
        h = rng.uniform(-math.pi, math.pi)
        args = (pts, 40, 1.0, s_self, float(x), float(y), float(h), 12.0, 1.6, math.cos(math.radians(45)))
        got = paths.ahead_on_path(*args)
        agree += got == paths.ahead_on_path_np(*args)
        ahead += got
    assert agree == 600
    assert 20 < ahead < 400  # both answers occur


def test_ahead_on_path_cases():
    pts = np.column_stack([np.arange(30.0), np.zeros(30)])
    cos45 = math.cos(math.radians(45))
    case = lambda x, y, h, s_self=5.0: paths.ahead_on_path(pts, 30, 1.0, s_self, x, y, h, 12.0, 1.6, cos45)
    assert case(10.0, 0.5, 0.1)               # in the lane, ahead, same way
    assert not case(3.0, 0.0, 0.0)            # behind
    assert not case(10.0, 3.2, 0.0)           # the next lane
    assert not case(10.0, 0.0, math.pi)       # oncoming
    assert not case(10.0, 0.0, math.pi / 2)   # crossing
    assert not case(20.0, 0.0, 0.0)           # beyond the reach
    assert not paths.ahead_on_path(pts, 30, 1.0, 5.0, 10.0, 0.0, 0.0, 12.0, 0.0, cos45)  # a type that follows no one


# ---------------------------------------------------------------- the velocity choice
def _line(x0, x1, y=0.0, num=40):
    x = np.linspace(x0, x0 + num - 1, num)
    return np.column_stack([x, np.full(num, y)])


def _choose(xy, speed, pref_speed, progress, ego=None, sees=None, route_s=None):
    # Cars on one straight lane heading +x, each on its own copy of the lane's path.
    n = len(xy)
    xy = np.asarray(xy, dtype=np.float64)
    vel = np.column_stack([np.asarray(speed, dtype=np.float64), np.zeros(n)])
    pref = np.column_stack([np.asarray(pref_speed, dtype=np.float64), np.zeros(n)])
    pts = np.stack([_line(-20.0, 20.0)] * n)
    route = None if route_s is None else (_line(-20.0, 20.0), route_s)
    return gamma.choose_velocities(xy, vel, 0.0, gamma.CAR, 4.5, 1.8, pref, ego=ego, sees_ego=sees, use_grid=False,
                                   paths=(pts, 40, np.asarray(progress, dtype=np.float64)), route=route)


def test_a_leader_does_not_speed_up_or_swerve_for_its_follower():
    # Car 0 ahead at 2 m/s wanting 2 m/s; car 1 close behind at 5 m/s.
    alone = _choose([[20.0, 0.0]], [2.0], [2.0], [40.0])
    pair = _choose([[20.0, 0.0], [12.0, 0.0]], [2.0, 5.0], [2.0, 5.0], [40.0, 32.0])
    np.testing.assert_allclose(pair[0], alone[0], atol=1e-12)
    assert pair[1, 0] < 4.0  # the follower brakes for it
    # ... nor for the ego coming up behind it, attentive or not.
    ego = (12.0, 0.0, 5.0, 0.0, 0.0, 4.5, 1.8)
    for sees in (True, False):
        with_ego = _choose([[20.0, 0.0]], [2.0], [2.0], [40.0], ego=ego, sees=[sees], route_s=32.0)
        np.testing.assert_allclose(with_ego[0], alone[0], atol=1e-12)
    # Without the rule (reciprocal avoidance) the attentive leader makes room: the rule is what holds it.
    vel = np.array([[2.0, 0.0]])
    reciprocal = gamma.choose_velocities([[20.0, 0.0]], vel, 0.0, gamma.CAR, 4.5, 1.8, vel, ego=ego, use_grid=False)
    assert np.linalg.norm(reciprocal[0] - alone[0]) > 0.05


def test_an_inattentive_follower_brakes_for_the_ego_ahead():
    ego = (20.0, 0.0, 0.0, 0.0, 0.0, 4.5, 1.8)  # standing in the lane
    blind = _choose([[12.0, 0.0]], [5.0], [5.0], [32.0], ego=ego, sees=[False], route_s=40.0)
    free = _choose([[12.0, 0.0]], [5.0], [5.0], [32.0])
    seeing = _choose([[12.0, 0.0]], [5.0], [5.0], [32.0], ego=ego, sees=[True], route_s=40.0)
    assert free[0, 0] == pytest.approx(5.0)
    assert blind[0, 0] < 3.0
    np.testing.assert_allclose(blind, seeing, atol=1e-12)  # attention decides nothing in the lane


# ---------------------------------------------------------------- in the world
def _world_with_one_car(along: float, lateral_path: bool, speed: float, ego_speed: float, follow: bool = True):
    try:
        scene = project_scene("straight")
    except MapError as exc:
        pytest.skip(f"project map 'straight' not there yet: {exc}")
    rule = {} if follow else dict(follow_half=(0.0, 0.0, 0.0))
    cfg = world.SimConfig(sigma_accel=(0.0, 0.0, 0.0), sigma_steer=(0.0, 0.0, 0.0), gamma=gamma.GammaConfig(**rule))
    route = scene.routes[0]
    crowd = {**scene.crowd_for(route), "num_cars": 1, "num_bikes": 0, "num_pedestrians": 0, "spawn_radius": 1.0,
             "spawn_inner_radius": 0.5, "remove_radius": 500.0}
    sim = world.Simulator(scene.lane_graph(), cfg, crowd)
    rng = world.make_streams(route.seed)
    state = sim.reset(scene.route_path(route), rng, ego_speed=ego_speed)
    e = state.exo
    s_ego = 40.0
    # Put the ego 40 m along its route.
    x, y, h = paths.path_point(state.route, state.route_n, 1.0, s_ego)
    state.ego[[world.EGO_X, world.EGO_Y, world.EGO_HEADING, world.EGO_PROGRESS]] = x, y, h, s_ego
    if lateral_path:
        # A crossing: from 30 m to the side, straight across the route 12 m ahead of the ego.
        cross = np.array(paths.path_point(state.route, state.route_n, 1.0, s_ego + 12.0)[:2])
        normal = np.array([-math.sin(h), math.cos(h)])
        start = cross + 30.0 * normal
        buf, n = paths.resample(np.vstack([start, cross - 30.0 * normal]), 1.0, e.cand_points.shape[2])
        heading = math.atan2(-normal[1], -normal[0])
    else:
        k = int(s_ego + along)
        buf, n = paths.resample(state.route[k:k + e.cand_points.shape[2]], 1.0, e.cand_points.shape[2])
        start = buf[0]
        heading = h
    place_blind_car(e, start, heading, buf, n, speed)
    return sim, state, rng


def test_an_inattentive_car_behind_a_braking_ego_slows_and_does_not_strike_it():
    sim, state, rng = _world_with_one_car(along=-14.0, lateral_path=False, speed=5.0, ego_speed=5.0)
    closest = math.inf
    for _ in range(30):
        state = sim.step(state, -3.0, rng)  # the ego brakes to a stop
        assert not state.ego_collided
        e = state.exo
        closest = min(closest, collision.box_separation(*state.ego[:3], 4.5, 1.8, *e.xy[0], e.heading[0], 4.5, 1.8))
    assert state.ego[world.EGO_SPEED] == 0.0
    assert state.exo.speed[0] < 0.5
    assert closest < 6.0  # it did come up behind the ego
    # Without car-following the same blind car runs into the standing ego.
    sim, state, rng = _world_with_one_car(along=-14.0, lateral_path=False, speed=5.0, ego_speed=5.0, follow=False)
    hit = False
    for _ in range(30):
        state = sim.step(state, -3.0, rng)
        hit |= state.ego_collided
    assert hit


def test_the_same_car_crossing_ahead_ignores_the_ego():
    # The ego stands on the route; the blind car crosses it 12 m ahead of the ego... at the ego's place.
    sim, state, rng = _world_with_one_car(along=0.0, lateral_path=True, speed=5.0, ego_speed=0.0)
    # Move the crossing onto the ego: the car's path crosses the route where the ego stands.
    e = state.exo
    e.cand_points[0, 0] -= np.array([math.cos(state.ego[world.EGO_HEADING]),
                                     math.sin(state.ego[world.EGO_HEADING])]) * 12.0
    e.xy[0] = e.cand_points[0, 0, 0]
    hit = False
    for _ in range(30):
        state = sim.step(state, 0.0, rng)
        hit |= state.ego_collided
    assert hit  # no car-following across a crossing: an inattentive agent drives into the ego
