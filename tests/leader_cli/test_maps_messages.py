"""``leader maps``: an OSM file handed to ``scene``, and what ``info`` prints with and without ``--json``."""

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
