"""The driving POMDP, planner and closed loop: behaviour on constructed and real scenes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from leader.attention import BeliefAttention, TTCAttention, UniformAttention
from leader.driving import model as dm
from leader.driving import reward
from leader.driving.loop import DriveConfig, Episode
from leader.driving.observe import observe
from leader.driving.planner import LEADER_PLANNER, DrivingPlanner
from obs_factory import line
from scene_factory import Forced, stopped_car_ahead
from sim2d import layout
from sim2d import world as world_mod
from sim2d.scene import project_scene

N, M, P = 20, 6, 64


@pytest.fixture(scope="module")
def straight_sim():
    scene = project_scene("straight")
    return world_mod.Simulator(scene.lane_graph(), world_mod.SimConfig(), {"num_cars": 0, "num_bikes": 0,
                                                                          "num_pedestrians": 0})


@pytest.fixture(scope="module")
def planner(straight_sim):
    cfg = dataclasses.replace(LEADER_PLANNER, time_per_move=None, max_trials=300)
    return DrivingPlanner(straight_sim, cfg, num_slots=N)


def crossing_obs(ego_speed=6.0):
    """The ego heads +x at its speed limit, 6 m/s, on a straight path. One car
    10 m ahead and 5.5 m to the left, facing south at 4 m/s: its likely
    intention turns away to the north, its unlikely one ("cut") crosses the
    ego's path at once. Only braking now avoids a collision on "cut"."""
    from leader.observation import DrivingObs

    paths = np.zeros((N, M, P, 2))
    num = np.ones((N, M), np.int64)
    valid = np.zeros((N, M), bool)
    start = np.array([10.0, 5.5])
    away = np.vstack([line(start, (10.0 - 8.0, 5.5 + 8.0), 12)[:-1], line((2.0, 13.5), (2.0, 62.5), 50)])
    cut = line(start, (10.0, -54.5), 61)
    for k, pts in enumerate((away, cut)):
        paths[0, k, :61] = pts
        paths[0, k, 61:] = pts[-1]
        num[0, k] = 61
        valid[0, k] = True
    exo_valid = np.zeros(N, bool)
    exo_valid[0] = True
    heading = np.zeros(N)
    heading[0] = -np.pi / 2  # facing south, towards the ego's path
    xy = np.zeros((N, 2))
    xy[0] = start
    speed = np.zeros(N)
    speed[0] = 4.0
    return DrivingObs(
        ego_xy=np.zeros(2), ego_heading=0.0, ego_speed=ego_speed, ego_length=4.5, ego_width=1.8,
        ego_path=line((0, 0), (150, 0), 151), ego_s=0.0, exo_valid=exo_valid,
        exo_id=np.where(exo_valid, 7, -1), exo_xy=xy, exo_heading=heading, exo_speed=speed,
        exo_length=np.full(N, 4.5), exo_width=np.full(N, 1.8), exo_type=np.zeros(N, np.int64),
        paths=paths, path_num_points=num, path_valid=valid, path_s=np.zeros((N, M)),
        path_version=np.zeros(N, np.int64))


@pytest.fixture(scope="module")
def bare_planner(straight_sim):
    """The planner without its safety margin ahead: the crossing case below is laid out for the bare
    boxes (with the margin, the likely intention's pass 4 m ahead of the ego counts as a hit too)."""
    cfg = dataclasses.replace(LEADER_PLANNER, time_per_move=None, max_trials=300)
    return DrivingPlanner(straight_sim, cfg, num_slots=N, front_margin=0.0)


def test_attention_on_the_unlikely_cut_in_makes_the_planner_brake(bare_planner):
    """K = 5 scenarios drawn from the belief rarely hold the 3 % cut-in; drawn
    from TTC attention they mostly do, and their weights keep the estimate honest. The car does not
    see the ego (a crossing is a conflict: an attentive car would yield there, in the model as in the
    world), so on "cut" only the ego's braking avoids the collision."""
    obs = crossing_obs()
    b = np.zeros((N, M))
    b[0, :2] = (0.97, 0.03)
    blind = (np.zeros(N, bool), np.ones(N))
    brakes = {}
    for name, att in (("belief", BeliefAttention()), ("ttc", TTCAttention())):
        q = att(b, obs)
        brakes[name] = sum(bare_planner.plan(obs, b, q, np.random.default_rng(seed), yielding=blind).action == reward.DEC
                           for seed in range(6))
    assert brakes["ttc"] >= 4
    assert brakes["belief"] <= 2


def test_same_seed_same_decision(planner):
    obs = crossing_obs()
    b = np.zeros((N, M))
    b[0, :2] = (0.5, 0.5)
    q = UniformAttention()(b, obs)
    r1 = planner.plan(obs, b, q, np.random.default_rng(11))
    r2 = planner.plan(obs, b, q, np.random.default_rng(11))
    assert (r1.action, r1.value, r1.nodes) == (r2.action, r2.value, r2.nodes)


def test_importance_weights_are_p_over_q(planner):
    obs = crossing_obs()
    b = np.zeros((N, M))
    b[0, :2] = (0.9, 0.1)
    q = np.zeros((N, M))
    q[0, :2] = (0.2, 0.8)
    states, w = planner.start_states(obs, b, q, np.random.default_rng(0))
    theta = states[:, dm.EXO_START + dm.A_INTENT].astype(int)
    qq = (1 - 1e-3) * q[0, :2] + 1e-3 * 0.5
    ratio = b[0, theta] / qq[theta]
    np.testing.assert_allclose(w, ratio / ratio.sum())


def test_empty_road_reaches_and_holds_the_speed_limit():
    scene = project_scene("straight")
    cfg = DriveConfig(max_steps=60).with_trials(60)
    ep = Episode(scene, scene.route(0), UniformAttention(), cfg, seed=0,
                 crowd={"num_cars": 0, "num_bikes": 0, "num_pedestrians": 0})
    m = ep.run()
    actions = [r.action for r in ep.records]
    speeds = np.array([r.speed for r in ep.records])
    v_max = cfg.sim.ego_v_max
    assert reward.DEC not in actions
    assert m.collisions == 0
    reached = int(np.argmax(speeds >= v_max - 1e-6))
    assert speeds[reached] >= v_max - 1e-6 and reached <= 10
    assert np.all(speeds[reached:] >= v_max - 1e-6)


def _true_model_step(planner, state, obs):
    """The model's row and data for a world state: its agents' true intentions, speeds and attention."""
    row = np.zeros(dm.state_dim(N))
    row[layout.EGO_X], row[layout.EGO_Y] = obs.ego_xy
    row[layout.EGO_HEADING], row[layout.EGO_SPEED], row[layout.EGO_PROGRESS] = obs.ego_heading, obs.ego_speed, obs.ego_s
    row[layout.EGO_STEER] = state.ego[world_mod.EGO_STEER]
    index = {int(a): i for i, a in enumerate(state.exo.agent_id) if state.exo.valid[i]}
    for i in np.flatnonzero(obs.exo_valid):
        j = index[int(obs.exo_id[i])]
        b = dm.EXO_START + i * dm.EXO_DIM
        row[b + dm.A_X], row[b + dm.A_Y] = obs.exo_xy[i]
        row[b + dm.A_H], row[b + dm.A_V] = obs.exo_heading[i], obs.exo_speed[i]
        row[b + dm.A_INTENT] = state.exo.intent[j]
        row[b + dm.A_S] = state.exo.progress[j]
    data = planner.model_data(obs)
    true = data.inputs._replace(
        pref_speed=np.array([state.exo.pref_speed[index[int(obs.exo_id[i])]] if obs.exo_valid[i] else 0.0
                             for i in range(N)]),
        sees_ego=np.array([bool(state.exo.sees_ego[index[int(obs.exo_id[i])]]) if obs.exo_valid[i] else True
                           for i in range(N)]),
        ego_resp=np.array([state.exo.ego_resp[index[int(obs.exo_id[i])]] if obs.exo_valid[i] else 1.0
                           for i in range(N)]))
    return row, data._replace(inputs=true)


QUIET = dataclasses.replace(world_mod.SimConfig(), sigma_accel=(0.0, 0.0, 0.0), sigma_steer=(0.0, 0.0, 0.0))


def test_model_and_simulator_agree_step_for_step():
    """With the true intentions and no noise, one model step is one world step."""
    scene = project_scene("magic")
    route = scene.route(0, "train")
    sim = world_mod.Simulator(scene.lane_graph(), QUIET, {"num_cars": 12, "num_bikes": 4, "num_pedestrians": 2})
    streams = world_mod.make_streams(5)
    state = sim.reset(scene.route_path(route), streams)
    planner = DrivingPlanner(sim, dataclasses.replace(LEADER_PLANNER, time_per_move=None, max_trials=10),
                             num_slots=N, noise=False, yield_cone_deg=None,
                             front_margin=0.0)
    compared = 0
    for t in range(12):
        obs = observe(state, QUIET.ds, N)
        slots = np.flatnonzero(obs.exo_valid)
        assert len(slots) == state.exo.valid.sum()  # everyone is observed
        row, data = _true_model_step(planner, state, obs)
        action = (reward.ACC, reward.CUR, reward.DEC)[t % 3]
        dm.step(row, action, 0.25, data)
        sim.step_inplace(state, reward.acceleration(action), streams)
        np.testing.assert_allclose(row[[layout.EGO_X, layout.EGO_Y, layout.EGO_HEADING, layout.EGO_SPEED]],
                                   state.ego[:4], atol=1e-9)
        for i in slots:
            aid = int(obs.exo_id[i])
            j = np.flatnonzero((state.exo.agent_id == aid) & state.exo.valid)
            if len(j) == 0:
                continue  # removed by the crowd manager after moving
            b = dm.EXO_START + i * dm.EXO_DIM
            np.testing.assert_allclose(row[b + dm.A_X: b + dm.A_V + 1],
                                       [*state.exo.xy[j[0]], state.exo.heading[j[0]], state.exo.speed[j[0]]],
                                       atol=1e-9)
            compared += 1
    assert compared > 50


@pytest.mark.parametrize("case", ["crowd", "collision"])
def test_the_world_and_the_model_pay_the_same_reward(case):
    """The closed loop's reward of a world step is the model's on the same transition (true intentions, no
    noise); on a collision the model adds only its terminal charge."""
    if case == "crowd":
        scene = project_scene("magic")
        route = scene.route(0, "train")
        crowd = {"num_cars": 12, "num_bikes": 4, "num_pedestrians": 2}
        actions = [(reward.ACC, reward.CUR, reward.DEC)[t % 3] for t in range(12)]
    else:
        scene = project_scene("straight")
        route = scene.route(0)
        crowd = {"num_cars": 1, "num_bikes": 0, "num_pedestrians": 0, "stuck_time": 1e6}
        actions = [reward.ACC] * 20
    cfg = DriveConfig(max_steps=len(actions), sim=QUIET).with_trials(10)
    ep = Episode(scene, route, UniformAttention(), cfg, seed=5, crowd=crowd)
    if case == "collision":
        stopped_car_ahead(ep, 12.0)
    model_planner = DrivingPlanner(ep.sim, cfg.planner, num_slots=N, noise=False, yield_cone_deg=None,
                             front_margin=0.0)
    ep.planner = Forced(ep.planner, actions)
    terminal = 1.0 / (1.0 - cfg.planner.discount)
    collided = False
    while not ep.done and not collided:
        row, data = _true_model_step(model_planner, ep.state, ep.observe())
        rec = ep.step()
        r, _, collided = dm.step(row, rec.action, 0.25, data)
        assert collided == (rec.collisions > 0)
        assert r + (terminal if collided else 0.0) == pytest.approx(rec.reward, abs=1e-9)
    assert collided == (case == "collision")


def test_stops_behind_a_stopped_car():
    scene = project_scene("straight")
    route = scene.route(0)
    crowd = {"num_cars": 1, "num_bikes": 0, "num_pedestrians": 0, "stuck_time": 1e6}
    ep = Episode(scene, route, UniformAttention(), DriveConfig(max_steps=60).with_trials(100), seed=0, crowd=crowd)
    st = ep.state
    exo = st.exo
    i = stopped_car_ahead(ep, 40.0)
    m = ep.run()
    assert m.collisions == 0
    assert ep.records[-1].speed < 0.3
    from sim2d import collision

    e = st.ego
    gap = collision.box_separation(e[world_mod.EGO_X], e[world_mod.EGO_Y], e[world_mod.EGO_HEADING],
                                   e[world_mod.EGO_LENGTH], e[world_mod.EGO_WIDTH], exo.xy[i, 0], exo.xy[i, 1],
                                   exo.heading[i], exo.length[i], exo.width[i])
    assert 0.0 < gap < 12.0  # behind it, not in it
    assert any(r.action == reward.DEC for r in ep.records)


def test_belief_converges_once_an_agent_commits_to_a_branch():
    scene = project_scene("magic")
    route = scene.route(1, "train")
    ep = Episode(scene, route, UniformAttention(), DriveConfig(max_steps=45).with_trials(30), seed=2)
    hits = total = 0
    while not ep.done:
        exo = ep.state.exo
        intent = {int(a): int(k) for a, k, v in zip(exo.agent_id, exo.intent, exo.valid) if v}
        rec = ep.step()
        z = rec.obs
        for i in np.flatnonzero(z.exo_valid):
            aid = int(z.exo_id[i])
            k = intent[aid]
            others = [j for j in np.flatnonzero(z.path_valid[i]) if j != k]
            if not others or z.exo_speed[i] < 1.0:
                continue
            # committed: 4 m further on, the true path is 2 m or more from every other
            def at(j):
                n = z.path_num_points[i, j]
                s = min(z.path_s[i, j] + 4.0, n - 1.0)
                return z.paths[i, j, int(round(s))]
            if min(np.hypot(*(at(k) - at(j))) for j in others) < 2.0:
                continue
            total += 1
            hits += rec.belief[i, k] > 0.8
    assert total >= 20, total
    assert hits >= 0.8 * total, (hits, total)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["uniform", "ttc", "belief_beh", "oracle_yield"])
def test_every_planner_brakes_in_time_behind_a_slower_inattentive_bike(name):
    """The ego closes at up to 6 m/s on a bike 15 m ahead in its lane, riding at 2 m/s and blind to the
    ego. Every planner, the ceiling included, slows to its pace and keeps behind it (without the
    model's safety margin ahead they all followed at 0.1-0.3 m, and struck it when its speed wavered)."""
    from leader.attention import make_attention, planner as planner_spec
    from sim2d import collision, crowd as crowd_mod, gamma

    scene = project_scene("straight")
    route = scene.route(0)
    crowd = {"num_cars": 1, "num_bikes": 0, "num_pedestrians": 0, "stuck_time": 1e6}
    cls = planner_spec(name).episode_class() or Episode
    for seed in range(2):
        ep = cls(scene, route, make_attention(name, seed=seed, evaluation=True),
                 DriveConfig(max_steps=45).with_trials(50), seed=seed, crowd=crowd)
        i = stopped_car_ahead(ep, 15.0)
        e, t = ep.state.exo, ep.sim.types
        e.kind[i] = gamma.BIKE
        e.length[i], e.width[i] = t[gamma.BIKE, crowd_mod.TT_LENGTH], t[gamma.BIKE, crowd_mod.TT_WIDTH]
        e.speed[i] = e.pref_speed[i] = 2.0
        closest, fastest = np.inf, 0.0
        while not ep.done:
            rec = ep.step()
            st = ep.state
            fastest = max(fastest, rec.speed)
            closest = min(closest, collision.box_separation(*st.ego[:3], st.ego[layout.EGO_LENGTH],
                                                            st.ego[layout.EGO_WIDTH], *st.exo.xy[i],
                                                            st.exo.heading[i], st.exo.length[i], st.exo.width[i]))
        assert ep.metrics().collisions == 0, (name, seed)
        assert fastest >= 4.0           # it did close in
        assert 0.3 < closest < 6.0      # and kept behind the bike, not far back
