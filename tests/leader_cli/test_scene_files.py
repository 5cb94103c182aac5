"""Scene files wherever a map is named (drive, viz, train, eval), the view's map control, first-run messages."""

from __future__ import annotations

import json
import shutil
import socket
import time
from pathlib import Path

import pytest

from sim2d.scene import scene_dir

FAST = ["--steps", "3", "--trials", "5"]


def own_scene(folder: Path, name: str = "mine") -> Path:
    """A copy of the project's ``straight`` scene under another name, in ``folder``: a user's own scene file."""
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(scene_dir() / "straight.net.xml", folder / "road.net.xml")
    text = (scene_dir() / "straight.toml").read_text()
    text = text.replace('name = "straight"', f'name = "{name}"').replace('"straight.net.xml"', '"road.net.xml"')
    assert f'name = "{name}"' in text and "road.net.xml" in text
    (folder / f"{name}.toml").write_text(text)
    return folder / f"{name}.toml"


def test_drive_takes_a_scene_file(tmp_path, capsys):
    from leader_cli.main import main

    path = own_scene(tmp_path)
    assert main(["drive", "--map", str(path), "--no-progress", *FAST]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["map"] == "mine" and out["steps"] == 3
    assert main(["drive", "--map", str(tmp_path / "absent.toml"), "--no-progress"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_eval_takes_scene_files_keyed_by_their_names(tmp_path, monkeypatch, capsys):
    from leader.evaluation import protocol
    from leader_cli.commands import eval as eval_cmd

    a, b = own_scene(tmp_path / "a", "first"), own_scene(tmp_path / "b", "second")
    refs = protocol.project_scenes([str(a), "straight"])
    assert refs == [protocol.SceneRef("first", str(a.resolve())), protocol.SceneRef("straight", "straight")]
    with pytest.raises(ValueError, match="both named first"):
        protocol.project_scenes([str(a), str(own_scene(tmp_path / "c", "first"))])
    monkeypatch.chdir(tmp_path)
    assert eval_cmd.main(["--maps", "a/first.toml,b/second.toml", "--planners", "uniform", "--runs", "2",
                          "--steps", "3", "--trials", "5", "--workers", "0", "--out", "o", "--no-progress"]) == 0
    rows = [json.loads(line) for line in (tmp_path / "o" / "runs.jsonl").read_text().splitlines()]
    assert sorted(r["map"] for r in rows if "planner" in r) == ["first", "second"]
    assert eval_cmd.main(["--maps", "nope.toml", "--out", "o2", "--no-progress"]) == 2
    assert "nope.toml" in capsys.readouterr().err


def test_train_takes_a_scene_file(tmp_path, monkeypatch, capsys):
    from leader_cli.commands import train as train_cmd

    path = own_scene(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert train_cmd._absolute_scene_paths("mine.toml, straight") == f"{path.resolve()},straight"
    assert train_cmd._absolute_scene_paths("magic, meskel") == "magic, meskel"
    assert train_cmd.main(["--maps", "mine.toml", "--out", "run", "--backend", "inprocess", "--actors", "1",
                           "--total-steps", "6", "--warmup-steps", "3", "--trials", "5", "--max-episode-steps", "3",
                           "--quiet"]) == 0
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["maps"] == str(path.resolve())
    assert "mine.toml" in (tmp_path / "run" / "curves.csv").read_text()
    assert train_cmd.main(["--maps", "absent.toml", "--out", "run2"]) == 2
    err = capsys.readouterr().err
    assert "absent.toml" in err and "Traceback" not in err


def test_viz_lists_every_given_scene_beside_the_project_ones(tmp_path):
    import argparse

    from leader_cli.commands import viz as viz_cmd
    from sim2d.scene import project_scene_names
    from viz import app as app_mod
    from viz.session import SessionConfig

    a, b = own_scene(tmp_path / "a", "first"), own_scene(tmp_path / "b", "second")
    parser = argparse.ArgumentParser()
    viz_cmd.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["viz", "--map", str(a), "--map", str(b), "--map", "magic"])
    assert args.map == str(a) and args.more_maps == [str(a), str(b), "magic"]
    assert parser.parse_args(["viz"]).map == "magic"
    assert app_mod.map_choices(str(a), [str(a), str(b), "magic"]) == [str(a), str(b), *project_scene_names()]
    assert app_mod.map_choices("magic") == project_scene_names()

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    config = SessionConfig(map=str(a), route="train-0", planner="ttc", time_per_move=None, trials=5,
                           max_steps=4)
    app = app_mod.VizApp.live(config, port=port, autoplay=False, maps=(str(a), str(b)))
    try:
        assert list(app.map_menu.options) == [str(a), str(b), *project_scene_names()]
        app.start()
        assert app.session.wait_for(0, timeout=60)
        app.map_menu.value = str(b)  # choosing the other file starts an episode on it
        deadline = time.monotonic() + 60
        while app.session.config.map != str(b) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert app.session.config.map == str(b) and app.session.episode.scene.name == "second"
    finally:
        app.close()
    assert viz_cmd.run(parser.parse_args(["viz", "--map", str(a), "--map", str(tmp_path / "x.toml")])) == 2


def test_a_cold_cache_is_detected_from_the_files_and_said(tmp_path, monkeypatch, capsys):
    from leader.despot import search
    from leader.driving import planner
    from leader_cli.main import main

    model = planner.make_model(1, 1, 2)
    monkeypatch.setenv("LEADER_DESPOT_CACHE", str(tmp_path))
    assert not search.is_cached(model) and planner.first_run_note() == planner.FIRST_RUN_NOTE
    _, name = search._generated_source(model)
    (tmp_path / f"{name}.py").write_text("")
    assert not search.is_cached(model)  # the module without numba's index: nothing compiled yet
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / f"{name}._run_trials-215.py311.nbi").write_bytes(b"")
    assert search.is_cached(model) and planner.first_run_note() is None
    monkeypatch.delenv("LEADER_DESPOT_CACHE")

    monkeypatch.setattr(planner, "first_run_note", lambda: planner.FIRST_RUN_NOTE)
    assert main(["drive", "--map", "straight", "--no-progress", *FAST]) == 0
    assert f"leader drive: {planner.FIRST_RUN_NOTE}" in capsys.readouterr().err
    monkeypatch.setattr(planner, "first_run_note", lambda: None)
    assert main(["drive", "--map", "straight", "--no-progress", *FAST]) == 0
    assert "compiling" not in capsys.readouterr().err


@pytest.mark.parametrize("cold", [True, False])
def test_the_page_says_what_a_cold_start_waits_for(monkeypatch, cold):
    from leader.driving import planner
    from viz import app as app_mod
    from viz.session import SessionConfig

    monkeypatch.setattr(planner, "first_run_note", lambda: planner.FIRST_RUN_NOTE if cold else None)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = app_mod.VizApp.live(SessionConfig(map="straight", trials=5, time_per_move=None), port=port,
                              autoplay=False)
    try:
        assert ("compiling the planner's kernels" in app.status.content) is cold
        assert app.status.content.startswith("Starting")
    finally:
        app.close()


def test_maps_scene_help_states_the_held_out_rule(capsys):
    from leader_cli.main import main
    from sim2d.scene_writer import MAX_TEST_OVERLAP

    with pytest.raises(SystemExit) as done:
        main(["maps", "scene", "--help"])
    assert done.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "none starts on a road (a SUMO edge, all its lanes side by side) where a training route starts" in text
    assert "none ends on a road where one ends" in text
    assert f"more than {MAX_TEST_OVERLAP:.0%} of its length on the roads of any one training route" in text
    assert "fewer routes are written and the command says why on stderr" in text
