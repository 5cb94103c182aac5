"""The paper's three places, real OpenStreetMap: our import and SUMMIT's networks.

Checks topology, not just that the files parse. Skips where ../shared/maps/summit
is absent.
"""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest

from conftest import SUMMIT_MAPS
from sim2d.lane_graph import LaneGraph, load_lane_graph
from sim2d.osm_import import import_osm

CASES = [(name, lefthand, origin) for name, lefthand in SUMMIT_MAPS for origin in ("ours", "summit")]


@pytest.fixture(scope="module")
def graphs(summit_dir, tmp_path_factory) -> dict[tuple[str, str], LaneGraph]:
    out = {}
    tmp = tmp_path_factory.mktemp("summit")
    for name, lefthand in SUMMIT_MAPS:
        net = import_osm(summit_dir / f"{name}.osm", tmp / f"{name}.net.xml", lefthand=lefthand)
        out[name, "ours"] = load_lane_graph(net)
        out[name, "summit"] = load_lane_graph(summit_dir / f"{name}.summit.net.xml")
    return out


def main_flow(g: LaneGraph) -> set[int]:
    """The largest set of lanes joined by driving on or changing lanes."""
    return max(nx.weakly_connected_components(g.graph), key=len)


@pytest.mark.parametrize("name,lefthand,origin", CASES)
def test_traffic_side_is_read(graphs, name, lefthand, origin):
    assert graphs[name, origin].lefthand is lefthand


@pytest.mark.parametrize("name,lefthand,origin", CASES)
def test_every_lane_of_the_main_flow_reaches_and_is_reached(graphs, name, lefthand, origin):
    """Clipped extracts have no single strongly connected core: traffic enters
    at the boundary and leaves at it. Every lane of the largest flow must be
    fed from an entry (or a ring) and drain to an exit (or a ring), and
    entries and exits lie at the edge of the extract, not in the middle."""
    g = graphs[name, origin]
    h = g.graph.subgraph(main_flow(g))  # driving on and changing lanes
    assert len(h) >= 0.5 * g.num_lanes
    entries = [i for i in h if h.in_degree(i) == 0 or g.next_graph.in_degree(i) == 0]
    exits = [i for i in h if h.out_degree(i) == 0 or g.next_graph.out_degree(i) == 0]
    # Through the condensation: a ring (a strongly connected set) counts as a
    # source and a sink of traffic itself.
    cond = nx.condensation(h)
    member = cond.graph["mapping"]
    ends = {member[i] for i in exits} | {c for c in cond if len(cond.nodes[c]["members"]) > 1}
    starts = {member[i] for i in entries} | {c for c in cond if len(cond.nodes[c]["members"]) > 1}
    drains = set(ends).union(*(nx.ancestors(cond, c) for c in ends))
    fed = set(starts).union(*(nx.descendants(cond, c) for c in starts))
    for i in h:
        assert member[i] in fed, f"lane {g.lane_ids[i]} is never reached"
        assert member[i] in drains, f"lane {g.lane_ids[i]} leads nowhere"
    xmin, ymin, xmax, ymax = g.bounds
    diag = math.hypot(xmax - xmin, ymax - ymin)

    def to_edge(p):
        return min(p[0] - xmin, xmax - p[0], p[1] - ymin, ymax - p[1])

    inner = [i for i in entries if to_edge(g.polyline(i).points[0]) > 0.15 * diag]
    inner += [i for i in exits if to_edge(g.polyline(i).points[-1]) > 0.15 * diag]
    assert len(inner) <= max(1, 0.2 * (len(entries) + len(exits))), \
        f"dead ends inside the map: {[g.lane_ids[i] for i in inner]}"


@pytest.mark.parametrize("name,lefthand,origin", CASES)
def test_connections_run_in_the_direction_of_travel(graphs, name, lefthand, origin):
    g = graphs[name, origin]
    for i, j, kind in g.graph.edges(data="kind"):
        if kind == "next":
            gap = float(np.hypot(*(g.polyline(i).points[-1] - g.polyline(j).points[0])))
            assert gap < 1.0, f"{g.lane_ids[i]} -> {g.lane_ids[j]} jumps {gap:.1f} m"


@pytest.mark.parametrize("origin", ["ours", "summit"])
def test_magic_rings_turn_both_ways(graphs, origin):
    """The Magic Roundabout: around its centre run two rings the opposite way
    of each other, and in left-hand traffic the clockwise flow is the outer one."""
    g = graphs["magic", origin]
    h = g.next_graph.subgraph(g.main_component())
    signed = []
    for cycle in nx.simple_cycles(h, length_bound=30):
        pts = np.concatenate([g.polyline(i).points for i in cycle])
        x, y = pts.T
        area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
        signed.append((area, pts.mean(axis=0)))
    assert any(a < 0 for a, _ in signed), "no clockwise ring"
    assert any(a > 0 for a, _ in signed), "no anticlockwise ring"


@pytest.mark.parametrize("name,lefthand,origin", CASES)
def test_traffic_keeps_to_its_side(graphs, name, lefthand, origin):
    """Where a lane has an oncoming lane beside it, that lane lies to its right
    in left-hand traffic and to its left in right-hand traffic."""
    g = graphs[name, origin]
    right_side = wrong_side = 0
    for i in range(g.num_lanes):
        if g.arrays.is_junction[i]:
            continue
        line = g.polyline(i)
        s = line.length / 2
        p, h = line.point_at(s), float(line.heading_at(s))
        for j in range(g.num_lanes):
            if j == i or g.arrays.is_junction[j]:
                continue
            sj, dj, dist = g.polyline(j).project(p)
            hj = float(g.polyline(j).heading_at(sj))
            if dist < 8.0 and math.cos(hj - h) < -0.9:
                # where is lane j as seen from lane i?
                _, d, _ = line.project(g.polyline(j).point_at(sj))
                if (d < 0) == lefthand:
                    right_side += 1
                else:
                    wrong_side += 1
                break
    assert right_side > 0 or name == "highway"
    assert wrong_side <= 0.05 * max(right_side + wrong_side, 1)


@pytest.mark.parametrize("name,lefthand,origin", CASES)
def test_candidate_paths_from_almost_every_lane_point(graphs, name, lefthand, origin):
    g = graphs[name, origin]
    flow = main_flow(g)
    exits = {i for i in flow if g.next_graph.out_degree(i) == 0}
    ok = total = 0
    for i in sorted(flow):
        length = g.graph.nodes[i]["length"]
        for s in np.arange(0.0, length, 10.0):
            total += 1
            paths = g.candidate_paths(i, float(s), length=50.0)
            # long enough, or cut short only by the edge of the map
            if paths and any(p.length >= 49.0 or p.lanes[-1] in exits for p in paths):
                ok += 1
    assert ok >= 0.97 * total


@pytest.mark.parametrize("name,lefthand,origin", CASES)
def test_a_route_crosses_the_map(graphs, name, lefthand, origin):
    g = graphs[name, origin]
    h = g.route_graph(20.0).subgraph(main_flow(g))
    entries = [i for i in h if g.next_graph.in_degree(i) == 0] or list(h)
    best = -1.0
    for a in entries:
        p0 = g.polyline(a).point_at(1.0)
        for b in nx.descendants(h, a):
            crow = float(np.hypot(*(g.polyline(b).points[-1] - p0)))
            if crow > best:
                best, pair = crow, (a, b)
    a, b = pair
    start = g.polyline(a).point_at(1.0)
    goal = g.polyline(b).point_at(g.graph.nodes[b]["length"] - 1.0)
    r = g.route(start, goal, start_heading=float(g.polyline(a).heading_at(1.0)))
    xmin, ymin, xmax, ymax = g.bounds
    crow = float(np.hypot(*(goal - start)))
    assert crow >= 0.25 * max(xmax - xmin, ymax - ymin)  # across the map
    assert r.length >= crow - 1.0
    assert np.hypot(*(r.polyline.points[-1] - goal)) < 1.0
    assert np.hypot(*(r.polyline.points[0] - start)) < 1.0
    for u, v in zip(r.lanes, r.lanes[1:]):
        assert v in g.successors(u) or v in (g.neighbour(u, "left"), g.neighbour(u, "right"))
    # no jumps: consecutive vertices are joined, and the path is about as long as the lanes it uses
    assert r.polyline.length <= sum(g.graph.nodes[i]["length"] for i in r.lanes) + 1.0
