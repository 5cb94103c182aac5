"""The project's own maps (maps/*.toml): scenes, routes, traffic side, rings, regeneration."""

from __future__ import annotations

import importlib.util
import math
import sys
import xml.etree.ElementTree as ET

import networkx as nx
import numpy as np
import pytest

from sim2d.errors import MapError
from sim2d.osm_import import find_netconvert
from sim2d.scene import project_scene, scene_dir

MAIN_MAPS = ("magic", "meskel", "highway")
SMALL_MAPS = ("straight", "tjunction", "crossroads", "roundabout")
LEFTHAND = {"magic": True, "meskel": False, "highway": True, "straight": False, "tjunction": False,
            "crossroads": False, "roundabout": False}
# Roundabouts netconvert found in each network (junction=roundabout ways).
NUM_RINGS = {"magic": 5, "meskel": 1, "roundabout": 1}


def load_make_maps():
    """maps/make_maps.py as a module (maps/ is a folder of data, not a package)."""
    if "make_maps" not in sys.modules:
        spec = importlib.util.spec_from_file_location("make_maps", scene_dir() / "make_maps.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules["make_maps"] = module  # its dataclasses look their module up
        spec.loader.exec_module(module)
    return sys.modules["make_maps"]


@pytest.fixture(scope="module", params=MAIN_MAPS + SMALL_MAPS)
def scene(request):
    return project_scene(request.param)


def cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def test_every_map_has_a_scene():
    assert sorted(p.stem for p in scene_dir().glob("*.toml")) == sorted(MAIN_MAPS + SMALL_MAPS)
    assert sorted(m.name for m in load_make_maps().MAPS) == sorted(MAIN_MAPS + SMALL_MAPS)


def test_scene_loads_with_its_traffic_side_and_crowd(scene):
    assert scene.lefthand is LEFTHAND[scene.name]
    g = scene.lane_graph()  # raises if the scene's side contradicts the network
    assert g.lefthand is scene.lefthand
    assert set(scene.crowd) == {"num_cars", "num_bikes", "num_pedestrians"}
    expected = (75, 25, 10) if scene.name in MAIN_MAPS else (10, 3, 3)
    assert (scene.crowd["num_cars"], scene.crowd["num_bikes"], scene.crowd["num_pedestrians"]) == expected


def test_routes_drive_and_have_the_required_length(scene):
    train, test = scene.routes_for("train"), scene.routes_for("test")
    if scene.name in MAIN_MAPS:
        assert len(train) == 5 and len(test) == 5
    else:
        assert len(train) >= 1 and len(test) >= 1 and len(scene.routes) >= 2
    assert len({r.seed for r in scene.routes}) == len(scene.routes)
    g = scene.lane_graph()
    for r in scene.routes:
        # Start and goal lie on lane centrelines, the start on a road lane going its way.
        pose = g.locate(r.start, r.start_heading)
        assert pose.dist < 0.05, r.name
        assert not g.graph.nodes[pose.lane]["is_junction"], r.name
        assert g.locate(r.goal).dist < 0.05, r.name
        path = scene.route_path(r)
        if scene.name in MAIN_MAPS:
            assert 150.0 <= path.length <= 500.0, (r.name, path.length)
        else:
            assert path.length >= 100.0, (r.name, path.length)


def test_held_out_routes_start_or_end_elsewhere(scene):
    if scene.name == "straight":
        pytest.skip("one road: every route starts and ends on it")
    g = scene.lane_graph()

    def ends(r):
        path = scene.route_path(r)
        return g.graph.nodes[path.lanes[0]]["edge"], g.graph.nodes[path.lanes[-1]]["edge"]

    train = {ends(r) for r in scene.routes_for("train")}
    for r in scene.routes_for("test"):
        assert ends(r) not in train, r.name


def ring_lanes(scene) -> list[set[int]]:
    """Per roundabout in the network: its road lanes and the junction lanes that go round it."""
    g = scene.lane_graph()
    out = []
    for el in ET.parse(scene.network).getroot().iter("roundabout"):
        edges = set(el.get("edges").split())
        road = {i for i, e in g.graph.nodes(data="edge") if e in edges}
        through = {i for i in range(g.num_lanes) if g.graph.nodes[i]["is_junction"]
                   and set(g.predecessors(i)) & road and set(g.successors(i)) & road}
        out.append(road | through)
    return out


@pytest.mark.parametrize("name", sorted(NUM_RINGS))
def test_rings_circulate_the_right_way(name):
    scene = project_scene(name)
    g = scene.lane_graph()
    rings = ring_lanes(scene)
    assert len(rings) == NUM_RINGS[name]
    for lanes in rings:
        # Twice the signed area swept about the ring's centre: > 0 anticlockwise.
        pts = [g.polyline(i).points for i in lanes]
        centre = np.concatenate(pts).mean(axis=0)
        area = sum(float(cross(p[:-1] - centre, np.diff(p, axis=0)).sum()) for p in pts)
        assert (area < 0) is scene.lefthand, "left-hand rings turn clockwise, right-hand anticlockwise"
        # Driving on and changing lanes, every ring lane reaches every other;
        # each lane of the ring road goes round by driving on alone.
        assert nx.is_strongly_connected(g.graph.subgraph(lanes))
        for i in lanes:
            if not g.graph.nodes[i]["is_junction"]:
                assert any(i in c and len(c) > 1 for c in nx.strongly_connected_components(g.next_graph))
    # The lanes form one network by driving on, but for lanes that SUMO ends
    # beside a lane that goes on (a lane drop: change lanes to go on).
    network = max(nx.weakly_connected_components(g.next_graph), key=len)
    assert len(network) >= 0.9 * g.num_lanes
    for i in set(range(g.num_lanes)) - network:
        assert not g.successors(i) and {g.neighbour(i, "left"), g.neighbour(i, "right")} & network


def test_magic_has_two_counter_rotating_rings():
    scene = project_scene("magic")
    g = scene.lane_graph()
    centre = np.mean([g.polyline(i).points.mean(axis=0) for i in range(g.num_lanes)], axis=0)
    minis = set().union(*ring_lanes(scene))
    # The links between the mini roundabouts: road lanes, not of a mini, near the centre.
    links = [i for i in range(g.num_lanes) if not g.graph.nodes[i]["is_junction"] and i not in minis
             and np.hypot(*(g.polyline(i).points.mean(axis=0) - centre)) < 60.0]
    assert len(links) == 10
    turn = {}
    for i in links:
        p = g.polyline(i).points
        turn[i] = float(cross(p[:-1] - centre, np.diff(p, axis=0)).sum())
        radius = float(np.hypot(*(p - centre).T).mean())
        turn[i] = (turn[i] > 0, radius)
    # Left-hand traffic: the clockwise flow runs on the outside, the anticlockwise inside.
    cw = [r for ccw, r in turn.values() if not ccw]
    ccw = [r for is_ccw, r in turn.values() if is_ccw]
    assert len(cw) == len(ccw) == 5
    assert min(cw) > max(ccw)


def lane_side(g, lane: int, other: int) -> float:
    """> 0 where lane ``other`` lies left of ``lane`` (seen along its travel) at its middle."""
    line = g.polyline(lane)
    s = line.length / 2
    m = line.point_at(s)
    h = line.heading_at(s)
    s_o, _, _ = g.polyline(other).project(m)
    q = g.polyline(other).point_at(s_o)
    return float(cross(np.array([math.cos(h), math.sin(h)]), q - m))


def test_traffic_keeps_to_its_side(scene):
    g = scene.lane_graph()
    by_edge: dict[str, list[int]] = {}
    for i in range(g.num_lanes):
        if not g.graph.nodes[i]["is_junction"]:
            by_edge.setdefault(g.graph.nodes[i]["edge"], []).append(i)
    num_two_way = 0
    for edge, lanes in by_edge.items():
        lanes.sort(key=lambda i: g.graph.nodes[i]["index"])
        # Lane index 0 is the kerb lane: leftmost in left-hand traffic.
        for lo, hi in zip(lanes, lanes[1:]):
            assert (lane_side(g, lo, hi) < 0) is scene.lefthand, edge
        # A two-way road's other direction lies to the right in left-hand traffic.
        if not edge.startswith("-") and "-" + edge in by_edge:
            num_two_way += 1
            for i in lanes:
                for j in by_edge["-" + edge]:
                    assert (lane_side(g, i, j) < 0) is scene.lefthand, (edge, i, j)
    if scene.name not in ("straight", "highway"):
        assert num_two_way > 0


def test_highway_carriageways_and_ramps_keep_left():
    g = project_scene("highway").lane_graph()
    motorway = [i for i in range(g.num_lanes) if g.graph.nodes[i]["speed"] > 24.0 and not g.graph.nodes[i]["is_junction"]]
    east = [g.polyline(i).points[:, 1].mean() for i in motorway if math.cos(g.polyline(i).heading_at(0.0)) > 0]
    west = [g.polyline(i).points[:, 1].mean() for i in motorway if math.cos(g.polyline(i).heading_at(0.0)) < 0]
    assert east and west and min(east) > max(west), "eastbound runs on the northern carriageway"
    edges = {g.graph.nodes[i]["edge"] for i in motorway}
    assert sum(e.endswith("-AddedOnRampEdge") for e in edges) == 2, "acceleration lanes"
    assert sum(e.endswith("-AddedOffRampEdge") for e in edges) == 2, "deceleration lanes"
    ramps = [i for i in range(g.num_lanes)
             if abs(g.graph.nodes[i]["speed"] - 60 / 3.6) < 0.1 and not g.graph.nodes[i]["is_junction"]]
    assert len(ramps) == 4
    for r in ramps:
        # Through the junction lanes to the motorway lanes the ramp meets: all kerb lanes.
        near = [j for k in g.predecessors(r) for j in g.predecessors(k)] + \
               [j for k in g.successors(r) for j in g.successors(k)]
        met = [j for j in near if j in motorway]
        assert met and all(g.graph.nodes[j]["index"] == 0 for j in met)


def test_make_maps_regenerates_the_same_bytes(tmp_path):
    try:
        find_netconvert()
    except MapError as exc:
        pytest.skip(str(exc))
    make_maps = load_make_maps()
    assert make_maps.main([], out_dir=tmp_path) == 0
    for spec in make_maps.MAPS:
        for suffix in (".osm", ".net.xml", ".toml"):
            name = spec.name + suffix
            assert (tmp_path / name).read_bytes() == (scene_dir() / name).read_bytes(), name


def test_resolve_scene_takes_a_name_or_a_path(tmp_path):
    from sim2d.scene import project_scene_names, resolve_scene

    assert project_scene_names() == sorted(MAIN_MAPS + SMALL_MAPS)
    by_name = resolve_scene("straight")
    assert by_name.name == "straight" and by_name.path == scene_dir() / "straight.toml"
    by_path = resolve_scene(str(scene_dir() / "straight.toml"))
    assert by_path.routes == by_name.routes
    with pytest.raises(MapError, match=r"no scene named 'nowhere'; known: crossroads, highway, magic"):
        resolve_scene("nowhere")
    with pytest.raises(MapError, match="no such file"):
        resolve_scene(tmp_path / "missing.toml")


def test_maps_info_takes_a_project_scene_name(capsys):
    from leader_cli.main import main

    assert main(["maps", "info", "straight", "--json"]) == 0
    assert '"scene": "straight"' in capsys.readouterr().out
    assert main(["maps", "info", "nowhere"]) == 2
    assert "known: crossroads" in capsys.readouterr().err
