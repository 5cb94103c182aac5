"""The world step: determinism, purity, ids and versions, collisions, the observation."""

import hashlib
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim2d import collision, observe, paths, world
from sim2d.errors import MapError
from sim2d.scene import project_scene

ROOT = Path(__file__).resolve().parents[2]


def _scene(name):
    try:
        return project_scene(name)
    except MapError as exc:
        pytest.skip(f"project map {name!r} not there yet: {exc}")


def _setup(name="crossroads", config=world.SimConfig(), **crowd):
    scene = _scene(name)
    route = scene.routes[0]
    sim = world.Simulator(scene.lane_graph(), config, {**scene.crowd_for(route), **crowd})
    return sim, scene.route_path(route), route.seed


def digest(state) -> str:
    h = hashlib.sha256()
    for a in (state.ego, state.counters, *state.exo):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def drive(sim, state, cruise=4.0):
    """A simple ego controller: cruise, and stop before the end of the route."""
    if sim.ego_remaining(state) < 2.0 + state.ego[world.EGO_SPEED] ** 2 / 4.0:
        return -3.0
    return 1.0 if state.ego[world.EGO_SPEED] < cruise else 0.0


def _run(sim, path, seed, steps):
    rng = world.make_streams(seed)
    state = sim.reset(path, rng)
    out = [digest(state)]
    for k in range(steps):
        state = sim.step(state, (3.0, 0.0, -3.0)[k % 3], rng)
        out.append(digest(state))
    return out, state


def test_same_seed_gives_identical_arrays():
    sim, path, seed = _setup(num_cars=20, num_bikes=6, num_pedestrians=4)
    a, _ = _run(sim, path, seed, 150)
    b, _ = _run(sim, path, seed, 150)
    c, _ = _run(sim, path, seed + 1, 150)
    assert a == b
    assert a[0] != c[0] and a[-1] != c[-1]


def test_same_seed_across_processes():
    script = (
        "import sys; sys.path.insert(0, %r); sys.path.insert(0, %r)\n"
        "import test_world as t\n"
        "sim, path, seed = t._setup(num_cars=20, num_bikes=6, num_pedestrians=4)\n"
        "print(t._run(sim, path, seed, 60)[0][-1])\n" % (str(ROOT), str(Path(__file__).parent)))
    _setup()  # skips here if the map is missing
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, cwd=ROOT)
    sim, path, seed = _setup(num_cars=20, num_bikes=6, num_pedestrians=4)
    assert out.stdout.strip() == _run(sim, path, seed, 60)[0][-1]


def test_step_is_pure():
    sim, path, seed = _setup()
    rng = world.make_streams(seed)
    s0 = sim.reset(path, rng)
    before = digest(s0)
    s1 = sim.step(s0, 3.0, rng)
    assert digest(s0) == before
    assert s1.counters[world.C_STEP] == 1 and s0.counters[world.C_STEP] == 0
    assert s1.ego[world.EGO_SPEED] == pytest.approx(1.0)


def test_crowd_targets_ids_and_versions():
    sim, path, seed = _setup()
    rng = world.make_streams(seed)
    state = sim.reset(path, rng)
    targets = np.array(sim.crowd.targets)
    alive: dict[int, int] = {}
    gone: set[int] = set()
    full = 0
    sizes = []
    versions: dict[int, tuple[int, bytes]] = {}
    for k in range(400):
        state = sim.step(state, drive(sim, state), rng)
        e = state.exo
        ids = e.agent_id[e.valid]
        assert len(set(ids.tolist())) == len(ids)
        now = {int(e.agent_id[i]): int(i) for i in np.flatnonzero(e.valid)}
        for aid, slot in now.items():
            assert aid not in gone                       # ids are never reused
            assert alive.get(aid, slot) == slot          # an agent keeps its slot
            v = int(e.cand_version[slot])
            pts = e.cand_points[slot].tobytes()
            if aid in versions:
                old_v, old_pts = versions[aid]
                assert (v == old_v) == (pts == old_pts)  # the version changes exactly with the candidates
                assert v >= old_v
            versions[aid] = (v, pts)
        gone |= set(alive) - set(now)
        alive = now
        full += np.array_equal(np.bincount(e.kind[e.valid], minlength=3), targets)
        sizes.append(int(e.valid.sum()))
    # Removed agents come back within a step or a few (spawning needs a free, clear spot).
    assert full > 200
    assert np.mean(sizes) > 0.95 * targets.sum() and min(sizes[10:]) >= 0.75 * targets.sum()
    assert any(v > 0 for v, _ in versions.values())      # some agents were re-planned


def _lone_agent_world(delay):
    # An empty straight road; one car (blind to the ego) drives across it.
    cfg = world.SimConfig(sigma_accel=(0.0, 0.0, 0.0), sigma_steer=(0.0, 0.0, 0.0))
    sim, path, seed = _setup("straight", cfg, num_cars=1, num_bikes=0, num_pedestrians=0, spawn_radius=1.0,
                             spawn_inner_radius=0.5, remove_radius=500.0)
    rng = world.make_streams(seed)
    state = sim.reset(path, rng, ego_speed=5.0)
    e = state.exo
    x0, y0, h0 = paths.path_point(state.route, state.route_n, 1.0, 0.0)
    cross = np.array([x0, y0]) + 30.0 * np.array([math.cos(h0), math.sin(h0)])
    normal = np.array([-math.sin(h0), math.cos(h0)])
    side = 30.0 + 5.0 * delay                     # starts this far to the side, at 5 m/s
    start = cross + side * normal
    buf, n = paths.resample(np.vstack([start, cross - 30.0 * normal]), 1.0, e.cand_points.shape[2])
    from conftest import place_blind_car  # here: the module is also imported alone, in a subprocess

    place_blind_car(e, start, math.atan2(-normal[1], -normal[0]), buf, n, 5.0)
    return sim, state, rng


@pytest.mark.parametrize("delay, expect_hit", [(0.0, True), (1.3, False)])
def test_cut_across_collides_and_a_near_miss_does_not(delay, expect_hit):
    sim, state, rng = _lone_agent_world(delay)
    hit, closest = False, math.inf
    for _ in range(40):
        state = sim.step(state, 0.0, rng)
        e = state.exo
        hit |= state.ego_collided
        if state.ego_collided:
            assert state.collision_ids.tolist() == [999]
        if e.valid[0]:
            closest = min(closest, collision.box_separation(*state.ego[:3], 4.5, 1.8, *e.xy[0], e.heading[0], 4.5, 1.8))
    assert hit == expect_hit
    if not expect_hit:
        assert 0.0 < closest < 1.5                     # a near miss, not a wide one


def test_observation_is_the_nearest_agents_with_their_candidates():
    sim, path, seed = _setup()
    rng = world.make_streams(seed)
    state = sim.reset(path, rng)
    for _ in range(30):
        state = sim.step(state, 1.0, rng)
    obs = observe.observe(state, 8)
    e = state.exo
    c = int(obs.valid.sum())
    assert c == min(8, int(e.valid.sum()))
    assert np.all(np.diff(obs.distance[:c]) >= 0)
    d_all = np.sort(np.hypot(*(e.xy[e.valid] - state.ego[:2]).T))
    np.testing.assert_allclose(obs.distance[:c], d_all[:c])
    for k in range(c):
        slot = int(np.flatnonzero(e.agent_id == obs.agent_id[k])[0])
        np.testing.assert_array_equal(obs.cand_points[k], e.cand_points[slot])
        assert obs.cand_valid[k, obs.true_intent[k]]
        assert obs.cand_prob[k].sum() == pytest.approx(1.0)
        assert np.all(obs.cand_prob[k][~obs.cand_valid[k]] == 0)
    assert not obs.valid[c:].any() and np.all(obs.agent_id[c:] == -1)
    big = observe.observe(state, 200)
    assert big.valid.sum() == e.valid.sum()
