"""``--mix``: drive or evaluate LEADER's checkpoint with another defensive mixture."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from leader.learning.checkpoint import load_checkpoint
from leader.learning.shipped import SHIPPED, load_learned_attention, save_with_mix
from leader_cli.commands import eval as eval_cmd
from leader_cli.main import main

pytestmark = pytest.mark.skipif(not SHIPPED.is_file(), reason="no shipped checkpoint in this checkout")


def test_drive_with_a_mix(capsys):
    args = ["drive", "--map", "straight", "--planner", "leader", "--steps", "3", "--trials", "5", "--no-progress"]
    assert main(args + ["--mix", "0.4"]) == 0
    # LEADER's own behaviours are the belief's (leader.attention.DEFAULT_BEHAVIOURS).
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["planner"] == "leader_beh"
    assert main(args + ["--behaviours", "none", "--mix", "0.4"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["planner"] == "leader"
    assert main(args + ["--mix", "1.5"]) == 2
    assert "mix must lie in [0, 1]" in capsys.readouterr().err
    assert main(["drive", "--map", "straight", "--planner", "ttc", "--mix", "0.4", "--no-progress"]) == 2
    assert "--planner leader only" in capsys.readouterr().err


def test_a_mixed_copy_of_the_checkpoint_is_the_same_bytes_each_time(tmp_path):
    a = save_with_mix(tmp_path / "a.pt", 0.3)
    b = save_with_mix(tmp_path / "b.pt", 0.3)
    assert a.read_bytes() == b.read_bytes()
    tensors, meta = load_checkpoint(a)
    assert meta["net"]["mix"] == 0.3 and meta["mixed_from"]["mix"] == 0.0
    assert not any(k.startswith(("replay.", "opt_")) for k in tensors)
    assert load_learned_attention(a).generator.config.mix == 0.3


def test_eval_with_a_mix_plans_with_the_mixed_copy(tmp_path):
    parser = argparse.ArgumentParser()
    eval_cmd.add_arguments(parser)
    args = parser.parse_args(["--out", str(tmp_path), "--mix", "0.25"])
    eval_cmd._with_mix(args)
    assert Path(args.checkpoint) == tmp_path / "leader-mix-0.25.pt"
    assert load_learned_attention(args.checkpoint).generator.config.mix == 0.25
