"""``leader maps``: the traffic side checked on import, an OSM file handed to ``scene``, and what ``info``
prints with and without ``--json``."""

from __future__ import annotations

import json
import shutil

import pytest
from conftest import write_crossing


@pytest.mark.parametrize("name", ["x.osm", "x.xml"])  # by suffix, and by the XML root element
def test_maps_scene_on_an_osm_file_says_to_import_it_first(tmp_path, capsys, name):
    from leader_cli.main import main

    osm = write_crossing(tmp_path / "crossing.osm")
    if name != osm.name:
        osm = shutil.copy(osm, tmp_path / name)
    assert main(["maps", "scene", str(osm), "-o", str(tmp_path / "x.toml")]) == 2
    captured = capsys.readouterr()
    assert "OpenStreetMap export" in captured.err and "import it first" in captured.err
    assert f"leader maps import {osm}" in captured.err and "x.net.xml" in captured.err
    assert "Traceback" not in captured.err and "no drivable lanes" not in captured.err
    assert not (tmp_path / "x.toml").exists()


def test_maps_info_prints_json_only_with_the_flag_and_explains_main_component(capsys):
    from leader_cli.commands.maps import MAIN_COMPONENT_NOTE
    from leader_cli.main import main

    assert main(["maps", "info", "straight"]) == 0
    out = capsys.readouterr().out
    assert "{" not in out and "main_component:" in out and MAIN_COMPONENT_NOTE in out
    assert main(["maps", "info", "straight", "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["scene"] == "straight"
    with pytest.raises(SystemExit):
        main(["maps", "info", "--help"])
    assert "main_component" in " ".join(capsys.readouterr().out.split())


# A hand-written export: a 200 m two-way road in Old Delhi, with the bounds an OSM export has.
DELHI_OSM = """<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6" generator="hand">
  <bounds minlat="28.6545" minlon="77.2290" maxlat="28.6565" maxlon="77.2340"/>
  <node id="1" lat="28.6555" lon="77.2300" version="1"/>
  <node id="2" lat="28.6555" lon="77.2315" version="1"/>
  <node id="3" lat="28.6555" lon="77.2330" version="1"/>
  <way id="1" version="1">
    <nd ref="1"/><nd ref="2"/><nd ref="3"/>
    <tag k="highway" v="primary"/><tag k="lanes" v="4"/>
  </way>
</osm>
"""


@pytest.mark.parametrize("flag,lefthand,warned", [("--righthand", False, True), ("--lefthand", True, False),
                                                  (None, True, False)])
def test_maps_import_warns_when_the_side_given_is_not_the_places(tmp_path, capsys, flag, lefthand, warned):
    from leader_cli.main import main
    from sim2d.lane_graph import load_lane_graph

    osm = tmp_path / "delhi.osm"
    osm.write_text(DELHI_OSM, encoding="utf-8")
    out = tmp_path / "delhi.net.xml"
    assert main(["maps", "import", str(osm), *([flag] if flag else []), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    # The warning names the side given, the side expected and how that is known; the import goes ahead as asked.
    assert ("warning" in err) is warned
    if warned:
        assert "--righthand given" in err and "imported with --lefthand" in err
        assert "the export's bounds lie in India (left-hand traffic)" in err
    if flag is None:  # no flag: the place's side, and the command says which and why
        assert "importing with left-hand traffic: the export's bounds lie in India" in err
    if flag == "--lefthand":
        assert err == ""
    assert load_lane_graph(out).lefthand is lefthand


def test_maps_import_without_a_side_where_it_cannot_tell(tmp_path, capsys):
    from leader_cli.main import main

    osm = tmp_path / "border.osm"  # bounds across the Hong Kong - Shenzhen border
    osm.write_text(DELHI_OSM.replace('minlat="28.6545" minlon="77.2290" maxlat="28.6565" maxlon="77.2340"',
                                     'minlat="22.49" minlon="114.05" maxlat="22.56" maxlon="114.12"'),
                   encoding="utf-8")
    assert main(["maps", "import", str(osm), "-o", str(tmp_path / "x.net.xml")]) == 2
    err = capsys.readouterr().err
    assert "cannot tell its traffic side" in err and "give --lefthand or --righthand" in err
    assert not (tmp_path / "x.net.xml").exists()
    with pytest.raises(SystemExit):
        main(["maps", "import", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "India" in text and "Japan" in text and "everywhere else" in text
