"""Options from the config dataclasses: types, defaults and help come from the fields."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field

import pytest

from leader_cli import flags
from leader_cli.main import build_parser, main


@dataclass(frozen=True)
class Toy:
    rate: float = field(default=0.5, metadata={"help": "a rate [1/s]"})
    count: int = field(default=3, metadata={"help": "how many"})
    name: str | None = field(default=None, metadata={"help": "a name"})
    fast: bool = field(default=False, metadata={"help": "go fast"})
    items: tuple[str, ...] = field(default=("a", "b"), metadata={"help": "some items"})


def test_add_fields_take_types_defaults_and_help_from_the_fields():
    p = argparse.ArgumentParser()
    flags.add_fields(p, Toy)
    args = p.parse_args([])
    assert (args.rate, args.count, args.name, args.fast, args.items) == (0.5, 3, None, False, "a,b")
    args = p.parse_args(["--rate", "2", "--count", "7", "--name", "x", "--fast", "--items", "c"])
    assert (args.rate, args.count, args.name, args.fast, args.items) == (2.0, 7, "x", True, "c")
    text = p.format_help()
    assert "a rate [1/s] (default: 0.5)" in text and "--count COUNT" in text and "(default: a,b)" in text


def test_suppressed_defaults_leave_out_what_was_not_typed():
    p = argparse.ArgumentParser()
    flags.add_fields(p, Toy, suppress=True)
    assert vars(p.parse_args(["--count", "4"])) == {"count": 4}


def test_add_field_from_an_instance_with_its_own_flag_and_default():
    p = argparse.ArgumentParser()
    flags.add_field(p, Toy(rate=0.25), "rate", "rate (default {default})", flag="--r", default=None)
    assert p.parse_args([]).r is None and p.parse_args(["--r", "1"]).r == 1.0
    assert "rate (default 0.25)" in p.format_help()


def test_bad_fields_are_clear_errors():
    @dataclass
    class Odd:
        table: dict = field(default_factory=dict)

    with pytest.raises(ValueError, match="Toy has no field 'speed'"):
        flags.add_field(argparse.ArgumentParser(), Toy, "speed", "")
    with pytest.raises(TypeError, match="table: no command-line option"):
        flags.add_field(argparse.ArgumentParser(), Odd, "table", "")


def test_command_defaults_are_the_config_defaults(capsys):
    from leader_cli.commands import eval as eval_cmd
    from leader.driving.loop import DriveConfig
    from leader.evaluation.protocol import ProtocolConfig
    from viz.session import SessionConfig

    parser = build_parser()
    e = parser.parse_args(["eval", "--out", "x"])
    c = ProtocolConfig()
    assert (eval_cmd.planners_of(e), e.runs, e.steps, e.trials, e.seed_base, e.checkpoint) == (
        c.planners, c.runs, c.steps, c.trials, c.seed_base, c.checkpoint)
    v = parser.parse_args(["viz"])
    s = SessionConfig()
    assert (v.map, v.route, v.planner, v.behaviours, v.seed, v.trials, v.steps, v.checkpoint) == (
        s.map, s.route, s.planner, s.behaviours, s.seed, s.trials, s.max_steps, s.checkpoint)
    with pytest.raises(SystemExit):
        main(["drive", "--help"])
    drive = DriveConfig()
    text = " ".join(capsys.readouterr().out.split())
    assert f"[s] (default {drive.planner.time_per_move})" in text and f"(default {drive.max_steps})" in text


def test_drive_viz_and_eval_take_the_same_planner_and_behaviour_names(capsys):
    from leader import attention
    from leader_cli.commands import eval as eval_cmd

    parser = build_parser()
    for planner in attention.attention_names():
        for behaviours in attention.behaviour_names():
            drive = parser.parse_args(["drive", "--planner", planner, "--behaviours", behaviours])
            viz = parser.parse_args(["viz", "--planner", planner, "--behaviours", behaviours])
            assert (drive.planner, drive.behaviours) == (viz.planner, viz.behaviours) == (planner, behaviours)
    # Both open on q = b with behaviours, the best planner measured so far.
    drive, viz = parser.parse_args(["drive"]), parser.parse_args(["viz"])
    assert attention.resolve(drive.planner, drive.behaviours) == "belief_beh"
    assert attention.resolve(viz.planner, viz.behaviours, view=True) == "belief_beh"
    # eval keeps the run logs' names; --behaviours applies to the short ones.
    given = ["eval", "--out", "x", "--planners", "uniform,belief,leader,oracle,belief_beh,esac"]
    assert eval_cmd.planners_of(parser.parse_args(given)) == ("uniform", "belief", "leader", "oracle", "belief_beh",
                                                              "esac")
    assert eval_cmd.planners_of(parser.parse_args(["eval", "--out", "x", "--planners", "belief,leader",
                                                   "--behaviours", "belief"])) == ("belief_beh", "leader_beh")
    assert eval_cmd.planners_of(parser.parse_args(["eval", "--out", "x", "--planners", "oracle",
                                                   "--behaviours", "truth"])) == ("oracle_yield",)
    assert eval_cmd.planners_of(parser.parse_args(given + ["--behaviours", "none"])) == eval_cmd.planners_of(
        parser.parse_args(given))
    # A wrong name: one line that lists the valid ones, in every command.
    for command in (["drive"], ["viz"], ["eval", "--out", "x"]):
        flag = "--planners" if command[0] == "eval" else "--planner"
        with pytest.raises(SystemExit):
            main(command + ["--behaviours", "psychic"])
        assert "invalid choice: 'psychic' (choose from 'none', 'belief', 'uniform', 'ttc', 'critical'" in (
            capsys.readouterr().err)
        if flag == "--planner":
            with pytest.raises(SystemExit):
                main(command + [flag, "astrologer"])
            assert "invalid choice: 'astrologer' (choose from 'uniform', 'ttc', 'belief', 'leader')" in (
                capsys.readouterr().err)
    # A pair that is no planner: the command says which behaviours the planner takes.
    assert main(["drive", "--planner", "uniform", "--behaviours", "belief", "--no-progress"]) == 2
    assert capsys.readouterr().err.strip() == ("leader drive: planner 'uniform' has no behaviours 'belief': with "
                                               "uniform choose behaviours none or uniform")
    assert main(["viz", "--planner", "ttc", "--behaviours", "ttc"]) == 2
    assert "leader viz: planner 'ttc' with behaviours 'ttc' (DESPOT-TTC + behaviours) is not offered in the view" in (
        capsys.readouterr().err)
    assert main(["eval", "--out", "x", "--planners", "uniform", "--behaviours", "belief"]) == 2
    assert "leader eval: planner 'uniform' has no behaviours 'belief'" in capsys.readouterr().err


def test_train_reports_a_checkpoint_error_and_fails(tmp_path, capsys):
    assert main(["train", "--out", str(tmp_path), "--resume", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("leader train: ") and "no run to resume" in err
