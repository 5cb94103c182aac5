"""``leader eval``: missing checkpoints stop it before any run, and tables of a user's scenes carry their names."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_scene_files import own_scene


@pytest.mark.parametrize("flags, named", [
    (["--planners", "uniform,leader", "--checkpoint", "runs/my/last.pt"], "runs/my/last.pt"),
    (["--planners", "uniform,leader", "--checkpoint", "runs/my"], "runs/my/last.pt"),
    (["--planners", "uniform,esac", "--rl-checkpoint", "esac=runs/esac"], "esac=runs/esac"),
])
def test_eval_stops_before_running_where_a_checkpoint_is_missing(tmp_path, monkeypatch, capsys, flags, named):
    from leader_cli.commands import eval as eval_cmd

    monkeypatch.chdir(tmp_path)
    if flags[-1] == "runs/my":
        (tmp_path / "runs" / "my").mkdir(parents=True)  # a run folder without its last.pt
    assert eval_cmd.main(["--maps", "straight", *flags, "--runs", "2", "--steps", "3", "--trials", "5",
                          "--workers", "0", "--out", "o", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and named in err and "no such file" in err
    assert "leader train" in err and "--out runs/NAME" in err
    assert not (tmp_path / "o" / "runs.jsonl").exists()


def test_eval_tables_of_own_scenes_are_titled_by_their_names(tmp_path, monkeypatch, capsys):
    from leader_cli.commands import eval as eval_cmd

    own_scene(tmp_path / "a", "first")
    monkeypatch.chdir(tmp_path)
    common = ["--planners", "uniform", "--runs", "2", "--steps", "3", "--trials", "5", "--workers", "0",
              "--no-progress"]
    assert eval_cmd.main(["--maps", "a/first.toml,straight", *common, "--out", "o"]) == 0
    table = (tmp_path / "o" / "table.md").read_text()
    assert "Held-out routes of first, straight" in table and "project maps" not in table
    assert eval_cmd.main(["--maps", "a/first.toml,straight", "--table-only", "--out", "o"]) == 0
    assert "Held-out routes of first, straight" in Path("o/table.md").read_text()
    assert eval_cmd.main(["--maps", "straight", *common, "--out", "p"]) == 0
    assert "Held-out routes of the project maps" in (tmp_path / "p" / "table.md").read_text()
