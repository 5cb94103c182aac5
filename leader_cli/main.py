"""The ``leader`` command: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import importlib.util
import sys

# Subcommand modules in leader_cli/commands/, in the order ``leader --help`` lists them.
COMMANDS = ("maps", "drive", "train", "train_rl", "eval", "viz", "bench")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="leader",
        description="LEADER in Python: maps, driving, training, evaluation, browser view.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        # A subcommand whose module is not part of this checkout is not offered;
        # one that is present but broken fails loudly here.
        if importlib.util.find_spec(f"leader_cli.commands.{name}") is not None:
            importlib.import_module(f"leader_cli.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
