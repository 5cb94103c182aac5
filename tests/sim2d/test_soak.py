"""Long runs on every map: the crowd keeps its size, stays on the road, and does not lock up."""

import math
import time

import numpy as np
import pytest
import shapely

from sim2d import crowd, world
from sim2d.gamma import PEDESTRIAN
from sim2d.lane_graph import load_lane_graph
from sim2d.scene import load_scene

from conftest import ROOT, SUMMIT_DIR as SUMMIT  # honours LEADER_SUMMIT_DIR

PROJECT_MAPS = ("magic", "meskel", "highway", "straight", "tjunction", "crossroads", "roundabout")
SUMMIT_MAPS = ("magic", "meskel_square", "highway")
# SUMMIT's Magic Roundabout holds about 50 cars within 100 m of its central lane with
# spawn clearance: the paper's 75 cannot all be placed there.
SUMMIT_CROWDS = {"magic": crowd.CrowdConfig(num_cars=50, num_bikes=20, num_pedestrians=10)}
STEPS = 10_000
SAMPLE = 30          # check the road every 30 steps (10 s)


def _drive(sim, state, cruise=4.0):
    if sim.ego_remaining(state) < 2.0 + state.ego[world.EGO_SPEED] ** 2 / 4.0:
        return -3.0
    return 1.0 if state.ego[world.EGO_SPEED] < cruise else 0.0


def _central_route(graph):
    # The longest lane-keeping path from the road lane nearest the middle of the map.
    comp = sorted(graph.main_component())
    lanes = [i for i in comp if not graph.graph.nodes[i]["is_junction"]] or comp
    mid = graph.arrays.points.mean(axis=0)
    near = sorted(lanes, key=lambda i: np.hypot(*(graph.polyline(i).point_at(0.0) - mid)))[:10]
    paths = [graph.candidate_paths(i, 0.0, length=400.0, lane_changes=False)[0] for i in near]
    return max(paths, key=lambda p: p.length)


def _soak(graph, route, crowd_cfg, seed):
    sim = world.Simulator(graph, world.SimConfig(), crowd_cfg)
    rng = world.make_streams(seed)
    state = sim.reset(route, rng)
    targets = np.array(crowd_cfg.targets)
    road = graph.road_polygon
    on_road = road.buffer(3.0)     # a vehicle shoved onto the verge by a jam still counts as on the road
    walkable = road.buffer(4.0)    # sidewalks run 1.5 m outside the road
    shapely.prepare(on_road)
    shapely.prepare(walkable)
    sizes = np.zeros((STEPS, 3), dtype=np.int64)
    off_run: dict[int, int] = {}
    worst_off = 0
    removed = stuck_removed = 0
    for k in range(STEPS):
        prev_valid = state.exo.valid.copy()
        prev_ids = state.exo.agent_id.copy()
        prev_stuck = state.exo.stuck_time.copy()
        sim.step_inplace(state, _drive(sim, state), rng)
        e = state.exo
        sizes[k] = np.bincount(e.kind[e.valid], minlength=3)
        gone = prev_valid & ~(e.valid & (e.agent_id == prev_ids))
        removed += int(gone.sum())
        stuck_removed += int((gone & (prev_stuck >= crowd_cfg.stuck_time - 0.5)).sum())
        v = e.valid
        assert np.isfinite(e.xy[v]).all() and np.isfinite(e.heading[v]).all() and np.isfinite(e.speed[v]).all()
        if k % SAMPLE == 0:
            ok_all = np.where(e.kind == PEDESTRIAN, shapely.contains_xy(walkable, e.xy[:, 0], e.xy[:, 1]),
                              shapely.contains_xy(on_road, e.xy[:, 0], e.xy[:, 1]))
            for i in np.flatnonzero(v):
                ok = ok_all[i]
                aid = int(e.agent_id[i])
                off_run[aid] = 0 if ok else off_run.get(aid, 0) + 1
                worst_off = max(worst_off, off_run[aid])
    return sizes, targets, worst_off, removed, stuck_removed, state


def _check(name, sizes, targets, worst_off, removed, stuck_removed, state):
    mean = sizes[100:].mean(axis=0)
    print(f"{name}: mean crowd {mean.round(1).tolist()} of {targets.tolist()}, removed {removed} "
          f"(stuck {stuck_removed}), longest off-road {worst_off * SAMPLE} steps, "
          f"collisions {state.counters[world.C_COLLISIONS]}")
    assert np.all(mean >= 0.85 * targets), f"{name}: the crowd fell short of its targets"
    assert worst_off <= 2, f"{name}: an agent was off the road for {worst_off * SAMPLE} steps or more"
    # Stuck (or shoved off their path) agents are removed after 5 s, so nothing stays locked;
    # they must stay a minority of the removals (most leave the area or finish their path).
    assert stuck_removed <= 0.35 * max(removed, 1), f"{name}: {stuck_removed} of {removed} removals were stuck agents"


@pytest.mark.slow
@pytest.mark.parametrize("name", PROJECT_MAPS)
def test_soak_project_map(name):
    path = ROOT / "maps" / f"{name}.toml"
    if not path.is_file():
        pytest.skip(f"project map {name} not generated yet ({path} missing)")
    scene = load_scene(path)
    route = scene.routes[0]
    cfg = crowd.CrowdConfig.from_table(scene.crowd_for(route))
    _check(name, *_soak(scene.lane_graph(), scene.route_path(route), cfg, route.seed))


@pytest.mark.slow
@pytest.mark.parametrize("name", SUMMIT_MAPS)
def test_soak_summit_map(name):
    path = SUMMIT / f"{name}.summit.net.xml"
    if not path.is_file():
        pytest.skip(f"real SUMMIT networks not found ({path} missing; ../shared/maps/summit or LEADER_SUMMIT_DIR)")
    graph = load_lane_graph(path)
    _check(f"summit-{name}", *_soak(graph, _central_route(graph), SUMMIT_CROWDS.get(name, crowd.PAPER_CROWD), 7))
