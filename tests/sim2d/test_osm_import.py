"""OSM -> SUMO network with a real netconvert run; bad input; atomic output."""

from __future__ import annotations

import os

import numpy as np
import pytest

from conftest import write_osm
from sim2d.errors import MapError
from sim2d.lane_graph import load_lane_graph
from sim2d.osm_import import check_osm, find_netconvert, import_osm

TWO_WAY = {"highway": "primary", "lanes": "4", "maxspeed": "50"}


def straight_road(tmp_path, tags=TWO_WAY):
    return write_osm(tmp_path / "road.osm", {1: (0.0, 0.0), 2: (100.0, 0.0), 3: (200.0, 0.0)}, [([1, 2, 3], tags)])


@pytest.mark.parametrize("lefthand", [True, False])
def test_two_way_road_keeps_its_side(tmp_path, lefthand):
    out = import_osm(straight_road(tmp_path), tmp_path / "road.net.xml", lefthand=lefthand)
    g = load_lane_graph(out)
    assert g.lefthand is lefthand
    assert g.num_lanes == 4  # two per direction
    for i in range(g.num_lanes):
        line = g.polyline(i)
        mid = line.point_at(line.length / 2)
        eastbound = np.cos(line.heading_at(line.length / 2)) > 0
        # Looking along travel, the kerb is on the left in left-hand traffic:
        # eastbound lanes lie north of the centre line (y > 0) there.
        assert (mid[1] > 0) == (eastbound == lefthand)


@pytest.mark.parametrize("lefthand", [True, False])
def test_lane_index_zero_is_the_kerb_lane(tmp_path, lefthand):
    out = import_osm(straight_road(tmp_path), tmp_path / "road.net.xml", lefthand=lefthand)
    g = load_lane_graph(out)
    for i in range(g.num_lanes):
        other = g.neighbour(i, "right" if lefthand else "left")
        if g.graph.nodes[i]["index"] == 0:
            # the kerb lane's only neighbour lies towards the road's centre
            assert other is not None
            assert g.neighbour(i, "left" if lefthand else "right") is None
            s, d, _ = g.polyline(i).project(g.polyline(other).point_at(10.0))
            assert (d < 0) == lefthand


def test_missing_and_malformed_and_empty(tmp_path):
    with pytest.raises(MapError, match="no such file"):
        import_osm(tmp_path / "nope.osm", tmp_path / "x.net.xml", lefthand=False)
    bad = tmp_path / "bad.osm"
    bad.write_text("<osm><node id='1'", encoding="utf-8")
    with pytest.raises(MapError, match="malformed XML") as exc:
        import_osm(bad, tmp_path / "x.net.xml", lefthand=False)
    assert exc.value.source == str(bad)
    foot = write_osm(tmp_path / "foot.osm", {1: (0, 0), 2: (50, 0)}, [([1, 2], {"highway": "footway"})])
    with pytest.raises(MapError, match="no drivable ways"):
        import_osm(foot, tmp_path / "x.net.xml", lefthand=False)
    html = tmp_path / "page.osm"
    html.write_text("<html><body/></html>", encoding="utf-8")
    with pytest.raises(MapError, match="not an OpenStreetMap file"):
        check_osm(html)
    assert not (tmp_path / "x.net.xml").exists()


def test_netconvert_failure_leaves_nothing(tmp_path):
    # A way whose nodes are missing: netconvert itself refuses it.
    osm = tmp_path / "nonodes.osm"
    osm.write_text('<osm version="0.6"><way id="1"><nd ref="5"/><nd ref="6"/>'
                   '<tag k="highway" v="primary"/></way></osm>', encoding="utf-8")
    out = tmp_path / "out" / "x.net.xml"
    with pytest.raises(MapError, match="netconvert failed: .*No nodes loaded"):
        import_osm(osm, out, lefthand=False)
    assert os.listdir(out.parent) == []


def test_netconvert_missing(tmp_path):
    with pytest.raises(MapError, match="could not be started"):
        import_osm(straight_road(tmp_path), tmp_path / "x.net.xml", lefthand=False,
                   netconvert=str(tmp_path / "no-such-netconvert"))
    assert not (tmp_path / "x.net.xml").exists()
    assert find_netconvert()  # the osm extra is installed for the tests


def test_failed_import_keeps_the_previous_output(tmp_path):
    out = import_osm(straight_road(tmp_path), tmp_path / "road.net.xml", lefthand=False)
    before = out.read_bytes()
    osm = tmp_path / "nonodes.osm"
    osm.write_text('<osm version="0.6"><way id="1"><nd ref="5"/><nd ref="6"/>'
                   '<tag k="highway" v="primary"/></way></osm>', encoding="utf-8")
    with pytest.raises(MapError):
        import_osm(osm, out, lefthand=False)
    assert out.read_bytes() == before


def test_cli_import_and_info(tmp_path, capsys):
    from leader_cli.main import main

    osm = straight_road(tmp_path)
    out = tmp_path / "road.net.xml"
    assert main(["maps", "import", str(osm), "--righthand", "-o", str(out)]) == 0
    assert "4 lanes" in capsys.readouterr().out
    assert main(["maps", "info", str(out), "--json"]) == 0
    assert '"lanes": 4' in capsys.readouterr().out
    assert main(["maps", "import", str(tmp_path / "missing.osm"), "--lefthand", "-o", str(out)]) == 2
    assert "no such file" in capsys.readouterr().err
