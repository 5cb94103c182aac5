"""Scenes written on a network: deterministic, routes on drivable lanes that reach their goals, the split asked,
held-out routes held out from the training routes (here and in the project's own scenes)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import write_crossing, write_osm
from sim2d.errors import MapError
from sim2d.lane_graph import load_lane_graph
from sim2d.osm_import import import_osm
from sim2d.scene import load_scene, project_scene, project_scene_names
from sim2d.scene_writer import (MAX_TEST_OVERLAP, SceneSpec, choose_routes, choose_split, held_out_impossible,
                                num_test, route_leaks, split_routes, write_scene)

# Project scenes whose held-out routes cannot keep to the rule, and why; the test below
# also checks that held_out_impossible finds the same.
EXEMPT = {"straight": "one one-way road: every route starts and ends on it, so no route can be held out"}


@pytest.fixture(scope="module", params=[False, True], ids=["righthand", "lefthand"])
def crossing(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp("crossing")
    return import_osm(write_crossing(folder / "x.osm"), folder / "x.net.xml", lefthand=request.param)


CORRIDOR_LENGTH = 900.0  # [m]
SIDE_STREETS = (300.0, 600.0)  # [m] along the corridor, each 160 m long to the south


@pytest.fixture(scope="module")
def corridor(tmp_path_factory):
    """A long two-way road, two lanes each way, with two side streets: where a naive split leaks."""
    folder = tmp_path_factory.mktemp("corridor")
    nodes = {1: (0.0, 0.0), 2: (CORRIDOR_LENGTH, 0.0)}
    main, ways = [1], []
    for k, x in enumerate(SIDE_STREETS):
        nodes[10 + 2 * k], nodes[11 + 2 * k] = (x, 0.0), (x, -160.0)
        main.append(10 + 2 * k)
        ways.append(([10 + 2 * k, 11 + 2 * k], {"highway": "secondary", "lanes": "2", "maxspeed": "40"}))
    ways.insert(0, ([*main, 2], {"highway": "primary", "lanes": "4", "maxspeed": "50"}))
    return import_osm(write_osm(folder / "c.osm", nodes, ways), folder / "c.net.xml", lefthand=False)


def ends(graph, scene, route) -> tuple[int, int, str, str]:
    """A scene route's first and last lanes, and their roads (SUMO edges)."""
    path = scene.route_path(route)
    return (path.lanes[0], path.lanes[-1], graph.graph.nodes[path.lanes[0]]["edge"],
            graph.graph.nodes[path.lanes[-1]]["edge"])


def test_the_same_inputs_give_the_same_bytes(crossing, tmp_path):
    import subprocess
    import sys

    out = tmp_path / "x.toml"
    first = write_scene(crossing, out).read_bytes()
    out.unlink()
    # A fresh process (another hash seed) writes the same bytes.
    code = "import sys; from sim2d.scene_writer import write_scene; write_scene(sys.argv[1], sys.argv[2])"
    subprocess.run([sys.executable, "-c", code, str(crossing), str(out)], check=True)
    assert out.read_bytes() == first
    assert write_scene(crossing, out).read_bytes() == first


def test_routes_lie_on_drivable_lanes_and_reach_their_goals(crossing, tmp_path):
    scene = load_scene(write_scene(crossing, tmp_path / "x.toml", SceneSpec(num_routes=8)))
    graph = scene.lane_graph()
    assert scene.lefthand == load_lane_graph(crossing).lefthand
    assert len(scene.routes) == 8 and len({(r.start, r.goal) for r in scene.routes}) == 8
    for route in scene.routes:
        for point in (route.start, route.goal):
            pose = graph.locate(point, max_dist=0.5)
            assert not graph.graph.nodes[pose.lane]["is_junction"] and pose.dist < 0.5
        path = scene.route_path(route)
        assert path.length >= SceneSpec().min_length
        end = path.polyline.point_at(path.length)
        assert math.dist(end, route.goal) < 1.0
        start_pose = graph.locate(route.start, route.start_heading)
        assert path.lanes[0] == start_pose.lane


@pytest.mark.parametrize("routes, share, tests", [(10, 0.5, 5), (10, 0.3, 3), (7, 0.5, 3), (1, 0.5, 0),
                                                  (4, 0.0, 0), (4, 1.0, 4)])
def test_the_split_is_the_one_asked_for(corridor, tmp_path, routes, share, tests):
    notes = []
    scene = load_scene(write_scene(corridor, tmp_path / "x.toml",
                                   SceneSpec(num_routes=routes, test_share=share, seed=40), report=notes.append))
    assert notes == []
    assert len(scene.routes) == routes and num_test(routes, share) == tests
    assert len(scene.routes_for("test")) == tests and len(scene.routes_for("train")) == routes - tests
    assert [r.seed for r in scene.routes] == list(range(40, 40 + routes))
    for split in ("train", "test"):
        assert [r.name for r in scene.routes_for(split)] == [f"{split}-{k}" for k in range(len(scene.routes_for(split)))]


def test_the_split_interleaves_and_rejects_bad_shares(crossing):
    chosen = choose_routes(load_lane_graph(crossing), 6)
    assert [r.split for r in split_routes(chosen, 0.5)] == ["train", "test"] * 3
    with pytest.raises(ValueError, match="test share"):
        split_routes(chosen, 1.5)
    with pytest.raises(ValueError, match="num_routes"):
        SceneSpec(num_routes=0)


def test_crowd_settings_are_written(crossing, tmp_path):
    scene = load_scene(write_scene(crossing, tmp_path / "x.toml", SceneSpec(num_cars=3, num_bikes=0,
                                                                             num_pedestrians=2)))
    assert dict(scene.crowd) == {"num_cars": 3, "num_bikes": 0, "num_pedestrians": 2}


def test_a_map_too_small_names_the_longest_route(tmp_path):
    net = import_osm(write_crossing(tmp_path / "s.osm", arm=40.0), tmp_path / "s.net.xml", lefthand=False)
    with pytest.raises(MapError, match=r"at least 150 m \(the longest found is \d+ m\)"):
        write_scene(net, tmp_path / "s.toml")
    assert not (tmp_path / "s.toml").exists()


def test_the_command_writes_a_scene_and_fails_clearly_on_a_small_map(crossing, tmp_path, capsys):
    from leader_cli.main import main

    out = tmp_path / "mine.toml"
    assert main(["maps", "scene", str(crossing), "-o", str(out), "--routes", "4", "--test-share", "0.5",
                 "--cars", "5", "--bikes", "1", "--pedestrians", "2", "--seed", "7"]) == 0
    assert "2 training and 2 held-out routes" in capsys.readouterr().out
    scene = load_scene(out)
    assert scene.name == "mine" and scene.network == crossing.resolve()
    assert dict(scene.crowd) == {"num_cars": 5, "num_bikes": 1, "num_pedestrians": 2}
    assert [r.seed for r in scene.routes] == [7, 8, 9, 10]
    small = import_osm(write_crossing(tmp_path / "s.osm", arm=40.0), tmp_path / "s.net.xml", lefthand=True)
    assert main(["maps", "scene", str(small), "-o", str(tmp_path / "s.toml")]) == 2
    err = capsys.readouterr().err
    assert "longest found is" in err and "Traceback" not in err
    assert main(["maps", "scene", str(crossing), "-o", str(tmp_path / "bad.txt")]) == 2
    assert ".toml" in capsys.readouterr().err


def test_spread_routes_start_on_distinct_entries_first(crossing):
    chosen = choose_routes(load_lane_graph(crossing), 4)
    assert len({r.start for r in chosen}) == 4
    assert all(np.isfinite(r.start_heading) for r in chosen)


def test_held_out_routes_on_a_corridor_share_no_start_or_goal_road_with_a_training_route(corridor, tmp_path):
    graph = load_lane_graph(corridor)
    # The plain spread split holds out routes one lane over from a training route: the case to beat.
    naive = split_routes(choose_routes(graph, 10), 0.5)
    assert route_leaks(graph, [r.route for r in naive if r.split == "train"],
                       [r.route for r in naive if r.split == "test"])

    scene = load_scene(write_scene(corridor, tmp_path / "c.toml", SceneSpec(num_routes=10, test_share=0.5)))
    train, test = scene.routes_for("train"), scene.routes_for("test")
    assert len(train) == 5 and len(test) == 5
    assert route_leaks(graph, train, test) == []
    train_ends = [ends(graph, scene, r) for r in train]
    for r in test:
        start_lane, goal_lane, start_road, goal_road = ends(graph, scene, r)
        for t_start_lane, t_goal_lane, t_start_road, t_goal_road in train_ends:
            assert start_lane != t_start_lane and start_road != t_start_road, r.name
            assert goal_lane != t_goal_lane and goal_road != t_goal_road, r.name
        # The symptom this rule cures: held-out routes that start or end within a few metres of a training route.
        assert min(math.dist(r.start, t.start) for t in train) > 8.0, r.name
        assert min(math.dist(r.goal, t.goal) for t in train) > 8.0, r.name


def corridor_ends(graph) -> tuple[dict, dict]:
    """Where the corridor's drives start and end: ``west``, ``east``, ``side0``, ``side1`` -> (x, y, heading)."""
    xmin, _, xmax, _ = graph.bounds

    def place(xy):
        if abs(xy[0] - xmin) < 5.0:
            return "west"
        if abs(xy[0] - xmax) < 5.0:
            return "east"
        return f"side{int(xy[0] - xmin > sum(SIDE_STREETS) / 2)}"

    starts, goals = {}, {}
    for lane in range(graph.num_lanes):  # the first lane of each road end, by index
        poly, ng = graph.polyline(lane), graph.next_graph
        if graph.graph.nodes[lane]["is_junction"]:
            continue
        if ng.in_degree(lane) == 0:
            xy = poly.point_at(3.0)
            starts.setdefault(place(xy), (float(xy[0]), float(xy[1]), float(poly.heading_at(3.0))))
        if ng.out_degree(lane) == 0:
            xy = poly.point_at(poly.length - 3.0)
            goals.setdefault(place(xy), (float(xy[0]), float(xy[1]), None))
    assert sorted(starts) == sorted(goals) == ["east", "side0", "side1", "west"]
    return starts, goals


def drive(name, starts, goals, a, b):
    """A route from road end ``a`` to road end ``b`` of the corridor."""
    return type("Drive", (), dict(name=name, start=starts[a][:2], goal=goals[b][:2], start_heading=starts[a][2]))


def test_the_overlap_is_measured_along_the_held_out_route(corridor):
    graph = load_lane_graph(corridor)
    starts, goals = corridor_ends(graph)
    through = drive("through", starts, goals, "west", "east")
    back = drive("back", starts, goals, "east", "west")
    across = drive("across", starts, goals, "side0", "side1")
    # The other way along the same road shares nothing; a route from one side street to the
    # other shares the corridor between them (300 m of its about 620 m) with the through route.
    assert route_leaks(graph, [through], [back]) == []
    assert route_leaks(graph, [through], [across]) == []
    [problem] = route_leaks(graph, [through], [across], max_overlap=0.3)
    assert problem.startswith("across against through: runs 4") and "on the training route's roads" in problem
    [same] = route_leaks(graph, [through], [through])
    assert "starts on the same road" in same and "ends on the same road" in same and "runs 100%" in same
    [start] = route_leaks(graph, [through], [drive("turn", starts, goals, "west", "side1")])
    assert start.startswith("turn against through: starts on the same road") and "ends" not in start


def test_route_leaks_names_bad_input(corridor):
    graph = load_lane_graph(corridor)
    starts, goals = corridor_ends(graph)
    nowhere = type("Drive", (), dict(name="test-7", start=(-5000.0, 5000.0), goal=goals["east"][:2],
                                     start_heading=None))
    ok = drive("train-0", starts, goals, "west", "east")
    with pytest.raises(MapError, match="route test-7: no lane within"):
        route_leaks(graph, [ok], [nowhere])
    with pytest.raises(ValueError, match="max_overlap"):
        route_leaks(graph, [ok], [ok], max_overlap=1.5)


def test_a_map_short_of_held_out_drives_says_so_and_writes_fewer(crossing, tmp_path, capsys):
    from leader_cli.main import main

    # A four-way crossing of one lane each way has 12 drives: 4 training routes from two arms
    # to the other two leave 4 held out, not the 5 asked.
    notes = []
    scene = load_scene(write_scene(crossing, tmp_path / "x.toml", SceneSpec(num_routes=10), report=notes.append))
    assert len(scene.routes_for("test")) == 4 and len(scene.routes_for("train")) == 4
    assert route_leaks(scene.lane_graph(), scene.routes_for("train"), scene.routes_for("test")) == []
    assert notes[0].startswith("4 held-out routes written, not the 5 asked: each of the other 4 of the 12 drives")
    assert "fewer routes are written rather than leaky ones" in notes[0]
    assert all(f"# {note}" in (tmp_path / "x.toml").read_text() for note in notes)

    assert main(["maps", "scene", str(crossing), "-o", str(tmp_path / "y.toml"), "--routes", "10"]) == 0
    out, err = capsys.readouterr()
    assert "4 training and 4 held-out routes" in out
    assert f"leader maps scene: {crossing}: 4 held-out routes written, not the 5 asked" in err
    assert "Traceback" not in err
    # Enough routes for the map: nothing said.
    assert main(["maps", "scene", str(crossing), "-o", str(tmp_path / "z.toml"), "--routes", "8"]) == 0
    assert capsys.readouterr().err == ""


def test_one_road_holds_nothing_out(tmp_path):
    osm = write_osm(tmp_path / "s.osm", {1: (0.0, 0.0), 2: (400.0, 0.0)},
                    [([1, 2], {"highway": "primary", "lanes": "2", "oneway": "yes", "maxspeed": "50"})])
    graph = load_lane_graph(import_osm(osm, tmp_path / "s.net.xml", lefthand=False))
    routes, notes = choose_split(graph, 4, 0.5)
    assert [r.split for r in routes] == ["train", "train"]
    assert notes[0].startswith("0 held-out routes written, not the 2 asked")
    assert "every road of the network" in held_out_impossible(graph, [r.route for r in routes])
    assert held_out_impossible(graph, []) is None


@pytest.mark.parametrize("name", project_scene_names())
def test_every_project_scene_holds_its_test_routes_out(name):
    scene = project_scene(name)
    graph = scene.lane_graph()
    train, test = scene.routes_for("train"), scene.routes_for("test")
    leaks = route_leaks(graph, train, test, MAX_TEST_OVERLAP)
    if name in EXEMPT:
        # Exempt only while the rule cannot be kept there, whatever the test routes.
        assert leaks and held_out_impossible(graph, train) is not None, f"{name} is no longer exempt: {EXEMPT[name]}"
    else:
        assert leaks == [], f"{name}: " + "; ".join(leaks)
        assert held_out_impossible(graph, train) is None
