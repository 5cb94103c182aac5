"""The notebook surface: the README's example runs, and an episode there is the one ``leader drive`` drives."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from leader import api
from sim2d.errors import MapError

README = Path(__file__).resolve().parents[2] / "README.md"


def python_block(text: str, section: str) -> str:
    """The first ```python block under the heading ``## section``."""
    part = text.split(f"## {section}\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", part, re.S)
    assert blocks, f"no python block under {section!r}"
    return blocks[0]


def test_the_readme_example_runs(capsys):
    code = python_block(README.read_text(encoding="utf-8"), "Use from Python")
    exec(compile(code, "README.md", "exec"), {"__name__": "readme"})
    out = capsys.readouterr().out
    assert "agents seen" in out and "uniform" in out


def test_run_episode_matches_leader_drive(capsys):
    from leader_cli.main import main

    assert main(["drive", "--map", "straight", "--route", "0", "--planner", "ttc", "--seed", "2", "--steps", "5",
                 "--trials", "15", "--no-progress"]) == 0
    drove = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    metrics = api.run_episode("straight", "ttc", route=0, seed=2, steps=5, trials=15).to_dict()
    drop = ("latency_mean_s", "latency_p99_s")
    assert {k: v for k, v in metrics.items() if k not in drop} == {k: drove[k] for k in metrics if k not in drop}


def test_the_world_starts_where_the_episode_starts():
    scene = api.load_scene("straight")
    episode = api.episode(scene, "uniform", route="train-0", seed=4, steps=2, trials=5)
    world = api.world(scene, route="train-0", seed=4)
    np.testing.assert_array_equal(world.state.ego, episode.state.ego)
    for mine, theirs in zip(world.state.exo, episode.state.exo):
        np.testing.assert_array_equal(mine, theirs)
    before = world.ego_speed
    world.step(1.0)
    assert world.ego_speed > before
    with pytest.raises(ValueError, match="finite"):
        world.step(float("nan"))


def test_bad_names_give_clear_errors():
    with pytest.raises(MapError, match="no scene named"):
        api.load_scene("no-such-map")
    with pytest.raises(MapError, match="out of range"):
        api.route_of(api.load_scene("straight"), 99)
    with pytest.raises(ValueError, match="not both"):
        api.drive_config(trials=5, time_per_move=0.1)
