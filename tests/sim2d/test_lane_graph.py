"""LaneGraph: topology from a real netconvert run, lane queries, flat arrays, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import write_osm
from sim2d.errors import MapError
from sim2d.lane_graph import load_lane_graph
from sim2d.osm_import import import_osm
from sim2d.polyline import Polyline

ROAD = {"highway": "secondary", "lanes": "4", "maxspeed": "50"}  # two each way


@pytest.fixture(scope="module")
def tee(tmp_path_factory):
    """A T-junction of two-way roads, right-hand traffic: west-east road, a road south."""
    d = tmp_path_factory.mktemp("tee")
    nodes = {1: (-150.0, 0.0), 2: (0.0, 0.0), 3: (150.0, 0.0), 4: (0.0, -150.0)}
    osm = write_osm(d / "tee.osm", nodes, [([1, 2, 3], ROAD), ([2, 4], ROAD)])
    return load_lane_graph(import_osm(osm, d / "tee.net.xml", lefthand=False))


def at(g, x, y):
    """Map coordinates of a point given relative to the T-junction's centre.

    netconvert moves the network's origin; the junction lanes are centred on
    the OSM junction node.
    """
    centre = g.arrays.points[np.repeat(g.arrays.is_junction, np.diff(g.arrays.lane_start))].mean(axis=0)
    return np.array([x, y]) + centre


def test_junction_lanes_and_connections(tee):
    s = tee.summary()
    assert s["junction_lanes"] > 0 and s["road_lanes"] == 12
    # Every next edge joins a lane's end to its successor's start, so that
    # connections run in the direction of travel.
    for i, j, kind in tee.graph.edges(data="kind"):
        if kind == "next":
            gap = np.hypot(*(tee.polyline(i).points[-1] - tee.polyline(j).points[0]))
            assert gap < 0.5
    # Road lanes reach road lanes only through junction lanes.
    arr = tee.arrays
    for i in range(tee.num_lanes):
        if not arr.is_junction[i]:
            for j in arr.succ[arr.succ_start[i]:arr.succ_start[i + 1]]:
                assert arr.is_junction[j]


def test_flat_arrays_match_graph(tee):
    arr = tee.arrays
    assert arr.points.dtype == np.float64 and arr.succ.dtype == np.int64
    for i in range(tee.num_lanes):
        pts = arr.points[arr.lane_start[i]:arr.lane_start[i + 1]]
        np.testing.assert_array_equal(pts, tee.polyline(i).points)
        arc = arr.arc[arr.lane_start[i]:arr.lane_start[i + 1]]
        assert arc[0] == 0.0 and math.isclose(arc[-1], arr.length[i])
        assert list(arr.succ[arr.succ_start[i]:arr.succ_start[i + 1]]) == tee.successors(i)
        for side, col in (("left", arr.left), ("right", arr.right)):
            nb = tee.neighbour(i, side)
            assert col[i] == (-1 if nb is None else nb)
    assert not arr.points.flags.writeable


def test_locate_uses_heading_to_pick_the_carriageway(tee):
    # Right-hand traffic: eastbound lanes lie south of the west-east road's axis.
    east = tee.locate(at(tee, -80.0, -1.0), heading=0.0)
    west = tee.locate(at(tee, -80.0, -1.0), heading=math.pi)
    assert east.lane != west.lane
    assert math.cos(tee.polyline(east.lane).heading_at(east.s)) > 0.9
    assert math.cos(tee.polyline(west.lane).heading_at(west.s)) < -0.9
    assert abs(east.d) < 4.0 and east.dist == pytest.approx(abs(east.d))
    with pytest.raises(MapError, match="no lane within"):
        tee.locate(at(tee, 500.0, 500.0))
    with pytest.raises(MapError, match="non-finite"):
        tee.locate((float("nan"), 0.0))


def test_candidate_paths_branch_at_the_junction(tee):
    # Eastbound, 20 m before the junction: straight on, or right turn south;
    # and a lane change on the two-lane approach.
    pose = tee.locate(at(tee, -30.0, -1.6), heading=0.0)
    paths = tee.candidate_paths(pose.lane, pose.s, length=50.0)
    keep = [p for p in paths if p.kind == "keep"]
    assert len(keep) >= 1
    ends = [p.polyline.points[-1] for p in paths]
    assert any(e[0] > at(tee, 15.0, 0.0)[0] for e in ends)  # goes on east
    assert all(p.length <= 50.0 + 1e-6 for p in paths)
    assert any(p.kind in ("left", "right") for p in paths)
    for p in paths:
        # a path starts where the agent is
        assert np.hypot(*(p.polyline.points[0] - tee.polyline(pose.lane).point_at(pose.s))) < 1e-6
        for a, b in zip(p.lanes[1:], p.lanes[2:]):
            assert b in tee.successors(a)
    # The kerb lane of the approach may turn south.
    turns = []
    south = at(tee, 0.0, -15.0)[1]
    for i in range(tee.num_lanes):
        line = tee.polyline(i)
        if not tee.arrays.is_junction[i] and math.cos(line.heading_at(line.length)) > 0.9 \
                and line.points[-1][0] < at(tee, 0.0, 0.0)[0]:
            turns += [p for p in tee.candidate_paths(i, line.length - 15.0, length=50.0, lane_changes=False)
                      if p.polyline.points[-1][1] < south]
    assert turns, "no path turns into the south road"


def test_route_is_shortest_and_follows_lanes(tee):
    r = tee.route(at(tee, -120.0, -1.6), at(tee, -1.6, -120.0), start_heading=0.0)
    assert r.kind == "route"
    # West arm to the junction, then south: about 120 + 120 m.
    assert 200.0 < r.length < 260.0
    assert np.hypot(*(r.polyline.points[-1] - at(tee, -1.6, -120.0))) < 4.0
    for a, b in zip(r.lanes, r.lanes[1:]):
        assert b in tee.successors(a) or b in (tee.neighbour(a, "left"), tee.neighbour(a, "right"))
    # A route that must change lanes: onto the kerb lane, to turn south from it.
    kerb = [i for i in range(tee.num_lanes) if not tee.arrays.is_junction[i]
            and tee.graph.nodes[i]["index"] == 1 and math.cos(tee.polyline(i).heading_at(5.0)) > 0.9]
    assert kerb
    inner = tee.polyline(kerb[0])
    r2 = tee.route(inner.point_at(20.0), at(tee, -1.6, -120.0), start_heading=0.0)
    kinds = [tee.graph.edges[u, v]["kind"] for u, v in zip(r2.lanes, r2.lanes[1:])]
    assert kinds.count("next") >= 1
    assert np.hypot(*(r2.polyline.points[-1] - at(tee, -1.6, -120.0))) < 4.0
    assert r2.polyline.points[0] == pytest.approx(inner.point_at(20.0))
    with pytest.raises(MapError, match="behind the start"):
        tee.route(at(tee, 100.0, -1.6), at(tee, 50.0, -1.6), start_heading=0.0)
    with pytest.raises(MapError, match="no drive"):
        # the east arm leads off the map, and there are no U-turns
        tee.route(at(tee, 100.0, -1.6), at(tee, -100.0, 1.6), start_heading=0.0)


def test_polyline_arc_length():
    line = Polyline.from_points(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.0], [3.0, 10.0]]))
    assert line.length == pytest.approx(11.0)
    np.testing.assert_allclose(line.point_at(5.0), [3.0, 4.0])
    np.testing.assert_allclose(line.point_at(8.0), [3.0, 7.0])
    np.testing.assert_allclose(line.point_at(99.0), [3.0, 10.0])
    assert line.heading_at(8.0) == pytest.approx(math.pi / 2)
    s, d, dist = line.project((4.0, 7.0))
    assert s == pytest.approx(8.0) and d == pytest.approx(-1.0) and dist == pytest.approx(1.0)
    r = line.resample(1.0)
    assert r.length == pytest.approx(11.0) and np.diff(r.s).max() <= 1.0 + 1e-9
    with pytest.raises(ValueError):
        Polyline.from_points(np.zeros((3, 2)))


def test_bad_networks(tmp_path):
    with pytest.raises(MapError, match="no such file"):
        load_lane_graph(tmp_path / "none.net.xml")
    bad = tmp_path / "bad.net.xml"
    bad.write_text('<?xml version="1.0"?><net version="1.20"><edge id="a"', encoding="utf-8")
    with pytest.raises(MapError, match="cannot be read") as exc:
        load_lane_graph(bad)
    assert exc.value.source == str(bad)
    empty = tmp_path / "empty.net.xml"
    empty.write_text('<?xml version="1.0"?><net version="1.20"></net>', encoding="utf-8")
    with pytest.raises(MapError, match="no drivable lanes"):
        load_lane_graph(empty)
    walk = tmp_path / "walk.net.xml"
    walk.write_text(
        '<?xml version="1.0"?><net version="1.20">'
        '<location netOffset="0,0" convBoundary="0,0,10,0" origBoundary="0,0,10,0" projParameter="!"/>'
        '<edge id="w" from="a" to="b"><lane id="w_0" index="0" allow="pedestrian" speed="1" length="10" '
        'shape="0,0 10,0"/></edge>'
        '<junction id="a" type="dead_end" x="0" y="0" incLanes="" intLanes="" shape="0,0"/>'
        '<junction id="b" type="dead_end" x="10" y="0" incLanes="w_0" intLanes="" shape="10,0"/></net>',
        encoding="utf-8")
    with pytest.raises(MapError, match="no drivable lanes"):
        load_lane_graph(walk)
    text = tmp_path / "notes.net.xml"
    text.write_text("just some words", encoding="utf-8")
    with pytest.raises(MapError, match="not a SUMO network"):
        load_lane_graph(text)


def load_or_refuse(path, content: bytes) -> None:
    """Whatever the bytes, the loader gives a graph with lanes or a MapError naming the file."""
    path.write_bytes(content)
    try:
        g = load_lane_graph(path)
    except MapError as exc:
        assert str(path) in str(exc)
    else:
        assert g.num_lanes > 0


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=400))
def test_loader_on_random_bytes(tmp_path, data):
    load_or_refuse(tmp_path / "random.net.xml", b'<?xml version="1.0"?><net version="1.20">' + data)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.integers(min_value=0, max_value=100_000))
def test_loader_on_truncated_network(tmp_path, tee, cut):
    text = open(tee.source, "rb").read()
    load_or_refuse(tmp_path / "cut.net.xml", text[: cut % len(text)])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=300))
def test_osm_check_on_random_bytes(tmp_path, data):
    from sim2d.osm_import import check_osm

    path = tmp_path / "random.osm"
    path.write_bytes(b'<?xml version="1.0"?><osm version="0.6">' + data)
    try:
        assert check_osm(path) > 0
    except MapError as exc:
        assert str(path) in str(exc)


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-300, 300), y=st.floats(-300, 300), h=st.floats(-math.pi, math.pi))
def test_locate_random_points(tee, x, y, h):
    try:
        pose = tee.locate((x, y), heading=h, max_dist=8.0)
    except MapError as exc:
        assert "no lane within" in str(exc)
    else:
        assert 0 <= pose.lane < tee.num_lanes and pose.dist <= 8.0
        assert -1e-9 <= pose.s <= tee.graph.nodes[pose.lane]["length"] + 1e-9
        foot = tee.polyline(pose.lane).point_at(pose.s)
        assert math.isclose(np.hypot(foot[0] - x, foot[1] - y), pose.dist, abs_tol=1e-6)
