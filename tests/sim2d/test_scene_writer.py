"""Scenes written on a network: deterministic, routes on drivable lanes that reach their goals, the split asked."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import write_crossing
from sim2d.errors import MapError
from sim2d.lane_graph import load_lane_graph
from sim2d.osm_import import import_osm
from sim2d.scene import load_scene
from sim2d.scene_writer import SceneSpec, choose_routes, num_test, split_routes, write_scene


@pytest.fixture(scope="module", params=[False, True], ids=["righthand", "lefthand"])
def crossing(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp("crossing")
    return import_osm(write_crossing(folder / "x.osm"), folder / "x.net.xml", lefthand=request.param)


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
def test_the_split_is_the_one_asked_for(crossing, tmp_path, routes, share, tests):
    scene = load_scene(write_scene(crossing, tmp_path / "x.toml",
                                   SceneSpec(num_routes=routes, test_share=share, seed=40)))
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
